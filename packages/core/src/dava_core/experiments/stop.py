"""How a ``dava-train`` job stops when its launcher goes away.

A Hydra multirun runs its jobs in joblib (loky) worker processes. Killing the ``dava-train``
parent (``kill PID``, a closed terminal, a batch system's time limit on the parent) does not reach
those workers: they go on training, hold the cores and the run's heartbeat, and a new sweep sees
the cell as busy. :func:`stop_with_parent` makes a worker notice that its parent died and
stop itself with SIGTERM, which Lightning turns into a clean exit at the next batch, so
``run_guard`` marks the run KILLED; the worker then leaves (:func:`exit_if_orphaned`: a loky
worker catches a job's ``SystemExit`` and would wait for the next job from a parent that is
gone). Outside a fit SIGTERM ends the process at once. A worker that has not ended ``grace_s``
after the signal is ended by the watcher; its run is then left RUNNING with a heartbeat that
goes stale. Either way the next ``dava-train`` resumes the run from its last checkpoint.
"""

from __future__ import annotations

import multiprocessing
import os
import signal
import sys
import threading
from collections.abc import Iterator
from contextlib import contextmanager

EXIT_SIGTERM = 128 + signal.SIGTERM  # the shell's status for a process ended by SIGTERM


_watcher: threading.Thread | None = None  # one per process: loky reuses a worker for jobs
_orphaned = threading.Event()  # set once the watcher saw the parent die


def is_worker_process() -> bool:
    """True in a process that a Python parent started as a worker (loky, multiprocessing);
    False in the process a user or a script launched, whose parent (a shell, ``nohup``) may
    rightly exit first."""
    return multiprocessing.parent_process() is not None


def orphaned() -> bool:
    """True once :func:`stop_with_parent`'s watcher has seen this process's parent die."""
    return _orphaned.is_set()


def _leave() -> None:
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):
            pass
    os._exit(EXIT_SIGTERM)  # not SystemExit: the worker's job loop would catch that


@contextmanager
def exit_if_orphaned() -> Iterator[None]:
    """Around a job: when it ends, however it ends, after the parent died, the whole process
    exits (its run already marked by ``run_guard``); else the job's result or error goes on."""
    try:
        yield
    finally:
        if orphaned():
            _leave()


def _starting_parent() -> int:
    """The pid of the process that started this one: multiprocessing's record of it where
    there is one (not ``os.getppid()`` now, which is already init's if the parent has died)."""
    started_by = multiprocessing.parent_process()
    pid = getattr(started_by, "pid", None)
    return pid if isinstance(pid, int) and pid > 0 else os.getppid()


def stop_with_parent(poll_s: float = 2.0, grace_s: float = 30.0) -> threading.Thread:
    """Start a daemon thread that sends this process SIGTERM once its parent has died (once per
    process; a second call returns the running thread).

    A process whose parent dies is re-parented (to init or a subreaper), so ``os.getppid()``
    changes; that is checked every ``poll_s`` seconds against the pid of the process that
    started this one (``multiprocessing.parent_process()``, the loky or multiprocessing parent),
    so a parent that died before the watcher started is seen at the first poll. Should the
    job not have ended ``grace_s`` seconds after the signal (stuck in native code), the
    process exits anyway.
    Call it only in a worker (:func:`is_worker_process`). Returns the thread."""
    global _watcher
    if poll_s <= 0:
        raise ValueError(f"poll_s must be > 0 seconds, got {poll_s}")
    if _watcher is not None and _watcher.is_alive():
        return _watcher
    parent = _starting_parent()

    def watch() -> None:
        stop = threading.Event()
        while not stop.wait(poll_s):
            if os.getppid() != parent:
                _orphaned.set()
                os.kill(os.getpid(), signal.SIGTERM)
                if not stop.wait(grace_s):
                    _leave()
                return

    _watcher = threading.Thread(target=watch, name="dava-stop-with-parent", daemon=True)
    _watcher.start()
    return _watcher
