"""The Q-network of NAVREN-RL (paper §IV-F) and its frame preprocessing.

The paper uses "a modified AlexNet": 5 convolutional and 3 fully connected layers, fed the resized
camera frame. The authors' code (DRLwithTL_real) feeds 227x227 frames, standardised per image
(tf.image.per_image_standardization); their net is a dueling AlexNet, but the paper describes no
dueling head, so here the third FC layer is the plain n_actions output.

Layout (AlexNet, no LRN, no dropout):
    conv1 11x11 stride 4 -> ReLU -> maxpool 3/2
    conv2 5x5 pad 2      -> ReLU -> maxpool 3/2
    conv3 3x3 pad 1 -> ReLU, conv4 3x3 pad 1 -> ReLU, conv5 3x3 pad 1 -> ReLU -> maxpool 3/2
    flatten -> fc[0] -> ReLU -> fc[1] -> ReLU -> n_actions
A frame stack (`frames` k > 1, a navren setting: docs/architecture.md, "What the camera cannot see") runs
the convs on each of a state's k frames (shared weights) and feeds the FC layers their k maps side by
side; a batch of B states is B*k frame rows, each state's k rows together, newest first.
At 227 this is the classic 55 -> 27 -> 13 -> 6 and a 256*6*6 = 9216 flatten. For small inputs a
pool whose 3x3 window no longer fits (spatial size < 3, which would give an empty map) is dropped.
"""

from __future__ import annotations

from collections.abc import Sequence
from itertools import pairwise

import cv2
import numpy as np
import torch
from torch import nn

__all__ = ["ALEXNET_FC", "ALEXNET_WIDTHS", "QNetwork", "preprocess"]

ALEXNET_WIDTHS = (96, 256, 384, 384, 256)
ALEXNET_FC = (1024, 512)


def _pool_out(n: int) -> int:
    return (n - 3) // 2 + 1


class QNetwork(nn.Module):
    """Modified AlexNet: float [B*k,3,S,S] (standardised frames, k per state) -> Q values [B,n_actions]."""

    def __init__(self, input_size: int, n_actions: int = 3, widths: Sequence[int] = ALEXNET_WIDTHS,
                 fc: Sequence[int] = ALEXNET_FC, frames: int = 1):
        super().__init__()
        widths, fc = tuple(int(w) for w in widths), tuple(int(f) for f in fc)
        if len(widths) != 5 or len(fc) != 2:
            raise ValueError(f"need 5 conv widths and 2 hidden FC sizes, got {widths}, {fc}")
        if input_size < 11:
            raise ValueError(f"input_size {input_size} < 11 (conv1 is 11x11)")
        if frames < 1:
            raise ValueError(f"a state is at least one frame, got frames={frames}")
        self.input_size, self.n_actions, self.widths, self.fc_sizes = input_size, n_actions, widths, fc
        self.frames = int(frames)

        size = (input_size - 11) // 4 + 1  # after conv1 (no padding, as AlexNet)
        layers: list[nn.Module] = []
        self.pools: list[bool] = []  # which of the three pools are kept (for introspection/tests)

        def pool():
            nonlocal size
            keep = size >= 3
            self.pools.append(keep)
            if keep:
                layers.append(nn.MaxPool2d(3, 2))
                size = _pool_out(size)

        layers += [nn.Conv2d(3, widths[0], 11, stride=4), nn.ReLU(inplace=True)]
        pool()
        layers += [nn.Conv2d(widths[0], widths[1], 5, padding=2), nn.ReLU(inplace=True)]
        pool()
        for cin, cout in pairwise(widths[1:]):  # conv3-5
            layers += [nn.Conv2d(cin, cout, 3, padding=1), nn.ReLU(inplace=True)]
        pool()
        self.features = nn.Sequential(*layers)

        with torch.no_grad():  # flatten size from a dummy forward, not from arithmetic
            n_flat = self.features(torch.zeros(1, 3, input_size, input_size)).numel()
        self.n_flat = n_flat
        self.head = nn.Sequential(
            nn.Flatten(),
            nn.Linear(n_flat * self.frames, fc[0]), nn.ReLU(inplace=True),
            nn.Linear(fc[0], fc[1]), nn.ReLU(inplace=True),
            nn.Linear(fc[1], n_actions),
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.tail(x, 0)

    def tail(self, x: torch.Tensor, cut: int) -> torch.Tensor:
        """Q values from the output of the first `cut` feature layers (0: the frames), k rows a state."""
        if x.shape[0] % self.frames:
            raise ValueError(f"{x.shape[0]} frame rows are not whole states of {self.frames} frames")
        y = self.features[cut:](x)
        return self.head(y.reshape(y.shape[0] // self.frames, -1))

    def conv_end(self, k: int) -> int:
        """Index in `features` just past the k-th conv layer's block (its ReLU and any pool after it)."""
        if not 0 <= k <= 5:
            raise ValueError(f"there are 5 conv layers, not {k}")
        convs = [i for i, m in enumerate(self.features) if isinstance(m, nn.Conv2d)]
        if k == 0:
            return 0
        end = len(self.features) if k == 5 else convs[k]
        return end


def preprocess(frames: np.ndarray, input_size: int) -> torch.Tensor:
    """uint8 RGB frames [B,H,W,3] or [H,W,3] -> float32 tensor [B,3,S,S].

    Each frame is resized to S x S with cv2.INTER_AREA (skipped when already S x S), then
    standardised per image like tf.image.per_image_standardization:
        (x - mean) / max(std, 1/sqrt(N)),   N = S*S*3, mean/std over all pixels and channels.
    """
    frames = np.asarray(frames)
    if frames.ndim == 3:
        frames = frames[None]
    if frames.ndim != 4 or frames.shape[-1] != 3:
        raise ValueError(f"expected [B,H,W,3] or [H,W,3] frames, got shape {frames.shape}")
    b, h, w, _ = frames.shape
    s = int(input_size)
    if (h, w) == (s, s):
        out = frames.astype(np.float32)
    else:
        out = np.empty((b, s, s, 3), np.float32)
        for i in range(b):
            out[i] = cv2.resize(frames[i], (s, s), interpolation=cv2.INTER_AREA)
    n = s * s * 3
    flat = out.reshape(b, -1)
    mean = flat.mean(axis=1, keepdims=True)
    std = np.maximum(flat.std(axis=1, keepdims=True), np.float32(1.0 / np.sqrt(n)))
    flat = ((flat - mean) / std).astype(np.float32, copy=False)
    return torch.from_numpy(np.ascontiguousarray(flat.reshape(b, s, s, 3).transpose(0, 3, 1, 2)))
