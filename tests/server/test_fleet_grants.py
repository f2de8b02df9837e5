"""The learner's grants to a fleet's actors (server/runtime/fleet_hub.py), on hand-computed cases,
and the replay store's batch: one transaction, all of it or none."""

import sqlite3

import pytest

from server.rl.replay import ReplayStore, TransitionRow
from server.runtime.fleet_hub import ActorBook, grantable, kept_up, share


@pytest.mark.parametrize("phase, expert_left, online_left, online_done, online_updates, utd, slack, room", [
    ("expert", 6, 40, 0, 0, 1.0, 2, 6),  # the expert budget's rest
    ("online", 0, 35, 5, 5, 1.0, 2, 2),  # kept up: 5 updates for 5 points, plus one tick of slack
    ("online", 0, 35, 5, 3, 1.0, 2, 0),  # the learner is 2 behind: the slack is used up
    ("online", 0, 35, 5, 10, 2.0, 2, 2),  # utd 2: 10 updates keep up with 5 points
    ("online", 0, 1, 5, 50, 1.0, 4, 1),  # the budget's last point
    ("pretrain", 0, 40, 0, 0, 1.0, 4, 0),  # actors hover while the learner pre-trains
    ("online", 0, 58, 2, 0, 0.25, 2, 2),  # utd 0.25: round(0.25 · 2) = 0 updates keep up with 2 points
    ("online", 0, 50, 10, 2, 0.25, 2, 2),  # 2 updates keep up with 10 points (round(2.5) = 2), not 11
])
def test_grantable_holds_the_budget_and_the_replay_ratio(phase, expert_left, online_left, online_done,
                                                         online_updates, utd, slack, room):
    assert grantable(phase, expert_left, online_left, online_done, online_updates, utd, slack) == room


@pytest.mark.parametrize("updates, utd, points", [(0, 1.0, 0), (7, 1.0, 7), (0, 0.25, 2), (1, 0.25, 5), (2, 0.25, 10),
                                                   (3, 2.0, 1), (4, 2.0, 2)])
def test_kept_up_is_the_most_points_whose_updates_are_done(updates, utd, points):
    assert kept_up(updates, utd) == points
    assert round(utd * points) <= updates < round(utd * (points + 1)) or utd > 1  # the next point needs one more


def test_share_gives_each_actor_its_ticks_in_order_and_counts_what_they_hold():
    a, b = ActorBook("ra", 2), ActorBook("rb", 2)
    share(3, [a, b], ticks=1)
    assert (a.allowed, b.allowed) == (2, 1)
    a.ingested = 2  # a sent its two; b still holds one
    share(3, [a, b], ticks=1)  # 3 less the one b holds: a gets its two, none is left for b
    assert (a.allowed, b.allowed) == (4, 1)
    share(4, [a, b], ticks=1)  # 4 less the 2 + 1 held: one to give, and only b has room for it
    assert (a.allowed, b.allowed) == (4, 2)
    share(10, [a, b])  # two ticks each: a holds 2 and may hold 4, b holds 2 and may hold 4
    assert (a.allowed, b.allowed) == (6, 4)


def test_a_batch_is_stored_whole_or_not_at_all(tmp_path):
    store = ReplayStore(tmp_path / "replay.sqlite")
    frame = b"\xff\xd8" + bytes(100) + b"\xff\xd9"
    ids = store.add_batch("s", [(frame, (1, 1, 1), 1, 1, "jpeg"), (frame, (1, 0.5, 1), 1, 2, "jpeg")],
                          [TransitionRow(-1, 0, 0.3, -2, terminal=False, expert=True, aggregated=False, episode=1, step=2)])
    assert len(ids) == 2 and store.data_points("s", expert=True) == 1
    more = [TransitionRow(ids[1], 1, 0.1, -1, terminal=False, expert=True, aggregated=False, episode=1, step=3),
            TransitionRow(-1, 0, 0.1, -5, terminal=False, expert=True, aggregated=False, episode=1, step=3)]
    with pytest.raises(ValueError, match="row names batch observation 4, the batch has 1"):
        store.add_batch("s", [(frame, (1, 1, 1), 1, 3, "jpeg")], more)
    with pytest.raises(ValueError, match="unknown observation id"):
        store.add_batch("s", [(frame, (1, 1, 1), 1, 3, "jpeg")],
                        [TransitionRow(999, 1, 0.1, -1, terminal=False, expert=True, aggregated=False, episode=1, step=3)])
    store.close()
    with sqlite3.connect(tmp_path / "replay.sqlite") as db:  # neither refused batch left anything behind
        assert db.execute("SELECT COUNT(*) FROM observations").fetchone()[0] == 2
        assert db.execute("SELECT COUNT(*) FROM transitions").fetchone()[0] == 1
