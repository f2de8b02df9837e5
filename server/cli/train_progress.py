"""What `navren train` shows a user while a session runs: the plan first, then one bar per phase
in turn (expert steps, pretrain updates, online steps), then the outcome and what to run next."""

import threading

from tqdm import tqdm

# Seconds per unit on an idle 2-core CPU with the cpu preset (`make run`, 700 + 700 + 2300: 158 s
# in `navren bench train`, 21 s of them pretraining and 113 s online).
EXPERT_S, UPDATE_S, ONLINE_S = 0.035, 0.03, 0.05


def estimate_s(n_expert: int, m_pretrain: int, n_online: int) -> float:
    return n_expert * EXPERT_S + m_pretrain * UPDATE_S + n_online * ONLINE_S


def plan(cfg, arena: str, data_dir, resume: bool, vehicles: int = 1) -> str:
    """The lines printed before anything starts: what will run, where results go, how long."""
    sid = cfg.session
    fleet = f", {vehicles} vehicles feeding one learner (replay ratio {cfg.utd:g})" if vehicles > 1 else ""
    lines = [f"navren train: {'resuming' if resume else 'session'} {sid!r}: NAVREN-RL ({cfg.method} method, "
             f"{cfg.preset} preset, {cfg.depth_estimator} depth) in {arena}{fleet}",
             f"  expert {cfg.n_expert} steps -> pretrain {cfg.m_pretrain} updates -> online {cfg.n_online} steps"
             + (" (lock-step)" if cfg.lockstep else ""),
             f"  results: {data_dir}/checkpoints/{sid}/learner.*, {data_dir}/sessions/{sid}/ (metrics.jsonl, "
             f"curves.png); logs: {data_dir}/logs/"]
    if cfg.preset == "cpu":
        m = estimate_s(cfg.n_expert, cfg.m_pretrain, cfg.n_online) / 60
        took = "under a minute" if 2.4 * m < 1 else f"about {max(1, round(m))} min on an idle 2-core CPU, " \
            f"{round(2.4 * m)} beside other work"
        lines.append(f"  {took}; Ctrl-C stops it, --resume goes on")
    else:
        lines.append("  the paper preset is sized for a GPU: on a CPU it takes hours")
    return "\n".join(lines)


class PhaseBars:
    """One bar per phase, opened when the session enters it and left on screen when it ends.
    Reads the session twice a second from its own thread (counters only)."""

    def __init__(self, ts, enabled: bool = True):
        self.ts, self.enabled = ts, enabled
        self.phase: str | None = None
        self.bar: tqdm | None = None
        self._done = threading.Event()
        self._thread = threading.Thread(target=self._poll, daemon=True, name="train-progress")

    def start(self) -> "PhaseBars":
        if self.enabled:
            self._thread.start()
        return self

    def close(self) -> None:
        self._done.set()
        if self.enabled:
            self._thread.join(2.0)
            self.refresh()
            if self.bar is not None:
                self.bar.close()

    def _done_in(self, phase: str, snap) -> int:
        st, cfg = snap.state, self.ts.cfg
        return {"expert": st.n_expert_done, "pretrain": min(snap.updates, cfg.m_pretrain),
                "online": st.n_online_done}[phase]

    def _poll(self) -> None:
        while not self._done.wait(0.5):
            self.refresh()

    def refresh(self) -> None:
        snap = self.ts.snapshot()
        st, cfg = snap.state, self.ts.cfg
        phase = {"recover": "online", "stopped": self.phase, "waiting": self.phase}.get(st.phase, st.phase)
        if phase is None:
            return
        if phase != self.phase:
            if self.bar is not None:  # the phase it left is complete: show it so
                self.bar.update(self._done_in(self.phase, snap) - self.bar.n)
                self.bar.close()
            total = {"expert": cfg.n_expert, "pretrain": cfg.m_pretrain, "online": cfg.n_online}[phase]
            self.bar = tqdm(total=total, desc=f"{phase:8s}", unit="update" if phase == "pretrain" else "step",
                            mininterval=0.5, dynamic_ncols=True)
            self.phase = phase
        self.bar.update(self._done_in(phase, snap) - self.bar.n)
        loss = snap.loss
        if phase == "pretrain":
            self.bar.set_postfix_str(f"loss {loss:.4f}" if loss is not None else "", refresh=False)
        else:
            self.bar.set_postfix_str(f"episode {st.episode} virtual crashes {st.crashes} collisions {st.collisions}"
                                     + (f" updates {snap.updates}" if phase == "online" else ""),
                                     refresh=False)


def outcome(st, cfg, stopped_by_user: bool) -> str:
    """`finished` (every budget spent), `stopped by the user`, or `ended early` (the vehicle was lost)."""
    if st.n_expert_done >= cfg.n_expert and st.n_online_done >= cfg.n_online:
        return "finished"
    return "stopped by the user" if stopped_by_user else "ended early"


def next_steps(arena: str, ckpt) -> list[str]:
    return [f"navren eval --arena {arena} --method navren --checkpoint {ckpt}",
            f"navren up --arena {arena} --policy navren --checkpoint {ckpt}"]
