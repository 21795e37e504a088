"""MLflow tracking: where runs live, how a (model, seed) cell maps to one run, and the names
every producer and the report agree on.

Everything goes through :class:`mlflow.tracking.MlflowClient` with explicit run ids: fluent
``mlflow.start_run`` keeps a process-global active run that leaks into the next job of a
multirun when a job fails (DESIGN, "Measured on these machines").

Default store: ``sqlite:///<repo>/mlruns/mlflow.db`` with artifacts in ``<repo>/mlruns/artifacts``.
``tracking.uri`` in the config, else ``MLFLOW_TRACKING_URI``, overrides it; ``DAVA_HOME`` moves
the repository root. Parallel jobs share the sqlite file; calls retry while it is locked.
"""

from __future__ import annotations

import functools
import hashlib
import json
import os
import random
import subprocess
import sys
import time
import urllib.error
import urllib.parse
import urllib.request
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Literal, TypeVar

try:
    import fcntl
except ImportError:  # pragma: no cover - Windows: no cross-process lock around table creation
    fcntl = None  # type: ignore[assignment]

from mlflow.entities import Metric, Param, RunTag
from mlflow.exceptions import MlflowException
from mlflow.tracking import MlflowClient

# --- names shared with the rollout evaluator and the report -------------------------------

MOTIONS: tuple[str, ...] = ("picking", "dragging", "consecutive")
SUCCESS_KINDS: tuple[str, ...] = ("count", "trials", "rate")
VAL_LOSS_JOINT = "val/loss_joint"
TRAIN_LOSS = "train/loss"  # the weighted training loss, per epoch
EXPERT = "expert"
MEAN_PLAN = "mean_plan"  # the blind reference cell (dava_core.evaluation.mean_plan)
# Reference cells: evaluated on the same trials as the models, never trained. The expert plans
# from the simulator state; the mean plan replays each motion's mean training command sequence
# open loop: a model counts as seeing only where it beats it.
REFERENCES: tuple[str, ...] = (EXPERT, MEAN_PLAN)
REFERENCE_LABELS: dict[str, str] = {EXPERT: "Expert", MEAN_PLAN: "Blind (mean plan)"}


def success_metric(motion: str, kind: Literal["count", "trials", "rate"]) -> str:
    """Metric name for one motion's success count, trial count or rate."""
    if motion not in MOTIONS or kind not in SUCCESS_KINDS:
        raise ValueError(f"no success metric for ({motion!r}, {kind!r}); "
                         f"motions {list(MOTIONS)}, kinds {list(SUCCESS_KINDS)}")
    return f"success/{motion}/{kind}"


def success_metrics(counts: Mapping[str, tuple[int, int]]) -> dict[str, float]:
    """``{motion: (successes, trials)}`` -> the count/trials/rate metrics for each motion."""
    out: dict[str, float] = {}
    for motion, (k, n) in counts.items():
        out[success_metric(motion, "count")] = float(k)
        out[success_metric(motion, "trials")] = float(n)
        out[success_metric(motion, "rate")] = float(k) / n if n else float("nan")
    return out


TAG_MODEL = "dava.model"
TAG_SEED = "dava.seed"
TAG_CONFIG_HASH = "dava.config_hash"
TAG_PRESET = "dava.preset"
TAG_SWEEP = "dava.sweep"
TAG_DATASET_CHECKSUM = "dava.dataset_checksum"
TAG_GIT_COMMIT = "mlflow.source.git.commit"  # the UI's own commit column (Version)
TAG_SOURCE_NAME = "mlflow.source.name"  # the UI's Source column: the entry point
TAG_SOURCE_TYPE = "mlflow.source.type"
TAG_GIT_DIRTY = "dava.git_dirty"
TAG_SOURCE_COMMIT = "dava.source_commit"  # an evaluation's checkpoints' training commit(s)
TAG_SOURCE_RUN = "dava.source_run"  # the run(s) whose checkpoint an evaluation ran
TAG_ERROR = "dava.error"
TAG_LAYOUT_SET = "dava.layout_set"  # test | selection (dava_core.evaluation.layout_sets)
TAG_ENSEMBLE_SEEDS = "dava.ensemble_seeds"  # an ensemble evaluation's member seeds ("0,1,2")
TAG_LEVER = "dava.lever"  # the lever a run measures (tracking.lever)
TAG_RUN_NAME = "mlflow.runName"

# Config keys (top-level, or dotted paths) that do not change a result: excluded from the
# cell's config hash.
NON_IDENTITY_KEYS: tuple[str, ...] = ("paths", "tracking", "hydra", "torch_threads", "sweep_name",
                                      "trainer.progress_bar", "data.num_workers")

_MAX_PARAMS_PER_BATCH = 100  # mlflow.utils.validation.MAX_PARAMS_TAGS_PER_BATCH
_MAX_METRICS_PER_BATCH = 1000  # MAX_METRICS_PER_BATCH
_MAX_PARAM_VALUE = 6000  # MAX_PARAM_VAL_LENGTH
_MAX_TAG_VALUE = 8000  # MAX_TAG_VAL_LENGTH
_MAX_KEY = 250  # MAX_ENTITY_KEY_LENGTH


class TrackingError(RuntimeError):
    """The tracking store cannot be used; the message names the URI and the fix."""


# --- where the store is ---------------------------------------------------------------------


def repo_root(honour_env: bool = True) -> Path:
    """Where data, outputs, mlruns and reports live: ``$DAVA_HOME`` (unless ``honour_env`` is
    false: then the code's checkout), else the nearest folder above this file or the working
    directory holding ``packages/core`` and a ``pyproject.toml``, else the working directory."""
    env = os.environ.get("DAVA_HOME") if honour_env else None
    if env:
        return Path(env).expanduser().resolve()
    for start in (Path(__file__).resolve().parent, Path.cwd().resolve()):
        for d in (start, *start.parents):
            if (d / "packages" / "core").is_dir() and (d / "pyproject.toml").is_file():
                return d
    return Path.cwd().resolve()


def _under_repo(path: str | Path) -> tuple[str, bool]:
    """``path`` relative to :func:`repo_root` and True when under it, else its name and False."""
    p, root = Path(path).expanduser().resolve(), repo_root().resolve()
    return (str(p.relative_to(root)), True) if p.is_relative_to(root) else (p.name, False)


def workspace_label(path: str | Path) -> str:
    """A file as a committed report names it: relative to :func:`repo_root` when under it, else
    by its name alone (a report must not name the machine or the user that wrote it)."""
    return _under_repo(path)[0]


def store_label(uri: str) -> str:
    """A store's URI (MLflow's or Optuna's) as a committed report names it: a sqlite file by
    :func:`workspace_label`, anything else as it is (pass a server URL through a password
    filter first)."""
    prefix = "sqlite:///"
    if uri.startswith(prefix):
        label, under = _under_repo(uri[len(prefix):])
        return f"`sqlite:///{label}`" + (" (under the repo)" if under else "")
    return f"`{uri}`"


def default_tracking_uri(root: Path | None = None) -> str:
    """``sqlite:///<root>/mlruns/mlflow.db``."""
    return f"sqlite:///{(root or repo_root()) / 'mlruns' / 'mlflow.db'}"


def resolve_tracking_uri(configured: str | None = None) -> str:
    """The config value if set, else ``$MLFLOW_TRACKING_URI``, else the repo's sqlite file."""
    return configured or os.environ.get("MLFLOW_TRACKING_URI") or default_tracking_uri()


def sqlite_path(uri: str) -> Path | None:
    """The database file of a ``sqlite:///`` URI, None for other stores."""
    if not uri.startswith("sqlite:///"):
        return None
    return Path(urllib.parse.unquote(uri[len("sqlite:///"):]).split("?")[0])


def artifact_root(uri: str) -> str | None:
    """Where new experiments keep artifacts: ``artifacts/`` beside a sqlite file, else None
    (a server decides)."""
    db = sqlite_path(uri)
    return (db.parent / "artifacts").as_uri() if db is not None else None


def check_tracking_uri(uri: str, timeout_s: float = 3.0) -> None:
    """Fail fast, before any work, when the store at ``uri`` cannot be used."""
    scheme = urllib.parse.urlparse(uri).scheme
    fix = ("start the server (e.g. `mlflow server --host 127.0.0.1 --port 5000 "
           "--backend-store-uri sqlite:///mlruns/mlflow.db`), or unset MLFLOW_TRACKING_URI / "
           f"tracking.uri to use the local store {default_tracking_uri()}")
    if scheme in ("http", "https"):
        try:
            with urllib.request.urlopen(uri.rstrip("/") + "/health", timeout=timeout_s):
                return
        except urllib.error.HTTPError as exc:
            if exc.code < 500:  # something answered: an older server without /health, a proxy
                return
            reason = f"HTTP {exc.code}"
        except (urllib.error.URLError, TimeoutError, OSError) as exc:
            reason = str(getattr(exc, "reason", exc)) or type(exc).__name__
        raise TrackingError(f"MLflow tracking server {uri} is unreachable ({reason}); {fix}")
    if scheme in ("", "file"):
        raise TrackingError(f"tracking URI {uri!r} is a plain file store, which MLflow 3 refuses; "
                            f"use a sqlite URI such as {default_tracking_uri()}")
    db = sqlite_path(uri)
    if db is not None:
        try:
            db.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise TrackingError(f"cannot create {db.parent} for tracking URI {uri} ({exc}); "
                                "set tracking.uri or DAVA_HOME to a writable place") from exc
        if not os.access(db.parent, os.W_OK):
            raise TrackingError(f"{db.parent} (tracking URI {uri}) is not writable; "
                                "set tracking.uri or DAVA_HOME to a writable place")


# --- sqlite locking ---------------------------------------------------------------------------

T = TypeVar("T")
LOCK_ERRORS: tuple[str, ...] = ("database is locked", "database table is locked")


def with_retry(
    fn: Callable[..., T], *args: Any, attempts: int = 12,
    errors: tuple[str, ...] = LOCK_ERRORS, **kwargs: Any,
) -> T:
    """Call ``fn``; while it fails with a message containing one of ``errors`` (sqlite's lock
    errors by default), back off with jitter and try again. A locked write was rolled back, so
    retrying loses and duplicates nothing."""
    delay = 0.05
    for attempt in range(attempts):
        try:
            return fn(*args, **kwargs)
        except Exception as exc:
            text = str(exc).lower()
            if attempt == attempts - 1 or not any(e in text for e in errors):
                raise
            time.sleep(delay * (1 + random.random()))
            delay = min(delay * 2, 2.0)
    raise AssertionError("unreachable")


class RetryingClient(MlflowClient):
    """An MlflowClient whose public calls retry on sqlite lock errors (see :func:`with_retry`)."""

    def __getattribute__(self, name: str) -> Any:
        attr = super().__getattribute__(name)
        if name.startswith("_") or not callable(attr):
            return attr
        return functools.partial(with_retry, attr)


def download_artifact(client: MlflowClient, run_id: str, path: str, dst: str) -> str:
    """``client.download_artifacts`` without MLflow's progress bar: a bar for a file of a few
    MB is a line of noise in a CLI's output (``--quiet`` or not) and in a job's log."""
    key = "MLFLOW_ENABLE_ARTIFACTS_PROGRESS_BAR"
    before = os.environ.get(key)
    os.environ[key] = "false"
    try:
        return client.download_artifacts(run_id, path, dst)
    finally:
        if before is None:
            os.environ.pop(key, None)
        else:
            os.environ[key] = before


class RunCache:
    """A tracking client whose ``get_run`` reads each run once, for commands that read FINISHED
    runs' tags and params several times (dava-ensembles' and dava-eval's checks before the
    first trial, then the evaluation). Everything else goes to the wrapped client."""

    def __init__(self, client: MlflowClient) -> None:
        self._client = client
        self._runs: dict[str, Any] = {}

    def get_run(self, run_id: str):
        if run_id not in self._runs:
            self._runs[run_id] = self._client.get_run(run_id)
        return self._runs[run_id]

    def __getattr__(self, name: str):
        return getattr(self._client, name)


def connect(uri: str | None = None, check: bool = True, timeout_s: float = 3.0) -> MlflowClient:
    """A client on the resolved store, checked (:func:`check_tracking_uri`) and initialised
    (a fresh sqlite file gets its tables here, under retry)."""
    uri = resolve_tracking_uri(uri)
    if check:
        check_tracking_uri(uri, timeout_s)
    with store_lock(uri, "init"):  # creating the store creates or migrates a sqlite file's tables
        client = RetryingClient(tracking_uri=uri)
        client.search_experiments(max_results=1)
    return client


@contextmanager
def store_lock(uri: str, purpose: str) -> Iterator[None]:
    """An exclusive lock shared by the processes of one machine on a sqlite store
    (``<db>.<purpose>.lock``, fcntl); a no-op for a server URL, which serialises itself.
    ``init``: MLflow's table creation (concurrent migrations of one fresh sqlite file corrupt
    it, "duplicate column name"; busy timeouts do not prevent that); ``cells``: deciding and
    claiming a sweep cell (:mod:`dava_core.experiments.cells`)."""
    db = sqlite_path(uri)
    if db is None or fcntl is None:
        yield
        return
    db.parent.mkdir(parents=True, exist_ok=True)
    with open(db.with_name(f"{db.name}.{purpose}.lock"), "a") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def get_or_create_experiment(client: MlflowClient, name: str) -> str:
    """The id of experiment ``name``, created (artifacts beside a sqlite store) or restored
    from deletion as needed; safe when several processes race to create it."""
    exp = client.get_experiment_by_name(name)
    if exp is None:
        try:
            location = artifact_root(client.tracking_uri)
            if location is not None:
                location = f"{location}/{_slug(name)}"
            return client.create_experiment(name, artifact_location=location)
        except MlflowException:
            exp = client.get_experiment_by_name(name)  # another process won the race
            if exp is None:
                raise
    if exp.lifecycle_stage == "deleted":
        client.restore_experiment(exp.experiment_id)
    return exp.experiment_id


def _slug(name: str) -> str:
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in name)


# --- provenance ---------------------------------------------------------------------------------


def git_state(root: Path | None = None) -> tuple[str, bool]:
    """``(commit, dirty)`` of the checkout holding this code (or ``root``); ``("unknown",
    True)`` outside git. Untracked files do not count as dirty."""
    cwd = root or Path(__file__).resolve().parent
    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=cwd, capture_output=True,
                                text=True, check=True, timeout=10).stdout.strip()
        status = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"],
                                cwd=cwd, capture_output=True, text=True, check=True,
                                timeout=30).stdout
    except (OSError, subprocess.SubprocessError):
        return "unknown", True
    return commit, bool(status.strip())


def provenance_tags(source: str, root: Path | None = None) -> dict[str, str]:
    """The tags that say where a run's code came from, in MLflow's own keys (the UI's Source
    and Version columns: ``source``, the entry point, e.g. ``dava-train``; the commit) and the
    project's (whether the tree was dirty)."""
    commit, dirty = git_state(root)
    return {TAG_GIT_COMMIT: commit, TAG_GIT_DIRTY: str(dirty).lower(),
            TAG_SOURCE_NAME: source, TAG_SOURCE_TYPE: "LOCAL"}


def flatten(cfg: Any, prefix: str = "") -> dict[str, Any]:
    """Nested mappings (a resolved DictConfig, a dict) -> ``{"a.b.c": leaf}``; lists stay
    leaves."""
    try:
        from omegaconf import DictConfig, ListConfig, OmegaConf

        if isinstance(cfg, DictConfig | ListConfig):
            cfg = OmegaConf.to_container(cfg, resolve=True)
    except ImportError:  # pragma: no cover - omegaconf comes with hydra-core
        pass
    out: dict[str, Any] = {}
    if isinstance(cfg, Mapping):
        for key, value in cfg.items():
            name = f"{prefix}.{key}" if prefix else str(key)
            if isinstance(value, Mapping) and value:
                out.update(flatten(value, name))
            else:
                out[name] = value
    else:
        out[prefix] = cfg
    return out


def _text(value: Any) -> str:
    if isinstance(value, str):
        return value
    return json.dumps(value, sort_keys=True, default=str)


def config_hash(cfg: Any, exclude: tuple[str, ...] = NON_IDENTITY_KEYS) -> str:
    """A short stable hash of the config's result-relevant part (``exclude`` keys and the
    keys below them dropped), identifying a sweep cell together with model and seed."""
    flat = {k: _text(v) for k, v in flatten(cfg).items()
            if not any(k == e or k.startswith(e + ".") for e in exclude)}
    return hashlib.sha256(json.dumps(flat, sort_keys=True).encode()).hexdigest()[:16]


# --- logging ------------------------------------------------------------------------------


def log_params(client: MlflowClient, run_id: str, cfg: Any) -> int:
    """Log the flattened config as params in batches of 100; values longer than MLflow's limit
    are cut with a marker, over-long keys shortened with a hash. Returns the number logged."""
    params: list[Param] = []
    for key, value in flatten(cfg).items():
        text = _text(value)
        if len(text) > _MAX_PARAM_VALUE:
            text = text[: _MAX_PARAM_VALUE - 20] + "...[truncated]"
        if len(key) > _MAX_KEY:
            key = key[: _MAX_KEY - 17] + "~" + hashlib.sha256(key.encode()).hexdigest()[:16]
        params.append(Param(key, text))
    for i in range(0, len(params), _MAX_PARAMS_PER_BATCH):
        client.log_batch(run_id, params=params[i : i + _MAX_PARAMS_PER_BATCH])
    return len(params)


def log_metrics(
    client: MlflowClient, run_id: str, metrics: Mapping[str, float], step: int = 0
) -> None:
    """Log ``metrics`` at ``step`` in as few batches as MLflow allows."""
    now = int(time.time() * 1000)
    items = [Metric(k, float(v), now, step) for k, v in metrics.items()]
    for i in range(0, len(items), _MAX_METRICS_PER_BATCH):
        client.log_batch(run_id, metrics=items[i : i + _MAX_METRICS_PER_BATCH])


def set_tags(client: MlflowClient, run_id: str, tags: Mapping[str, str]) -> None:
    """Set several tags in one call (values cut to MLflow's length limit)."""
    client.log_batch(run_id, tags=[RunTag(k, str(v)[:_MAX_TAG_VALUE]) for k, v in tags.items()])



DATASET_DIGEST_LEN = 32  # MLflow's dataset digest column holds 36 characters
DATASET_RACE_ERRORS: tuple[str, ...] = ("unique constraint failed: datasets",
                                        "duplicate entry", "duplicate key value") + LOCK_ERRORS


def log_dataset(client: MlflowClient, run_id: str, path: str | Path, checksum: str,
                context: str = "train") -> None:
    """Record the HDF5 dataset the run trains on as an MLflow dataset input, so the UI's
    Dataset column names it: name = the file's stem, digest = the start of its array checksum
    (:func:`dava_sim.dataset.array_checksum`, the same data always has the same digest), source
    = its path, profile = episodes per split and the collection config."""
    from dava_sim.dataset import read_attrs
    from mlflow.entities import Dataset, DatasetInput, InputTag

    path = Path(path)
    attrs = read_attrs(path)
    profile = {"config": attrs.get("config"), "image": [attrs.get("image_height"),
                                                        attrs.get("image_width")],
               "mujoco_version": attrs.get("mujoco_version")}
    dataset = Dataset(name=path.stem, digest=checksum[:DATASET_DIGEST_LEN], source_type="local",
                      source=json.dumps({"uri": str(path.resolve())}),
                      profile=json.dumps(profile, default=str))
    # The store links an existing (experiment, name, digest) row or inserts a new one, but it
    # checks and inserts without a lock: two jobs starting at once against one tracking server
    # can both insert, and the loser's whole call is rolled back with sqlite's UNIQUE error. On
    # the retry the winner's row exists and is linked, so retrying loses and duplicates nothing.
    with_retry(client.log_inputs, run_id, datasets=[DatasetInput(
        dataset, tags=[InputTag("mlflow.data.context", context)])],
        attempts=5, errors=DATASET_RACE_ERRORS)


try:  # Hydra is a dependency of dava_core, but keep tracking importable without it.
    from hydra.experimental.callback import Callback as _HydraCallback
except ImportError:  # pragma: no cover
    _HydraCallback = object  # type: ignore[assignment,misc]


class InitTrackingCallback(_HydraCallback):  # type: ignore[misc,valid-type]
    """Hydra callback: check the store and create the experiment once in the launching process,
    before parallel jobs race to create the sqlite tables and the experiment."""

    def _init(self, config: Any) -> None:
        try:
            client = connect(config.tracking.uri,
                             timeout_s=float(config.tracking.check_timeout_s))
            get_or_create_experiment(client, str(config.tracking.experiment))
        except TrackingError as exc:
            # Hydra turns a callback's exception into a warning and goes on to the job, which
            # then dies in a traceback: stop here, with the one line every bad input gets.
            print(f"dava-train: error: {exc}", file=sys.stderr)
            raise SystemExit(2) from None

    def on_run_start(self, config: Any, **kwargs: Any) -> None:
        self._init(config)

    def on_multirun_start(self, config: Any, **kwargs: Any) -> None:
        self._init(config)


def client_logger(client: Any, run_id: str) -> Any:
    """A Lightning logger writing per-epoch metrics (step = epoch) into ``run_id`` through the
    retrying client.

    Not Lightning's MLFlowLogger: its ``finalize`` marks the run FINISHED when ``fit`` ends,
    before the rollout evaluation (a job killed during evaluation would then be skipped on re-run
    as done), and its client does not retry on sqlite locks.
    """
    from lightning.pytorch.loggers import Logger
    from lightning.pytorch.utilities import rank_zero_only

    class ClientLogger(Logger):
        @property
        def name(self) -> str:
            return "mlflow"

        @property
        def version(self) -> str:
            return run_id

        @rank_zero_only
        def log_hyperparams(self, params: Any, *args: Any, **kwargs: Any) -> None:
            pass  # the flattened resolved config is logged when the run is opened

        @rank_zero_only
        def log_metrics(self, metrics: dict[str, float], step: int | None = None) -> None:
            epoch = metrics.get("epoch")
            values = {k: float(v) for k, v in metrics.items() if k != "epoch"}
            if values:
                log_metrics(client, run_id, values,
                            step=int(epoch) if epoch is not None else int(step or 0))

    return ClientLogger()
