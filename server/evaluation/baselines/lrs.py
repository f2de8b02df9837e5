"""LRS: left/right/straight from three cameras on expert flights (Giusti et al. 2016, CAD2RL's baseline).

During expert flights two extra cameras, yawed left and right of the heading, record with the
centre one, at every step where the expert flies forward (its heading is then the way to go;
while it turns, it is not). A left-camera image is what the drone sees when it points too far left, so it is
labelled `right`; right-camera images are labelled `left`; centre images `forward`. The
Q-network's layout is trained as a 3-class classifier and flown by argmax.
"""

import numpy as np
from tqdm import tqdm

from protocol import Action
from protocol.messages import LEARNED_ACTIONS
from server.evaluation.baselines.classifier import FrameClassifier
from server.evaluation.baselines.places import baseline_env
from server.evaluation.baselines.wire import WireFrames
from server.runtime.policies import ScriptedExpert

CLASSES = [a.value for a in LEARNED_ACTIONS]  # forward, left, right
FLIP = {1: 2, 2: 1}  # a mirrored image swaps left and right


def collect_lrs(arena: str, n_frames: int, offset_deg: float = 30.0, seed: int = 0, progress: bool = True):
    """(frames [3k,H,W,3], labels [3k]) from the k forward steps among n_frames steps of expert flight.

    A collision ends the flight; the next one starts at the next arena start."""
    env = WireFrames(baseline_env(arena, max_steps=10**9, side_cameras_deg=offset_deg))
    frames, labels = [], []
    try:
        w = env.unwrapped.world
        expert = ScriptedExpert(w.hfov_deg, w.vfov_deg)
        n_starts, start = len(w.arena.starts), 0
        frame, info = env.reset(seed=seed, options={"start": start})
        for step in tqdm(range(n_frames), desc=f"LRS data {arena}", unit="pt", disable=not progress, leave=False):
            a = expert.act(frame, info["depth"])
            if a == Action.forward:  # the expert's heading is the way to go only while it goes forward
                left, right = info["side_frames"]
                frames += [frame, left, right]
                labels += [CLASSES.index("forward"), CLASSES.index("right"), CLASSES.index("left")]
            frame, _, terminated, _, info = env.step(LEARNED_ACTIONS.index(a))
            if terminated:
                start = (start + 1) % n_starts
                expert = ScriptedExpert(w.hfov_deg, w.vfov_deg)
                frame, info = env.reset(seed=seed + step + 1, options={"start": start})
    finally:
        env.close()
    return np.stack(frames), np.array(labels, np.int64)


def train_lrs(arena: str, n_frames: int, out: str, offset_deg: float = 30.0, epochs: int = 8, preset: str = "cpu",
              seed: int = 0, progress: bool = True) -> FrameClassifier:
    frames, labels = collect_lrs(arena, n_frames, offset_deg, seed, progress)
    clf = FrameClassifier(CLASSES, preset, seed, meta={"method": "lrs", "arena": arena, "n_frames": n_frames,
                                                        "offset_deg": offset_deg, "epochs": epochs, "seed": seed})
    clf.fit(frames, labels, epochs=epochs, seed=seed, hflip_pairs=FLIP, desc=f"LRS train {arena}")
    clf.save(out)
    return clf


class LRSPolicy:
    name = "lrs"

    def __init__(self, clf: FrameClassifier):
        if clf.classes != CLASSES:
            raise ValueError(f"an LRS classifier has classes {CLASSES}, this one {clf.classes}")
        self.clf = clf

    def act(self, frame: np.ndarray, depth=None, mask: frozenset = frozenset()) -> Action:
        p = self.clf.probs(frame)[0]
        for a in mask:
            if a in LEARNED_ACTIONS:
                p[LEARNED_ACTIONS.index(a)] = -1.0
        return LEARNED_ACTIONS[int(np.argmax(p))]
