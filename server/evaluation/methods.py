"""The evaluated methods by name (docs/architecture.md, Evaluation): each gives a fresh greedy policy per flight."""

from collections.abc import Callable

METHODS = ("sl", "lrs", "ss", "navren", "expert", "sb3-dqn", "reward-greedy")
NEEDS_CHECKPOINT = {"lrs", "ss", "navren", "sb3-dqn"}
UNMASKABLE = {"sb3-dqn", "reward-greedy"}  # policies that ignore an action mask (so a guard)


def policy_factory(method: str, checkpoint: str | None = None, guard: bool = False, depth: str = "learned",
                   depth_model: str | None = None, rl_method: str | None = None) -> Callable:
    """`make(link)` -> a policy with `act(frame, depth, mask)`; `link` gives the camera's FOV.

    `guard`: behind the flight guard (server/runtime/policies.py Guarded), which reads `depth`
    ("oracle": the sim's map that evaluation hands every policy; else an estimator of its own).
    `rl_method` (paper or navren, default navren): whose reward reward-greedy and the guard read.
    """
    make = _factory(method, checkpoint, rl_method)
    if not guard:
        return make
    if method in UNMASKABLE:
        raise ValueError(f"method {method} cannot fly behind the flight guard: its policy takes no action mask")
    from server.depth.estimator import make_estimator
    from server.rl.method import DEFAULT_METHOD, reward_settings
    from server.runtime.policies import Guarded

    rs = reward_settings(rl_method or DEFAULT_METHOD)
    # None: the map the flight hands over. A motion estimator keeps the last frame, so one per flight.
    shared = None if depth in ("oracle", "motion") else make_estimator(depth, depth_model)
    return lambda link: Guarded(make(link), rs, make_estimator(depth, depth_model) if depth == "motion" else shared)


def _factory(method: str, checkpoint: str | None, rl_method: str | None = None) -> Callable:
    from server.runtime.policies import GreedyQ, RewardGreedy, ScriptedExpert, StraightLine

    if method not in METHODS:
        raise ValueError(f"unknown method {method!r}; choose one of {', '.join(METHODS)}")
    if method in NEEDS_CHECKPOINT and not checkpoint:
        raise ValueError(f"method {method} needs --checkpoint (train one first, see `navren baseline` / `navren train`)")
    if method == "sl":
        return lambda link: StraightLine()
    if method == "expert":
        return lambda link: ScriptedExpert(link.info.hfov_deg, link.info.vfov_deg)
    if method == "reward-greedy":
        return lambda link: RewardGreedy(link, method=rl_method)
    if method == "navren":
        from server.rl.learner import Learner
        from server.rl.checkpoint_files import resolve_learner

        learner = Learner.load(resolve_learner(checkpoint))
        return lambda link: GreedyQ(learner)
    if method == "sb3-dqn":
        from server.evaluation.baselines.sb3_dqn import SB3Policy

        model = SB3Policy.load_model(checkpoint)
        return lambda link: SB3Policy(model)
    from server.evaluation.baselines.classifier import FrameClassifier

    clf = FrameClassifier.load(checkpoint, expect=method)
    if method == "lrs":
        from server.evaluation.baselines.lrs import LRSPolicy

        return lambda link: LRSPolicy(clf)
    from server.evaluation.baselines.ss import SSPolicy

    return lambda link: SSPolicy(clf)
