"""The supervised baselines' network: NAVREN-RL's Q-network layout as a k-class classifier.

LRS and SS use the same modified AlexNet, trunk initialisation and preprocessing as the learner
(the cpu or paper preset), so that the comparison is about the training signal, not the network.
Trained with cross-entropy and Adam; saved as safetensors + JSON like every checkpoint here.
"""

from __future__ import annotations

import json
import uuid
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from safetensors.torch import load_file, save_file
from tqdm import tqdm

from server.rl.learner import PRESETS
from server.rl.network import QNetwork, preprocess
from server.rl.trunk import apply_trunk
from server.rl.checkpoint_files import pair_paths, read_pair_json

FORMAT = "navren-classifier/1"


class FrameClassifier:
    def __init__(self, classes: list[str], preset: str = "cpu", seed: int = 0, meta: dict | None = None):
        if preset not in PRESETS:
            raise ValueError(f"unknown preset {preset!r}; choose one of {sorted(PRESETS)}")
        cfg = PRESETS[preset]
        torch.manual_seed(seed)
        self.classes, self.preset, self.input_size = list(classes), preset, cfg.input_size
        self.net = apply_trunk(QNetwork(cfg.input_size, len(classes), cfg.widths, cfg.fc), cfg.trunk, cfg.freeze_trunk)
        self.meta = dict(meta or {})

    def probs(self, frames: np.ndarray) -> np.ndarray:
        """Class probabilities [B, k] for uint8 RGB frames [B,H,W,3] or [H,W,3]."""
        self.net.eval()
        with torch.no_grad():
            return F.softmax(self.net(preprocess(frames, self.input_size)), dim=1).numpy()

    def fit(self, frames: np.ndarray, labels: np.ndarray, epochs: int = 8, batch: int = 32, lr: float = 1e-4,
            seed: int = 0, hflip_pairs: dict[int, int] | None = None, desc: str = "classifier") -> list[float]:
        """Mean cross-entropy per epoch. `hflip_pairs` mirrors frames as augmentation, mapping each
        label to its mirror image's label (left <-> right); None: no flipping."""
        labels = np.asarray(labels, np.int64)
        if len(frames) != len(labels) or not len(labels):
            raise ValueError(f"need as many labels as frames, got {len(frames)} frames and {len(labels)} labels")
        if labels.min() < 0 or labels.max() >= len(self.classes):
            raise ValueError(f"labels must be in 0..{len(self.classes) - 1}")
        rng = np.random.default_rng(seed)
        torch.manual_seed(seed)
        x_all = preprocess(frames, self.input_size)
        flip = None if hflip_pairs is None else torch.tensor([hflip_pairs.get(i, i) for i in range(len(self.classes))])
        # Balanced classes: each sample is weighted by the inverse frequency of its class.
        counts = np.bincount(labels, minlength=len(self.classes)).astype(np.float64)
        weight = torch.tensor(np.where(counts > 0, len(labels) / np.maximum(counts, 1) / len(self.classes), 0.0),
                              dtype=torch.float32)
        opt = torch.optim.Adam([q for q in self.net.parameters() if q.requires_grad], lr=lr, weight_decay=1e-5)
        y_all = torch.from_numpy(labels)
        history = []
        for _ in tqdm(range(epochs), desc=desc, unit="epoch", leave=False):
            self.net.train()
            order, total = rng.permutation(len(labels)), 0.0
            for i in range(0, len(order), batch):
                idx = torch.from_numpy(order[i:i + batch])
                x, y = x_all[idx], y_all[idx]
                if flip is not None:
                    m = torch.from_numpy(rng.random(len(idx)) < 0.5)
                    x = torch.where(m[:, None, None, None], x.flip(3), x)
                    y = torch.where(m, flip[y], y)
                loss = F.cross_entropy(self.net(x), y, weight=weight)
                opt.zero_grad(set_to_none=True)
                loss.backward()
                opt.step()
                total += float(loss.detach()) * len(idx)
            history.append(total / len(labels))
        self.meta["history"] = history
        return history

    def save(self, path: str | Path) -> None:
        p = Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        save_id = uuid.uuid4().hex
        st, js = pair_paths(p)
        save_file({k: v.contiguous() for k, v in self.net.state_dict().items()}, str(st), metadata={"save_id": save_id})
        js.write_text(json.dumps(
            {"format": FORMAT, "save_id": save_id, "classes": self.classes, "preset": self.preset,
             "meta": self.meta}, indent=1))

    @classmethod
    def load(cls, path: str | Path, expect: str | None = None) -> FrameClassifier:
        meta, st = read_pair_json(path, FORMAT, "classifier checkpoint")
        if expect and meta.get("meta", {}).get("method") != expect:
            raise ValueError(f"{path} is a {meta.get('meta', {}).get('method')!r} checkpoint, not {expect!r}")
        clf = cls(meta["classes"], meta["preset"], meta=meta.get("meta"))
        clf.net.load_state_dict(load_file(str(st)))
        return clf
