"""`navren data stats|export|import`: inspect and move the replay store of a server data directory."""

import json
import sqlite3
import sys
from pathlib import Path

STORE = "replay.sqlite"
KEYS = ("transitions", "expert", "online", "aggregated", "episodes")


class DataError(Exception):
    pass


def _store(data_dir: str, create: bool = False):
    from server.agent.replay import ReplayStore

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
    with _store(args.data_dir) as store:
        n = store.export_expert(args.out, args.session)
    print(f"exported {n} expert transitions to {args.out}")
    return 0


@_run
def cmd_import(args) -> int:
    if not Path(args.file).is_file():
        raise DataError(f"{args.file}: no such file")
    with _store(args.data_dir, create=True) as store:
        n = store.import_expert(args.file, args.session)
    print(f"imported {n} expert transitions from {args.file} into session {args.session}")
    return 0


def add_data_parser(subparsers) -> None:
    p = subparsers.add_parser("data", help="replay store: stats, export / import the expert set")
    sub = p.add_subparsers(dest="data", required=True, metavar="{stats,export,import}")

    s = sub.add_parser("stats", help="transition counts (print a table, write JSON)")
    s.add_argument("--data-dir", required=True)
    s.add_argument("--session")
    s.add_argument("--json", metavar="PATH", help="also write the counts as JSON here")
    s.set_defaults(func=cmd_stats)

    s = sub.add_parser("export", help="write the expert transitions to one self-contained file")
    s.add_argument("--data-dir", required=True)
    s.add_argument("--session")
    s.add_argument("--out", required=True, metavar="FILE")
    s.set_defaults(func=cmd_export)

    s = sub.add_parser("import", help="add an exported expert dataset to a session")
    s.add_argument("--data-dir", required=True)
    s.add_argument("--session", required=True)
    s.add_argument("file", metavar="FILE")
    s.set_defaults(func=cmd_import)
