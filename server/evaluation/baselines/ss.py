"""SS: learning to fly by crashing (Gandhi, Pinto and Gupta 2017), self-supervised.

Data: from an arena start with a random heading, fly straight until a collision; turn a
random 90-270° and fly straight again (no human, no depth). The last `crash_k` frames before
each collision are `crash`, frames more than `safe_gap` steps before it are `safe`; the ones
between are ambiguous and dropped. A binary classifier with the Q-network's layout learns
P(safe | image).

Control (pyrobot's crash_detection release of the same group): P(safe) of the full frame and
of the centre, left and right windows. Go forward while the full and centre frames are safe
above `threshold`; otherwise turn toward the safer side and keep turning that way
(hysteresis) until the way ahead is safe again.
"""

import cv2
import numpy as np
from tqdm import tqdm

from protocol import Action
from protocol.arena_seeds import is_places
from protocol.messages import LEARNED_ACTIONS
from server.evaluation.baselines.classifier import FrameClassifier
from server.evaluation.baselines.places import baseline_env
from server.evaluation.baselines.wire import WireFrames

CLASSES = ["crash", "safe"]
FORWARD, LEFT, RIGHT = (LEARNED_ACTIONS.index(a) for a in (Action.forward, Action.left, Action.right))


def label_flight(n: int, collided: bool, crash_k: int, safe_gap: int) -> list[int | None]:
    """Labels of a straight flight's n frames: 0 crash, 1 safe, None dropped."""
    if not collided:
        return [1] * n
    return [0 if n - i <= crash_k else (1 if n - i > safe_gap else None) for i in range(n)]


def collect_ss(arena: str, n_frames: int, seed: int = 0, crash_k: int = 3, safe_gap: int = 6,
               max_straight: int = 120, progress: bool = True):
    """(frames, labels) from n_frames steps of self-supervised crash flights."""
    rng = np.random.default_rng(seed)
    env = WireFrames(baseline_env(arena, max_steps=10**9))
    frames, labels, run, used = [], [], [], 0
    bar = tqdm(total=n_frames, desc=f"SS data {arena}", unit="pt", disable=not progress, leave=False)

    def close_run(collided: bool):
        for f, lab in zip(run, label_flight(len(run), collided, crash_k, safe_gap)):
            if lab is not None:
                frames.append(f), labels.append(lab)
        run.clear()

    try:
        n_starts = len(env.unwrapped.world.arena.starts)
        frame, _ = env.reset(seed=seed, options={"start": int(rng.integers(n_starts))})
        turns = int(rng.integers(8))  # a random initial heading, in 45° turns
        while used < n_frames:
            if turns:
                frame, _, terminated, _, _ = env.step(LEFT if rng.random() < 0.5 else RIGHT)
                turns -= 1
                if terminated:  # wedged: start afresh
                    frame, _ = env.reset(seed=int(rng.integers(2**31)), options={"start": int(rng.integers(n_starts))})
                used += 1
                bar.update(1)
                continue
            run.append(frame)
            frame, _, terminated, _, _ = env.step(FORWARD)
            used += 1
            bar.update(1)
            if terminated or len(run) >= max_straight:
                close_run(bool(terminated))
                turns = int(rng.integers(2, 7))
                if terminated and is_places(arena):  # across places: each crash flight ends a place's visit
                    frame, _ = env.reset(seed=int(rng.integers(2**31)))
        if run:
            close_run(False)
    finally:
        bar.close()
        env.close()
    if not frames:
        raise ValueError(f"SS collection in {arena} gave no labelled frames in {n_frames} steps")
    return np.stack(frames), np.array(labels, np.int64)


def train_ss(arena: str, n_frames: int, out: str, epochs: int = 8, preset: str = "cpu", seed: int = 0,
             crash_k: int = 3, safe_gap: int = 6, progress: bool = True) -> FrameClassifier:
    frames, labels = collect_ss(arena, n_frames, seed, crash_k, safe_gap, progress=progress)
    clf = FrameClassifier(CLASSES, preset, seed, meta={
        "method": "ss", "arena": arena, "n_frames": n_frames, "epochs": epochs, "seed": seed, "crash_k": crash_k,
        "safe_gap": safe_gap, "labelled": {"crash": int((labels == 0).sum()), "safe": int((labels == 1).sum())}})
    clf.fit(frames, labels, epochs=epochs, seed=seed, hflip_pairs={}, desc=f"SS train {arena}")
    clf.save(out)
    return clf


def windows(frame: np.ndarray) -> list[np.ndarray]:
    """Full frame, centre half, left half, right half (pyrobot's crops, all rows)."""
    w = frame.shape[1]
    return [frame, frame[:, w // 4: w - w // 4], frame[:, : w // 2], frame[:, w // 2:]]


class SSPolicy:
    name = "ss"

    def __init__(self, clf: FrameClassifier, threshold: float = 0.5):
        if clf.classes != CLASSES:
            raise ValueError(f"an SS classifier has classes {CLASSES}, this one {clf.classes}")
        self.clf, self.threshold = clf, threshold
        self.turning: Action | None = None  # hysteresis: the side chosen when the way was blocked

    def act(self, frame: np.ndarray, depth=None, mask: frozenset = frozenset()) -> Action:
        p_full, p_centre, p_left, p_right = self.clf.probs(np.stack([_fit(c, frame) for c in windows(frame)]))[:, 1]
        if min(p_full, p_centre) > self.threshold and Action.forward not in mask:
            self.turning = None
            return Action.forward
        if self.turning is None or self.turning in mask:
            self.turning = Action.left if p_left >= p_right else Action.right
            if self.turning in mask:
                self.turning = Action.right if self.turning == Action.left else Action.left
        return self.turning


def _fit(crop: np.ndarray, like: np.ndarray) -> np.ndarray:
    """Crops go to the network at the full frame's size (preprocess resizes to square anyway)."""
    return crop if crop.shape == like.shape else cv2.resize(crop, (like.shape[1], like.shape[0]),
                                                            interpolation=cv2.INTER_LINEAR)
