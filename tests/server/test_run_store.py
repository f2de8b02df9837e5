"""The code a report's runs are kept for: the tracked files outside the report's folder, read from git."""

import subprocess
from pathlib import Path

import pytest

from server.evaluation.run_store import RunStore, code_id, head_commit


pytestmark = pytest.mark.process  # git, in a repository of its own


def _git(*args, cwd):
    subprocess.run(["git", "-c", "user.name=t", "-c", "user.email=t@t", *args], cwd=cwd, check=True,
                   capture_output=True)


def test_a_commit_of_report_outputs_keeps_the_code_and_a_code_change_does_not(tmp_path, monkeypatch):
    (tmp_path / "server.py").write_text("x = 1\n")
    (tmp_path / "reports").mkdir()
    (tmp_path / "reports" / "REPORT.md").write_text("old\n")
    (tmp_path / "tests").mkdir()
    (tmp_path / "tests" / "test_x.py").write_text("assert True\n")
    _git("init", "-q", cwd=tmp_path)
    _git("add", ".", cwd=tmp_path)
    _git("commit", "-qm", "one", cwd=tmp_path)
    monkeypatch.chdir(tmp_path)
    out = Path("reports")
    first, code = head_commit(out), code_id(out)
    assert len(first) == 40 and len(code) == 12
    (tmp_path / "reports" / "REPORT.md").write_text("new\n")
    assert head_commit(out) == first and code_id(out) == code  # the report's own outputs are not the code
    assert head_commit(None).endswith("+dirty")
    (tmp_path / "tests" / "test_x.py").write_text("assert 1\n")
    assert code_id(out) == code and head_commit(out).endswith("+dirty")  # a test cannot change a run
    _git("commit", "-qam", "report", cwd=tmp_path)
    assert head_commit(out) != first and code_id(out) == code  # a commit of runs: resumable from any clone
    (tmp_path / "server.py").write_text("x = 2\n")
    assert code_id(out) == code + "+dirty" and head_commit(out).endswith("+dirty")
    assert head_commit(Path("/elsewhere")).endswith("+dirty")  # a folder outside the repository hides nothing
    _git("commit", "-qam", "code", cwd=tmp_path)
    assert code_id(out) not in (code, code + "+dirty")
    assert not RunStore(tmp_path / "done", code + "+dirty", {}).usable and RunStore(tmp_path / "done", code, {}).usable


def test_no_repository_means_no_code_to_keep_runs_for(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("GIT_CEILING_DIRECTORIES", str(tmp_path.parent))
    assert head_commit(Path("reports")) == "unknown" and code_id(Path("reports")) == "unknown"
    assert not RunStore(tmp_path / "done", "unknown", {}).usable
