"""`navren router`: eclipse-zenoh in router mode (the embedded default's bus)."""

import logging
import threading

from protocol.bus import zenoh_config

import zenoh

log = logging.getLogger("navren.router")


def run_router(listen: list[str], stop: threading.Event) -> None:
    with zenoh.open(zenoh_config("router", listen=listen)) as session:
        log.info("zenoh router %s listening on %s", session.zid(), ", ".join(listen))
        stop.wait()
