"""Helpers for tests that start real processes."""

import json

from navren_testing import start, wait_until  # noqa: F401 (re-exported: one copy for every test package)


def json_lines(path, event):
    out = []
    for line in path.read_text().splitlines():
        i = line.find("{")
        if i >= 0:
            try:
                d = json.loads(line[i:])
            except json.JSONDecodeError:
                continue
            if d.get("event") == event:
                out.append(d)
    return out
