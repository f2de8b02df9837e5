"""The two methods (server/rl/method.py): departures, their order of precedence, and the
NAVREN_REWARD__* variables that training and reward-greedy must honour."""

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from protocol.messages import Action
from server.rl.method import DEPARTURES, METHODS, departure, reward_settings
from server.rl.reward import D_RECOVER, RewardSettings, compute_reward
from server.runtime.session_config import SessionConfig
from server.runtime.settings import FlightSettings


def test_paper_is_the_paper_and_navren_departs():
    paper = reward_settings("paper")
    assert paper == RewardSettings()  # Algorithm 1 as written: no turn cost
    assert paper.turn_cost == 0.0
    assert reward_settings("navren").turn_cost == departure("navren", "turn_cost") > 0.0
    for d in DEPARTURES:
        assert departure("paper", d.name) == d.paper and departure("navren", d.name) == d.navren
        assert len(d.why) > 40, f"departure {d.name} needs its reason"


def test_unknown_method_is_refused_by_name():
    with pytest.raises(ValueError, match="unknown method 'pape'.*paper, navren"):
        departure("pape", "turn_cost")
    with pytest.raises(ValueError):
        SessionConfig(method="pape")


def test_explicit_beats_environment_beats_method(monkeypatch):
    monkeypatch.setenv("NAVREN_REWARD__TURN_COST", "0.25")
    assert reward_settings("paper").turn_cost == 0.25
    assert reward_settings("navren", turn_cost=0.05).turn_cost == 0.05
    assert reward_settings("navren", turn_cost=None).turn_cost == 0.25  # None: unset


def test_session_config_reads_reward_variables(monkeypatch):
    # The bug: SessionConfig.reward was a plain RewardSettings() and ignored these.
    monkeypatch.setenv("NAVREN_REWARD__D_THRESH", "0.05")
    monkeypatch.setenv("NAVREN_REWARD__ALPHA", "0.25")
    for m in METHODS:
        cfg = SessionConfig(method=m)
        assert (cfg.reward.d_thresh, cfg.reward.alpha) == (0.05, 0.25)
    assert SessionConfig().reward.turn_cost == departure("navren", "turn_cost")
    assert SessionConfig(method="paper").reward.turn_cost == 0.0


def test_bad_reward_variable_names_the_field(monkeypatch):
    monkeypatch.setenv("NAVREN_REWARD__D_THRESH", "-1")
    with pytest.raises(ValueError, match="d_thresh"):
        SessionConfig()


def test_saved_reward_survives_a_resume_under_other_variables(monkeypatch):
    saved = SessionConfig(method="navren").model_dump(mode="json")
    monkeypatch.setenv("NAVREN_REWARD__TURN_COST", "0.5")
    assert SessionConfig.model_validate(saved).reward.turn_cost == departure("navren", "turn_cost")


def test_departures_resolve_from_the_session_or_the_method():
    assert SessionConfig(method="paper").resolved("recover_forward") == "every"
    assert SessionConfig(method="navren").resolved("recover_forward") == "crashing"
    assert SessionConfig(method="paper", recover_forward="crashing").resolved("recover_forward") == "crashing"
    assert SessionConfig(method="paper").resolved("gamma") == 0.9
    assert SessionConfig(method="navren", gamma=0.3).resolved("gamma") == 0.3


def test_one_d_recover_default():
    # It was 0.05 in SessionConfig and 0.04 in FlightSettings.
    assert SessionConfig().d_recover == FlightSettings().d_recover == D_RECOVER


def test_turn_cost_is_charged_on_turns_only():
    rs = RewardSettings(turn_cost=0.1)
    s, s2 = np.full((12, 20), 4.0), np.full((12, 20), 4.0)  # d = 4 m: scaled 0.3, no side term
    assert compute_reward(s, Action.forward, s2, rs).value == pytest.approx(0.3)
    assert compute_reward(s, Action.left, s2, rs).value == pytest.approx(0.2)
    assert compute_reward(s, Action.right, s2, rs).value == pytest.approx(0.2)
    near = np.full((12, 20), 0.3)  # a virtual crash is r_crash, with or without a turn cost
    assert compute_reward(s, Action.left, near, rs).value == -1.0


def test_reward_greedy_honours_reward_variables(monkeypatch):
    from server.runtime.policies import RewardGreedy

    class Link:
        def preview(self, action):
            return None, np.full((12, 20), 4.0), False

    monkeypatch.setenv("NAVREN_REWARD__D_THRESH", "0.4")  # 4 m scaled is 0.3 < 0.4: every action crashes
    assert set(RewardGreedy(Link()).values(np.full((12, 20), 4.0)).values()) == {-1.0}
    monkeypatch.delenv("NAVREN_REWARD__D_THRESH")
    # The default method's reward, as training's: navren charges its turn cost of 0.1; paper does not.
    assert RewardGreedy(Link()).values(np.full((12, 20), 4.0))[Action.left] == pytest.approx(0.2)
    assert RewardGreedy(Link(), method="paper").values(np.full((12, 20), 4.0))[Action.left] == pytest.approx(0.3)


def test_crash_windows_all_crashes_on_a_near_side_window():
    # lcr map: left 0.3 m (under d_thresh's 0.40 m), centre and right 4 m.
    d = np.full((12, 20), 4.0)
    d[:, :5] = 0.3
    centre, every = RewardSettings(), RewardSettings(crash_windows="all")
    far = np.full((12, 20), 4.0)
    r = compute_reward(far, Action.forward, d, centre)
    assert not r.crashed and r.clearance == pytest.approx(r.d_c)
    r = compute_reward(far, Action.forward, d, every)
    assert r.crashed and r.value == -1.0 and r.clearance == pytest.approx(0.3 * 0.075)
    assert reward_settings("navren").crash_windows == "all" and reward_settings("paper").crash_windows == "centre"


@pytest.mark.parametrize("raw, n", [("", 1), ("2", 2), ("0", 1), ("two", 1)])
def test_torch_threads_setting(monkeypatch, raw, n):
    from server.runtime.threads import torch_threads

    monkeypatch.setenv("NAVREN_TORCH_THREADS", raw)
    assert torch_threads() == n


def test_openmp_waits_passively_unless_the_user_chose(monkeypatch):
    from server.runtime.threads import passive_openmp

    monkeypatch.delenv("OMP_WAIT_POLICY", raising=False)
    passive_openmp()
    assert os.environ["OMP_WAIT_POLICY"] == "PASSIVE"
    monkeypatch.setenv("OMP_WAIT_POLICY", "ACTIVE")
    passive_openmp()
    assert os.environ["OMP_WAIT_POLICY"] == "ACTIVE"


@pytest.mark.process  # a fresh interpreter: torch not yet loaded
def test_the_cli_sets_the_wait_policy_before_torch_loads():
    code = ("import os, sys\nfrom server.cli.main import main\ntry:\n    main(['--help'])\nexcept SystemExit:\n    pass\n"
            "print(os.environ.get('OMP_WAIT_POLICY'), 'torch' in sys.modules)")
    env = {k: v for k, v in os.environ.items() if k != "OMP_WAIT_POLICY"}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True,
                         cwd=Path(__file__).resolve().parents[2]).stdout.split()
    assert out[-2:] == ["PASSIVE", "False"]


@pytest.mark.parametrize("method, preset, trunk, frozen, layers_fixed", [
    ("navren", "cpu", None, None, 1),     # conv1 from the shipped trunk, fixed
    ("paper", "cpu", None, None, 0),      # random init, every layer trained
    ("navren", "cpu", "none", 0, 0),      # the departure turned off
    ("navren", "paper", None, None, 0),   # no shipped trunk of the paper preset's shape
])
def test_the_frozen_conv_departure_takes_its_layers_from_the_shipped_trunk(method, preset, trunk, frozen,
                                                                          layers_fixed):
    import torch

    from server.rl.trunk import SHIPPED, load_trunk
    from server.runtime.session_setup import learner_for

    cfg = SessionConfig(method=method, preset=preset, trunk=trunk, frozen_convs=frozen, device="cpu")
    lrn = learner_for(cfg, Path("/nonexistent/learner"), Path("/nonexistent"), resume=False)
    assert lrn.n_frozen == layers_fixed
    convs = [m for m in lrn.online.features if isinstance(m, torch.nn.Conv2d)]
    assert [all(not p.requires_grad for p in c.parameters()) for c in convs] == [i < layers_fixed for i in range(5)]
    if layers_fixed:
        ref = type(lrn.online)(lrn.cfg.input_size, 3, lrn.cfg.widths, lrn.cfg.fc)
        load_trunk(ref, SHIPPED)
        assert torch.equal(convs[0].weight, ref.features[0].weight)
