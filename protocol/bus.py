"""Zenoh session helpers: open a session as router, peer or client from settings.

Multicast scouting is always off and endpoints are explicit, so the same code runs on
loopback, across containers (where multicast does not cross the bridge) and on Wi-Fi.
"""

import json
from pathlib import Path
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
    # A router with access control (compose) wants a user and its password (or a file holding it).
    user: str | None = Field(default=None, description="Zenoh user name (NAVREN_USER)")
    password: str | None = Field(default=None, repr=False)
    password_file: Path | None = Field(default=None, description="a file holding the password")

    @classmethod
    def from_cli(cls, args) -> "BusSettings":
        """The environment's settings, with `--router` and `--prefix` where a command line gave them."""
        return cls(**{k: v for k in ("router", "prefix") if (v := getattr(args, k, None))})

    def credentials(self) -> tuple[str, str] | None:
        if not self.user:
            return None
        if self.password is None and self.password_file is None:
            raise ValueError(f"NAVREN_USER is {self.user!r} but neither NAVREN_PASSWORD nor NAVREN_PASSWORD_FILE is set")
        try:
            pw = self.password if self.password is not None else self.password_file.read_text().strip()
        except OSError as e:
            raise ValueError(f"cannot read the bus password from {self.password_file}: {e.strerror or e}") from None
        return self.user, pw

    @property
    def keys(self) -> Keys:
        return Keys(self.prefix)


def add_bus_args(parser, router_help: str = "Zenoh router endpoint to connect to") -> None:
    """`--router` and `--prefix`, as every command on the bus takes them (read by BusSettings.from_cli)."""
    parser.add_argument("--router", help=f"{router_help} (default NAVREN_ROUTER or tcp/127.0.0.1:7447)")
    parser.add_argument("--prefix", help="key expression prefix (default NAVREN_PREFIX or navren)")


def zenoh_config(mode: str, connect: list[str] = (), listen: list[str] = (),
                 credentials: tuple[str, str] | None = None) -> zenoh.Config:
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps(mode))
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("connect/endpoints", json.dumps(list(connect)))
    conf.insert_json5("listen/endpoints", json.dumps(list(listen)))
    if mode == "client":
        # A client waits for its router instead of giving up at once.
        conf.insert_json5("connect/timeout_ms", "-1")
    if credentials:
        conf.insert_json5("transport/auth/usrpwd/user", json.dumps(credentials[0]))
        conf.insert_json5("transport/auth/usrpwd/password", json.dumps(credentials[1]))
    return conf


def open_session(settings: BusSettings) -> zenoh.Session:
    if settings.mode == "router":
        conf = zenoh_config("router", listen=[settings.router, *settings.listen])
    elif settings.mode == "peer":
        conf = zenoh_config("peer", connect=[settings.router], listen=settings.listen,
                            credentials=settings.credentials())
    else:
        conf = zenoh_config("client", connect=[settings.router], credentials=settings.credentials())
    return zenoh.open(conf)


def put(publisher, msg, **encode_kwargs) -> None:
    """Encodes a message and puts it on a Zenoh publisher."""
    payload, attachment = encode(msg, **encode_kwargs)
    publisher.put(payload, attachment=attachment)
