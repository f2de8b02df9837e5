"""TensorBoard event files of a session, under the keys RL users know (issue 20)."""

from types import SimpleNamespace

from navren_testing import tensorboard_scalars as scalars
from server.runtime.tensorboard_log import TensorBoardLog


def test_steps_and_episodes_become_sb3_style_scalars(tmp_path):
    tb = TensorBoardLog(tmp_path)
    st = SimpleNamespace(steps=0, crashes=0, collisions=0)
    for i, (loss, q) in enumerate([(None, None), (0.5, 0.9), (0.25, 1.1)], start=1):
        st.steps = i
        st.crashes = i - 1
        tb.record({"event": "step", "loss": loss, "mean_max_q": q, "reward": 0.1 * i, "d_c": 1.0,
                   "updates": i, "p_greedy": 0.2}, st)
    tb.record({"event": "episode", "return": 2.0, "length": 3, "distance_m": 0.75}, st)
    st.steps = 7
    tb.record({"event": "episode", "return": -1.0, "length": 4, "distance_m": 1.25}, st)
    tb.close()
    s = scalars(tmp_path)
    assert s["train/loss"] == [(2, 0.5), (3, 0.25)]  # no loss before the first update: no point
    assert s["train/q_mean"] == [(2, 0.9), (3, 1.1)]
    assert s["rollout/ep_rew_mean"] == [(3, 2.0), (7, 0.5)]  # mean of 2.0 and -1.0
    assert s["rollout/ep_len_mean"] == [(3, 3.0), (7, 3.5)]
    assert s["navren/safe_flight_m"] == [(3, 0.75), (7, 1.0)]
    assert s["navren/virtual_crashes"] == [(1, 0.0), (2, 1.0), (3, 2.0)]
    assert s["navren/epsilon_greedy"][-1] == (3, 0.2)


def test_time_fps_is_steps_over_wall_time(tmp_path):
    clock = iter([100.0, 102.0])
    tb = TensorBoardLog(tmp_path, clock=lambda: next(clock))
    st = SimpleNamespace(steps=0, crashes=0, collisions=0)
    for step in (1, 51):
        st.steps = step
        tb.record({"event": "step"}, st)
    tb.close()
    assert scalars(tmp_path)["time/fps"] == [(51, 25.0)]  # 50 steps in 2 s
