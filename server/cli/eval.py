"""`navren eval` (greedy flights from every start and from random free poses: docs/architecture.md, Evaluation)
and `navren baseline` (train LRS/SS/SB3).

    navren eval --arena hallway --method sl --json reports/sl.json
    navren eval --arena hallway --method navren --checkpoint data/checkpoints/S/learner --seeds 3 --bus --json r.json
    navren baseline lrs --arena hallway --frames 700 --out data/baselines/lrs-hallway
"""

import argparse
import sys

from server.evaluation.benchio import write_json
from server.defaults import PRESETS
from server.evaluation.eval_runs import run_eval


def add_eval_parser(sub) -> None:
    from protocol.codec import FRAME_ENCODINGS
    from server.defaults import EVAL_SEED, MAX_STEPS, RANDOM_POSES, STUCK_AFTER
    from server.evaluation.methods import METHODS

    p = sub.add_parser("eval", help="greedy flights from each arena start and random free poses: safe flight "
                                    "and total distance",
                       formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--arena", default="hallway", help="arena name or JSON path")
    p.add_argument("--method", required=True, choices=METHODS)
    p.add_argument("--checkpoint", help="the method's checkpoint (lrs, ss, navren, sb3-dqn)")
    p.add_argument("--seeds", type=int, default=1, help="repeats of the whole set of flights (noise seeds)")
    p.add_argument("--seed", type=int, default=EVAL_SEED,
                   help="base seed: flight j of repeat k uses seed + 1000 k + j (j < starts: start j; "
                        "else a random free pose the sim draws from that seed)")
    p.add_argument("--random-poses", type=int, default=RANDOM_POSES,
                   help="random free poses flown per repeat beside the arena's starts")
    p.add_argument("--encoding", choices=FRAME_ENCODINGS, default="jpeg",
                   help="frames as the wire sends them to training (jpeg) or raw (rgb8)")
    p.add_argument("--max-steps", type=int, default=MAX_STEPS, help="step cap per flight")
    p.add_argument("--stuck-after", type=int, default=STUCK_AFTER, help="actions without a forward move that end a flight")
    p.add_argument("--bus", action="store_true", help="fly a sim client over Zenoh instead of the in-process env")
    p.add_argument("--guard", action="store_true",
                   help="fly behind the flight guard: actions whose depth window reads a virtual crash are masked")
    p.add_argument("--depth", choices=("learned", "motion", "oracle"), default="learned",
                   help="with --guard: the depth the guard reads (oracle: the sim's)")
    p.add_argument("--places", type=int, default=0,
                   help="fly N held-out procedural arenas instead of --arena, scored against always-forward (0) "
                        "and the scripted expert (1) from the same poses (server/evaluation/places.py)")
    p.add_argument("--flights", type=int, default=20, help="with --places: free poses flown per arena")
    p.add_argument("--references", metavar="PATH",
                   help="with --places: reuse the always-forward and expert flights kept here (same plan), and "
                        "keep them there")
    p.add_argument("--first-place", type=int, default=None,
                   help="with --places: the first held-out arena seed (default: the range's first)")
    p.add_argument("--json", metavar="PATH", help="also write the results as JSON here")
    p.set_defaults(func=cmd_eval)

    b = sub.add_parser("baseline", help="train a baseline: lrs, ss (supervised) or sb3-dqn (stable-baselines3)")
    b.add_argument("method", choices=["lrs", "ss", "sb3-dqn"])
    b.add_argument("--arena", default="hallway")
    b.add_argument("--frames", type=int, default=700, help="data budget in steps (lrs: expert steps; ss, sb3: all)")
    b.add_argument("--out", required=True, help="checkpoint path without suffix")
    b.add_argument("--epochs", type=int, default=8)
    b.add_argument("--offset-deg", type=float, default=30.0, help="LRS side-camera yaw offset")
    b.add_argument("--preset", choices=PRESETS, default="cpu")
    b.add_argument("--seed", type=int, default=0)
    b.set_defaults(func=cmd_baseline)


def cmd_eval(args) -> int:
    if args.places:
        return cmd_eval_places(args)
    try:
        r = run_eval(args.arena, args.method, args.checkpoint, args.seeds, args.seed, args.max_steps,
                     args.stuck_after, args.bus, guard=args.guard, depth=args.depth,
                     random_poses=args.random_poses, frame_encoding=args.encoding)
    except (ValueError, FileNotFoundError, RuntimeError) as e:
        print(f"navren eval: {e}", file=sys.stderr)
        return 2
    print(f"{'start':>5} {'seed':>6} {'distance m':>11} {'steps':>6}  end")
    for f in r["per_start"]:
        start = "free" if f["start"] is None else f["start"]  # a random free pose
        print(f"{start:>5} {f['seed']:>6} {f['distance_m']:>11.2f} {f['steps']:>6}  {f['end']}")
    who = r["method"] + (f" behind the flight guard ({r['guard']} depth)" if "guard" in r else "")
    print(f"{who} in {r['arena']}: safe flight {r['safe_flight_mean']:.2f} ± {r['safe_flight_std']:.2f} m, "
          f"total over the starts {r['total_mean']:.2f} m ({r['flights']} flights, {r['random_poses']} of each "
          f"repeat from random free poses; {r['link']}, {r['frame_encoding']} frames)")
    if args.json:
        write_json(args.json, r)
    return 0


def cmd_eval_places(args) -> int:
    from protocol.arena_seeds import EVAL_ARENA_SEEDS
    from server.evaluation.methods import policy_factory
    from server.evaluation.places import REFERENCES, fly_places, load_references, place_summary, plan_of

    plan = plan_of(args.flights, args.max_steps, args.stuck_after)
    try:
        makes = {m: policy_factory(m, args.checkpoint if m == args.method else None, args.guard, args.depth)
                 for m in dict.fromkeys((args.method, *REFERENCES))}
        known = load_references(args.references, plan) if args.references else []
        rows = fly_places(makes, args.places, args.flights, args.first_place or EVAL_ARENA_SEEDS.start,
                          args.max_steps, args.stuck_after, known=known)
        r = place_summary(rows, args.method)
    except (ValueError, FileNotFoundError, RuntimeError) as e:
        print(f"navren eval: {e}", file=sys.stderr)
        return 2
    print(f"{'arena':>18} {'mean m':>8} {'forward m':>10} {'expert m':>9} {'normalised':>11}")
    for p in r["places"]:
        print(f"{p['arena']:>18} {p['mean_m']:>8.2f} {p['forward_m']:>10.2f} {p['expert_m']:>9.2f} {p['normalised']:>11.3f}")
    print(f"{args.method} on {args.places} held-out arenas, {r['flights']} flights: normalised IQM "
          f"{r['normalised_iqm']:.3f} [{r['normalised_ci'][0]:.3f}, {r['normalised_ci'][1]:.3f}] "
          f"(always-forward 0, expert 1); IQM {r['iqm_m']:.2f} m = {r['ratio_to_forward']:.2f}x always-forward's "
          f"{r['forward_iqm_m']:.2f} m [{r['ratio_ci'][0]:.2f}, {r['ratio_ci'][1]:.2f}]")
    if args.references:  # what this run flew of the references joins what was kept
        seen = {r["arena_seed"] for r in rows}
        kept = [r for r in known if r["arena_seed"] not in seen]
        write_json(args.references, {"plan": plan, "rows": kept + [{k: r[k] for k in ("arena", "arena_seed", *REFERENCES)}
                                                                  for r in rows]})
    if args.json:
        write_json(args.json, {**r, "plan": plan, "rows": rows})
    return 0


def cmd_baseline(args) -> int:
    try:
        if args.method == "lrs":
            from server.evaluation.baselines.lrs import train_lrs

            clf = train_lrs(args.arena, args.frames, args.out, args.offset_deg, args.epochs, args.preset, args.seed)
        elif args.method == "ss":
            from server.evaluation.baselines.ss import train_ss

            clf = train_ss(args.arena, args.frames, args.out, args.epochs, args.preset, args.seed)
        else:
            from server.evaluation.baselines.sb3_dqn import train_sb3

            train_sb3(args.arena, args.frames, args.out, args.seed)
            print(f"wrote {args.out}.zip")
            return 0
    except (ValueError, FileNotFoundError, ImportError) as e:
        print(f"navren baseline: {e}", file=sys.stderr)
        return 2
    print(f"wrote {args.out}.safetensors ({args.method}, loss per epoch "
          f"{', '.join(f'{x:.3f}' for x in clf.meta['history'])})")
    return 0
