"""A dava-train worker stops when its parent dies (dava_core.experiments.stop), with real
processes: a parent that starts a multiprocessing worker and is then SIGKILLed."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
from dava_core.experiments import stop

# the parent: starts one spawned worker that watches it, prints the worker's pid, then sleeps
# the parent: starts one spawned worker that watches it, prints the worker's pid, then sleeps.
# The worker stands in for a training job: SIGTERM sets a flag (as Lightning's handler does) that
# its loop turns into SystemExit at the next step; with "deaf" it never looks at the flag.
PARENT = textwrap.dedent("""
    import multiprocessing as mp, signal, sys, time
    from pathlib import Path

    def worker(out, deaf, late):
        from dava_core.experiments import stop
        Path(out).write_text("worker? %s" % stop.is_worker_process())
        if late:  # the parent is killed before the watcher starts
            time.sleep(2.0)
        asked = []
        signal.signal(signal.SIGTERM, lambda *_: asked.append(1))
        stop.stop_with_parent(poll_s=0.1, grace_s=1.0)
        with stop.exit_if_orphaned():
            for _ in range(600):
                time.sleep(0.1)
                if asked and not deaf:
                    Path(out).write_text("stopped")
                    raise SystemExit(1)

    if __name__ == "__main__":
        deaf, late = sys.argv[2] == "deaf", sys.argv[3] == "late"
        p = mp.get_context("spawn").Process(target=worker, args=(sys.argv[1], deaf, late))
        p.start()
        print(p.pid, flush=True)
        time.sleep(60)
""")


def _wait_for(path: Path, text: str, timeout_s: float = 20.0) -> str:
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout_s:
        if path.is_file() and text in path.read_text():
            return path.read_text()
        time.sleep(0.05)
    return path.read_text() if path.is_file() else "(nothing written)"


def _gone(pid: int, timeout_s: float = 10.0) -> bool:
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout_s:
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return True
        time.sleep(0.05)
    os.kill(pid, signal.SIGKILL)
    return False


@pytest.mark.parametrize(("deaf", "late"), [(False, False), (True, False), (False, True)])
def test_a_worker_stops_once_its_parent_is_killed(tmp_path: Path, deaf: bool,
                                                  late: bool) -> None:
    """A worker that acts on SIGTERM stops at its next step and its process exits (a loky
    worker would wait for the next job); one that does not is ended after the grace period;
    one whose parent died before its watcher started stops too (under load a job may start
    the watcher seconds after the worker started)."""
    out = tmp_path / "worker.txt"
    script = tmp_path / "parent.py"
    script.write_text(PARENT)
    parent = subprocess.Popen([sys.executable, str(script), str(out), "deaf" if deaf else "-",
                               "late" if late else "-"], stdout=subprocess.PIPE, text=True)
    try:
        worker_pid = int(parent.stdout.readline())
        assert _wait_for(out, "worker?") == "worker? True"
        os.kill(parent.pid, signal.SIGKILL)  # the parent can do nothing about it
        parent.wait(10)
        assert _gone(worker_pid), "the worker outlived its parent by 10 s"
        assert out.read_text() == ("worker? True" if deaf else "stopped")
    finally:
        if parent.poll() is None:
            parent.kill()


def test_a_live_parent_is_left_alone_and_the_watcher_starts_once() -> None:
    # in a child process: a watcher in pytest's own process would outlive the test
    code = textwrap.dedent("""
        import time
        from dava_core.experiments import stop
        first = stop.stop_with_parent(poll_s=0.05)
        time.sleep(0.3)  # several polls: this process still has its parent
        print(first.is_alive(), stop.stop_with_parent(poll_s=0.05) is first)
    """)
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=30)
    assert done.stdout.split() == ["True", "True"], done.stderr


def test_a_launched_process_is_not_a_worker() -> None:
    # pytest runs in the process the shell started: a watcher there would stop a job whose
    # nohup'ed launcher script had exited
    assert stop.is_worker_process() is False


def test_a_bad_poll_period_is_refused() -> None:
    with pytest.raises(ValueError, match="poll_s"):
        stop.stop_with_parent(poll_s=0)
