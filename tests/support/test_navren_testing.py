"""The plugin's own rules: under --unit a test that starts a process or opens a Zenoh session
without its marker fails, however the code under test handles the refusal."""

import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.process  # an inner pytest run

SUITE = '''
import os, subprocess, threading
import pytest, zenoh
from protocol.bus import zenoh_config

def test_unmarked_popen():
    subprocess.run(["true"])

def test_unmarked_popen_caught():
    try:
        subprocess.run(["true"])
    except Exception:  # the refusal is no Exception: it cannot be swallowed here
        pass

def test_unmarked_process_in_a_thread():
    t = threading.Thread(target=os.system, args=("true",))
    t.start()
    t.join()

def test_unmarked_bus():
    zenoh.open(zenoh_config("peer")).close()

@pytest.mark.process
def test_marked_process():
    assert subprocess.run(["true"]).returncode == 0

@pytest.mark.bus
def test_marked_bus():
    zenoh.open(zenoh_config("peer")).close()

@pytest.fixture
def router():
    return "tcp/127.0.0.1:1"

def test_a_router_fixture_marks_it(router, request):
    assert {"process", "bus"} <= {m.name for m in request.node.iter_markers()}
    assert subprocess.run(["true"]).returncode == 0
'''


def test_unit_fails_what_starts_a_process_or_a_bus_unmarked(tmp_path):
    (tmp_path / "test_inner.py").write_text(SUITE)
    support = Path(__file__).resolve().parent
    r = subprocess.run([sys.executable, "-m", "pytest", "-p", "navren_testing", "--unit", "-rA", "-q", "-p",
                        "no:cacheprovider", "test_inner.py"], cwd=tmp_path, capture_output=True, text=True,
                       timeout=120, env={"PYTHONPATH": str(support), "PATH": "/usr/bin:/bin"})
    outcome = {line.split()[1].split("::")[1]: line.split()[0] for line in r.stdout.splitlines()
               if line.startswith(("PASSED ", "FAILED ", "ERROR "))}
    assert outcome == {"test_unmarked_popen": "FAILED", "test_unmarked_popen_caught": "FAILED",
                       "test_unmarked_process_in_a_thread": "FAILED", "test_unmarked_bus": "FAILED",
                       "test_marked_process": "PASSED", "test_marked_bus": "PASSED",
                       "test_a_router_fixture_marks_it": "PASSED"}, r.stdout[-3000:]
    assert "unit tests start no process: mark test_inner.py::test_unmarked_popen `process`" in r.stdout
    assert "unit tests open no Zenoh session: mark test_inner.py::test_unmarked_bus `bus`" in r.stdout
