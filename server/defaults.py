"""Names and defaults that several modules share, each stated once.

Light on purpose (no torch): the CLI, the panel and the settings validate with these alone.
"""

from typing import Literal, get_args

Estimator = Literal["oracle", "learned", "motion", "file", "onnx", "oracle-noise"]  # server/depth/estimator.py makes each
ESTIMATORS: tuple[str, ...] = get_args(Estimator)
SIM_DEPTH = ("oracle", "oracle-noise")  # the estimators that read the sim's depth part: a vehicle must send it
Preset = Literal["cpu", "paper"]  # the learner's layouts (server/rl/learner.py PRESETS)
PRESETS: tuple[str, ...] = get_args(Preset)

# The paper's data budgets per arena (§V): (expert, online) data points. Another arena gets the hallway's.
BUDGETS = {"hallway": (700, 2300), "sc_room": (600, 1400)}
DEFAULT_BUDGET = BUDGETS["hallway"]
CHECKPOINT_EVERY = 200  # data points between a session's checkpoints
MAX_RECOVER_STEPS = 8  # §IV-C: opposite moves at most before a recovery gives up

# The evaluation's settings (server/evaluation/greedy_flights.py), stated once for the CLI, the report and tests.
MAX_STEPS = 1000  # step cap per flight
STUCK_AFTER = 10  # §V: actions without a forward move that end a flight ("does not move forward for 10 iterations")
EVAL_SEED = 1000  # base seed: every method flies the same placements and noise
RANDOM_POSES = 15  # random free poses per repeat beside the 5 starts: 20 flights per checkpoint and arena


def budget(arena: str | None) -> tuple[int, int]:
    """(expert, online) data points for an arena: a shipped name or a file path (its stem)."""
    name = (arena or "").replace("\\", "/").rsplit("/", 1)[-1].removesuffix(".json")
    return BUDGETS.get(name, DEFAULT_BUDGET)
