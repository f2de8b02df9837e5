"""`navren data stats|export|import|check`: inspect and move the replay store of a server data directory."""

import json
import sqlite3
import sys
from pathlib import Path

STORE = "replay.sqlite"
KEYS = ("transitions", "expert", "online", "aggregated", "episodes")


class DataError(Exception):
    pass


def _store(data_dir: str, create: bool = False):
    from server.rl.replay import ReplayStore

    d = Path(data_dir)
    if not d.is_dir():
        raise DataError(f"data dir {d} does not exist")
    if not create and not (d / STORE).is_file():
        raise DataError(f"no replay store in {d} (expected {d / STORE})")
    return ReplayStore(d / STORE)


def _run(fn):
    def handler(args) -> int:
        try:
            return fn(args)
        except (DataError, ValueError, OSError, sqlite3.Error) as e:
            print(f"navren data: {e}", file=sys.stderr)
            return 2
    handler.__name__ = fn.__name__
    return handler


@_run
def cmd_stats(args) -> int:
    with _store(args.data_dir) as store:
        counts = store.counts(args.session)
        sessions = store.sessions()
    print(f"replay store {Path(args.data_dir) / STORE}  session: {args.session or 'all'}")
    for k in KEYS:
        print(f"  {k:<12} {counts[k]:>10}")
    if args.json:
        out = {k: counts[k] for k in KEYS} | {"observations": counts.get("observations"),
                                               "session": args.session, "sessions": sessions}
        Path(args.json).write_text(json.dumps(out, indent=2) + "\n")
    return 0


@_run
def cmd_export(args) -> int:
    if not Path(args.out).resolve().parent.is_dir():
        raise DataError(f"{Path(args.out).parent}: no such directory for --out")
    if args.format == "lerobot":
        from server.runtime.lerobot_dataset import export_lerobot

        if not args.session:
            raise DataError("--format lerobot exports one session: pass --session")
        with _store(args.data_dir) as store:
            info = export_lerobot(store, args.session, Path(args.out), args.part)
        what = {"expert": "expert", "online": "online", "all": "expert and online"}[args.part]
        print(f"exported {info['navren']['transitions']} {what} transitions of {args.session} as a LeRobot "
              f"{info['codebase_version']} dataset in {args.out} ({info['total_episodes']} episodes, "
              f"{info['total_frames']} frames)")
        return 0
    if args.part != "expert":
        raise DataError(f"--part {args.part}: the navren format holds the expert set only; use --format lerobot")
    with _store(args.data_dir) as store:
        n = store.export_expert(args.out, args.session)
    print(f"exported {n} expert transitions to {args.out}")
    return 0


@_run
def cmd_import(args) -> int:
    if Path(args.file).is_dir():  # a LeRobot dataset folder
        from server.runtime.lerobot_dataset import import_lerobot, import_reward, read_info

        with _store(args.data_dir, create=True) as store:
            n = import_lerobot(Path(args.file), store, args.session, method=args.method)
            _, reward = import_reward(store, args.session, args.method)
        left_out = read_info(Path(args.file)).get("navren", {}).get("part") in ("online", "all")
        print(f"imported {n} expert transitions from the LeRobot dataset {args.file} into session {args.session} "
              f"(rewards it lacks: {reward}" + ("; its online episodes are not D_E and were left out)" if left_out
                                                else ")"))
        return 0
    if not Path(args.file).is_file():
        raise DataError(f"{args.file}: no such file or folder")
    with _store(args.data_dir, create=True) as store:
        n = store.import_expert(args.file, args.session)
    print(f"imported {n} expert transitions from {args.file} into session {args.session}")
    return 0


def cmd_check(args) -> int:
    """Reads every file of a data dir the way a resume would; names each one that fails."""
    d = Path(args.data_dir)
    if not d.is_dir():
        print(f"navren data: data dir {d} does not exist", file=sys.stderr)
        return 2
    results = [_check_store(d / STORE)] if (d / STORE).exists() else []
    for js in sorted((d / "checkpoints").glob("*/*.json")):
        results.append(_check_checkpoint(js.with_suffix("")))
    bad = [(f, why) for f, why in results if why]
    for f, why in results:
        print(f"  {'BAD' if why else 'ok ':<4} {f}" + (f": {why}" if why else ""))
    if not results:
        print(f"no replay store and no checkpoints in {d}")
    if bad:
        print(f"{len(bad)} damaged file(s). A learner checkpoint's previous save is kept beside it as "
              "<name>.prev.*: copy its two files over the damaged pair. A damaged replay store: restore it "
              "from a backup, or train in a new --data-dir.", file=sys.stderr)
        return 2
    return 0


def _check_store(path: Path) -> tuple[Path, str | None]:
    try:
        db = sqlite3.connect(f"{path.resolve().as_uri()}?mode=ro", uri=True)
        try:
            ok = db.execute("PRAGMA integrity_check").fetchone()[0]
            for _session, state in db.execute("SELECT session, state FROM sessions"):
                json.loads(state)
        finally:
            db.close()
    except (sqlite3.Error, ValueError) as e:
        return path, f"{type(e).__name__}: {e}"
    return path, None if ok == "ok" else f"integrity check: {ok}"


def _check_checkpoint(path: Path) -> tuple[Path, str | None]:
    from server.rl.learner import Learner

    try:
        Learner.load(path)
    except Exception as e:  # noqa: BLE001 - any failure to load is what this reports
        return path, f"{type(e).__name__}: {str(e)[:200]}"
    return path, None


def add_data_parser(subparsers) -> None:
    from server.rl.method import DEFAULT_METHOD, METHODS

    p = subparsers.add_parser("data", help="replay store: stats, export / import the expert set")
    sub = p.add_subparsers(dest="data", required=True, metavar="{stats,export,import,check}")

    s = sub.add_parser("stats", help="transition counts (print a table, write JSON)")
    s.add_argument("--data-dir", required=True)
    s.add_argument("--session")
    s.add_argument("--json", metavar="PATH", help="also write the counts as JSON here")
    s.set_defaults(func=cmd_stats)

    s = sub.add_parser("export", help="write the expert transitions to one file, or a session's flights to a "
                                      "LeRobot dataset folder")
    s.add_argument("--data-dir", required=True)
    s.add_argument("--session")
    s.add_argument("--format", choices=["navren", "lerobot"], default="navren",
                   help="navren: one SQLite file of the expert set D_E; lerobot: a LeRobot v3.0 dataset folder "
                        "(parquet + mp4) of the --part chosen")
    s.add_argument("--part", choices=["expert", "online", "all"], default="expert",
                   help="(lerobot) expert: the expert set D_E (default); online: the online flights; all: both, "
                        "each episode one part (column navren.expert). The derived aggregated points are never "
                        "exported")
    s.add_argument("--out", required=True, metavar="FILE|DIR")
    s.set_defaults(func=cmd_export)

    s = sub.add_parser("import", help="add an exported expert dataset (file) or a LeRobot v3.0 dataset (folder) "
                                      "to a session as D_E")
    s.add_argument("--data-dir", required=True)
    s.add_argument("--session", required=True)
    s.add_argument("--method", choices=list(METHODS), default=DEFAULT_METHOD,
                   help="(LeRobot folder) whose reward scores rows without next.reward; a session the store "
                        f"already holds uses its own (default {DEFAULT_METHOD})")
    s.add_argument("file", metavar="FILE|DIR")
    s.set_defaults(func=cmd_import)

    s = sub.add_parser("check", help="read the replay store and every checkpoint as a resume would; name what is damaged")
    s.add_argument("--data-dir", required=True)
    s.set_defaults(func=cmd_check)
