"""The estimators that read one frame (server/depth/estimator.py makes each by name): the sim's depth
(`oracle`), our network (`learned`) and a user's TorchScript model (`file`). The motion cue builds on
`learned` in server/depth/motion.py; this module imports neither that nor the factory."""

from pathlib import Path

import numpy as np

WEIGHTS = Path(__file__).parent / "weights" / "depthnet"  # the shipped checkpoint (safetensors + JSON)


def check_frame(frame) -> np.ndarray:
    f = np.asarray(frame)
    if f.dtype != np.uint8 or f.ndim != 3 or f.shape[2] != 3:
        raise ValueError(f"a depth estimator takes an RGB uint8 HxWx3 frame, got {f.dtype} {f.shape}")
    return f


class OracleDepth:
    name, camera_only = "oracle", False

    def estimate(self, frame, oracle_depth: np.ndarray | None = None) -> np.ndarray:
        f = check_frame(frame)
        if oracle_depth is None:
            raise ValueError("the oracle estimator needs the sim's depth part; this observation has none")
        d = np.asarray(oracle_depth, dtype=np.float32)
        if d.shape != f.shape[:2]:
            raise ValueError(f"oracle depth is {d.shape}, the frame is {f.shape[:2]}")
        return d

    def resolution(self, frame_shape) -> tuple[int, int]:
        return tuple(frame_shape[:2])


class LearnedDepth:
    name, camera_only = "learned", True

    def __init__(self, checkpoint: str | Path = WEIGHTS):
        import torch  # noqa: F401 (the server's own dependency; imported only when used)

        from server.denormals import flush_denormals
        from server.depth.model import load_checkpoint

        flush_denormals()  # this thread runs the network on every frame
        self.net, self.cfg, self.meta = load_checkpoint(checkpoint)
        self.checkpoint = str(checkpoint)

    def estimate(self, frame, oracle_depth=None) -> np.ndarray:
        from server.depth.model import predict

        return predict(self.net, check_frame(frame)[None])[0]

    def resolution(self, frame_shape) -> tuple[int, int]:
        return tuple(frame_shape[:2])  # predicted at the frame's own size


class FileDepth:
    """A TorchScript model: input float [1, 3, H, W] RGB in [0, 1], output metres [1, (1,) h, w]."""

    name, camera_only = "file", True

    def __init__(self, path: str | Path):
        import torch

        p = Path(path)
        if not p.is_file():
            raise ValueError(f"depth model file {p} does not exist")
        try:
            self.model = torch.jit.load(str(p), map_location="cpu").eval()
        except (RuntimeError, ValueError) as e:
            raise ValueError(f"{p} is not a TorchScript model: {e}") from None
        self.torch = torch

    def estimate(self, frame, oracle_depth=None) -> np.ndarray:
        import cv2

        f = check_frame(frame)
        x = self.torch.from_numpy(f).permute(2, 0, 1)[None].float() / 255.0
        with self.torch.no_grad():
            y = self.model(x)
        d = y.squeeze().cpu().numpy().astype(np.float32)
        if d.ndim != 2 or not np.isfinite(d).all():
            raise ValueError(f"depth model returned {d.shape} with non-finite values" if d.ndim == 2
                             else f"depth model returned shape {tuple(y.shape)}, expected [1, (1,) h, w]")
        if d.shape != f.shape[:2]:
            d = cv2.resize(d, (f.shape[1], f.shape[0]), interpolation=cv2.INTER_LINEAR)
        return d

    def resolution(self, frame_shape) -> tuple[int, int]:
        return tuple(frame_shape[:2])
