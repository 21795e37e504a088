"""A sweep cell's MLflow run: one (model, seed, config) cell, one run, owned while it trains.

:func:`open_cell` is what ``dava-train`` calls first. It decides, for the cell's runs in the
experiment:

==========  ==================================================================================
``skip``    a FINISHED run exists (``tracking.skip_finished``)
``busy``    a RUNNING run whose owner is alive: another sweep trains it now, leave it alone
``resume``  a KILLED run, or a RUNNING one whose owner is dead, started by the same commit:
            continue it and take it over
``new``     none of the above: a RUNNING run with the provenance tags and the config as params.
            A dead run of another commit is not continued (its checkpoint would go on under
            code that did not start it, and the run would name the wrong commit): it is
            marked KILLED with ``dava.not_resumed`` saying why, and the cell starts anew
==========  ==================================================================================

Ownership: a run being trained carries ``dava.owner`` (``host:pid:start``) and
``dava.heartbeat`` (unix seconds), refreshed every :data:`HEARTBEAT_S` by :class:`Heartbeat`
while the job runs. The owner is alive while its heartbeat is younger than
:data:`STALE_AFTER_S`; on the same host also only while its pid exists (a job killed with
SIGKILL is resumed at once, not after the heartbeat goes stale). Runs written before ownership
existed have no owner and count as dead (resumed, as before).

Two sweeps started at the same moment: the decision and the run's creation or claim happen
under :func:`dava_core.experiments.tracking.store_lock` on a sqlite store, so on one machine
exactly one of them gets the cell. A tracking server offers no such lock; there a new run is
checked after its creation (of two live new runs of one cell, the older wins; the younger is
deleted and its job reports ``busy``), and a resumed run's claim is read back after
:data:`CLAIM_SETTLE_S` (the last writer of ``dava.owner`` wins). Both leave a window of about
that long in which two machines could still take one cell.
"""

from __future__ import annotations

import os
import socket
import threading
import time
import traceback
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any, Literal

from mlflow.entities import Run
from mlflow.tracking import MlflowClient

from dava_core.experiments.tracking import (
    _MAX_TAG_VALUE,
    TAG_CONFIG_HASH,
    TAG_DATASET_CHECKSUM,
    TAG_ERROR,
    TAG_GIT_COMMIT,
    TAG_MODEL,
    TAG_PRESET,
    TAG_SEED,
    TAG_SWEEP,
    TrackingError,
    config_hash,
    get_or_create_experiment,
    git_state,
    log_params,
    provenance_tags,
    store_lock,
)

TAG_OWNER = "dava.owner"
TAG_NOT_RESUMED = "dava.not_resumed"  # why a dead run of another commit was left, not continued
TAG_HEARTBEAT = "dava.heartbeat"
HEARTBEAT_S = 30.0  # how often a training job refreshes its run's heartbeat
STALE_AFTER_S = 120.0  # a heartbeat older than this: the owner is dead
CLAIM_SETTLE_S = 1.0  # server stores: wait this long before reading a resume claim back

_STARTED = time.time()


def owner_id() -> str:
    """This process as an owner: ``host:pid:start`` (start: when this module was imported)."""
    return f"{socket.gethostname()}:{os.getpid()}:{_STARTED:.0f}"


def parse_owner(owner: str) -> tuple[str, int] | None:
    """``(host, pid)`` of an owner id (``host:pid:start``); None when it is not one."""
    try:
        host, pid, _ = owner.strip().rsplit(":", 2)
        return host, int(pid)
    except ValueError:
        return None


def pid_alive(pid: int) -> bool:
    """Whether a process with this pid exists on this host."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # exists, owned by another user
        return True
    return True


def owner_alive(tags: Mapping[str, str], now: float | None = None) -> bool:
    """Whether the process that owns a RUNNING run (its tags) still trains it. This process
    never counts as a live owner of a run it is opening: its earlier attempt has ended."""
    owner, beat = tags.get(TAG_OWNER), tags.get(TAG_HEARTBEAT)
    if not owner or not beat:
        return False
    if owner == owner_id():
        return False
    parsed = parse_owner(owner)
    if parsed is None:
        return False
    try:
        age = (time.time() if now is None else now) - float(beat)
    except ValueError:
        return False
    if age > STALE_AFTER_S:
        return False
    host, pid = parsed
    return pid_alive(pid) if host == socket.gethostname() else True


def claim(client: MlflowClient, run_id: str) -> None:
    """Mark this process the run's owner, heartbeat now."""
    client.set_tag(run_id, TAG_OWNER, owner_id())
    client.set_tag(run_id, TAG_HEARTBEAT, f"{time.time():.3f}")


class Heartbeat:
    """Refresh the run's heartbeat every ``interval`` seconds from a daemon thread, between
    ``start()`` and ``stop()`` (or as a context manager). A failed refresh is retried at the
    next beat: a store that is briefly locked must not kill the training."""

    def __init__(self, client: MlflowClient, run_id: str, interval: float = HEARTBEAT_S) -> None:
        self.client, self.run_id, self.interval = client, run_id, float(interval)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._beat, name=f"heartbeat-{run_id[:8]}",
                                        daemon=True)

    def _beat(self) -> None:
        while not self._stop.wait(self.interval):
            try:
                self.client.set_tag(self.run_id, TAG_HEARTBEAT, f"{time.time():.3f}")
            except Exception:  # noqa: BLE001 - next beat retries
                pass

    def start(self) -> Heartbeat:
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=5)

    def __enter__(self) -> Heartbeat:
        return self.start()

    def __exit__(self, *exc: Any) -> None:
        self.stop()


def run_name(model: str, seed: int) -> str:
    """``<model>-s<seed>``."""
    return f"{model}-s{seed}"


def start_run(
    client: MlflowClient,
    experiment_id: str,
    *,
    model: str,
    seed: int,
    cfg_hash: str,
    preset: str | None = None,
    sweep: str | None = None,
    dataset_checksum: str | None = None,
    extra_tags: Mapping[str, str] | None = None,
) -> Run:
    """Create a RUNNING run named ``<model>-s<seed>`` carrying the provenance tags."""
    tags = {
        TAG_MODEL: model,
        TAG_SEED: str(seed),
        TAG_CONFIG_HASH: cfg_hash,
        TAG_PRESET: preset or "",
        TAG_SWEEP: sweep or "",
        TAG_DATASET_CHECKSUM: dataset_checksum or "",
        **provenance_tags("dava-train"),
        **(extra_tags or {}),
    }
    return client.create_run(experiment_id, run_name=run_name(model, seed), tags=tags)


def _cell_filter(model: str, seed: int, cfg_hash: str) -> str:
    return (f"tags.`{TAG_MODEL}` = '{model}' AND tags.`{TAG_SEED}` = '{seed}' "
            f"AND tags.`{TAG_CONFIG_HASH}` = '{cfg_hash}'")


def find_runs(
    client: MlflowClient, experiment_id: str, model: str, seed: int, cfg_hash: str,
    statuses: tuple[str, ...],
) -> list[Run]:
    """Runs of one (model, seed, config hash) cell with one of ``statuses``, newest first."""
    runs = client.search_runs(
        [experiment_id], filter_string=_cell_filter(model, seed, cfg_hash),
        order_by=["attributes.start_time DESC"], max_results=100,
    )
    return [r for r in runs if r.info.status in statuses]


def find_finished_run(
    client: MlflowClient, experiment_id: str, model: str, seed: int, cfg_hash: str
) -> Run | None:
    """The newest FINISHED run of the cell: a rerun sweep skips the cell when there is one."""
    runs = find_runs(client, experiment_id, model, seed, cfg_hash, ("FINISHED",))
    return runs[0] if runs else None


def find_resumable_run(
    client: MlflowClient, experiment_id: str, model: str, seed: int, cfg_hash: str
) -> Run | None:
    """The newest RUNNING or KILLED run of the cell (a job killed mid-training). FAILED runs
    are not resumed: an error is rerun from scratch and stays on record."""
    runs = find_runs(client, experiment_id, model, seed, cfg_hash, ("RUNNING", "KILLED"))
    return runs[0] if runs else None


def resume_run(client: MlflowClient, run_id: str) -> Run:
    """Mark a RUNNING/KILLED run RUNNING again so training continues into it."""
    run = client.get_run(run_id)
    if run.info.status not in ("RUNNING", "KILLED"):
        raise TrackingError(f"run {run_id} is {run.info.status}; only RUNNING or KILLED runs "
                            "are resumed")
    client.update_run(run_id, status="RUNNING")
    return client.get_run(run_id)


def finish_run(client: MlflowClient, run_id: str) -> None:
    """Mark the run FINISHED."""
    client.set_terminated(run_id, status="FINISHED")


def fail_run(client: MlflowClient, run_id: str, error: BaseException | str) -> None:
    """Mark the run FAILED with the error (type, message, traceback tail) as a tag."""
    if isinstance(error, BaseException):
        tb = "".join(traceback.format_exception(type(error), error, error.__traceback__))
        text = f"{type(error).__name__}: {error}\n\n{tb[-(_MAX_TAG_VALUE - 1000):]}"
    else:
        text = error
    client.set_tag(run_id, TAG_ERROR, text[:_MAX_TAG_VALUE])
    client.set_terminated(run_id, status="FAILED")


@dataclass(frozen=True)
class Cell:
    """What to do for one (model, seed, config) cell (see the module docstring); ``owner``:
    for ``busy``, who trains it."""

    action: Literal["skip", "busy", "resume", "new"]
    run_id: str
    experiment_id: str
    owner: str = ""


def _decide(client: MlflowClient, exp_id: str, model: str, seed: int, h: str,
            skip_finished: bool, resume: bool) -> tuple[str, Run | None]:
    if skip_finished and (done := find_finished_run(client, exp_id, model, seed, h)):
        return "skip", done
    for run in find_runs(client, exp_id, model, seed, h, ("RUNNING",)):
        if owner_alive(run.data.tags):
            return "busy", run
    if resume and (old := find_resumable_run(client, exp_id, model, seed, h)):
        started_by = old.data.tags.get(TAG_GIT_COMMIT, "")
        here = git_state()[0]
        if started_by == here:
            return "resume", old
        client.set_tag(old.info.run_id, TAG_NOT_RESUMED,
                       f"started by commit {started_by or 'unknown'}; a later sweep at commit "
                       f"{here} trained the cell anew (a run is continued only by the code "
                       "that started it)")
        client.set_terminated(old.info.run_id, status="KILLED")
    return "new", None


def _younger_duplicate(client: MlflowClient, exp_id: str, run: Run, model: str, seed: int,
                       h: str) -> Run | None:
    """The live RUNNING run of the cell that wins over ``run`` (older start, then smaller id),
    if there is one (server stores: two sweeps created a run each)."""
    key = (run.info.start_time, run.info.run_id)
    for other in find_runs(client, exp_id, model, seed, h, ("RUNNING",)):
        if other.info.run_id != run.info.run_id and owner_alive(other.data.tags) and \
                (other.info.start_time, other.info.run_id) < key:
            return other
    return None


def open_cell(
    client: MlflowClient,
    experiment: str,
    *,
    model: str,
    seed: int,
    cfg: Any,
    preset: str | None = None,
    sweep: str | None = None,
    dataset_checksum: str | None = None,
    skip_finished: bool = True,
    resume: bool = True,
    extra_tags: Mapping[str, str] | None = None,
) -> Cell:
    """Decide skip/busy/resume/new for the cell and, for resume and new, leave a RUNNING run
    owned by this process with its tags and params logged. ``extra_tags`` go on a new run only
    (e.g. where its checkpoints live, so a resumed job finds them). Start a :class:`Heartbeat`
    on the run next (``run_guard`` does)."""
    exp_id = get_or_create_experiment(client, experiment)
    h = config_hash(cfg)
    uri = client.tracking_uri
    with store_lock(str(uri), "cells"):
        action, run = _decide(client, exp_id, model, seed, h, skip_finished, resume)
        if action in ("skip", "busy"):
            assert run is not None
            return Cell(action, run.info.run_id, exp_id, run.data.tags.get(TAG_OWNER, ""))
        if action == "resume":
            assert run is not None
            resume_run(client, run.info.run_id)
            claim(client, run.info.run_id)
            new = None
        else:
            new = start_run(client, exp_id, model=model, seed=seed, cfg_hash=h, preset=preset,
                            sweep=sweep, dataset_checksum=dataset_checksum,
                            extra_tags={**(extra_tags or {}), TAG_OWNER: owner_id(),
                                        TAG_HEARTBEAT: f"{time.time():.3f}"})
    if new is not None:
        winner = _younger_duplicate(client, exp_id, new, model, seed, h)
        if winner is not None:  # a server store: another sweep created the cell's run first
            client.delete_run(new.info.run_id)
            return Cell("busy", winner.info.run_id, exp_id, winner.data.tags.get(TAG_OWNER, ""))
        log_params(client, new.info.run_id, cfg)
        return Cell("new", new.info.run_id, exp_id)
    assert run is not None
    if store_is_server(str(uri)):
        time.sleep(CLAIM_SETTLE_S)
        owner = client.get_run(run.info.run_id).data.tags.get(TAG_OWNER, "")
        if owner != owner_id():
            return Cell("busy", run.info.run_id, exp_id, owner)
    return Cell("resume", run.info.run_id, exp_id)


def store_is_server(uri: str) -> bool:
    return uri.startswith(("http://", "https://"))


@contextmanager
def run_guard(client: MlflowClient, run_id: str, heartbeat_s: float | None = HEARTBEAT_S
              ) -> Iterator[str]:
    """Keep the run's heartbeat while the body runs (``heartbeat_s`` None: no heartbeat), and
    terminate the run on leaving: FINISHED on success, KILLED on Ctrl-C / SIGTERM exit, FAILED
    (error tagged) on an exception, which is re-raised."""
    beat = Heartbeat(client, run_id, heartbeat_s).start() if heartbeat_s else None
    try:
        try:
            yield run_id
        finally:  # no heartbeat after the run's end
            if beat is not None:
                beat.stop()
    except (KeyboardInterrupt, SystemExit):
        client.set_terminated(run_id, status="KILLED")
        raise
    except BaseException as exc:
        fail_run(client, run_id, exc)
        raise
    else:
        finish_run(client, run_id)
