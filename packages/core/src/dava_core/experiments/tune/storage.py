"""Optuna storage: the default sqlite file, and the exact trial budget across processes."""

from __future__ import annotations

import contextlib
import threading
import warnings
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import optuna
from optuna.storages import RDBStorage
from optuna.trial import FrozenTrial, TrialState

from dava_core.experiments import tracking as tr

try:
    import fcntl
except ImportError:  # pragma: no cover - Windows: no cross-process lock
    fcntl = None  # type: ignore[assignment]

from .spec import STORAGE_DIR, BudgetReached, TuneError


def default_storage(study: str, root: Path | None = None) -> str:
    """``sqlite:///<repo>/optuna/<study>.db``."""
    return f"sqlite:///{(root or tr.repo_root()) / STORAGE_DIR / f'{study}.db'}"


def safe_url(url: str) -> str:
    """The storage URL without a password (for tags, reports and messages)."""
    try:
        from sqlalchemy.engine import make_url

        return make_url(url).render_as_string(hide_password=True)
    except Exception:
        return url.split("@")[-1] if "@" in url else url


class _Lock:
    """A cross-process file lock beside a sqlite database (a thread lock otherwise)."""

    def __init__(self, db: Path | None) -> None:
        self._path = db.with_name(db.name + ".lock") if db is not None else None
        self._thread = threading.RLock()

    @contextlib.contextmanager
    def __call__(self) -> Iterator[None]:
        with self._thread:
            if self._path is None or fcntl is None:
                yield
                return
            with open(self._path, "a") as fh:
                fcntl.flock(fh, fcntl.LOCK_EX)
                try:
                    yield
                finally:
                    fcntl.flock(fh, fcntl.LOCK_UN)


class BudgetStorage(RDBStorage):
    """An RDBStorage that refuses (:class:`BudgetReached`) to create a new trial once the
    study's finished trials (COMPLETE + PRUNED) plus the live running ones reach the budget.
    Live = RUNNING and not heartbeat-stale. Count and creation happen under :attr:`lock`.

    (Optuna's ``_CachedStorage`` creates trials through ``_create_new_trial``; both entry
    points are guarded.)"""

    def __init__(self, url: str, *, lock: _Lock, **kwargs: Any) -> None:
        self.lock = lock
        self.budget: dict[int, int] = {}  # study_id -> total
        super().__init__(url, **kwargs)

    def counts(self, study_id: int) -> dict[str, int]:
        trials = self.get_all_trials(study_id, deepcopy=False)
        stale = set(self._get_stale_trial_ids(study_id)) if self.heartbeat_interval else set()
        out = {s.name: 0 for s in TrialState}
        for t in trials:
            out[t.state.name] += 1
        out["LIVE"] = sum(1 for t in trials if t.state == TrialState.RUNNING and
                          t._trial_id not in stale)
        out["FINISHED"] = out["COMPLETE"] + out["PRUNED"]
        return out

    def _check_budget(self, study_id: int) -> None:
        total = self.budget.get(study_id)
        if total is None:
            return
        c = self.counts(study_id)
        if c["FINISHED"] + c["LIVE"] >= total:
            raise BudgetReached(f"{c['FINISHED']} finished + {c['LIVE']} running = "
                                f"{c['FINISHED'] + c['LIVE']} of {total} trials")

    def _create_new_trial(self, study_id: int, template_trial: FrozenTrial | None = None
                          ) -> FrozenTrial:
        if template_trial is not None:  # enqueue_trial / copies: not a new budgeted trial
            return super()._create_new_trial(study_id, template_trial)
        with self.lock():
            self._check_budget(study_id)
            return super()._create_new_trial(study_id, template_trial)


def open_storage(url: str, heartbeat_s: int | None = 60) -> BudgetStorage:
    """Open (creating tables as needed) the Optuna storage at ``url``; a sqlite file gets a
    generous lock timeout and its folder. Raises :class:`TuneError` with the fix."""
    db = tr.sqlite_path(url)
    engine_kwargs: dict[str, Any] = {}
    if db is not None:
        try:
            db.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise TuneError(f"storage {url}: cannot create {db.parent} ({exc})") from None
        engine_kwargs = {"connect_args": {"timeout": 120}}
    elif url.startswith("sqlite"):
        raise TuneError(f"storage {url!r}: a sqlite URL is sqlite:///<absolute or relative "
                        "path to the .db file>")
    lock = _Lock(db)
    try:
        with lock(), warnings.catch_warnings():
            warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
            return BudgetStorage(url, lock=lock, engine_kwargs=engine_kwargs,
                                 heartbeat_interval=heartbeat_s)
    except Exception as exc:  # sqlalchemy: ArgumentError, OperationalError, ImportError, ...
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise TuneError(f"cannot open the Optuna storage {safe_url(url)} ({type(exc).__name__}: "
                        f"{first}); give a database URL such as sqlite:///optuna/optuna.db or "
                        "postgresql://user@host/db (storage: in the tune file or --storage)"
                        ) from None
