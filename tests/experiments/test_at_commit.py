"""scripts/at-commit: a job runs the code of one commit (a worktree) with this checkout's venv and
data, and its runs name that commit, clean."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SCRIPT = ROOT / "scripts" / "at-commit"


def _git(*args: str) -> str:
    return subprocess.run(["git", "-C", str(ROOT), *args], capture_output=True, text=True,
                          check=True).stdout.strip()


@pytest.fixture
def worktrees(tmp_path: Path, monkeypatch: pytest.MonkeyPatch):
    if subprocess.run(["git", "-C", str(ROOT), "rev-parse"], capture_output=True).returncode:
        pytest.skip("not a git checkout")
    if not (ROOT / ".venv" / "bin" / "python").exists():
        pytest.skip("no .venv (make install)")
    monkeypatch.setenv("DAVA_WORKTREES", str(tmp_path / "wt"))
    yield tmp_path / "wt"
    for wt in (tmp_path / "wt").glob("*"):
        subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(wt)],
                       capture_output=True)


def test_the_job_runs_the_commits_code_and_names_it(worktrees: Path) -> None:
    head = _git("rev-parse", "HEAD")
    probe = ("import dava_core, dava_baselines, os;"
             "from dava_core.experiments.tracking import git_state, repo_root;"
             "print(dava_core.__file__); print(dava_baselines.__file__);"
             "print(*git_state()); print(repo_root())")
    out = subprocess.run([str(SCRIPT), "--foreground", "--", sys.executable, "-c", probe],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    core, baselines, state, home = out.stdout.strip().splitlines()
    wt = worktrees / head[:12]
    assert Path(core).is_relative_to(wt) and Path(baselines).is_relative_to(wt)
    assert state == f"{head} False"  # the worktree's commit, clean whatever is edited here
    assert Path(home) == ROOT  # data, mlruns and reports stay this checkout's


def test_a_bad_ref_or_no_command_is_one_clear_line(worktrees: Path) -> None:
    out = subprocess.run([str(SCRIPT), "--commit", "no-such-ref", "--", "true"],
                         capture_output=True, text=True)
    assert out.returncode == 2 and "at-commit: no-such-ref is not a commit" in out.stderr
    out = subprocess.run([str(SCRIPT)], capture_output=True, text=True)
    assert out.returncode == 2 and "no command given after --" in out.stderr
    assert not worktrees.exists()
    # a command that does not exist in the worktree fails now, not in the background's log
    log = worktrees.parent / "job.log"
    out = subprocess.run([str(SCRIPT), "--log", str(log), "--", ".venv/bin/dava-train"],
                         capture_output=True, text=True)
    assert out.returncode == 2 and "command not found in" in out.stderr
    assert ".venv/bin/dava-train" in out.stderr and "name them bare" in out.stderr
    assert not log.exists()


def _zombie(pid: str) -> bool:
    """A process that exited and waits to be reaped (by an init that may never reap it)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] == "Z"
    except OSError:
        return True  # gone already


def test_a_background_job_is_its_own_process_group_so_one_kill_stops_it_all(
        worktrees: Path, tmp_path: Path) -> None:
    import os
    import re
    import signal
    import time

    # the job starts a child, as a sweep starts its workers: both must stop with one kill
    job = "import subprocess, time; subprocess.Popen(['sleep', '60']); time.sleep(60)"
    out = subprocess.run([str(SCRIPT), "--log", str(tmp_path / "job.log"), "--", sys.executable,
                          "-c", job], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    pid = int(re.search(r"\(pid (\d+)\)", out.stdout).group(1))
    assert f"kill -- -{pid}" in out.stdout
    try:
        assert os.getpgid(pid) == pid  # the group's leader: PID is the group id
        deadline = time.time() + 30
        while time.time() < deadline:  # the child exists
            kids = subprocess.run(["pgrep", "-g", str(pid)], capture_output=True, text=True)
            if len(kids.stdout.split()) >= 2:
                break
            time.sleep(0.2)
        os.killpg(pid, signal.SIGTERM)
        time.sleep(1)
        left = subprocess.run(["pgrep", "-g", str(pid)], capture_output=True, text=True)
        assert [p for p in left.stdout.split() if not _zombie(p)] == []  # the child went too
    finally:
        try:
            os.killpg(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
