"""Shared by the test packages (a pytest plugin, `-p navren_testing`): a real Zenoh router, and waiting."""

import subprocess
import sys
import time

import pytest

from server.procs import free_port, stop_all, wait_port


@pytest.fixture
def router(tmp_path):
    """A real eclipse-zenoh router process on a loopback port chosen free now."""
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    log = open(tmp_path / "router.log", "wb")
    proc = subprocess.Popen([sys.executable, "-m", "server", "router", "--listen", endpoint],
                            stdout=log, stderr=subprocess.STDOUT)
    wait_port("127.0.0.1", port, proc=proc)
    yield endpoint
    stop_all([proc])


def wait_until(pred, timeout_s: float = 20.0, what: str = "condition", poll_s: float = 0.05) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if pred():
            return
        time.sleep(poll_s)
    raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")


def tensorboard_scalars(folder) -> dict[str, list[tuple[int, float]]]:
    """Every scalar of the TensorBoard event files in folder: {key: [(step, value), ...]}."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(str(folder))
    acc.Reload()
    return {k: [(e.step, round(e.value, 6)) for e in acc.Scalars(k)] for k in acc.Tags()["scalars"]}


# A small room with a pillar: random flight crashes often (training and stepper tests).
SMALL_ROOM = {
    "name": "small_room", "flight_height": 0.8,
    "walls": [{"from": a, "to": b, "height": 2.6} for a, b in
              [[[0, 0], [4, 0]], [[4, 0], [4, 3]], [[4, 3], [0, 3]], [[0, 3], [0, 0]]]],
    "objects": [{"kind": "box", "label": "pillar", "center": [2.6, 1.5, 1.3], "size": [0.4, 0.4, 2.6]}],
    "starts": [{"xy": [1.0, 1.5], "yaw_deg": 0}, {"xy": [3.3, 0.7], "yaw_deg": 90}],
}


def arena_file(folder, arena: dict = SMALL_ROOM) -> str:
    """The arena as a JSON file in `folder` (what `--arena` and SimLink take)."""
    import json
    from pathlib import Path

    p = Path(folder) / f"{arena['name']}.json"
    p.write_text(json.dumps(arena))
    return str(p)
