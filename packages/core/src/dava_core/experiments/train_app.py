"""``dava-train``: one (model, seed) cell of an experiment, fit then rollout evaluation, all in
ONE MLflow run. Thin: compose (Hydra), check, and call library code (``fit_model``,
``run_protocol``, ``dava_core.experiments.tracking``).

::

    dava-train                                          # quick preset, Active+Layered, seed 0
    dava-train experiment=smoke model=vanilla_fcn seed=1
    dava-train model=expert                             # the expert column: evaluation only
    dava-train model=mean_plan                          # the blind reference: evaluation only
    dava-train eval.layout_set=selection                # evaluate on the selection layouts
    dava-train --multirun --config-dir sweeps --config-name table1 seed=0     # Table I

Steps: the config is validated (a bad one exits with status 2 and one ``dava-train: error:``
line before anything runs) -> :func:`dava_core.experiments.cells.open_cell` decides: a cell
with a FINISHED run is skipped, a RUNNING one with a live owner is left alone, a KILLED one (or
a RUNNING one whose owner died) is resumed, else a new run is created (tags: commit, dataset
checksum, preset, sweep, and ``dava.train_dir``, where its checkpoints live) -> inside
:func:`dava_core.experiments.cells.run_guard` (FINISHED / FAILED with the error / KILLED):
fit (per-epoch ``train/*`` and ``val/*`` losses logged into the same run, step = epoch), the
evaluation protocol on the last checkpoint (``success/<motion>/{count,trials,rate}``), and the
artifacts: ``config/resolved_config.yaml``, ``checkpoints/last.ckpt``, ``eval/trials.csv``,
``eval/metrics.json``, ``eval/videos/*.mp4``.

Resume: the same command again after a kill continues from ``<train_dir>/checkpoints/
last.ckpt`` into the same run. Outputs go to ``${hydra:runtime.output_dir}``; nothing depends
on the working directory.

Stop: SIGTERM during the fit (Lightning's handler) or Ctrl-C ends the run KILLED. In a
multirun, each joblib worker watches its parent and stops itself once the parent has died
(``dava_core.experiments.stop``), so killing a sweep's ``dava-train`` leaves no workers
training.
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path
from typing import Any

import hydra
from hydra.core.hydra_config import HydraConfig
from hydra.types import RunMode
from omegaconf import DictConfig, OmegaConf

from dava_core.evaluation.mean_plan import PLAN_FILE as MEAN_PLAN_FILE
from dava_core.experiments import cells, stop
from dava_core.experiments import config as dc
from dava_core.experiments import tracking as tr
from dava_core.experiments.app_logging import tidy_library_logging
from dava_core.experiments.output_dir import OutputDirBusy, claim_output_dir, record_hydra_run
from dava_core.experiments.pipeline import evaluate_from_config, fit_from_config, policy_from_config

os.environ.setdefault("MUJOCO_GL", "egl")  # headless rendering, as in the Makefile

PROG = "dava-train"
TAG_TRAIN_DIR = "dava.train_dir"  # the run's training folder (checkpoints/) for resuming
CHECKPOINT_NAME = "last.ckpt"


def _multirun() -> bool:
    try:
        return HydraConfig.get().mode == RunMode.MULTIRUN
    except ValueError:  # not under @hydra.main (called from Python)
        return False


def check(cfg: DictConfig) -> None:
    """:func:`dava_core.experiments.config.validate`; a bad config prints one line and exits 2. In a
    multirun the job raises instead, so Hydra records it failed and runs the other jobs."""
    if not _multirun():
        dc.check_or_exit(cfg, prog=PROG)
        return
    try:
        dc.validate(cfg)
    except dc.ConfigError as exc:
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        raise


def _progress(cfg: DictConfig) -> bool:
    flag = cfg.trainer.progress_bar
    return bool(sys.stderr.isatty() and not _multirun()) if flag is None else bool(flag)


def _final_checkpoint(path: Path, every: int) -> Any:
    """Save ``last.ckpt`` after the final epoch when it is not on the checkpoint period, so
    the evaluation always sees the last epoch (DESIGN: the primary number)."""
    from lightning.pytorch.callbacks import Callback

    class FinalCheckpoint(Callback):
        def on_train_epoch_end(self, trainer: Any, pl_module: Any) -> None:
            done = trainer.current_epoch + 1
            if done >= trainer.max_epochs and done % every != 0:
                trainer.save_checkpoint(path)

    return FinalCheckpoint()


def _train(cfg: DictConfig, client: Any, run_id: str, train_dir: Path, resume: bool) -> Path:
    ckpt_dir = train_dir / "checkpoints"
    last = ckpt_dir / CHECKPOINT_NAME
    ckpt_path = last if resume and last.is_file() else None
    if ckpt_path is not None:
        print(f"{PROG}: resuming run {run_id} from {ckpt_path}", file=sys.stderr)
    ckpt, _ = fit_from_config(
        cfg, train_dir, logger=tr.client_logger(client, run_id),
        callbacks=[_final_checkpoint(last, int(cfg.trainer.checkpoint_every_n_epochs))],
        progress_bar=_progress(cfg), ckpt_path=ckpt_path,
    )
    ckpt = ckpt if str(ckpt) not in ("", ".") and ckpt.is_file() else last
    if not ckpt.is_file():
        raise FileNotFoundError(f"training ended without {last}")
    return ckpt


def run(cfg: DictConfig) -> dict[str, float] | None:
    """One cell; returns its success metrics (None when skipped: FINISHED, or trained by
    another live sweep)."""
    check(cfg)
    if _multirun() and stop.is_worker_process():
        stop.stop_with_parent()  # a killed sweep's workers stop too (dava_core.experiments.stop)
    with stop.exit_if_orphaned():
        return _run_cell(cfg)


def _run_cell(cfg: DictConfig) -> dict[str, float] | None:
    dc.resolve_runtime(cfg)  # trainer.precision=auto -> what this machine computes natively
    if cfg.torch_threads:
        import torch

        torch.set_num_threads(int(cfg.torch_threads))
    out = Path(cfg.paths.output_dir)
    try:
        claim_output_dir(out)  # before anything is recorded: one process per folder
    except OutputDirBusy as exc:
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        if _multirun():
            raise
        raise SystemExit(2) from None
    record_hydra_run(out, cfg)  # .hydra/ and the log, now that the folder is this run's
    tidy_library_logging()  # one line per message, no third-party adverts
    resolved = out / "resolved_config.yaml"
    resolved.write_text(OmegaConf.to_yaml(cfg, resolve=True))
    name, seed = str(cfg.model.name), int(cfg.seed)
    is_reference = name in dc.REFERENCES
    checksum = None
    if Path(cfg.data.path).is_file():
        from dava_sim.dataset import array_checksum

        checksum = array_checksum(cfg.data.path)

    try:
        client = tr.connect(cfg.tracking.uri, timeout_s=float(cfg.tracking.check_timeout_s))
    except tr.TrackingError as exc:  # the server went down after the launcher's check
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        if _multirun():
            raise  # Hydra records the job failed and runs the others
        raise SystemExit(2) from None
    cell = cells.open_cell(client, str(cfg.tracking.experiment), model=name, seed=seed, cfg=cfg,
                        preset=str(cfg.preset), sweep=cfg.sweep_name, dataset_checksum=checksum,
                        skip_finished=bool(cfg.tracking.skip_finished),
                        resume=bool(cfg.tracking.resume),
                        extra_tags={TAG_TRAIN_DIR: str(out),
                                    tr.TAG_LAYOUT_SET: str(cfg.eval.layout_set),
                                    **({tr.TAG_LEVER: str(cfg.tracking.lever)}
                                       if cfg.tracking.lever else {})})
    (out / "cell.txt").write_text(f"{cell.action} {cell.run_id}\n")
    if cell.action == "new" and checksum is not None:
        tr.log_dataset(client, cell.run_id, cfg.data.path, checksum)
    label = cells.run_name(name, seed)
    if cell.action == "skip":
        print(f"{PROG}: {label}: skipped, FINISHED run {cell.run_id} exists in "
              f"{cfg.tracking.experiment!r}", file=sys.stderr)
        return None
    if cell.action == "busy":
        print(f"{PROG}: {label}: left alone, run {cell.run_id} is being trained by "
              f"{cell.owner or 'another process'} (live heartbeat)", file=sys.stderr)
        return None
    train_dir = out
    if cell.action == "resume":
        old = client.get_run(cell.run_id).data.tags.get(TAG_TRAIN_DIR)
        if old and (Path(old) / "checkpoints" / CHECKPOINT_NAME).is_file():
            train_dir = Path(old)
        else:
            client.set_tag(cell.run_id, TAG_TRAIN_DIR, str(out))
    with cells.run_guard(client, cell.run_id):
        t0 = time.perf_counter()
        ckpt = None if is_reference else _train(cfg, client, cell.run_id, train_dir,
                                             resume=cell.action == "resume")
        t_fit = time.perf_counter() - t0
        policy, image_size = policy_from_config(cfg, ckpt)
        result = evaluate_from_config(cfg, policy, image_size, out / "eval",
                                      videos=int(cfg.eval.record_videos),
                                      progress=_progress(cfg))
        metrics = tr.success_metrics(result.counts())
        tr.log_metrics(client, cell.run_id, {**metrics, **result.failure_metrics(),
                                             "time/fit_s": t_fit,
                                             "time/eval_s": result.wall_s})
        client.log_artifact(cell.run_id, str(resolved), "config")
        if ckpt is not None:
            client.log_artifact(cell.run_id, str(ckpt), "checkpoints")
        if name == dc.MEAN_PLAN:  # what it replayed, for later evaluations (dava-generalise)
            client.log_artifact(cell.run_id, str(policy.save(out / MEAN_PLAN_FILE)), "plans")
        for f in ("trials.csv", "metrics.json"):
            client.log_artifact(cell.run_id, str(out / "eval" / f), "eval")
        if result.videos:
            client.log_artifacts(cell.run_id, str(out / "eval" / "videos"), "eval/videos")
    print(f"{PROG}: {label}: {result.summary()} (run {cell.run_id}, fit {t_fit:.0f} s, "
          f"eval {result.wall_s:.0f} s)", file=sys.stderr)
    return metrics


# model=<name> for registered models without a conf/model file (packages of their own)
dc.register_model_configs()


@hydra.main(version_base="1.3", config_path="../conf", config_name="config")
def main(cfg: DictConfig) -> dict[str, float] | None:
    return run(cfg)


if __name__ == "__main__":
    main()
