"""A fleet: many vehicles, one session, one replay, one learner (server/runtime/fleet.py), in process.
One vehicle is today's session byte for byte; N vehicles in lock-step are one session for a seed."""

import hashlib
import json
import sqlite3
from pathlib import Path

import numpy as np
import pytest

from navren_testing import arena_file
from server.runtime.session import TrainingSession
from server.runtime.sim_link import SimLink
from test_session import N_EXPERT, N_ONLINE, M_PRETRAIN, config, rows, tiny_learner

GOLDEN = json.loads((Path(__file__).parent / "golden_fleet_one.json").read_text())


def flown(data: Path) -> dict:
    """A session's store and weights as the golden file records them."""
    with sqlite3.connect(data / "replay.sqlite") as db:
        obs = db.execute("SELECT id, episode, step, jpeg FROM observations ORDER BY id").fetchall()
    return {"transitions": [[a, round(r, 6), bool(t), bool(e), bool(g), ep, s, s1, s2]
                            for a, r, t, e, g, ep, s, s1, s2 in rows(data)],
            "observations": [[i, ep, s, hashlib.sha1(f).hexdigest()] for i, ep, s, f in obs]}


@pytest.mark.parametrize("method", ["paper", "navren"])
def test_a_fleet_of_one_is_the_single_vehicle_session_byte_for_byte(tmp_path, method):
    """The golden file is what the session stored before it flew fleets (commit 9eafcf9): every
    transition, every frame's bytes, and the final weights."""
    golden = GOLDEN[method]
    cfg = config(method=method)
    ts = TrainingSession([SimLink(arena_file(tmp_path), seed=2)], cfg, tmp_path / "d", learner=tiny_learner(cfg))
    st = ts.run()
    got = flown(tmp_path / "d")
    assert got["transitions"] == golden["transitions"]
    assert got["observations"] == golden["observations"]
    # `places` came after the golden file (training across places): one arena, none counted.
    assert st.places == 0 and st.model_dump(exclude={"rng", "places"}) == golden["state"]
    for k, v in ts.learner.online.state_dict().items():
        np.testing.assert_allclose(v.flatten().numpy(), golden["online_weights"][k], atol=2e-6, err_msg=k)


def fleet(arena, data, n: int = 2, cfg=None, **kw) -> TrainingSession:
    cfg = cfg or config()
    links = [SimLink(arena, seed=2 + i, start=i, vehicle=f"sim{i}") for i in range(n)]
    return TrainingSession(links, cfg, data, learner=tiny_learner(cfg), **kw)


def records(data: Path, event: str) -> list[dict]:
    lines = (data / "sessions" / "unit" / "metrics.jsonl").read_text().splitlines()
    return [r for r in map(json.loads, lines) if r["event"] == event]


@pytest.fixture(scope="module")
def two(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("fleet")
    ts = fleet(arena_file(tmp), tmp / "data")
    return tmp / "data", ts, ts.run()


def test_two_vehicles_spend_one_budget_and_the_learner_holds_the_replay_ratio(two):
    data, ts, st = two
    assert (st.n_expert_done, st.n_online_done) == (N_EXPERT, N_ONLINE)
    assert ts.learner.updates == M_PRETRAIN + N_ONLINE  # utd 1 over all vehicles' data points
    steps = records(data, "step")
    assert [r["vehicle"] for r in steps[:4]] == ["sim0", "sim1", "sim0", "sim1"]  # a fixed round-robin
    per = {v: sum(r["vehicle"] == v for r in steps) for v in ("sim0", "sim1")}
    assert per["sim0"] + per["sim1"] == N_EXPERT + N_ONLINE and min(per.values()) >= 10


def test_each_vehicle_flies_its_own_episodes_and_crash_masks(two):
    data, ts, st = two
    steps = records(data, "step")
    owner: dict[int, set] = {}
    for r in steps:
        owner.setdefault(r["episode"], set()).add(r["vehicle"])
    assert all(len(v) == 1 for v in owner.values())  # an episode is one vehicle's
    assert {next(iter(v)) for v in owner.values()} == {"sim0", "sim1"}
    # Within an episode each transition starts where the one before it ended: no vehicle's s' is
    # another's s.
    by_episode: dict[int, list] = {}
    for r in rows(data):
        if not r[4]:
            by_episode.setdefault(r[5], []).append(r)
    chained = [(a, b) for ts_ in by_episode.values() for a, b in zip(ts_, ts_[1:])]
    assert chained and all(a[8] == b[7] for a, b in chained if not a[2])
    for v in ("sim0", "sim1"):  # after a crash, the vehicle's next action is not the crash action
        mine = [r for r in steps if r["vehicle"] == v]
        after = [(a, b) for a, b in zip(mine, mine[1:]) if a["crash"]]
        assert all(b["action"] != a["action"] and b["episode"] > a["episode"] for a, b in after)
    assert st.crashes == sum(r["crash"] for r in steps) >= 2


def test_a_lock_step_fleet_is_one_session_for_a_seed(two, tmp_path):
    data, _, _ = two
    again = fleet(arena_file(tmp_path), tmp_path / "again")
    again.run()
    assert flown(tmp_path / "again") == flown(data)


def test_a_fleet_refuses_what_it_cannot_fly(tmp_path):
    arena = arena_file(tmp_path)
    with pytest.raises(ValueError, match="ids must differ"):
        TrainingSession([SimLink(arena, seed=0), SimLink(arena, seed=1)], config(), tmp_path / "a")


def test_teleop_flies_the_first_vehicle_while_the_others_fly_the_scripted_expert(tmp_path):
    import threading

    from protocol import Action

    ts = fleet(arena_file(tmp_path), tmp_path / "d", cfg=config(expert_source="teleop", n_online=0, m_pretrain=0))
    moves = [Action.left, Action.forward, Action.right, Action.forward, Action.left, Action.left, Action.forward,
             Action.right, Action.forward, Action.left]

    def pilot():
        for a in moves:
            ts.submit_expert(a)
    threading.Thread(target=pilot, daemon=True).start()
    st = ts.run()
    assert st.n_expert_done == N_EXPERT
    steps = records(tmp_path / "d", "step")
    mine = [r["action"] for r in steps if r["vehicle"] == "sim0"]
    assert mine == [a.value for a in moves[:len(mine)]] and len(mine) == N_EXPERT // 2  # a move per command
    assert sum(r["vehicle"] == "sim1" for r in steps) == N_EXPERT // 2  # the scripted expert, beside it


def test_a_stopped_fleet_resumes_to_the_same_totals(tmp_path):
    arena = arena_file(tmp_path)
    first = fleet(arena, tmp_path / "d")
    first.on_step = lambda ts: ts.stop() if ts.state.n_online_done >= 7 else None
    assert first.run().n_online_done in (7, 8)  # the tick that reached 7 may have flown one more
    links = [SimLink(arena, seed=2 + i, start=i, vehicle=f"sim{i}") for i in range(2)]
    again = TrainingSession(links, config(), tmp_path / "d", resume=True)  # the learner from the checkpoint
    st = again.run()
    assert (st.n_expert_done, st.n_online_done, again.learner.updates) == (N_EXPERT, N_ONLINE, M_PRETRAIN + N_ONLINE)
    assert sum(1 for r in rows(tmp_path / "d") if not r[3] and not r[4]) == N_ONLINE  # nothing flown twice or lost
    episodes = [r["episode"] for r in records(tmp_path / "d", "step")]
    owner: dict[int, set] = {}
    for r in records(tmp_path / "d", "step"):
        owner.setdefault(r["episode"], set()).add(r["vehicle"])
    assert all(len(v) == 1 for v in owner.values()) and len(set(episodes)) >= 4  # resumed episodes are new ones


def test_apex_epsilon_is_horgan_et_al_s():
    from server.runtime.actor import apex_epsilon

    assert apex_epsilon(0, 1) == 0.4 and apex_epsilon(0, 8) == pytest.approx(0.4)
    assert apex_epsilon(7, 8) == pytest.approx(0.4 ** 8)  # ε^(1 + α), α = 7
    assert apex_epsilon(1, 3) == pytest.approx(0.4 ** 4.5)  # 1 + 7 * 1/2
