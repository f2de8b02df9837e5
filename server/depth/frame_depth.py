"""The estimators that read one frame (server/depth/estimator.py makes each by name): the sim's depth
(`oracle`), our network (`learned`, on torch or on its ONNX twin) and a user's TorchScript model
(`file`). The motion cue builds on `learned` in server/depth/motion.py, the sim's depth with errors of
a known kind (`oracle-noise`) in server/depth/error_depth.py; this module imports neither that nor the
factory."""

from pathlib import Path

import numpy as np

from server.depth.calibration import KEY
from server.depth.calibration import apply as apply_calibration
from server.depth.calibration import check as check_calibration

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

    def estimate_many(self, frames, oracle_depths) -> list[np.ndarray]:
        return [self.estimate(f, d) for f, d in zip(frames, oracle_depths, strict=True)]

    def resolution(self, frame_shape) -> tuple[int, int]:
        return tuple(frame_shape[:2])


class LearnedDepth:
    """Our network, run at the frame size it was trained at (`frame_hw` in its checkpoint) for any
    frame of the same shape: a drone's 640×360 frame is read at 160×90 and the map resized back, so
    objects span the pixels they did in training (at 640×360 itself the network saw everything four
    times too large; docs/real-frames.png). Frames of another aspect are read at their own size.
    It runs on ONNX Runtime where its checkpoint has a fresh ONNX twin beside it
    (`<checkpoint>-ort.onnx`, from `navren depth export`, whose side file names the safetensors'
    sha256) and the size read at is the twin's: the same metres, in less time on a 2-core CPU
    (`navren bench depth-runtime`). Any other size, a stale twin or none runs on torch."""

    name, camera_only = "learned", True

    def __init__(self, checkpoint: str | Path = WEIGHTS, runtime: str = "auto"):
        import torch  # noqa: F401 (the server's own dependency; imported only when used)

        from server.denormals import flush_denormals
        from server.depth.model import load_checkpoint

        if runtime not in RUNTIMES:
            raise ValueError(f"unknown depth runtime {runtime!r}; choose one of {RUNTIMES}")
        flush_denormals()  # this thread runs the network on every frame
        self.net, self.cfg, self.meta = load_checkpoint(checkpoint)
        self.checkpoint = str(checkpoint)
        self.twin = onnx_twin(checkpoint) if runtime == "auto" else None
        trained = self.meta.get("train", {}).get("frame_hw")
        self.trained_hw = tuple(trained) if trained else None
        cal = self.meta.get(KEY)  # server/depth/calibration.py: the network's range, undone
        self.calibration = check_calibration(cal) if cal is not None else None

    @property
    def runtime(self) -> str:
        return "onnxruntime" if self.twin is not None else "torch"

    def estimate(self, frame, oracle_depth=None) -> np.ndarray:
        import cv2

        from server.depth.model import predict

        f = check_frame(frame)
        hw = f.shape[:2]
        size = self.resolution(hw)
        x = f if size == hw else cv2.resize(f, size[::-1], interpolation=cv2.INTER_AREA)
        d = self.twin.run(x) if self.twin is not None and size == self.twin.size else predict(self.net, x[None])[0]
        d = apply_calibration(d, self.calibration)
        return d if size == hw else cv2.resize(d, hw[::-1], interpolation=cv2.INTER_LINEAR)

    def estimate_many(self, frames, oracle_depths=None) -> list[np.ndarray]:
        """Each frame's `estimate`, frames of one shape in one torch batch (a fleet's waiting vehicles,
        server/runtime/fleet.py). Where the ONNX twin serves the size it reads them one by one: on a CPU
        that is cheaper per frame than a torch batch (`navren bench fleet`)."""
        import cv2

        from server.depth.model import predict

        fs = [check_frame(f) for f in frames]
        hw = fs[0].shape[:2] if fs else None
        size = self.resolution(hw) if hw else None
        if len(fs) < 2 or any(f.shape[:2] != hw for f in fs) or (self.twin is not None and size == self.twin.size):
            return [self.estimate(f) for f in fs]
        xs = np.stack([f if size == hw else cv2.resize(f, size[::-1], interpolation=cv2.INTER_AREA) for f in fs])
        return [d if size == hw else cv2.resize(d, hw[::-1], interpolation=cv2.INTER_LINEAR)
                for d in (apply_calibration(m, self.calibration) for m in predict(self.net, xs))]

    def resolution(self, frame_shape) -> tuple[int, int]:
        """The size a frame is read at: the trained size for a frame of its shape (within 1 %)."""
        h, w = frame_shape[:2]
        t = self.trained_hw
        if t is not None and abs(w * t[0] - h * t[1]) <= 0.01 * h * t[1]:
            return t
        return h, w


class TwoFrameDepth(LearnedDepth):
    """`learned` with a two-frame network (DepthNetConfig.prev): it keeps the frame it last read
    and, told the camera's commanded step along its axis (`moved`, as the stepper tells the motion
    cue), shows the network both frames and the step, so that the network reads the expansion of a
    known move itself. After a turn, a reset or an unknown move it shows the frame twice with step 0,
    as it was trained. It runs on torch."""

    def __init__(self, checkpoint: str | Path = WEIGHTS, runtime: str = "auto"):
        super().__init__(checkpoint, runtime="torch")
        if not self.cfg.prev:
            raise ValueError(f"{checkpoint} is a one-frame network: LearnedDepth reads it")
        self._prev: np.ndarray | None = None
        self._step: float | None = None

    estimate_many = None  # it keeps one camera's last frame: a fleet gives each vehicle its own, unbatched

    def moved(self, step_m: float | None) -> None:
        """The camera moved `step_m` metres along its axis since the last frame (None: a turn or none)."""
        self._step = step_m

    def estimate(self, frame, oracle_depth=None) -> np.ndarray:
        import cv2

        from server.depth.model import predict

        f = check_frame(frame)
        hw = f.shape[:2]
        size = self.resolution(hw)
        x = f if size == hw else cv2.resize(f, size[::-1], interpolation=cv2.INTER_AREA)
        prev, step, self._prev, self._step = self._prev, self._step, x, None
        if prev is None or step is None or prev.shape != x.shape:
            prev, step = x, 0.0
        d = apply_calibration(predict(self.net, x[None], prev=prev[None], step_m=float(step))[0], self.calibration)
        return d if size == hw else cv2.resize(d, hw[::-1], interpolation=cv2.INTER_LINEAR)


def learned(checkpoint: str | Path = WEIGHTS, runtime: str = "auto") -> LearnedDepth:
    """The `learned` estimator for a checkpoint: TwoFrameDepth for a two-frame network."""
    import json

    from server.depth.model import _paths

    try:
        two = bool(json.loads(_paths(checkpoint)[1].read_text()).get("config", {}).get("prev"))
    except (OSError, ValueError, AttributeError):
        two = False  # LearnedDepth says what is wrong with the checkpoint
    return (TwoFrameDepth if two else LearnedDepth)(checkpoint, runtime)


RUNTIMES = ("auto", "torch")  # auto: ONNX Runtime where a fresh twin fits the frame, torch otherwise


def twin_path(checkpoint: str | Path) -> Path:
    from server.depth.model import _paths

    st = _paths(checkpoint)[0]
    return st.with_name(st.stem + "-ort.onnx")


def safetensors_sha256(checkpoint: str | Path) -> str:
    import hashlib

    from server.depth.model import _paths

    return hashlib.sha256(_paths(checkpoint)[0].read_bytes()).hexdigest()


def onnx_twin(checkpoint: str | Path):
    """The checkpoint's ONNX twin on ONNX Runtime, or None: none beside it, no onnxruntime, or one
    exported from other weights (its side file's `source_sha256` is not the safetensors')."""
    import json
    import logging

    p = twin_path(checkpoint)
    if not p.is_file():
        return None
    try:
        import onnxruntime  # noqa: F401
    except ImportError:
        return None
    side = p.with_suffix(".json")
    source = json.loads(side.read_text()).get("source_sha256") if side.is_file() else None
    if source != safetensors_sha256(checkpoint):
        logging.getLogger(__name__).warning("%s was exported from other weights than %s; running torch", p,
                                            checkpoint)
        return None
    from server.depth.onnx_model import OnnxModel

    return OnnxModel(p)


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
