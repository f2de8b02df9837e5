"""What a training session starts from: its learner and its state, new or resumed.

A resume continues from the last checkpoint and counts every data point committed since
(server/runtime/session.py): nothing flown is lost, nothing is flown twice.
"""

from pathlib import Path

from server.rl.learner import PRESETS, Learner
from server.rl.method import LEARNER_DEPARTURES
from server.rl.replay import ReplayStore
from server.rl.checkpoint_files import previous
from server.runtime.session_config import SessionConfig, SessionState


def learner_for(cfg: SessionConfig, ckpt: Path, data_dir: Path, resume: bool) -> Learner:
    """The checkpoint's learner on a resume, else a new one: the preset with the session's overrides."""
    import torch

    device = cfg.device
    if device == "auto":
        device = "cuda" if torch.cuda.is_available() else "cpu"
    if resume and ckpt.with_suffix(".json").exists():
        try:
            return Learner.load(ckpt, device=device)
        except Exception as e:  # noqa: BLE001 - torn or damaged files: say which, and what to do
            prev = previous(ckpt)
            raise ValueError(
                f"checkpoint {ckpt} (.json/.safetensors) cannot be read ({type(e).__name__}: {e}). "
                f"`navren data check --data-dir {data_dir}` tests every file; the checkpoint before it is "
                f"kept at {prev}.*: copy both files over {ckpt}.* to resume from there") from None
    over = {k: getattr(cfg, k) for k in ("lr", "double", "clip", "target_net", "trunk", "freeze_trunk", "frame_stack")
            if getattr(cfg, k) is not None}
    for name in LEARNER_DEPARTURES:
        over[name] = cfg.resolved(name)
    if over.get("frozen_convs") and "trunk" not in over:
        # Fixed random layers are no trunk: they come from the shipped one, which has the cpu
        # preset's shape; other presets train every layer (docs/architecture.md).
        if cfg.preset == "cpu":
            over["trunk"] = "shipped"
        else:
            over["frozen_convs"] = 0
    if over.get("trunk") == "none":
        over["trunk"] = None
    return Learner(PRESETS[cfg.preset].model_copy(update={**over, "seed": cfg.seed}), device=device)


def resumed_state(store: ReplayStore, cfg: SessionConfig, learner: Learner, data_dir: Path) -> SessionState:
    """The saved state, its counts taken from the store (data committed after the checkpoint counts)."""
    raw = store.load_state(cfg.session)
    if raw is None:
        raise ValueError(f"no session {cfg.session!r} to resume in {data_dir}")
    st = SessionState.model_validate(raw["state"])
    st.n_expert_done = store.data_points(cfg.session, expert=True, expert_from=tuple(cfg.expert_from))
    st.n_online_done = store.data_points(cfg.session, expert=False)
    if st.phase == "stopped":
        st.phase = st.resume_phase or "online"
    if st.phase == "recover":
        st.phase = "online"
    if st.phase == "pretrain" and learner.updates >= cfg.m_pretrain:
        st.phase = "online"
    step, episode = store.last_step(cfg.session)
    st.steps = max(st.steps, step)
    st.episode = max(st.episode, episode) + 1  # the vehicle is wherever it is now: a new episode
    return st
