"""`navren trunk`: pre-train the Q-network's conv layers on depth-dataset renders (server/rl/trunk.py)."""

import json
import sys
from server.defaults import PRESETS


def add_trunk_parser(sub) -> None:
    p = sub.add_parser("trunk", help="pre-train the Q-network's conv trunk on depth-dataset renders")
    p.add_argument("--data", required=True, nargs="+", help="depth dataset folder(s) (navren depth dataset)")
    p.add_argument("--out", default="server/rl/weights/trunk-cpu", help="trunk path without suffix")
    p.add_argument("--preset", choices=PRESETS, default="cpu", help="the learner layout it is for")
    p.add_argument("--epochs", type=int, default=6)
    p.add_argument("--seed", type=int, default=0)
    p.set_defaults(func=cmd_trunk)


def cmd_trunk(args) -> int:
    import numpy as np
    import torch

    from protocol.depth_shards import read_shards
    from server.rl.learner import PRESETS
    from server.rl.trunk import REPRODUCE, save_trunk, train_trunk

    if args.epochs < 1:
        print("navren trunk: --epochs must be >= 1", file=sys.stderr)
        return 2
    try:
        parts = [read_shards(d) for d in args.data]
        rgb, depth = np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts])
        cfg = PRESETS[args.preset]
        net, report = train_trunk(rgb, depth, cfg.input_size, cfg.widths, cfg.fc, epochs=args.epochs, seed=args.seed)
    except ValueError as e:
        print(f"navren trunk: {e}", file=sys.stderr)
        return 2
    path = save_trunk(net, args.out, {"preset": args.preset, "command": "navren " + " ".join(sys.argv[1:]),
                                      "reproduce": REPRODUCE, "torch": torch.__version__, **report})
    print(json.dumps({"trunk": str(path), "val_rmse_log": report["history"][-1]["val_rmse_log"],
                      "seconds": report["seconds"]}))
    return 0
