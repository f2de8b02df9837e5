"""Helpers for tests that start real processes."""

import json
import subprocess
import sys
import time


def start(tmp_path, name, *args):
    log = open(tmp_path / f"{name}.log", "wb")
    return subprocess.Popen([sys.executable, "-m", *args], stdout=log, stderr=subprocess.STDOUT)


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


def wait_until(pred, timeout_s=20.0, what="condition"):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if pred():
            return
        time.sleep(0.05)
    raise AssertionError(f"timed out waiting for {what}")
