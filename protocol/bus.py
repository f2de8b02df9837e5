"""Zenoh session helpers: open a session as router, peer or client from settings.

Multicast scouting is always off and endpoints are explicit, so the same code runs on
loopback, across containers (where multicast does not cross the bridge) and on Wi-Fi.
"""

import json
from typing import Literal

import zenoh
from pydantic import Field
from pydantic_settings import BaseSettings, SettingsConfigDict

from protocol.codec import DEFAULT_MAX_BYTES, encode
from protocol.keys import Keys


class BusSettings(BaseSettings):
    """Settings every process on the bus shares (NAVREN_PREFIX, NAVREN_ROUTER, ...)."""

    model_config = SettingsConfigDict(env_prefix="NAVREN_", extra="ignore")
    prefix: str = "navren"
    mode: Literal["client", "peer", "router"] = "client"
    router: str = Field(default="tcp/127.0.0.1:7447", description="endpoint to connect to (client/peer) or listen on (router)")
    listen: list[str] = Field(default_factory=list, description="extra endpoints to listen on")
    max_payload_bytes: int = Field(default=DEFAULT_MAX_BYTES, ge=1024)

    @property
    def keys(self) -> Keys:
        return Keys(self.prefix)


def zenoh_config(mode: str, connect: list[str] = (), listen: list[str] = ()) -> zenoh.Config:
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps(mode))
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("connect/endpoints", json.dumps(list(connect)))
    conf.insert_json5("listen/endpoints", json.dumps(list(listen)))
    if mode == "client":
        # A client waits for its router instead of giving up at once.
        conf.insert_json5("connect/timeout_ms", "-1")
    return conf


def open_session(settings: BusSettings) -> zenoh.Session:
    if settings.mode == "router":
        conf = zenoh_config("router", listen=[settings.router, *settings.listen])
    elif settings.mode == "peer":
        conf = zenoh_config("peer", connect=[settings.router], listen=settings.listen)
    else:
        conf = zenoh_config("client", connect=[settings.router])
    return zenoh.open(conf)


def put(publisher, msg, **encode_kwargs) -> None:
    """Encodes a message and puts it on a Zenoh publisher."""
    payload, attachment = encode(msg, **encode_kwargs)
    publisher.put(payload, attachment=attachment)
