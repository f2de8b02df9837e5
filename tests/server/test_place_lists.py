"""Training across a list of places (`--arenas procedural,hallway`): each episode in the list's next
entry, a shipped arena as it ships, the procedural ones from one stream of training seeds."""

import json

import pytest

from server.rl.learner import Learner, LearnerConfig
from server.rl.method import LEARNER_DEPARTURES
from server.runtime.session import TrainingSession
from server.runtime.session_config import SessionConfig
from server.runtime.sim_link import SimLink


def test_a_session_alternates_a_shipped_arena_with_procedural_ones(tmp_path):
    cfg = SessionConfig(session="mix", arena="hallway", arenas="procedural:100020,sc_room", n_expert=40,
                        m_pretrain=4, n_online=40, lockstep=True, depth_estimator="oracle", device="cpu",
                        checkpoint_every=1000, seed=3)
    learner = Learner(LearnerConfig(input_size=16, widths=(2, 2, 2, 2, 2), fc=(3, 3), seed=4,
                                    **{k: cfg.resolved(k) for k in LEARNER_DEPARTURES}))
    st = TrainingSession(SimLink("hallway", seed=3), cfg, tmp_path / "data", learner=learner).run()
    lines = [json.loads(x) for x in (tmp_path / "data" / "sessions" / "mix" / "metrics.jsonl").read_text().splitlines()]
    places = [m for m in lines if m["event"] == "place"]
    assert len(places) == st.places >= 3
    assert [p["arena_seed"] for p in places[::2]] == list(range(100_020, 100_020 + len(places[::2])))
    assert all(p["arena"] == "sc_room" and p["arena_seed"] is None for p in places[1::2])
    assert all(p["arena"].endswith(f"-{p['arena_seed']}") for p in places[::2])


def test_a_list_with_a_held_out_seed_is_refused():
    with pytest.raises(ValueError, match="held out for evaluation"):
        SessionConfig(session="x", arenas="sc_room,procedural:1000003")
