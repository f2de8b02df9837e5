"""reports/places.md: the generalisation table (server/evaluation/places_table.py) of reports/places_run.py's runs.

    .venv/bin/python reports/places_table.py > reports/places.md
"""

import sys
from pathlib import Path

from server.evaluation.places_table import places_section

if __name__ == "__main__":
    print("\n".join(places_section(Path(__file__).resolve().parent / "places")))
    sys.exit(0)
