"""One config (server/runtime/session_config.py): SessionConfig states every session default once, and
`navren train`, `navren bench train`, `train_session`, the panel's body and autotrain take them from it
(docs/architecture.md, "One world"). The tests walk the fields, so a default written twice fails here."""

import argparse

import pytest

from server.cli.autotrain import AutoTrainSettings
from server.cli.train import ABLATION_FIELDS, FLAGS, METHOD_FLAGS, TRUNK_FLAGS, add_train_parser, config_from_args
from server.defaults import BUDGETS, DEFAULT_BUDGET, MAX_RECOVER_STEPS
from server.panel.models import CreateSession
from server.rl.method import REWARD_DEPARTURES, discount, reward_settings
from server.runtime.session_config import SessionConfig
from server.runtime.settings import FlightSettings

# Fields that no `navren train` flag sets, and why.
NOT_FLAGS = {"arena": "--arena sets it (a shipped name or a file), with the sim it starts",
             "expert_source": "navren train flies the sim's scripted expert; teleop is the panel's",
             "reward": "the method's, with --turn-cost and --crash-windows (REWARD_DEPARTURES)",
             "turn_label": "an ablation of §IV-D.b's labels, set in code",
             **{f: "the report's Fig. 4 variants, set in code" for f in ABLATION_FIELDS}}


def train_parser():
    return add_train_parser(argparse.ArgumentParser().add_subparsers())


def test_every_config_field_is_a_train_flag_or_says_why_not():
    flagged = {f for f, _ in FLAGS + METHOD_FLAGS + TRUNK_FLAGS}
    assert flagged | set(NOT_FLAGS) == set(SessionConfig.model_fields)
    assert not flagged & set(NOT_FLAGS)


def test_train_flags_write_no_default_of_their_own():
    p = train_parser()
    by_dest = {a.dest: a for a in p._actions}
    for _, flag in FLAGS + METHOD_FLAGS + TRUNK_FLAGS + [(n, n) for n in REWARD_DEPARTURES]:
        assert by_dest[flag].default is None, f"--{flag} has a default of its own: {by_dest[flag].default!r}"
    # so a bare command line is the config's defaults, the arena's budgets among them
    for arena, (n_expert, n_online) in BUDGETS.items():
        cfg = config_from_args(p.parse_args(["--arena", arena]))
        want = SessionConfig(arena=arena)
        assert cfg == want and (cfg.n_expert, cfg.n_online, cfg.m_pretrain) == (n_expert, n_online, n_expert)
    assert config_from_args(p.parse_args([])) == SessionConfig(arena="hallway")


def test_flags_given_override_and_choices_come_from_the_field():
    p = train_parser()
    cfg = config_from_args(p.parse_args(["--arena", "sc_room", "--expert", "50", "--method", "paper",
                                         "--lockstep", "--expert-from", "d1,d2", "--turn-cost", "0.2"]))
    assert (cfg.n_expert, cfg.m_pretrain, cfg.n_online) == (50, 50, BUDGETS["sc_room"][1])
    assert cfg.method == "paper" and cfg.lockstep and cfg.expert_from == ["d1", "d2"]
    assert cfg.reward == reward_settings("paper", turn_cost=0.2)
    with pytest.raises(SystemExit):
        p.parse_args(["--depth", "sonar"])  # choices are the field's Literal


def test_train_session_parses_as_navren_train_does(tmp_path, monkeypatch):
    import server.cli.train as train

    seen = {}
    monkeypatch.setattr(train, "run_train", lambda args: seen.setdefault("cfg", config_from_args(args)) and 0)
    train.train_session("sc_room", tmp_path, "s", seed=3, inprocess=True)
    assert seen["cfg"] == SessionConfig(arena="sc_room", session="s", seed=3)
    with pytest.raises(ValueError, match="unknown training options"):
        train.train_session("hallway", tmp_path, "s", bogus=1)


def test_panel_body_and_autotrain_leave_config_fields_unset():
    shared = set(CreateSession.model_fields) & set(SessionConfig.model_fields)
    assert {"preset", "method", "n_expert", "seed", "checkpoint_every", "depth_estimator"} <= shared
    for name in shared:
        assert CreateSession.model_fields[name].default is None, f"CreateSession.{name} has its own default"
    s = AutoTrainSettings()
    for name in ("expert", "online", "pretrain", "preset", "expert_source", "depth", "depth_model", "checkpoint_every"):
        assert getattr(s, name) is None, f"AutoTrainSettings.{name} has its own default"


def test_budgets_come_from_the_arena_everywhere():
    assert SessionConfig(arena="sc_room").n_expert == BUDGETS["sc_room"][0]
    assert SessionConfig(arena="/some/where/sc_room.json").n_online == BUDGETS["sc_room"][1]
    assert (SessionConfig(arena="office").n_expert, SessionConfig().n_online) == DEFAULT_BUDGET
    assert SessionConfig(n_expert=40).m_pretrain == 40  # m = n_expert unless given


def test_one_reward_and_discount_per_method_at_every_entry_point():
    from server.evaluation.baselines.sb3_dqn import make_env
    from server.runtime.policies import RewardGreedy

    class Previewing:
        def preview(self, action):
            raise AssertionError("not flown here")

    for method in ("paper", "navren"):
        rs = reward_settings(method)
        assert SessionConfig(method=method).reward == rs
        assert FlightSettings(method=method).reward == rs  # navren server
        assert RewardGreedy(Previewing(), method=method).settings == rs
        env = make_env("hallway", depth="oracle", method=method)  # SB3 DQN
        try:
            assert env.env.rs == rs
        finally:
            env.close()
    assert FlightSettings().reward == SessionConfig().reward == reward_settings()
    assert (discount("paper"), discount("navren")) == (0.9, 0.7)
    assert SessionConfig().max_recover_steps == FlightSettings().max_recover_steps == MAX_RECOVER_STEPS


def test_the_evaluations_settings_are_stated_once():
    """Every evaluation entry point defaults to server/defaults.py's cap, stuck rule and seed."""
    import inspect

    from server.cli.eval import add_eval_parser
    from server.defaults import EVAL_SEED, MAX_STEPS, RANDOM_POSES, STUCK_AFTER
    from server.evaluation.eval_runs import run_eval
    from server.evaluation.greedy_flights import evaluate, evaluate_link, fly

    want = {"max_steps": MAX_STEPS, "stuck_after": STUCK_AFTER, "seed": EVAL_SEED}
    for fn in (fly, evaluate_link, evaluate, run_eval):
        for name, p in inspect.signature(fn).parameters.items():
            if name in want and p.default is not inspect.Parameter.empty:
                assert p.default == want[name], f"{fn.__name__}({name}={p.default}) has a default of its own"
    sub = argparse.ArgumentParser().add_subparsers()
    add_eval_parser(sub)
    args = sub.choices["eval"].parse_args(["--method", "sl"])
    assert (args.max_steps, args.stuck_after, args.seed, args.random_poses) == (MAX_STEPS, STUCK_AFTER, EVAL_SEED,
                                                                               RANDOM_POSES)


def test_navren_server_takes_reward_variables_over_the_methods_reward(monkeypatch):
    monkeypatch.setenv("NAVREN_REWARD__D_THRESH", "0.06")
    s = FlightSettings()
    assert s.reward == reward_settings("navren", d_thresh=0.06)  # the turn cost stays the method's
    assert FlightSettings(method="paper").reward.turn_cost == 0.0
