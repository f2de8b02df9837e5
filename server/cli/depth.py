"""`navren depth dataset|train|eval|poses` and `navren bench depth` (export and depth-runtime: depth_onnx.py).

Rendering belongs to the sim: `dataset` and `eval` run `python -m sim_client.depth_dataset`
as a process and read back the shards it writes (format in protocol/depth_shards.py).
"""

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from protocol.depth_shards import read_manifest, read_previous, read_shards
from server.cli.depth_calibrate import add_calibrate_parser
from server.cli.depth_onnx import add_onnx_parsers
from server.depth.flight_set import SET_DIR
from server.evaluation.benchio import write_json

# The shipped checkpoint: 4 epochs, 4 more from it, then 2 on a set with farther close-up views
# (head-on walls at 1-2.5 m had been read as 0.3 m: false virtual crashes in flight).
REPRODUCE = ("navren depth dataset --out data/depth-train --n 24000 --seed 1 && "
             "navren depth dataset --out data/depth-train2 --n 24000 --seed 2 && "
             "navren depth dataset --out data/depth-train3 --n 24000 --seed 3 --approach-m 0.15 2.5 && "
             "export OMP_NUM_THREADS=2 && "
             "navren depth train --data data/depth-train data/depth-train2 --epochs 4 --seed 0 --out data/depthnet-a && "
             "navren depth train --data data/depth-train data/depth-train2 --init data/depthnet-a --epochs 4 "
             "--lr 1e-3 --seed 0 --out data/depthnet-b && "
             "navren depth train --data data/depth-train2 data/depth-train3 --init data/depthnet-b --epochs 2 "
             "--lr 5e-4 --seed 0 --out server/depth/weights/depthnet")
RANGE_BINS = ((0.1, 0.5), (0.5, 1.0), (1.0, 2.0), (2.0, 4.0), (4.0, 20.0))


def add_depth_parser(sub, bsub) -> None:
    p = sub.add_parser("depth", help="monocular depth: dataset, train, eval, poses, export")
    dsub = p.add_subparsers(dest="depth", required=True)
    d = dsub.add_parser("dataset", help="render RGB + depth pairs from procedural indoor scenes")
    d.add_argument("--out", required=True)
    d.add_argument("--n", type=int, default=24000)
    d.add_argument("--seed", type=int, default=1)
    d.add_argument("--width", type=int, default=160)
    d.add_argument("--height", type=int, default=90)
    d.add_argument("--approach-m", type=float, nargs=2, metavar=("LO", "HI"),
                   help="distances of the close-up views of a body (default 0.15 0.9 m)")
    d.set_defaults(func=cmd_dataset)
    t = dsub.add_parser("train", help="train the depth network (safetensors + JSON, loss curve PNG)")
    t.add_argument("--data", required=True, nargs="+", help="dataset folder(s)")
    t.add_argument("--out", default="server/depth/weights/depthnet", help="checkpoint path without suffix")
    t.add_argument("--epochs", type=int, default=3)
    t.add_argument("--batch", type=int, default=32)
    t.add_argument("--lr", type=float, default=2e-3)
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--init", help="train this checkpoint further instead of a fresh network")
    t.add_argument("--device", default="cpu", help="cpu, or cuda (the whole set is copied to the GPU once)")
    t.add_argument("--amp", action="store_true", help="bfloat16 autocast for the forward pass (for a GPU)")
    t.add_argument("--max-minutes", type=float, help="end training after this long, keeping the best epoch")
    t.add_argument("--window-loss", type=float, default=0.0,
                   help="weight of the window-distance loss (server/depth/decision_loss.py; default 0: off)")
    t.add_argument("--crash-loss", type=float, default=0.0, help="weight of the crash-call loss (default 0: off)")
    t.add_argument("--two-frame", action="store_true",
                   help="the previous frame and the commanded step as more input (DepthNetConfig.prev)")
    t.add_argument("--no-coords", dest="coords", action="store_false",
                   help="leave out the row/column input channels (DepthNetConfig.coords)")
    t.set_defaults(func=cmd_train)
    e = dsub.add_parser("eval", help="AbsRel/RMSE/δ1 and reward agreement on held-out arenas")
    e.add_argument("--arena", action="append", help="arena name or path (default: hallway and sc_room)")
    e.add_argument("--model", help="checkpoint (default: the shipped one)")
    e.add_argument("--n", type=int, default=300, help="renders per arena")
    e.add_argument("--seed", type=int, default=7)
    e.add_argument("--json", required=True)
    e.set_defaults(func=cmd_eval)
    f = dsub.add_parser("poses", help="record the flight-pose set: views along expert and NAVREN-RL flights")
    f.add_argument("--out", required=True, help="the set's folder (the shipped one: server/depth/flight_set)")
    f.add_argument("--navren", action="append", default=[], metavar="ARENA=CKPT",
                   help="a trained NAVREN-RL checkpoint flown in ARENA (a shipped name, or * for every arena)")
    f.add_argument("--per-arena", type=int, default=300, help="pose pairs kept per arena")
    f.add_argument("--crash-share", type=float, default=0.0,
                   help="least share of crash states (clearance < d_thresh) per arena, where flown (default 0)")
    f.add_argument("--free-poses", type=int, default=0, help="random free poses flown from per round (default 0)")
    f.add_argument("--seed", type=int, default=0)
    f.set_defaults(func=cmd_poses)
    g = dsub.add_parser("flight-data", help="depth training data from flights (views a flight meets, near ones kept)")
    g.add_argument("--out", required=True)
    g.add_argument("--arenas", type=int, default=12, help="procedural arenas to fly in")
    g.add_argument("--seed", type=int, required=True, help="their seed (not the flight-pose set's)")
    g.add_argument("--navren", action="append", default=[], metavar="CKPT",
                   help="a trained NAVREN-RL checkpoint that flies too (DAgger: the one trained on the last round)")
    g.add_argument("--depth", default="learned", choices=("learned", "oracle", "motion"),
                   help="the estimator the flights' reward and expert read (default learned)")
    g.add_argument("--flights", type=int, default=2, help="rounds from every start and free pose")
    g.add_argument("--free-poses", type=int, default=4, help="random free poses flown from per round")
    g.add_argument("--steps", type=int, default=150, help="moves per flight at most")
    g.add_argument("--near-share", type=float, default=1 / 3, help="near views' least share of the set")
    g.set_defaults(func=cmd_flight_data)
    b = bsub.add_parser("depth", help="depth speed and accuracy: on flight poses, or on random poses")
    b.add_argument("--json", required=True)
    b.add_argument("--poses", choices=("flight", "random"), default="flight",
                   help="flight: the flight-pose set (server/depth/flight_set); random: random views of --arena")
    b.add_argument("--set", default=str(SET_DIR), help="the flight-pose set's folder")
    b.add_argument("--depth", dest="estimator", choices=("learned", "motion"), default="learned",
                   help="the estimator scored (as train and up take it)")
    b.add_argument("--model")
    b.add_argument("--n", type=int, help="with --poses random: renders per arena (default 300)")
    b.add_argument("--seed", type=int, default=7)
    b.add_argument("--arena", action="append", help="with --poses random: arena name or path (default both)")
    b.add_argument("--per-frame", action="store_true",
                   help="with --poses flight: also write each frame's estimated and true clearance")
    b.set_defaults(func=cmd_bench)
    add_onnx_parsers(dsub, bsub)
    add_calibrate_parser(dsub)


def _render(out: Path, *args: str) -> int:
    return subprocess.call([sys.executable, "-m", "sim_client.depth_dataset", "--out", str(out), *args])


def cmd_dataset(args) -> int:
    extra = ["--approach-m", *map(str, args.approach_m)] if args.approach_m else []
    return _render(Path(args.out), "--n", str(args.n), "--seed", str(args.seed),
                   "--width", str(args.width), "--height", str(args.height), *extra)


def _load_previous(dirs, rgb: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The views before each frame's move and the steps, set by set; a set without them (random
    views) gives each frame itself and step 0, as the two-frame estimator reads a frame after a turn."""
    prev, step, at = rgb.copy(), np.zeros(len(rgb), np.float32), 0
    for d in dirs:
        n, got = int(read_manifest(d)["n"]), read_previous(d)
        if got is not None:
            prev[at:at + n], step[at:at + n] = got
        at += n
    return prev, step


def _load_sets(dirs) -> tuple[np.ndarray, np.ndarray]:
    """All sets in one pair of arrays, filled set by set: peak memory is the total plus one set."""
    sizes = [read_manifest(d) for d in dirs]
    shapes = {(int(m["height"]), int(m["width"])) for m in sizes}
    if len(shapes) > 1:
        raise ValueError(f"the sets differ in frame size (height, width): {sorted(shapes)}; train on one size")
    (h, w), n = shapes.pop(), sum(int(m["n"]) for m in sizes)
    rgb, depth, at = np.empty((n, h, w, 3), np.uint8), np.empty((n, h, w), np.float32), 0
    for d in dirs:
        r, g = read_shards(d)
        rgb[at:at + len(r)], depth[at:at + len(r)] = r, g
        at += len(r)
    return rgb, depth


def cmd_train(args) -> int:
    from server.depth.model import DepthNetConfig
    from server.depth.train import train_depth

    try:
        rgb, depth = _load_sets(args.data)
        prev, step = _load_previous(args.data, rgb) if args.two_frame else (None, None)
    except ValueError as e:
        print(f"navren depth train: {e}", file=sys.stderr)
        return 2
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    command = "navren " + " ".join(sys.argv[1:])
    datasets = [{k: read_manifest(d)[k] for k in ("seed", "n", "width", "height")} for d in args.data]
    try:
        result = train_depth(rgb, depth, epochs=args.epochs, batch=args.batch, lr=args.lr, seed=args.seed, out=out,
                             curve_png=out.with_name(out.name + "-loss.png"), command=command, init=args.init,
                             cfg=DepthNetConfig(coords=args.coords, prev=args.two_frame), device=args.device,
                             amp=args.amp, prev_rgb=prev, step_m=step,
                             max_seconds=args.max_minutes * 60 if args.max_minutes else None,
                             window_weight=args.window_loss, crash_weight=args.crash_loss,
                             dataset={"datasets": datasets, "reproduce": REPRODUCE})
    except ValueError as e:
        print(f"navren depth train: {e}", file=sys.stderr)
        return 2
    print(json.dumps({k: v for k, v in result.items() if k not in ("step_losses", "history")}, default=str))
    return 0


def evaluate_depth(arenas: list[str], model: str | None, n: int, seed: int) -> dict:
    """Metrics of the learned estimator against oracle renders of arenas it never saw."""
    from server.depth.estimator import make_estimator
    from server.depth.metrics import MetricAccumulator
    from server.rl.method import reward_settings
    from server.rl.reward import depth_values

    est = make_estimator("learned", model)
    rs = reward_settings()  # the windows and d_thresh are the same in both methods
    out, acc_all = {}, MetricAccumulator()
    # Error by true distance: near walls are what a virtual crash is about.
    bins = [(lo, hi, MetricAccumulator(lo, hi, clamp_pred=False)) for lo, hi in RANGE_BINS]
    dc_l, dc_o = [], []
    for i, arena in enumerate(arenas):
        with tempfile.TemporaryDirectory() as tmp:
            if _render(Path(tmp), "--arena", arena, "--eval", "--n", str(n), "--seed", str(seed + i)):
                raise ValueError(f"rendering arena {arena} failed")
            rgb, gt = read_shards(tmp)
        acc = MetricAccumulator()
        for frame, g in zip(rgb, gt):
            p = est.estimate(frame)
            acc.update(p, g)
            acc_all.update(p, g)
            for _, _, b in bins:
                b.update(np.clip(p, 0.1, 20.0), g)
            dc_l.append(depth_values(p, rs).scaled[1])
            dc_o.append(depth_values(g, rs).scaled[1])
        out[Path(arena).stem] = acc.result()
    dl, do = np.array(dc_l), np.array(dc_o)
    crash_l, crash_o = dl < rs.d_thresh, do < rs.d_thresh
    tp = int((crash_l & crash_o).sum())
    by_range = {f"{lo:g}-{hi:g} m": {k: round(v, 4) for k, v in b.result().items()} for lo, hi, b in bins}
    return {**acc_all.result(), "per_arena": out, "by_range": by_range,
            "dc_correlation": round(float(np.corrcoef(dl, do)[0, 1]), 4),
            "crash_recall": round(tp / max(1, int(crash_o.sum())), 4),
            "crash_precision": round(tp / max(1, int(crash_l.sum())), 4),
            "crash_states": int(crash_o.sum()), "frames": int(len(dl)), "model": model or "shipped"}


def cmd_eval(args) -> int:
    try:
        r = evaluate_depth(args.arena or ["hallway", "sc_room"], args.model, args.n, args.seed)
    except ValueError as e:
        print(f"navren depth eval: {e}", file=sys.stderr)
        return 2
    _table(r)
    write_json(args.json, r)
    return 0


def cmd_poses(args) -> int:
    from server.evaluation.flight_poses import record_set

    navren = {}
    for item in args.navren:
        arena, sep, ckpt = item.partition("=")
        if not sep or not ckpt:
            print(f"navren depth poses: --navren takes ARENA=CKPT, got {item!r}", file=sys.stderr)
            return 2
        navren[arena] = ckpt
    if not 0.0 <= args.crash_share <= 1.0 or args.free_poses < 0 or args.per_arena < 1:
        print(f"navren depth poses: --crash-share takes 0-1 (got {args.crash_share}), --free-poses 0 or more "
              f"(got {args.free_poses}), --per-arena 1 or more (got {args.per_arena})", file=sys.stderr)
        return 2
    try:
        doc = record_set(Path(args.out), navren, per_arena=args.per_arena, seed=args.seed,
                         crash_share=args.crash_share, free_poses=args.free_poses)
    except ValueError as e:
        print(f"navren depth poses: {e}", file=sys.stderr)
        return 2
    for a in doc["arenas"]:
        crashes = sum(p[-1] for p in a["pairs"])  # near flags; the crash states are counted when scored
        print(f"{a['name']:<18} {len(a['pairs']):>5} pairs of {a['flown']} flown ({a['crash_flown']} crash states "
              f"flown), {crashes} near")
    return 0


def cmd_flight_data(args) -> int:
    from server.evaluation.flight_data import record_flight_data

    try:
        s = record_flight_data(Path(args.out), args.arenas, args.seed, args.navren, flights=args.flights,
                               steps=args.steps, free_poses=args.free_poses, near_share=args.near_share,
                               depth=args.depth)
    except ValueError as e:
        print(f"navren depth flight-data: {e}", file=sys.stderr)
        return 2
    n = sum(a["kept"] for a in s["arenas"])
    print(f"{n} views in {len(s['arenas'])} arenas, near share {s['near_share']:.2f} -> {args.out}")
    return 0


def cmd_bench(args) -> int:
    import torch

    from server.depth.estimator import make_estimator

    torch.set_num_threads(2)
    if args.poses == "flight":
        if args.arena or args.n:
            print("navren bench depth: --arena and --n choose random views; add --poses random "
                  "(flight poses are the set's own, see --set)", file=sys.stderr)
            return 2
        return _bench_flight(args)
    if args.estimator != "learned" or args.per_frame:
        print("navren bench depth: --poses random scores the learned network only, and per frame only on flight "
              "poses", file=sys.stderr)
        return 2
    est = make_estimator("learned", args.model)
    frame = np.random.default_rng(0).integers(0, 256, (90, 160, 3), dtype=np.uint8)
    for _ in range(5):
        est.estimate(frame)
    t0, k = time.perf_counter(), 100
    for _ in range(k):
        est.estimate(frame)
    ms = (time.perf_counter() - t0) / k * 1e3
    r = evaluate_depth(args.arena or ["hallway", "sc_room"], args.model, args.n or 300, args.seed)
    result = {"ms_per_frame": round(ms, 2), "frame": "160x90", "threads": 2, "cpu_count": os.cpu_count(),
              **{k: r[k] for k in ("abs_rel", "rmse", "delta1", "crash_recall", "crash_precision",
                                   "dc_correlation", "crash_states", "frames")}}
    print(f"ms per frame (160x90, 2 threads): {ms:.2f}")
    _table(r)
    write_json(args.json, result)
    return 0


def _bench_flight(args) -> int:
    from server.depth.estimator import make_estimator
    from server.evaluation.depth_flight_bench import print_table, score_flight_set
    from server.depth.flight_set import load_set

    try:
        arenas = load_set(args.set)
        est = make_estimator(args.estimator, args.model)
    except ValueError as e:
        print(f"navren bench depth: {e}", file=sys.stderr)
        return 2
    r = score_flight_set(est, arenas, per_frame=args.per_frame)
    print_table(r, f"flight poses ({args.set}), estimator {args.estimator}, model {args.model or 'shipped'}")
    top = r.get("unseen", {})
    write_json(args.json, {**top, "estimator": args.estimator, "model": args.model or "shipped", "threads": 2,
                           "poses": "flight", "arenas": r["arenas"], "shipped": r.get("shipped")})
    return 0


def _table(r: dict) -> None:
    print(f"{'arena':<12}{'AbsRel':>8}{'RMSE m':>8}{'δ1':>8}")
    for name, m in r["per_arena"].items():
        print(f"{name:<12}{m['abs_rel']:>8.3f}{m['rmse']:>8.3f}{m['delta1']:>8.3f}")
    print(f"{'all':<12}{r['abs_rel']:>8.3f}{r['rmse']:>8.3f}{r['delta1']:>8.3f}")
    for name, m in r.get("by_range", {}).items():
        print(f"{'  ' + name:<12}{m['abs_rel']:>8.3f}{m['rmse']:>8.3f}{m['delta1']:>8.3f}")
    print(f"centre distance correlation {r['dc_correlation']:.3f}; crash recall {r['crash_recall']:.3f}, "
          f"precision {r['crash_precision']:.3f} over {r['crash_states']} oracle crash states in {r['frames']} frames")
