"""A whole training session (Algorithm 2) on the in-process sim, no processes: phases and
budgets, the §IV-D.b aggregation counts, the crash mask, resume, and what a live view reads."""

import sqlite3

import pytest

from navren_testing import arena_file
from protocol import Action
from server.rl.learner import Learner, LearnerConfig
from server.rl.method import LEARNER_DEPARTURES
from server.runtime.session import TrainingSession
from server.runtime.session_config import SessionConfig
from server.runtime.sim_link import SimLink

N_EXPERT, M_PRETRAIN, N_ONLINE = 10, 6, 30


def config(**over) -> SessionConfig:
    base = dict(session="unit", n_expert=N_EXPERT, m_pretrain=M_PRETRAIN, n_online=N_ONLINE, lockstep=True,
                depth_estimator="oracle", method="paper", device="cpu", checkpoint_every=1000, seed=2)
    return SessionConfig(**{**base, **over})


def session(arena, data, cfg=None, **kw) -> TrainingSession:
    return TrainingSession(SimLink(arena, seed=2), cfg or config(), data, **kw)


def tiny_learner(cfg: SessionConfig, seed: int = 4) -> Learner:
    """A tiny Q-network with the session's method: these tests are about the loop (budgets, aggregation,
    masks, resume), not the net, whose cpu preset costs ~0.2 s an update on 2 cores (test_learner.py).
    Seed 4's greedy choices crash both forward and turning in the small room."""
    return Learner(LearnerConfig(input_size=16, widths=(2, 2, 2, 2, 2), fc=(3, 3), seed=seed,
                                 **{k: cfg.resolved(k) for k in LEARNER_DEPARTURES}))


def rows(data) -> list[tuple]:
    with sqlite3.connect(data / "replay.sqlite") as db:
        return db.execute("SELECT action, reward, terminal, expert, aggregated, episode, step, s_id, s2_id "
                          "FROM transitions ORDER BY id").fetchall()


def observations(data) -> list[tuple]:
    with sqlite3.connect(data / "replay.sqlite") as db:
        return db.execute("SELECT id, episode, step FROM observations ORDER BY id").fetchall()


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    """One session flown to the end: (its data dir, the session, its final state)."""
    tmp = tmp_path_factory.mktemp("session")
    ts = session(arena_file(tmp), tmp / "data", learner=tiny_learner(config()))
    return tmp / "data", ts, ts.run()


def test_the_budgets_of_each_phase_are_spent_exactly(finished):
    data, ts, st = finished
    assert (st.phase, st.n_expert_done, st.n_online_done) == ("stopped", N_EXPERT, N_ONLINE)
    assert ts.learner.updates == M_PRETRAIN + N_ONLINE  # m on D_E, then one per online data point (utd 1)
    flown = [r for r in rows(data) if not r[4]]
    assert sum(r[3] for r in flown) == N_EXPERT and sum(1 - r[3] for r in flown) == N_ONLINE
    assert st.steps == max(o[2] for o in observations(data))  # every command, recoveries included


def test_each_virtual_crash_stores_its_aggregated_data_points(finished):
    """The paper's rule (§IV-D.b, server/rl/aggregation.py): a forward crash adds one point, a turn
    crash 1 + 2 per recovery state; the recovery states are what was observed after the crash."""
    data, ts, st = finished
    rs, obs = rows(data), observations(data)
    crashes = [r for r in rs if r[2] and not r[4]]
    assert len(crashes) == st.crashes >= 2  # the small room crashes often
    assert {r[0] == 0 for r in crashes} == {True, False}  # forward and turn crashes: both rules below
    expected = 0
    for action, _, _, _, _, episode, step, _, _ in crashes:
        recovery = [o for o in obs if o[1] == episode and o[2] > step]
        expected += 1 if action == 0 else 1 + 2 * len(recovery)
    assert sum(r[4] for r in rs) == expected
    assert all(r[2] and r[1] == ts.cfg.reward.r_crash for r in rs if r[4])  # terminal, r_crash


def test_the_first_action_after_a_recovery_is_never_the_crash_action(finished):
    data, _, st = finished
    flown = [r for r in rows(data) if not r[4]]
    after = [(a, b) for a, b in zip(flown, flown[1:]) if a[2]]
    assert after and all(b[0] != a[0] and b[5] == a[5] + 1 for a, b in after)  # a new episode, masked


def test_a_live_view_reads_the_snapshot(finished):
    _, ts, st = finished
    snap = ts.snapshot()
    assert snap.state == st and snap.state is not ts.state  # a copy: the view cannot change the session
    assert (snap.updates, snap.depth_estimator, snap.recording) == (M_PRETRAIN + N_ONLINE, "oracle", True)
    assert snap.obs is not None and snap.obs.frame.shape == (90, 160, 3)


def test_a_stopped_session_resumes_to_the_same_totals(tmp_path):
    arena = arena_file(tmp_path)
    data = tmp_path / "data"
    first = session(arena, data, learner=tiny_learner(config()))
    first.on_step = lambda ts: ts.stop() if ts.state.n_online_done >= 5 else None
    st = first.run()
    assert st.phase == "stopped" and st.resume_phase == "online" and st.n_online_done == 5
    again = session(arena, data, resume=True)  # the learner from the first one's checkpoint
    assert again.learner.cfg == first.learner.cfg and again.learner.updates == M_PRETRAIN + 5
    st = again.run()
    assert (st.n_expert_done, st.n_online_done) == (N_EXPERT, N_ONLINE)
    assert again.learner.updates == M_PRETRAIN + N_ONLINE  # the checkpoint's updates, then the rest
    assert sum(1 for r in rows(data) if not r[3] and not r[4]) == N_ONLINE  # nothing flown twice or lost


def test_a_session_that_exists_is_refused_and_closes_its_link(finished, tmp_path):
    data, ts, _ = finished
    link = SimLink(arena_file(tmp_path), seed=0)
    with pytest.raises(ValueError, match="already exists.*--resume"):
        TrainingSession(link, config(), data)
    with pytest.raises(Exception, match="[Nn]ot connected"):  # closed: pybullet has no world left to step
        link.request(Action.forward)


@pytest.mark.parametrize("method", ["paper", "navren"])
def test_the_one_loop_flies_the_expert_phase_as_the_three_copies_did(tmp_path, method):
    """No behaviour change: the transitions the code before the stepper stored over the bus
    (tests/server/golden_expert_session.json), now in process. No learner decides here."""
    import json
    from pathlib import Path

    from server.cli.train import train_session

    golden = json.loads((Path(__file__).parent / "golden_expert_session.json").read_text())[method]
    d = tmp_path / method
    assert train_session(arena_file(tmp_path), d, "pin", seed=4, expert=40, online=0, pretrain=0, depth="oracle",
                         method=method, progress=False, lockstep=True, inprocess=True) == 0
    got = [[a, round(r, 4), bool(term), bool(agg)] for a, r, term, _, agg, *_ in rows(d)]
    assert got == golden
