"""`make test` brings the panel test's chromium itself (issue 20: the README's command alone)."""
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SCRIPT = ROOT / "scripts" / "ensure-chromium.sh"


def run(env: dict, path: Path) -> subprocess.CompletedProcess:
    return subprocess.run(["/bin/bash", str(SCRIPT)], env={"PATH": str(path), **env},
                          capture_output=True, text=True, timeout=30)


def test_make_test_ensures_the_browser_and_ci_is_only_make_test():
    make = (ROOT / "Makefile").read_text()
    assert "test: setup browser" in make and "scripts/ensure-chromium.sh" in make
    ci = [ln for ln in (ROOT / ".ci" / "run").read_text().splitlines() if ln and not ln.startswith("#")]
    assert ci[-1] == "make test" and not any("apt-get" in ln for ln in ci)


@pytest.mark.process  # bash runs the script
def test_a_box_without_chromium_or_apt_is_told_what_to_install(tmp_path):
    done = run({}, tmp_path)       # an empty PATH: no chromium, no apt-get
    assert done.returncode == 1
    assert "chromium" in done.stderr and "NAVREN_CHROMIUM" in done.stderr


@pytest.mark.process
def test_a_chromium_on_path_or_named_is_used_as_is(tmp_path):
    fake = tmp_path / "chromium"
    fake.write_text("#!/bin/sh\n")
    fake.chmod(0o755)
    assert run({}, tmp_path).returncode == 0
    assert run({"NAVREN_CHROMIUM": "/opt/c"}, tmp_path / "none").returncode == 0
