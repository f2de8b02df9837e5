"""`navren router`: eclipse-zenoh in router mode (the embedded default's bus)."""

import json
import logging
import threading
from pathlib import Path

from protocol.bus import zenoh_config
from protocol.lifecycle import wait_for_stop
from server.access import router_config

import zenoh

log = logging.getLogger("navren.router")


def run_router(listen: list[str], stop: threading.Event, access: Path | None = None, prefix: str = "navren",
               vehicles: list[str] = (), config: Path | None = None, connect: list[str] = ()) -> None:
    """`access`: a folder of credentials (made there on first use); then only known users connect,
    each limited to its role's keys (server/access.py). `config`: a zenohd configuration written by
    `navren access` (the compose router's), for its authentication and access control. Without
    either the router is open (the loopback default). `connect`: other routers to mesh with (another
    machine's: a fleet's actors and learner, docs/architecture.md), retried until they answer."""
    conf = zenoh_config("router", listen=listen, connect=connect)
    if connect:
        conf.insert_json5("connect/exit_on_failure", "false")
    rc = router_config(access, prefix, list(vehicles), listen) if access is not None else None
    if config is not None:
        try:
            rc = json.loads(Path(config).read_text())
        except (OSError, ValueError) as e:
            raise ValueError(f"router config {config}: {e}") from None
    if rc is not None:
        conf.insert_json5("transport/auth/usrpwd/dictionary_file", json.dumps(rc["transport"]["auth"]["usrpwd"]
                                                                            ["dictionary_file"]))
        conf.insert_json5("access_control", json.dumps(rc["access_control"]))
    with zenoh.open(conf) as session:
        log.info("zenoh router %s listening on %s%s", session.zid(), ", ".join(listen),
                 f", access control from {access or config}" if rc else "")
        wait_for_stop(stop)
