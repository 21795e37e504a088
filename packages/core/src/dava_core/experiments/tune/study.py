"""One ``dava-tune`` process on one study: trials, MLflow runs, the budget, failures."""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
import sys
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import optuna
from optuna.trial import FrozenTrial, TrialState

from dava_core.experiments import cells
from dava_core.experiments import config as dc
from dava_core.experiments import tracking as tr
from dava_core.experiments.pipeline import fit_from_config

from .pruning import PruningCallback, rollout_objective
from .spec import (
    ATTR_EPOCHS,
    ATTR_PARENT,
    ATTR_RUN,
    ATTR_SPEC,
    ATTR_WORKER,
    ATTR_WORKERS,
    FINISHED,
    PROG,
    TAG_INTERRUPTED,
    TAG_PARENT,
    TAG_STATE,
    TAG_STUDY,
    TAG_TRIAL,
    TAG_TUNE_FILE,
    BudgetReached,
    TuneError,
    TuneSpec,
    check_spec,
    make_pruner,
    make_sampler,
)
from .storage import default_storage, open_storage, safe_url
from .trial_config import compose, preflight, study_overrides


class Tuner:
    """One ``dava-tune`` process on one study: storage, study, parent run, objective."""

    def __init__(self, spec: TuneSpec, extra_overrides: Sequence[str] = (),
                 storage: str | None = None, n_trials: int | None = None) -> None:
        self.spec = spec
        if n_trials is not None:
            spec.n_trials = n_trials
            check_spec(spec, "--n-trials")
        self.extra = list(extra_overrides)
        self.root = tr.repo_root()
        self.url = storage or spec.storage or default_storage(spec.study, self.root)
        self.out_root = self.root / "outputs" / "tune" / spec.study
        self.base = preflight(spec, self.extra, self.out_root / "preflight")
        self.reports_dir = Path(self.base.paths.reports_dir) / spec.study
        self.storage = open_storage(self.url, spec.heartbeat_s)
        self.client = tr.connect(self.base.tracking.uri,
                                 timeout_s=float(self.base.tracking.check_timeout_s))
        self.experiment_id = tr.get_or_create_experiment(self.client, spec.experiment)
        self.study, self.worker = self._open_study()
        self.parent_id = self._parent_run()
        self.failures = 0
        self.stopped_for_failures = False

    # -- set-up
    def _open_study(self) -> tuple[optuna.Study, int]:
        spec = self.spec
        with self.storage.lock():
            try:
                study = optuna.create_study(
                    study_name=spec.study, storage=self.storage,
                    direction=optuna.study.StudyDirection[spec.direction.upper()],
                    pruner=make_pruner(spec.pruner), load_if_exists=True,
                    sampler=optuna.samplers.RandomSampler())  # replaced below
            except Exception as exc:
                raise TuneError(f"cannot open study {spec.study!r} in "
                                f"{safe_url(self.url)}: {exc}") from None
            attrs = study.user_attrs
            ident = spec.identity()
            if ATTR_SPEC not in attrs:
                study.set_user_attr(ATTR_SPEC, ident)
            elif attrs[ATTR_SPEC] != ident:
                raise TuneError(
                    f"study {spec.study!r} in {safe_url(self.url)} was created with a different "
                    f"search space or objective ({_diff(attrs[ATTR_SPEC], ident)}); give the "
                    "tune file a new study name (study: ...), or restore the old settings")
            if study.direction.name.lower() != spec.direction:
                raise TuneError(f"study {spec.study!r} is {study.direction.name.lower()}d; "
                                f"the tune file says {spec.direction}")
            worker = int(attrs.get(ATTR_WORKERS, 0))
            study.set_user_attr(ATTR_WORKERS, worker + 1)
        study.sampler = make_sampler(spec.sampler, worker)
        self.storage.budget[study._study_id] = spec.n_trials
        return study, worker

    def _parent_run(self) -> str:
        key = f"{ATTR_PARENT}.{hashlib.sha256(self.client.tracking_uri.encode()).hexdigest()[:8]}"
        with self.storage.lock():
            run_id = self.study.user_attrs.get(key)
            if run_id:
                try:
                    run = self.client.get_run(run_id)
                    if run.info.lifecycle_stage != "deleted":
                        if run.info.status != "RUNNING":
                            self.client.update_run(run_id, status="RUNNING")
                        return str(run_id)
                except tr.MlflowException:
                    pass
            run = self.client.create_run(self.experiment_id, run_name=f"tune-{self.spec.study}",
                                         tags={TAG_STUDY: self.spec.study,
                                               TAG_TUNE_FILE: str(self.spec.path),
                                               "optuna.storage": safe_url(self.url),
                                               **tr.provenance_tags("dava-tune")})
            run_id = run.info.run_id
            s = self.spec
            tr.log_params(self.client, run_id, {
                "study": s.study, "direction": s.direction, "objective": s.objective,
                "prune_metric": s.pruning_metric, "sampler": s.sampler, "pruner": s.pruner,
                "overrides": s.overrides, "space": {p.key: p.to_dict() for p in s.params}})
            self.study.set_user_attr(key, run_id)
        return str(run_id)

    # -- the objective
    def trial_overrides(self, trial: optuna.Trial) -> list[str]:
        return [p.override(p.suggest(trial)) for p in self.spec.params]

    def objective(self, trial: optuna.Trial) -> float:
        spec = self.spec
        out = self.out_root / f"trial-{trial.number:04d}"
        tuned = self.trial_overrides(trial)
        cfg = compose(study_overrides(spec, self.extra, tuned), out)
        dc.validate(cfg)
        dc.resolve_runtime(cfg)
        if cfg.torch_threads:
            import torch

            torch.set_num_threads(int(cfg.torch_threads))
        run = self.client.create_run(self.experiment_id, run_name=f"trial-{trial.number:03d}",
                                     tags={TAG_PARENT: self.parent_id, TAG_STUDY: spec.study,
                                           TAG_TRIAL: str(trial.number), TAG_STATE: "RUNNING",
                                           tr.TAG_MODEL: str(cfg.model.name),
                                           tr.TAG_SEED: str(cfg.seed),
                                           tr.TAG_PRESET: str(cfg.preset),
                                           tr.TAG_LAYOUT_SET: str(cfg.eval.layout_set),
                                           tr.TAG_CONFIG_HASH: tr.config_hash(cfg),
                                           "optuna.params": json.dumps(trial.params)})
        run_id = run.info.run_id
        trial.set_user_attr(ATTR_RUN, run_id)
        trial.set_user_attr(ATTR_WORKER, self.worker)
        tr.log_params(self.client, run_id, cfg)
        cb = PruningCallback(trial, spec.pruning_metric, spec.prune_sign)
        t0 = time.perf_counter()
        try:
            _, trainer = fit_from_config(cfg, out, callbacks=[cb],
                                         logger=tr.client_logger(self.client, run_id))
            trial.set_user_attr(ATTR_EPOCHS, cb.epochs)
            metrics = {k: float(v) for k, v in trainer.callback_metrics.items()}
            if spec.rollout_objective:
                ckpt = out / "final.ckpt"  # the weights after the last epoch
                trainer.save_checkpoint(ckpt)
                success = rollout_objective(cfg, ckpt, spec.objective, out / "eval")
                tr.log_metrics(self.client, run_id, success, step=cb.epochs)
                metrics.update(success)
            if spec.objective not in metrics:
                raise TuneError(f"objective {spec.objective!r} was not logged; logged: "
                                f"{', '.join(sorted(metrics))}")
            value = metrics[spec.objective]
            tr.log_metrics(self.client, run_id, {"objective": value,
                                                 "time/fit_s": time.perf_counter() - t0},
                           step=cb.epochs)
            if not math.isfinite(value):
                raise FloatingPointError(f"objective {spec.objective} = {value}")
        except optuna.TrialPruned:
            trial.set_user_attr(ATTR_EPOCHS, cb.epochs)
            tr.log_metrics(self.client, run_id, {"pruned_at_epoch": cb.epochs - 1,
                                                 "time/fit_s": time.perf_counter() - t0})
            self.client.set_tag(run_id, TAG_STATE, TrialState.PRUNED.name)
            self.client.set_terminated(run_id, status="KILLED")
            raise
        except Exception as exc:
            self.client.set_tag(run_id, TAG_STATE, TrialState.FAIL.name)
            cells.fail_run(self.client, run_id, exc)
            raise
        except BaseException:  # Ctrl-C, SIGTERM (Lightning turns Ctrl-C into SystemExit)
            trial.set_user_attr(TAG_INTERRUPTED, True)
            tr.set_tags(self.client, run_id, {TAG_STATE: TrialState.FAIL.name,
                                              TAG_INTERRUPTED: "true"})
            self.client.set_terminated(run_id, status="KILLED")
            raise KeyboardInterrupt from None  # Optuna marks the trial FAIL and re-raises it
        self.client.set_tag(run_id, TAG_STATE, TrialState.COMPLETE.name)
        cells.finish_run(self.client, run_id)
        return value

    # -- after each trial
    def after_trial(self, study: optuna.Study, trial: FrozenTrial) -> None:
        if trial.state == TrialState.FAIL:
            self.failures += 1
            if self.failures >= self.spec.max_consecutive_failures:
                print(f"{PROG}: stopping after {self.failures} failed trials in a row; see the "
                      "errors above (and tag dava.error of the trial runs)", file=sys.stderr)
                self.stopped_for_failures = True
                study.stop()
        else:
            self.failures = 0
        self.update_parent()

    def counts(self) -> dict[str, int]:
        return self.storage.counts(self.study._study_id)

    def update_parent(self, final: bool = False) -> None:
        c = self.counts()
        tr.log_metrics(self.client, self.parent_id, {
            "trials/complete": c["COMPLETE"], "trials/pruned": c["PRUNED"],
            "trials/fail": c["FAIL"]}, step=c["FINISHED"])
        best = best_trial(self.study)
        if best is not None:
            value = float(best.value)  # type: ignore[arg-type]  # COMPLETE: has a value
            tr.log_metrics(self.client, self.parent_id, {"best_value": value},
                           step=c["FINISHED"])
            tr.set_tags(self.client, self.parent_id, {
                "best_trial": str(best.number), "best_value": repr(value),
                **{f"best.{k}": str(v) for k, v in best.params.items()}})
            self.client.log_text(self.parent_id, json.dumps(
                {"trial": best.number, "value": best.value, "params": best.params,
                 "overrides": [p.override(best.params[p.key]) for p in self.spec.params
                               if p.key in best.params]}, indent=2), "best_params.json")
        if final and c["FINISHED"] >= self.spec.n_trials and c["LIVE"] == 0:
            self.client.set_terminated(self.parent_id, status="FINISHED")

    # -- the loop
    def optimize(self, trials_this_run: int | None = None, timeout: float | None = None
                 ) -> dict[str, int]:
        from optuna.study import MaxTrialsCallback

        c = self.counts()
        if c["FINISHED"] + c["LIVE"] >= self.spec.n_trials:
            running = f" and {c['LIVE']} running elsewhere" if c["LIVE"] else ""
            print(f"{PROG}: study {self.spec.study!r} has {c['FINISHED']} finished trials"
                  f"{running} of {self.spec.n_trials}: nothing to run", file=sys.stderr)
        else:
            print(f"{PROG}: study {self.spec.study!r} ({safe_url(self.url)}): {c['FINISHED']} "
                  f"of {self.spec.n_trials} trials finished, worker {self.worker}",
                  file=sys.stderr)
            try:
                self.study.optimize(
                    self.objective, n_trials=trials_this_run, timeout=timeout,
                    catch=(Exception,), gc_after_trial=True,
                    callbacks=[MaxTrialsCallback(self.spec.n_trials, states=FINISHED),
                               self.after_trial])
            except BudgetReached as exc:
                print(f"{PROG}: budget reached ({exc})", file=sys.stderr)
        self.update_parent(final=True)
        return self.counts()

    def interrupted(self) -> None:
        """Ctrl-C / SIGTERM: the parent run is KILLED unless other processes are working."""
        with contextlib.suppress(Exception):
            if self.counts()["LIVE"] == 0:
                self.client.set_terminated(self.parent_id, status="KILLED")


def _diff(old: Mapping[str, Any], new: Mapping[str, Any]) -> str:
    out = []
    for k in sorted(set(old) | set(new)):
        a, b = old.get(k), new.get(k)
        if a == b:
            continue
        if k == "params" and isinstance(a, list) and isinstance(b, list):
            pa = {p.get("key"): p for p in a if isinstance(p, Mapping)}
            pb = {p.get("key"): p for p in b if isinstance(p, Mapping)}
            out += [f"params.{key}: stored {pa.get(key)}, now {pb.get(key)}"
                    for key in sorted(set(pa) | set(pb), key=str) if pa.get(key) != pb.get(key)]
        else:
            out.append(f"{k}: stored {a!r}, now {b!r}")
    return "; ".join(out)


def best_trial(study: optuna.Study) -> FrozenTrial | None:
    done = [t for t in study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
            if t.value is not None and math.isfinite(t.value)]
    if not done:
        return None
    pick = min if study.direction == optuna.study.StudyDirection.MINIMIZE else max
    return pick(done, key=lambda t: (t.value, -t.number) if pick is max else
                (t.value, t.number))
