"""Double-DQN learner of NAVREN-RL (paper §IV-E, §IV-G, Algorithm 2, Table I).

We follow the PAPER, not the authors' code (docs/architecture.md, The learner and the authors' code):
the authors clip the TD error and swap the roles of two trained nets; the paper clips the Bellman
TARGET (eq. 4) and keeps a target copy theta' synced every n_target updates. Their lr was also silently read from dropout_rate.

Loss (eq. 5-7), our reading:
    J(theta) = sum_{i=1}^{n_batch} (y_i - Q(s_i, a_i; theta))^2  +  beta * sum_params ||theta||^2
    y_i      = clip(r_i + gamma * (1 - terminal_i) * Q(s'_i, a*_i; theta'), -1, 1)     (eq. 4)
    a*_i     = argmax_a Q(s'_i, a; theta)  (double, van Hasselt)  or  argmax_a Q(s'_i, a; theta')
  * ||.||_2 in eq. 6 and 7 is taken as the SQUARED L2 norm: the standard TD squared error and
    weight decay. The literal norm of a scalar residual would be |.| (non-smooth at 0, gradient
    of constant size), and the literal ||theta||_2 would not be the usual L2 regulariser.
  * Eq. 5 writes a sum over the mini-batch, so the TD term is summed, not averaged (this makes
    the effective step size scale with n_batch; lr in Table I is for that sum).
  * The regulariser covers all parameters (weights and biases) of the online net theta.
  * Eq. 4 writes max_a Q(s', a; theta'); §IV-E.3 names DDQN [19] (van Hasselt), whose target
    selects a* with the online net and evaluates it with the target net. ``double=True`` does
    that; ``double=False`` is the plain max over theta' of eq. 3/4.
  * Algorithm 2 prints "theta <- theta'" at the sync; the text says the target network "is
    updated with the weights of the behaviour network", so we copy theta -> theta'.
"""

from __future__ import annotations

import copy
import json
import os
import uuid
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import numpy as np
import torch
from safetensors.torch import load_file, save_file
from torch import nn

from server.rl.learner_config import PRESETS, Batch, LearnerConfig
from server.rl.network import QNetwork, preprocess
from server.rl.trunk import apply_trunk
from server.denormals import flush_denormals
from server.rl.checkpoint_files import pair_paths

__all__ = ["N_ACTIONS", "PRESETS", "Batch", "Learner", "LearnerConfig"]

N_ACTIONS = 3  # forward, left, right (protocol Action order: 0 forward, 1 left, 2 right)
STATE_VERSION = 1


def _as(x, dtype, device) -> torch.Tensor:
    return torch.as_tensor(np.asarray(x) if not isinstance(x, torch.Tensor) else x).to(device=device, dtype=dtype)


class Learner:
    """Online net theta, target net theta' (a copy), Adam; eq. 4-7 and the n_target sync.

    ``net_fn`` (tests) builds the online network; by default QNetwork from the config.
    """

    def __init__(self, cfg: LearnerConfig, device: str | torch.device = "cpu",
                 net_fn: Callable[[], nn.Module] | None = None):
        flush_denormals()  # this thread acts with the net, and starts the learner thread
        self.cfg = cfg
        self.device = torch.device(device)
        # Seeded init without disturbing the caller's global torch RNG.
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(cfg.seed)
            online = net_fn() if net_fn is not None else QNetwork(cfg.input_size, N_ACTIONS, cfg.widths, cfg.fc,
                                                                           cfg.frame_stack)
        if net_fn is None:
            apply_trunk(online, cfg.trunk, cfg.freeze_trunk)
        # The fixed first layers: their outputs stand in for frames in an update (features()).
        self.n_frozen = 5 if cfg.freeze_trunk else cfg.frozen_convs
        self._cut = 0
        if self.n_frozen:
            self._cut = online.conv_end(self.n_frozen)
            for p in online.features[:self._cut].parameters():
                p.requires_grad_(False)
        self.online = online.to(self.device)
        self.target = copy.deepcopy(self.online)
        for p in self.target.parameters():
            p.requires_grad_(False)
        # Adam's defaults (betas 0.9/0.999); the paper names no optimiser settings. Regularisation
        # is in the loss (eq. 5), not Adam's weight_decay, so it shows up in the logged loss.
        self.opt = torch.optim.Adam(self._trainable(), lr=cfg.lr)
        self.updates = 0

    # ---- eq. 4 -----------------------------------------------------------------------------
    def td_target(self, r, s2: torch.Tensor, terminal, features: bool = False) -> torch.Tensor:
        """Bellman target y [B] (no gradient): eq. 4 with DDQN selection, terminal -> y = r."""
        cfg = self.cfg
        with torch.no_grad():
            r = _as(r, torch.float32, self.device)
            term = _as(terminal, torch.bool, self.device)
            s2 = s2.to(self.device)
            evaluator = self.target if cfg.target_net else self.online
            q_eval = self._q(evaluator, s2, features)
            if cfg.double:
                q_sel = q_eval if evaluator is self.online else self._q(self.online, s2, features)
                a_star = q_sel.argmax(dim=1)
            else:
                a_star = q_eval.argmax(dim=1)
            boot = q_eval.gather(1, a_star[:, None]).squeeze(1)
            y = r + cfg.gamma * (~term).to(torch.float32) * boot
            if cfg.clip:
                y = y.clamp(-1.0, 1.0)
        return y.detach()

    # ---- eq. 5-7 ---------------------------------------------------------------------------
    def _trainable(self) -> list[nn.Parameter]:
        return [p for p in self.online.parameters() if p.requires_grad]

    def regulariser(self) -> torch.Tensor:
        """J_reg = sum over the trained online parameters (weights and biases) of theta^2."""
        return sum((p * p).sum() for p in self._trainable())

    def _q(self, net: nn.Module, x: torch.Tensor, features: bool) -> torch.Tensor:
        return net.tail(x, self._cut) if features else net(x)

    def _rows(self, x: np.ndarray) -> np.ndarray:
        """A batch of states as frame (or feature) rows: [B,k,...] -> [B*k,...] (a state is k rows)."""
        return np.asarray(x).reshape(-1, *np.shape(x)[2:]) if self.cfg.frame_stack > 1 else x

    def features(self, frames: np.ndarray) -> torch.Tensor:
        """The frozen first layers' output for uint8 frames: fixed, so computed once per frame, it
        stands in for the frames in a Batch (features=True) and an update skips those layers."""
        if not self.n_frozen:
            raise ValueError("features need a frozen trunk (freeze_trunk or frozen_convs): trained layers change them")
        with torch.no_grad():
            x = preprocess(frames, self.cfg.input_size).contiguous(memory_format=torch.channels_last)
            return self.online.features[:self._cut](x.to(self.device)).contiguous()

    def loss_from_tensors(self, s: torch.Tensor, a, r, s2: torch.Tensor, terminal, demo=None,
                          features: bool = False):
        """(total, td, reg, q_s) on preprocessed tensors (or frozen-trunk features);
        q_s = Q(s, .; theta) [B, n_actions]."""
        y = self.td_target(r, s2, terminal, features)
        a = _as(a, torch.int64, self.device)
        q_s = self._q(self.online, s.to(self.device), features)
        q_sa = q_s.gather(1, a[:, None]).squeeze(1)
        td = ((y - q_sa) ** 2).sum()
        reg = self.regulariser()
        total = td + self.cfg.beta * reg
        if self.cfg.expert_margin > 0 and demo is not None:
            total = total + self.cfg.expert_weight * self.margin_loss(q_s, a, _as(demo, torch.bool, self.device))
        return total, td, reg, q_s

    def margin_loss(self, q_s: torch.Tensor, a: torch.Tensor, demo: torch.Tensor) -> torch.Tensor:
        """DQfD (Hester et al. 2018): sum over demo rows of max_a [Q(s,a) + m 1(a != a_E)] - Q(s,a_E)."""
        m = torch.full_like(q_s, self.cfg.expert_margin).scatter(1, a[:, None], 0.0)
        per_row = (q_s + m).max(dim=1).values - q_s.gather(1, a[:, None]).squeeze(1)
        return (per_row * demo.to(q_s.dtype)).sum()

    def _tensors(self, batch: Batch):
        if batch.features:
            s, s2 = (_as(x, torch.float32, self.device).contiguous(memory_format=torch.channels_last)
                     if np.ndim(x) == 4 else _as(x, torch.float32, self.device)
                     for x in (self._rows(batch.s), self._rows(batch.s2)))
        else:  # channels-last: CPU max-pooling is ~10x faster on it (docs/architecture.md)
            s = preprocess(self._rows(batch.s), self.cfg.input_size).contiguous(memory_format=torch.channels_last)
            s2 = preprocess(self._rows(batch.s2), self.cfg.input_size).contiguous(memory_format=torch.channels_last)
        return s, batch.a, batch.r, s2, batch.terminal, batch.demo, batch.features

    def loss(self, batch: Batch):
        """(total, td, reg) of eq. 5: total = sum_i (y_i - Q(s_i,a_i))^2 + beta * sum theta^2."""
        total, td, reg, _ = self.loss_from_tensors(*self._tensors(batch))
        return total, td, reg

    def update(self, batch: Batch) -> dict:
        """One Adam step on eq. 5; every n_target updates copy theta -> theta'."""
        total, td, reg, q_s = self.loss_from_tensors(*self._tensors(batch))
        self.opt.zero_grad(set_to_none=True)
        total.backward()
        self.opt.step()
        self.updates += 1
        if self.updates % self.cfg.n_target == 0:
            self.sync_target()
        return {
            "loss": float(total.detach()),
            "td": float(td.detach()),
            "reg": float(reg.detach()),
            "mean_max_q": float(q_s.detach().max(dim=1).values.mean()),
            "updates": self.updates,
        }

    def sync_target(self) -> None:
        self.target.load_state_dict(self.online.state_dict())

    # ---- acting ----------------------------------------------------------------------------
    def reversal(self, last: int | None) -> set[int]:
        """The action masked after `last` when no_reversal is on: the opposite turn (left 1 <-> right 2)."""
        if not self.cfg.no_reversal or last not in (1, 2):
            return set()
        return {3 - last}

    def q_values(self, frames: np.ndarray) -> np.ndarray:
        """Q(s, .; theta) for uint8 states [B,H,W,3] or [H,W,3] -> float32 [B, n_actions]; with a frame
        stack of k, [B,k,H,W,3] or [k,H,W,3] (FrameHistory.state)."""
        frames = np.asarray(frames)
        if self.cfg.frame_stack > 1:
            if frames.ndim == 4:
                frames = frames[None]
            if frames.ndim != 5 or frames.shape[1] != self.cfg.frame_stack:
                raise ValueError(f"a state is {self.cfg.frame_stack} frames [k,H,W,3]; got shape {frames.shape}")
            frames = self._rows(frames)
        x = preprocess(frames, self.cfg.input_size).contiguous(memory_format=torch.channels_last).to(self.device)
        with torch.no_grad():
            return self.online(x).cpu().numpy()

    @staticmethod
    def _allowed(n: int, mask: Iterable[int]) -> list[int]:
        masked = {int(m) for m in mask}
        allowed = [i for i in range(n) if i not in masked]
        if not allowed:
            raise ValueError(f"every action is masked: {sorted(masked)}")
        return allowed

    @classmethod
    def _argmax(cls, q: np.ndarray, mask: Iterable[int]) -> int:
        allowed = cls._allowed(len(q), mask)
        return allowed[int(np.argmax(q[allowed]))]

    def greedy(self, frame: np.ndarray, mask: Iterable[int] = ()) -> int:
        """argmax_a Q(frame, a; theta) over the actions not in ``mask``."""
        return self._argmax(self.q_values(frame)[0], mask)

    def act(self, frame: np.ndarray, p_greedy: float, rng, mask: Iterable[int] = ()):
        """Behaviour policy: with probability p_greedy the greedy action, else uniform among unmasked.

        p_greedy is the paper's epsilon (see server.rl.schedule.greedy_probability). ``rng`` is a
        numpy Generator (or random.Random). Returns (action, greedy, q): ``greedy`` says which branch
        was taken (a random draw that happens to hit the argmax still reports False).
        """
        return self.act_on(self.q_values(frame)[0], p_greedy, rng, mask)

    @classmethod
    def act_on(cls, q: np.ndarray, p_greedy: float, rng, mask: Iterable[int] = ()):
        """`act` on Q-values computed already (a fleet computes its vehicles' in one batch)."""
        mask = tuple(mask)
        if rng.random() < p_greedy:
            return cls._argmax(q, mask), True, q
        allowed = cls._allowed(len(q), mask)
        k = int(rng.integers(len(allowed))) if hasattr(rng, "integers") else rng.randrange(len(allowed))
        return allowed[k], False, q

    # ---- persistence -----------------------------------------------------------------------
    def state(self) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
        """(tensors, meta): online + target weights, Adam state, update count, cfg, torch RNG."""
        tensors: dict[str, torch.Tensor] = {}
        for k, v in self.online.state_dict().items():
            tensors[f"online.{k}"] = v
        for k, v in self.target.state_dict().items():
            tensors[f"target.{k}"] = v
        opt_sd = self.opt.state_dict()
        opt_meta: dict[str, Any] = {"param_groups": opt_sd["param_groups"], "state": {}}
        for idx, st in opt_sd["state"].items():
            entry = {}
            for key, val in st.items():
                if isinstance(val, torch.Tensor):
                    tensors[f"optim.{idx}.{key}"] = val
                    entry[key] = "tensor"
                else:
                    entry[key] = val
            opt_meta["state"][str(idx)] = entry
        tensors["rng.torch"] = torch.get_rng_state()
        if self.device.type == "cuda":
            tensors["rng.cuda"] = torch.cuda.get_rng_state(self.device)
        tensors = {k: v.detach().cpu().contiguous().clone() for k, v in tensors.items()}
        meta = {
            "version": STATE_VERSION,
            "cfg": self.cfg.model_dump(mode="json"),
            "updates": self.updates,
            "optim": opt_meta,
        }
        return tensors, meta

    def load_state(self, tensors: dict[str, torch.Tensor], meta: dict[str, Any]) -> None:
        if meta.get("version") != STATE_VERSION:
            raise ValueError(f"state version {meta.get('version')} != {STATE_VERSION}")
        cfg = LearnerConfig(**meta["cfg"])
        arch = ("input_size", "widths", "fc", "frame_stack")
        if any(getattr(cfg, k) != getattr(self.cfg, k) for k in arch):
            raise ValueError(f"architecture mismatch: saved {cfg.model_dump(include=set(arch))}, "
                             f"this learner {self.cfg.model_dump(include=set(arch))}")
        self.cfg = cfg

        def sub(prefix):
            return {k[len(prefix):]: v for k, v in tensors.items() if k.startswith(prefix)}

        self.online.load_state_dict(sub("online."))
        self.target.load_state_dict(sub("target."))
        opt_meta = meta["optim"]
        state = {}
        for idx, entry in opt_meta["state"].items():
            state[int(idx)] = {key: (tensors[f"optim.{idx}.{key}"] if val == "tensor" else val)
                               for key, val in entry.items()}
        groups = [{k: (tuple(v) if isinstance(v, list) and k != "params" else v) for k, v in g.items()}
                  for g in opt_meta["param_groups"]]  # JSON turned Adam's betas tuple into a list
        self.opt.load_state_dict({"state": state, "param_groups": groups})
        self.updates = int(meta["updates"])
        if "rng.torch" in tensors:
            torch.set_rng_state(tensors["rng.torch"].to(torch.uint8))
        if "rng.cuda" in tensors and self.device.type == "cuda":
            torch.cuda.set_rng_state(tensors["rng.cuda"].to(torch.uint8), self.device)

    def save(self, path: str | os.PathLike) -> None:
        """Write <path>.safetensors and <path>.json, each atomically (tmp file, then os.replace).

        Both carry the same save_id; load() refuses a pair whose ids differ (a save torn between
        the two renames).
        """
        p = Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        tensors, meta = self.state()
        save_id = uuid.uuid4().hex
        meta["save_id"] = save_id
        st, js = pair_paths(p)
        st_tmp, js_tmp = st.with_name(st.name + ".tmp"), js.with_name(js.name + ".tmp")
        save_file(tensors, str(st_tmp), metadata={"save_id": save_id})
        os.replace(st_tmp, st)
        js_tmp.write_text(json.dumps(meta, indent=1))
        os.replace(js_tmp, js)

    @classmethod
    def load(cls, path: str | os.PathLike, device: str | torch.device = "cpu") -> Learner:
        p = Path(path)
        st, js = pair_paths(p)
        meta = json.loads(js.read_text())
        from safetensors import safe_open

        with safe_open(str(st), framework="pt") as f:
            st_id = (f.metadata() or {}).get("save_id")
        if st_id != meta.get("save_id"):
            raise ValueError(f"{st} and {js} are from different saves ({st_id} vs {meta.get('save_id')})")
        # The saved weights include the trunk: do not read the trunk file again (it may be elsewhere).
        learner = cls(LearnerConfig(**meta["cfg"]).model_copy(update={"trunk": None}), device=device)
        learner.load_state(load_file(str(st), device="cpu"), meta)
        return learner
