"""Names and defaults that several modules share, each stated once.

Light on purpose (no torch): the CLI, the panel and the settings validate with these alone.
"""

from typing import Literal, get_args

Estimator = Literal["oracle", "learned", "motion", "file"]  # server/depth/estimator.py makes each
ESTIMATORS: tuple[str, ...] = get_args(Estimator)
Preset = Literal["cpu", "paper"]  # the learner's layouts (server/rl/learner.py PRESETS)
PRESETS: tuple[str, ...] = get_args(Preset)

# The paper's data budgets per arena (§V): (expert, online) data points. Another arena gets the hallway's.
BUDGETS = {"hallway": (700, 2300), "sc_room": (600, 1400)}
DEFAULT_BUDGET = BUDGETS["hallway"]
CHECKPOINT_EVERY = 200  # data points between a session's checkpoints
