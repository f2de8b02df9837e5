"""reports/places.md: the generalisation table (server/evaluation/places_table.py) of reports/places_run.py's runs.

    .venv/bin/python reports/places_table.py > reports/places.md
    .venv/bin/python reports/places_table.py --into reports/REPORT.md   # the report's section, as `navren report` puts it

A report rendered by `navren report` carries the section where it finds these runs beside it; `--into` puts it
in (or renews it in) a report rendered before the runs landed, before its Settings, as the renderer does.
"""

import argparse
import sys
from pathlib import Path

from server.evaluation.places_table import places_section

HEADING, SETTINGS = "## Flight in places never seen", "## Settings"


def into(report: Path, lines: list[str]) -> None:
    text = report.read_text()
    if SETTINGS not in text:
        raise SystemExit(f"{report}: no '{SETTINGS}' section to put the places table before")
    start = text.find(HEADING)
    end = text.index(SETTINGS)
    before = text[:start] if 0 <= start < end else text[:end]
    report.write_text(before + "\n".join([*lines, "", ""]) + text[end:])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--into", type=Path, metavar="REPORT_MD", help="put the section into this report instead")
    a = ap.parse_args(argv)
    root = Path(__file__).resolve().parent / "places"
    if a.into:
        into(a.into, places_section(root, "##"))
    else:
        print("\n".join(places_section(root)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
