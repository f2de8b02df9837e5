"""The evaluated methods by name (docs/architecture.md, Evaluation): each gives a fresh greedy policy per flight."""

from collections.abc import Callable

METHODS = ("sl", "lrs", "ss", "navren", "expert", "sb3-dqn", "reward-greedy")
NEEDS_CHECKPOINT = {"lrs", "ss", "navren", "sb3-dqn"}


def policy_factory(method: str, checkpoint: str | None = None) -> Callable:
    """`make(link)` -> a policy with `act(frame, depth, mask)`; `link` gives the camera's FOV."""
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
        return lambda link: RewardGreedy(link)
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
