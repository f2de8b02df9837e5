"""Training across places (docs/architecture.md, "Places"): a session moves its sim vehicle to the next
procedural training arena every episode, over the bus, and never into a held-out one."""

import json
import sqlite3
import subprocess
import sys

import pytest

from protocol.arena_seeds import TRAIN_ARENA_SEEDS
from protocol.bus import BusSettings, open_session
from server.runtime.link import FlightError, query_info, reset_vehicle
from server.runtime.procs import stop_all
from sim_client.arena_families import FAMILIES

from procs_util import start

PREFIX = "tplaces"
pytestmark = [pytest.mark.process, pytest.mark.bus]


def train(router, data, *extra):
    return subprocess.run([sys.executable, "-m", "server", "train", "--attach", "--router", router, "--prefix", PREFIX,
                           "--data-dir", str(data), "--no-progress", "--depth", "oracle", "--eval-steps", "0", *extra],
                          capture_output=True, text=True, timeout=240)


def test_every_episode_flies_in_the_next_training_arena(router, tmp_path):
    sim = start(tmp_path, "sim", "sim_client", "--arena", "hallway", "--router", router, "--prefix", PREFIX)
    data = tmp_path / "data"
    try:
        held_out = train(router, data, "--arenas", "procedural:1000000", "--expert", "5", "--online", "5")
        assert held_out.returncode == 2 and "held out for evaluation" in held_out.stderr
        r = train(router, data, "--arenas", "procedural:100010", "--expert", "30", "--online", "30", "--pretrain", "5")
        assert r.returncode == 0, r.stderr[-3000:]
        with open_session(BusSettings(router=router, prefix=PREFIX)) as session:
            bus = BusSettings(router=router, prefix=PREFIX)
            now_in = query_info(session, bus, "sim0").arena
            with pytest.raises(FlightError, match="not one of the sim's shipped arenas"):
                reset_vehicle(session, bus, "sim0", free_pose_seed=1, arena="nowhere")
            assert query_info(session, bus, "sim0").arena == now_in  # a refused reset moves nothing
            reset_vehicle(session, bus, "sim0", free_pose_seed=1, arena="sc_room")  # a shipped one, by name
            assert query_info(session, bus, "sim0").arena == "sc_room"
    finally:
        stop_all([sim])
    summary = json.loads(r.stdout.strip().splitlines()[-1])
    lines = [json.loads(x) for x in (data / "sessions" / "train" / "metrics.jsonl").read_text().splitlines()]
    places = [m for m in lines if m["event"] == "place"]
    episodes = [m for m in lines if m["event"] == "episode"]
    # The first episode already in a procedural arena, then one new arena each, seeds in order.
    assert [p["arena_seed"] for p in places] == list(range(100_010, 100_010 + len(places)))
    assert all(p["arena_seed"] in TRAIN_ARENA_SEEDS for p in places)
    assert places[0]["episode"] == 1 and len(places) == len(episodes) + 1 == summary["episodes"]
    assert [p["arena"] for p in places] == [f"{FAMILIES[p['arena_seed'] % 5]}-{p['arena_seed']}" for p in places]
    assert len({p["arena"].split("-")[0] for p in places}) >= 2
    assert now_in == places[-1]["arena"]  # the sim flies the last one still
    # Each episode's steps are in its own place: the stored observations of an episode share it.
    db = sqlite3.connect(data / "replay.sqlite")
    eps = {e for (e,) in db.execute("SELECT DISTINCT episode FROM observations WHERE session='train'")}
    assert eps == {p["episode"] for p in places}
    assert (summary["expert"], summary["online"]) == (30, 30)
