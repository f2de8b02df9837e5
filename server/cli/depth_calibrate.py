"""`navren depth calibrate`: fit a depth network's range calibration on flight views with the sim's
depth and write a copy of the checkpoint that carries it (server/depth/calibration.py)."""

import json
import shutil
import sys
from pathlib import Path

import numpy as np

from protocol.depth_shards import read_shards
from server.depth.calibration import KEY, MAX_FIT_M, apply, check, fit, window_distances
from server.depth.frame_depth import WEIGHTS, LearnedDepth, twin_path


def add_calibrate_parser(dsub) -> None:
    c = dsub.add_parser("calibrate", help="undo a depth network's squeezed range (fit on flight views)")
    c.add_argument("--data", nargs="+", required=True,
                   help="flight-view sets with the sim's depth (`navren depth flight-data`, not a scoring seed)")
    c.add_argument("--model", help="checkpoint (default: the shipped one)")
    c.add_argument("--out", required=True, help="the calibrated checkpoint (weights, JSON and ONNX twin copied)")
    c.set_defaults(func=cmd_calibrate)


def cmd_calibrate(args) -> int:
    from server.rl.method import reward_settings

    model = args.model or str(WEIGHTS)
    try:
        est = LearnedDepth(model)
        est.calibration = None  # fit the network's own range
        maps, truths = [], []
        for d in args.data:
            rgb, depth = read_shards(d)
            maps += est.estimate_many(list(rgb))
            truths += list(depth)
        e, t = window_distances(maps, truths, reward_settings("navren"))
        cal = fit(e, t)
        out = write_calibrated(model, args.out, {k: cal[k] for k in ("pivot_m", "exponent")},
                               [str(Path(d)) for d in args.data])
    except (OSError, ValueError) as err:
        print(f"navren depth calibrate: {err}", file=sys.stderr)
        return 2
    near = (t > 0.05) & (t <= MAX_FIT_M) & (e > 0.05)  # the windows fitted
    after = np.polyfit(np.log(t[near]), np.log(apply(e[near], cal)), 1)[0]
    print(f"{len(maps)} views, {cal['windows']} window distances: log slope {cal['slope']:.3f} -> {after:.3f} "
          f"(pivot {cal['pivot_m']:.3f} m, exponent {cal['exponent']:.3f}) -> {out}")
    return 0


def write_calibrated(src: str | Path, out: str | Path, cal: dict, fitted_on: list[str]) -> Path:
    """A copy of checkpoint `src` (weights, JSON and its ONNX twin, if any) that carries `cal`."""
    src, out = Path(src), Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(src.with_suffix(".safetensors"), out.with_suffix(".safetensors"))
    doc = json.loads(src.with_suffix(".json").read_text())
    doc.setdefault("meta", {})[KEY] = {**check(cal), "fitted_on": fitted_on}
    out.with_suffix(".json").write_text(json.dumps(doc, indent=1) + "\n")
    twin = twin_path(src)
    if twin.is_file():  # the twin names the weights' sha256, which the copy keeps
        shutil.copyfile(twin, twin_path(out))
        shutil.copyfile(twin.with_suffix(".json"), twin_path(out).with_suffix(".json"))
    return out
