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
PARENT = textwrap.dedent("""
    import multiprocessing as mp, sys, time
    from pathlib import Path

    def worker(out):
        from dava_core.experiments import stop
        Path(out).write_text("worker? %s" % stop.is_worker_process())
        stop.exit_on_sigterm()
        stop.stop_with_parent(poll_s=0.1)
        try:
            time.sleep(60)
        except SystemExit as exc:
            Path(out).write_text("stopped %s" % exc.code)
            raise

    if __name__ == "__main__":
        p = mp.get_context("spawn").Process(target=worker, args=(sys.argv[1],))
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


def test_a_worker_stops_with_sigterm_once_its_parent_is_killed(tmp_path: Path) -> None:
    out = tmp_path / "worker.txt"
    script = tmp_path / "parent.py"
    script.write_text(PARENT)
    parent = subprocess.Popen([sys.executable, str(script), str(out)], stdout=subprocess.PIPE,
                              text=True)
    try:
        worker_pid = int(parent.stdout.readline())
        assert _wait_for(out, "worker?") == "worker? True"
        os.kill(parent.pid, signal.SIGKILL)  # the parent can do nothing about it
        parent.wait(10)
        assert _wait_for(out, "stopped") == f"stopped {stop.EXIT_SIGTERM}"
    finally:
        if parent.poll() is None:
            parent.kill()
    # the worker is gone, not just signalled
    t0 = time.monotonic()
    while time.monotonic() - t0 < 10:
        try:
            os.kill(worker_pid, 0)
        except ProcessLookupError:
            break
        time.sleep(0.05)
    else:
        os.kill(worker_pid, signal.SIGKILL)
        pytest.fail("the worker outlived its parent by 10 s")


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


def test_sigterm_raises_system_exit_in_the_main_thread(tmp_path: Path) -> None:
    code = textwrap.dedent("""
        import os, signal, time
        from dava_core.experiments import stop
        assert stop.exit_on_sigterm()
        try:
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(5)
        except SystemExit as exc:
            print("exit", exc.code)
    """)
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=30)
    assert done.stdout.strip() == f"exit {stop.EXIT_SIGTERM}", done.stderr


def test_a_bad_poll_period_is_refused() -> None:
    with pytest.raises(ValueError, match="poll_s"):
        stop.stop_with_parent(poll_s=0)
