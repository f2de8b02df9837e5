"""The one loop (server/runtime/stepper.py) on the in-process sim: Algorithm 1's reward per step, the
virtual crash's recovery and mask (§IV-C), and a recovery that hits glass it cannot see."""

import copy

import pytest

from navren_testing import SMALL_ROOM, arena_file
from protocol import Action
from server.depth.estimator import make_estimator
from server.rl.reward import D_RECOVER, RewardSettings, clearance, depth_values, reward_from_windows
from server.runtime.sim_link import SimLink
from server.runtime.stepper import OPPOSITE, Stepper

EXACT = {"noise_dist_m": 0.0, "noise_yaw_deg": 0.0, "noise_drift_m": 0.0}
RS = RewardSettings()


def stepper(arena: str, **kw) -> Stepper:
    sp = Stepper(SimLink(arena, sim=EXACT), make_estimator("oracle"), RS, **kw)
    sp.observe()
    return sp


def fly_to_a_crash(sp: Stepper):
    for _ in range(20):
        step = sp.step(Action.forward)
        assert not step.collided, "the virtual crash should come before the wall"
        if step.reward.crashed:
            return step
    raise AssertionError("no virtual crash in 20 forward steps")


@pytest.fixture
def room(tmp_path):
    return arena_file(tmp_path)


def test_a_step_is_scored_by_algorithm_1_on_s_and_s_prime(room):
    sp = stepper(room)
    s = sp.obs
    step = sp.step(Action.left)
    expect = reward_from_windows(depth_values(s.depth, RS), Action.left, depth_values(step.obs.depth, RS), RS)
    assert step.s is s and sp.obs is step.obs and step.action == Action.left
    assert (step.reward.value, step.reward.crashed, step.reward.d_c) == (expect.value, expect.crashed, expect.d_c)
    assert step.obs.pose.yaw_deg == pytest.approx(s.pose.yaw_deg + 45.0)  # left: +45°, no noise
    assert sp.mask == frozenset()


def test_a_virtual_crash_recovers_backward_until_clear_then_masks_the_crash_action(room):
    sp = stepper(room)
    crash = fly_to_a_crash(sp)
    seen = []
    rec = sp.recover(crash.action, seen.append)
    assert seen == rec.steps and len(rec.steps) >= 1
    assert all(s.action == OPPOSITE[Action.forward] == Action.backward for s in rec.steps)
    assert clearance(sp.windows, RS) >= D_RECOVER and not (rec.gave_up or rec.cut or rec.collision)
    assert all(clearance(s.windows, RS) < D_RECOVER for s in rec.steps[:-1])  # it stops at the first clear one
    assert sp.mask == {Action.forward}
    sp.step(Action.left)
    assert sp.mask == frozenset()  # only the first choice of the new episode


def test_a_recovery_out_of_budget_or_stopped_is_cut_and_masks_nothing(room):
    import threading

    sp = stepper(room)
    crash = fly_to_a_crash(sp)
    rec = sp.recover(crash.action, budget=0)
    assert rec.cut and rec.steps == [] and sp.mask == frozenset()
    stop = threading.Event()
    stop.set()
    assert sp.recover(crash.action, stop=stop).cut


def test_a_recovery_that_runs_out_of_steps_gives_up_and_still_masks(room):
    sp = stepper(room, d_recover=0.9, max_recover_steps=2)  # 0.9 scaled: never clear in this room
    crash = fly_to_a_crash(sp)
    rec = sp.recover(crash.action)
    assert rec.gave_up and len(rec.steps) == 2 and sp.mask == {Action.forward}


def test_a_recovery_move_into_unseen_glass_ends_the_recovery_where_the_sim_restarts(tmp_path):
    # From x = 1.75 one forward step is a virtual crash (the pillar), and the recovery needs two
    # backward steps; an invisible pane 0.1 m behind the hull's tail at the start stops the second.
    arena = copy.deepcopy(SMALL_ROOM)
    arena["name"] = "glass_room"
    arena["starts"][0]["xy"] = [1.75, 1.5]
    pane = 1.75 - 0.26 - 0.1  # the hull's tail is 0.26 m behind its centre; a backward step is 0.25 m
    arena["walls"].append({"from": [pane, 0.2], "to": [pane, 2.8], "height": 2.6, "thickness": 0.02,
                           "glass": True, "glass_frames": False})
    sp = stepper(arena_file(tmp_path, arena))
    crash = sp.step(Action.forward)
    assert crash.reward.crashed and not crash.collided
    seen = []
    rec = sp.recover(crash.action, seen.append)
    assert len(rec.steps) == 1 == len(seen) and clearance(rec.steps[0].windows, RS) < D_RECOVER
    assert rec.collision is not None and rec.collision.action == Action.backward
    assert sp.mask == frozenset() and not rec.gave_up
    assert (sp.obs.pose.x, sp.obs.pose.y) == pytest.approx(SMALL_ROOM["starts"][1]["xy"])  # the sim's next start


def test_distance_flown_counts_forward_moves_without_contact_only():
    """One definition of distance flown (Step.forward_m): evaluation, sessions and `navren server` use it."""
    import numpy as np

    from protocol import Observation, Pose
    from server.runtime.stepper import Step

    def obs(x, y, collided=False, pose=True):
        return Observation(vehicle="v", seq=0, cmd_seq=0, t_capture_ns=0, width=2, height=2, collided=collided,
                           pose=Pose(x=x, y=y, z=1.0, yaw_deg=0.0) if pose else None, frame=np.zeros((2, 2, 3), np.uint8))

    assert Step(obs(0, 0), Action.forward, obs(0.15, 0.2), None, None).forward_m == pytest.approx(0.25)
    assert Step(obs(0, 0), Action.left, obs(0.01, 0.0), None, None).forward_m == 0.0  # a turn's drift
    assert Step(obs(0, 0), Action.backward, obs(-0.25, 0), None, None).forward_m == 0.0  # recovery
    assert Step(obs(0, 0), Action.forward, obs(5, 5, collided=True), None, None).forward_m == 0.0  # a restart
    assert Step(obs(0, 0, pose=False), Action.forward, obs(0.25, 0, pose=False), None, None).forward_m == 0.0
