"""Knowledge-based data aggregation (§IV-D.b) after a virtual crash.

The crash transition is (s_t, a_t, s′_t) with s′_t the crash state. Recovery then takes the
opposite action a′_t until d_c ≥ d_recover, through states r_1 … r_n (r_0 = s′_t).

- Always: (s′_t, a_F, s′_t, r_crash): going forward from the crash state crashes too.
- A turn crash also gives, for each recovery step i = 1 … n:
  (r_i, a_back, r_{i−1}, r_crash) and (r_i, a_F, r_i, r_crash).
- A forward crash gives nothing more: its recovery (backward) is outside the action space.

Our reading of a_back: the paper writes the tuple as (s_{t+i}, a′_t, s_{t+i−1}, r_crash).
The action that takes r_i back to r_{i−1}, toward the obstacle, is a_t, the crash action,
not a′_t. Labelling the recovery direction a crash would teach the agent that turning
away is dangerous. `turn_label="crash"` (default) uses a_t; `"opposite"` gives the
paper's literal a′_t for comparison.

`crashing` (the `navren` method's recover_forward="crashing"): one flag per recovery state,
whether it scores a virtual crash itself; (r_i, a_F, r_i, r_crash) is then added only where
it does. The paper adds it on every recovery state, the recovered one too, where d_c ≥
d_recover and forward is safe; the authors' code adds it only at the crash state.
"""

from collections.abc import Sequence
from typing import Literal

FORWARD, LEFT, RIGHT = 0, 1, 2
OPPOSITE = {LEFT: RIGHT, RIGHT: LEFT}


def aggregated_transitions(crash_action: int, crash_state: int, recovery_states: list[int], r_crash: float = -1.0,
                           turn_label: Literal["crash", "opposite"] = "crash",
                           crashing: Sequence[bool] | None = None) -> list[tuple[int, int, int, float]]:
    """(s, a, s2, r) tuples, all terminal, for one crash and its recovery trace (state ids)."""
    if crash_action not in (FORWARD, LEFT, RIGHT):
        raise ValueError(f"crash action {crash_action} is not in the learned action space")
    if crashing is not None and len(crashing) != len(recovery_states):
        raise ValueError(f"crashing has {len(crashing)} flags for {len(recovery_states)} recovery states")
    rows = [(crash_state, FORWARD, crash_state, r_crash)]
    if crash_action == FORWARD:
        return rows
    label = crash_action if turn_label == "crash" else OPPOSITE[crash_action]
    previous = crash_state
    for i, state in enumerate(recovery_states):
        rows.append((state, label, previous, r_crash))
        if crashing is None or crashing[i]:
            rows.append((state, FORWARD, state, r_crash))
        previous = state
    return rows
