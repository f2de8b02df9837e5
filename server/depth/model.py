"""DepthNet: a small FastDepth/U-Net-style metric depth network, trained from scratch on sim renders.

Architecture (docs/architecture.md, Depth):
- encoder: a 3x3 stride-2 stem, then MobileNetV2-style inverted-residual blocks (1x1 expand,
  3x3 depthwise, 1x1 project, BatchNorm + ReLU) at /2, /4, /8, /16 and a last /16 stage
  (channels 16-32-64-128-160 by default); the first block of each down stage has stride 2;
- decoder: bilinear x2 upsampling, concatenation with the encoder feature of that scale (skip
  connection), 3x3 conv + BN + ReLU, back to /2; then bilinear to full size, 3x3 conv + BN + ReLU
  and a 3x3 conv to one channel;
- head: depth = max_depth * sigmoid(x) (the Depth-Anything-V2 metric head), so the output lies in
  (0, max_depth) metres. The last bias starts at logit(init_depth / max_depth) so the untrained
  net predicts ~init_depth everywhere, a sane indoor start for a log-space loss.

Any input size works: `forward` pads H and W up to a multiple of 16 with reflection (90 rows ->
96: 3 above, 3 below) and crops the output back, so the prediction has the frame's own H x W.

Its size and speed, as measured, are in docs/architecture.md (Depth).

Checkpoints are `<p>.safetensors` (every floating tensor, BatchNorm running stats included, as
float16) + `<p>.json` (config, meta, a save_id tying the pair together).
"""

from __future__ import annotations

import json
import math
import os
import uuid
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator
from torch import nn

FORMAT = "navren-depthnet/1"
MULTIPLE = 16  # the encoder downsamples 4 times
STEP_SCALE = 4.0  # the step plane: metres x 4, so the commanded 0.25 m reads 1


class DepthNetConfig(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)
    # Encoder channels at /2 (stem), /4, /8, /16 and a last stride-1 stage at /16.
    channels: tuple[int, int, int, int, int] = (16, 32, 64, 128, 160)
    # Inverted-residual blocks per stage after the stem (stages /4, /8, /16, /16-last).
    blocks: tuple[int, int, int, int] = (2, 3, 3, 2)
    expand: int = Field(default=4, ge=1, le=8)  # inverted-residual expansion ratio
    # Decoder channels at /8, /4, /2 and full resolution.
    decoder: tuple[int, int, int, int] = (64, 32, 16, 8)
    max_depth: float = Field(default=20.0, gt=0.0)  # metres; output = max_depth * sigmoid(x)
    init_depth: float = Field(default=3.0, gt=0.0)  # metres, the untrained net's output
    # Two extra input channels, each pixel's row and column in [-1, 1] (CoordConv): a fully
    # convolutional net cannot otherwise tell where in the frame a pixel is, and a floor pixel's
    # distance is set by its row (camera height / tan of the angle below the horizon).
    coords: bool = False
    # Four more input channels: the previous frame (normalised RGB) and the commanded step along
    # the camera axis since it (a plane of step_m / 0.25 m), so that the network can learn the
    # expansion cue of a known move (server/depth/frame_depth.py TwoFrameDepth). With no axial
    # move (a turn, a reset) the previous frame is the frame itself and the step 0.
    prev: bool = False
    # Input normalisation, applied to RGB scaled to [0, 1] (ImageNet statistics).
    mean: tuple[float, float, float] = (0.485, 0.456, 0.406)
    std: tuple[float, float, float] = (0.229, 0.224, 0.225)

    @field_validator("channels", "blocks", "decoder")
    @classmethod
    def _positive(cls, v):
        if any(c < 1 for c in v):
            raise ValueError("channel and block counts must be >= 1")
        return v

    @field_validator("std")
    @classmethod
    def _std(cls, v):
        if any(s <= 0 for s in v):
            raise ValueError("std must be > 0")
        return v

    @model_validator(mode="after")
    def _init(self):
        if self.init_depth >= self.max_depth:
            raise ValueError("init_depth must be < max_depth")
        return self


class ConvBN(nn.Module):
    """Conv2d (no bias) + BatchNorm2d (+ ReLU).

    In eval mode with gradients off (inference), the BatchNorm is folded into the conv weights
    (w * gamma / sqrt(var + eps), bias beta - mean * gamma / sqrt(var + eps)): the same numbers,
    ~15 % faster on CPU. The folded copy is a plain attribute, not in the state_dict, and is
    rebuilt whenever a weight or BN tensor changed (their in-place version counters move on
    load_state_dict and optimiser steps).
    """

    def __init__(self, cin: int, cout: int, k: int = 3, stride: int = 1, groups: int = 1, relu: bool = True):
        super().__init__()
        self.conv = nn.Conv2d(cin, cout, k, stride, k // 2, groups=groups, bias=False)
        self.bn = nn.BatchNorm2d(cout)
        self.relu = relu
        self._fused: tuple | None = None

    def _versions(self) -> tuple:
        b = self.bn
        # running stats are updated inside the BN kernel without a version bump; the
        # num_batches_tracked counter (add_ in Python) does move on every train-mode forward.
        ts = (self.conv.weight, b.weight, b.bias, b.running_mean, b.running_var, b.num_batches_tracked)
        return tuple((id(t), t._version) for t in ts)

    def train(self, mode: bool = True):
        if mode:
            self._fused = None
        return super().train(mode)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if self.training or torch.is_grad_enabled():
            y = self.bn(self.conv(x))
        else:
            v = self._versions()
            if self._fused is None or self._fused[0] != v:
                b = self.bn
                scale = b.weight / torch.sqrt(b.running_var + b.eps)
                w = self.conv.weight * scale.view(-1, 1, 1, 1)
                self._fused = (v, w.contiguous(), (b.bias - b.running_mean * scale).contiguous())
            c = self.conv
            y = F.conv2d(x, self._fused[1], self._fused[2], c.stride, c.padding, c.dilation, c.groups)
        return F.relu(y, inplace=True) if self.relu else y


def conv_bn(cin: int, cout: int, k: int = 3, stride: int = 1, groups: int = 1, relu: bool = True) -> ConvBN:
    return ConvBN(cin, cout, k, stride, groups, relu)


class InvertedResidual(nn.Module):
    """MobileNetV2 block: 1x1 expand -> 3x3 depthwise (stride s) -> 1x1 project (linear)."""

    def __init__(self, cin: int, cout: int, stride: int, expand: int):
        super().__init__()
        mid = cin * expand
        layers: list[nn.Module] = [conv_bn(cin, mid, 1)] if expand != 1 else []
        layers += [conv_bn(mid, mid, 3, stride, groups=mid), conv_bn(mid, cout, 1, relu=False)]
        self.body = nn.Sequential(*layers)
        self.residual = stride == 1 and cin == cout

    def forward(self, x):
        y = self.body(x)
        return x + y if self.residual else y


class DepthNet(nn.Module):
    def __init__(self, cfg: DepthNetConfig | None = None):
        super().__init__()
        self.cfg = cfg = cfg or DepthNetConfig()
        c, e = cfg.channels, cfg.expand
        self.stem = conv_bn(3 + 4 * cfg.prev + 2 * cfg.coords, c[0], 3, 2)  # /2

        def stage(cin: int, cout: int, n: int, stride: int) -> nn.Sequential:
            return nn.Sequential(*[InvertedResidual(cin if i == 0 else cout, cout, stride if i == 0 else 1, e)
                                   for i in range(n)])

        self.enc1 = stage(c[0], c[1], cfg.blocks[0], 2)  # /4
        self.enc2 = stage(c[1], c[2], cfg.blocks[1], 2)  # /8
        self.enc3 = stage(c[2], c[3], cfg.blocks[2], 2)  # /16
        self.enc4 = stage(c[3], c[4], cfg.blocks[3], 1)  # /16
        d = cfg.decoder
        self.dec3 = conv_bn(c[4] + c[2], d[0])  # /8
        self.dec2 = conv_bn(d[0] + c[1], d[1])  # /4
        self.dec1 = conv_bn(d[1] + c[0], d[2])  # /2
        self.dec0 = conv_bn(d[2], d[3])  # full
        self.head = nn.Conv2d(d[3], 1, 3, 1, 1)
        self._init_weights()

    def _init_weights(self) -> None:
        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")
                if m.bias is not None:
                    nn.init.zeros_(m.bias)
            elif isinstance(m, nn.BatchNorm2d):
                nn.init.ones_(m.weight)
                nn.init.zeros_(m.bias)
        nn.init.normal_(self.head.weight, std=1e-3)
        p = self.cfg.init_depth / self.cfg.max_depth
        nn.init.constant_(self.head.bias, math.log(p / (1 - p)))

    @staticmethod
    def _up(x: torch.Tensor, like: torch.Tensor) -> torch.Tensor:
        return F.interpolate(x, size=like.shape[-2:], mode="bilinear", align_corners=False)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """x: normalised RGB [B, 3, H, W] (any H, W; with `prev`, [B, 7, H, W]: RGB, the previous
        frame's RGB, the step plane, as to_input builds it) -> metric depth [B, 1, H, W] in (0, max_depth)."""
        h, w = x.shape[-2:]
        if self.cfg.coords:  # channels-last, as frames arrive: NCHW convs run ~1.6x slower on CPU
            x = torch.cat([x, coord_channels(x)], 1).contiguous(memory_format=torch.channels_last)
        ph, pw = -h % MULTIPLE, -w % MULTIPLE
        if ph or pw:
            # Reflection needs pad < size; replicate covers tiny inputs (h or w < 16).
            mode = "reflect" if ph < h and pw < w else "replicate"
            x = F.pad(x, (pw // 2, pw - pw // 2, ph // 2, ph - ph // 2), mode=mode)
        s1 = self.stem(x)
        s2 = self.enc1(s1)
        s3 = self.enc2(s2)
        y = self.enc4(self.enc3(s3))
        y = self.dec3(torch.cat([self._up(y, s3), s3], 1))
        y = self.dec2(torch.cat([self._up(y, s2), s2], 1))
        y = self.dec1(torch.cat([self._up(y, s1), s1], 1))
        y = self.dec0(self._up(y, x))
        y = self.cfg.max_depth * torch.sigmoid(self.head(y))
        if ph or pw:
            y = y[..., ph // 2: ph // 2 + h, pw // 2: pw // 2 + w]
        return y


def coord_channels(x: torch.Tensor) -> torch.Tensor:
    """[B, 2, H, W]: each pixel's row and column, -1 at the first and +1 at the last."""
    b, _, h, w = x.shape
    rows = torch.linspace(-1.0, 1.0, h, dtype=x.dtype).view(1, 1, h, 1).expand(b, 1, h, w)
    cols = torch.linspace(-1.0, 1.0, w, dtype=x.dtype).view(1, 1, 1, w).expand(b, 1, h, w)
    return torch.cat([rows, cols], 1).to(x.dtype)  # a no-op here; the ONNX export's linspace comes out double


def n_params(net: nn.Module) -> int:
    return sum(p.numel() for p in net.parameters())


def normalise(x: torch.Tensor, cfg: DepthNetConfig) -> torch.Tensor:
    """uint8 [B, H, W, 3] tensor -> normalised float [B, 3, H, W]."""
    mean = torch.tensor(cfg.mean, dtype=torch.float32).view(1, 3, 1, 1)
    std = torch.tensor(cfg.std, dtype=torch.float32).view(1, 3, 1, 1)
    x = x.permute(0, 3, 1, 2).float().div_(255.0)
    return (x - mean) / std


def _frames(frames) -> torch.Tensor:
    f = frames if isinstance(frames, torch.Tensor) else torch.from_numpy(np.ascontiguousarray(frames))
    if f.dtype != torch.uint8 or f.ndim not in (3, 4) or f.shape[-1] != 3:
        raise ValueError(f"frames must be RGB uint8 [B,H,W,3] or [H,W,3], got {f.dtype} {tuple(f.shape)}")
    return f[None] if f.ndim == 3 else f


def step_plane(step_m, like: torch.Tensor) -> torch.Tensor:
    """[B, 1, H, W] of each sample's step_m * STEP_SCALE (None or a scalar: the same for all)."""
    b, _, h, w = like.shape
    s = torch.as_tensor(0.0 if step_m is None else step_m, dtype=like.dtype, device=like.device).reshape(-1)
    return (s.expand(b) * STEP_SCALE).view(b, 1, 1, 1).expand(b, 1, h, w)


def to_input(frames, cfg: DepthNetConfig | None = None, prev=None, step_m=None) -> torch.Tensor:
    """RGB uint8 [B, H, W, 3] or [H, W, 3] (numpy or torch) -> float [B, 3, H, W], normalised. A
    two-frame config (`prev`) adds the previous frames (default: the frames themselves) and the step
    plane (default 0): [B, 7, H, W]."""
    cfg = cfg or DepthNetConfig()
    x = normalise(_frames(frames), cfg)
    if not cfg.prev:
        return x
    p = x if prev is None else normalise(_frames(prev), cfg)
    if p.shape != x.shape:
        raise ValueError(f"the previous frames {tuple(p.shape)} differ from the frames {tuple(x.shape)}")
    return torch.cat([x, p, step_plane(step_m, x)], 1)


def with_prev_input(net: DepthNet) -> DepthNet:
    """A two-frame copy of a one-frame net that computes the same map: the stem's weights for the
    previous frame and the step start at 0 (training then learns what the second frame adds)."""
    if net.cfg.prev:
        return net
    wide = DepthNet(net.cfg.model_copy(update={"prev": True}))
    state = net.state_dict()
    w = state["stem.conv.weight"]
    new = torch.zeros(w.shape[0], w.shape[1] + 4, *w.shape[2:], dtype=w.dtype)
    new[:, :3], new[:, 7:] = w[:, :3], w[:, 3:]  # RGB first, the coordinates last (forward's order)
    wide.load_state_dict({**state, "stem.conv.weight": new})
    return wide.eval()


def predict(net: DepthNet, frames, batch_size: int = 64, prev=None, step_m=None) -> np.ndarray:
    """RGB uint8 [B, H, W, 3] or [H, W, 3] -> float32 [B, H, W] metres at the frames' own size.
    A two-frame net also reads `prev` (frames like `frames`) and `step_m` ([B] or a scalar, metres).

    Runs in eval mode without gradients and restores the net's previous train/eval mode.
    """
    x = frames if isinstance(frames, torch.Tensor) else np.asarray(frames)
    if x.ndim == 3:
        x = x[None]
    was_training = net.training
    if was_training:  # eval() walks every module (~0.5 ms): only when needed
        net.eval()
    out, dev = [], next(net.parameters()).device
    try:
        with torch.inference_mode():
            for i in range(0, len(x), batch_size):
                sl = slice(i, i + batch_size)
                pv = None if prev is None else (prev[None] if np.ndim(prev) == 3 else prev)[sl]
                st = step_m if step_m is None or np.ndim(step_m) == 0 else np.asarray(step_m, np.float32)[sl]
                out.append(net(to_input(x[sl], net.cfg, pv, st).to(dev))[:, 0].float().cpu().numpy())
    finally:
        if was_training:
            net.train()
    if not out:
        return np.zeros((0, *x.shape[1:3]), np.float32)
    return np.concatenate(out).astype(np.float32, copy=False)


# ---------------------------------------------------------------- checkpoints


def _paths(path) -> tuple[Path, Path]:
    p = Path(path)
    if p.suffix in (".safetensors", ".json"):
        p = p.with_suffix("")
    return p.with_name(p.name + ".safetensors"), p.with_name(p.name + ".json")


def save_checkpoint(net: DepthNet, cfg: DepthNetConfig | None, path, meta: dict | None = None) -> Path:
    """Write `<path>.safetensors` (floating tensors as float16) and `<path>.json`, each atomically.

    `path` is taken without suffix (a trailing .safetensors/.json is dropped). `meta` must be
    JSON-serialisable (training command, dataset manifest, metrics, ...). Returns the
    .safetensors path.
    """
    from safetensors.torch import save_file

    cfg = cfg or net.cfg
    st, js = _paths(path)
    st.parent.mkdir(parents=True, exist_ok=True)
    tensors = {k: (v.detach().to(torch.float16) if v.is_floating_point() else v.detach()).contiguous().cpu()
               for k, v in net.state_dict().items()}
    save_id = uuid.uuid4().hex
    doc = {"format": FORMAT, "save_id": save_id, "config": cfg.model_dump(mode="json"),
           "params": n_params(net), "weights_dtype": "float16", "meta": meta or {}}
    st_tmp, js_tmp = st.with_name(st.name + ".tmp"), js.with_name(js.name + ".tmp")
    save_file(tensors, str(st_tmp), metadata={"save_id": save_id, "format": FORMAT})
    os.chmod(st_tmp, 0o644)  # safetensors writes 0600; the shipped weights must be world-readable
    js_tmp.write_text(json.dumps(doc, indent=1, default=str))
    os.replace(st_tmp, st)
    os.replace(js_tmp, js)
    return st


def load_checkpoint(path) -> tuple[DepthNet, DepthNetConfig, dict]:
    """Read a save_checkpoint pair -> (net in eval mode with float32 weights, cfg, meta).

    Raises ValueError naming the file for a missing, unreadable or mismatched pair.
    """
    from safetensors import SafetensorError, safe_open
    from safetensors.torch import load_file

    st, js = _paths(path)
    for f in (st, js):
        if not f.is_file():
            raise ValueError(f"depth checkpoint file {f} does not exist (need both {st.name} and {js.name})")
    try:
        doc = json.loads(js.read_text())
    except (ValueError, UnicodeDecodeError) as e:
        raise ValueError(f"{js} is not a depth checkpoint JSON: {e}") from None
    if not isinstance(doc, dict):
        raise ValueError(f"{js} is not a depth checkpoint JSON: not an object")  # noqa: TRY004 (the API raises ValueError)
    if doc.get("format") != FORMAT:
        raise ValueError(f"{js} has format {doc.get('format')!r}, expected {FORMAT!r}")
    try:
        cfg = DepthNetConfig(**doc["config"])
    except (KeyError, TypeError, ValueError) as e:
        raise ValueError(f"{js} has no valid DepthNet config: {e}") from None
    try:
        with safe_open(str(st), framework="pt") as f:
            st_id = (f.metadata() or {}).get("save_id")
        tensors = load_file(str(st), device="cpu")
    except (SafetensorError, OSError, RuntimeError, ValueError) as e:
        raise ValueError(f"{st} is not a readable safetensors file: {e}") from None
    if st_id != doc.get("save_id"):
        raise ValueError(f"{st} and {js} are from different saves ({st_id} vs {doc.get('save_id')})")
    net = DepthNet(cfg)
    ref = net.state_dict()
    missing, extra = sorted(set(ref) - set(tensors)), sorted(set(tensors) - set(ref))
    bad = [k for k in set(ref) & set(tensors) if tuple(ref[k].shape) != tuple(tensors[k].shape)]
    if missing or extra or bad:
        raise ValueError(f"{st} does not match its config: missing {missing[:5]}, unexpected {extra[:5]}, "
                         f"wrong shape {sorted(bad)[:5]}")
    state = {k: (v.to(ref[k].dtype) if v.is_floating_point() else v) for k, v in tensors.items()}
    if not all(torch.isfinite(v).all() for v in state.values() if v.is_floating_point()):
        raise ValueError(f"{st} holds non-finite weights")
    net.load_state_dict(state, strict=True)
    net.eval()
    return net, cfg, doc.get("meta", {})
