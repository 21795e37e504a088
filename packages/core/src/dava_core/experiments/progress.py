"""``dava-progress``: where the training runs of a store stand, from the terminal.

::

    dava-progress                        # every RUNNING run of the repo's store
    dava-progress --experiment levers-quick --all     # FINISHED / FAILED ones of it too
    dava-progress --tracking-uri http://mlflow:5000

One line per run: experiment, lever, model, seed, epochs done of ``trainer.max_epochs``, seconds
per epoch over the last ten, the time left at that rate, the last training and validation
joint loss, the last closed-loop success curve (``val_success``, picking / dragging /
consecutive) and the attention probe's bottle R^2. A RUNNING run that logged nothing for ten
epochs' time (or 30 minutes before its first epoch) is marked ``stale``: its process is most
likely gone (a killed session leaves its runs RUNNING; the store cannot tell that from a
process that is paused or starved of CPU); the same training command resumes a gone one from
its last checkpoint. Reads the store only.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from itertools import pairwise
from typing import Any

from dava_core.analysis.probe_names import OBJECT_R2
from dava_core.experiments import tracking as tr

# success_curve.success_curve_metric(motion, "count"); not imported: that module loads torch and
# Lightning (8 s), which a status command does not need
CURVE = "val_success/{motion}/count"
CURVE_MOTIONS = tr.MOTIONS
RATE_WINDOW = 10  # epochs over which seconds per epoch are measured
STALE_FIRST_EPOCH_S = 1800.0


@dataclass(frozen=True)
class RunProgress:
    """One run's standing. Times in seconds; None where the run has not logged it yet."""

    run_id: str
    experiment: str
    status: str
    lever: str
    model: str
    seed: str
    epochs_done: int
    max_epochs: int | None
    s_per_epoch: float | None
    train_loss: float | None
    val_loss_joint: float | None
    curve: str  # "k/k/k @ epoch" of the last success-curve point, "" when none
    object_r2: float | None
    stale: bool

    @property
    def eta_s(self) -> float | None:
        if self.status != "RUNNING" or self.stale or self.max_epochs is None:
            return None
        if self.s_per_epoch is None:
            return None
        return max(self.max_epochs - self.epochs_done, 0) * self.s_per_epoch


def run_progress(client: Any, run: Any, experiment: str, now_ms: float | None = None
                 ) -> RunProgress:
    """The standing of ``run`` (an MLflow ``Run``) from its metric histories."""
    now_ms = time.time() * 1000 if now_ms is None else now_ms
    rid, tags, params = run.info.run_id, run.data.tags, run.data.params
    history = sorted(client.get_metric_history(rid, tr.TRAIN_LOSS), key=lambda m: m.timestamp)
    # a resumed or restarted fit logs a step again: its newest entry per step counts
    by_step = {m.step: m for m in history}
    steps = sorted(by_step)
    epochs_done = steps[-1] + 1 if steps else 0
    rate = None
    if len(history) >= 2:
        # the median seconds per epoch of the last RATE_WINDOW epochs: a pause (a job stopped
        # to let another use the cores, a suspended machine) inflates one interval, not it
        window = history[-(RATE_WINDOW + 1):]
        per_epoch = sorted((b.timestamp - a.timestamp) / 1000 / (b.step - a.step)
                           for a, b in pairwise(window) if b.step > a.step)
        if per_epoch:
            rate = per_epoch[len(per_epoch) // 2]
    elif history:
        rate = (history[0].timestamp - run.info.start_time) / 1000
    last_ms = history[-1].timestamp if history else run.info.start_time
    limit_s = (RATE_WINDOW * rate) if rate else STALE_FIRST_EPOCH_S
    stale = run.info.status == "RUNNING" and (now_ms - last_ms) / 1000 > max(limit_s, 60.0)
    metrics = run.data.metrics
    curve = ""
    points = [client.get_metric_history(rid, CURVE.format(motion=m)) for m in CURVE_MOTIONS]
    if all(points):
        last = [max(p, key=lambda m: (m.step, m.timestamp)) for p in points]
        curve = "/".join(f"{m.value:.0f}" for m in last) + f" @{last[0].step}"
    max_epochs = params.get("trainer.max_epochs")
    return RunProgress(
        run_id=rid, experiment=experiment, status=run.info.status,
        lever=tags.get(tr.TAG_LEVER, ""), model=tags.get(tr.TAG_MODEL, ""),
        seed=tags.get(tr.TAG_SEED, ""), epochs_done=epochs_done,
        max_epochs=int(max_epochs) if max_epochs and max_epochs.isdigit() else None,
        s_per_epoch=rate, train_loss=by_step[steps[-1]].value if steps else None,
        val_loss_joint=metrics.get(tr.VAL_LOSS_JOINT), curve=curve,
        object_r2=metrics.get(OBJECT_R2), stale=stale)


def store_progress(client: Any, experiments: Sequence[str] = (), include_done: bool = False,
                   now_ms: float | None = None) -> list[RunProgress]:
    """Every RUNNING run (with ``include_done`` every run) of ``experiments`` (default: all)."""
    if experiments:
        found = []
        for name in experiments:
            exp = client.get_experiment_by_name(name)
            if exp is None:
                names = ", ".join(sorted(e.name for e in client.search_experiments()))
                raise tr.TrackingError(f"no experiment {name!r} at {client.tracking_uri}; "
                                       f"existing: {names or '(none)'}")
            found.append(exp)
    else:
        found = list(client.search_experiments())
    out: list[RunProgress] = []
    for exp in found:
        query = "" if include_done else "attributes.status = 'RUNNING'"
        runs = client.search_runs([exp.experiment_id], filter_string=query, max_results=1000,
                                  order_by=["attributes.start_time ASC"])
        out += [run_progress(client, r, exp.name, now_ms) for r in runs]
    return out


def _minutes(seconds: float | None) -> str:
    return "-" if seconds is None else f"{seconds / 60:.0f} min"


def format_table(rows: Sequence[RunProgress]) -> str:
    """The rows as aligned text, one line per run."""
    head = ("run", "experiment", "lever", "model", "seed", "status", "epochs", "s/epoch",
            "left", "train loss", "val joint", "curve p/d/c", "bottle R2")
    lines = [head]
    for r in rows:
        status = "stale" if r.stale else r.status
        lines.append((
            r.run_id[:8], r.experiment, r.lever or "-", r.model, r.seed or "-", status,
            f"{r.epochs_done}/{r.max_epochs or '?'}",
            "-" if r.s_per_epoch is None else f"{r.s_per_epoch:.0f}", _minutes(r.eta_s),
            "-" if r.train_loss is None else f"{r.train_loss:.2e}",
            "-" if r.val_loss_joint is None else f"{r.val_loss_joint:.2e}",
            r.curve or "-", "-" if r.object_r2 is None else f"{r.object_r2:.2f}"))
    widths = [max(len(str(row[i])) for row in lines) for i in range(len(head))]
    return "\n".join("  ".join(str(c).ljust(w) for c, w in zip(row, widths, strict=True))
                     .rstrip() for row in lines)


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="dava-progress", description=__doc__.split("\n")[0])
    p.add_argument("--experiment", nargs="+", default=[], help="experiments (default: all)")
    p.add_argument("--all", action="store_true", help="finished and failed runs too")
    p.add_argument("--tracking-uri", help="MLflow store (default: the repo's sqlite file)")
    args = p.parse_args(argv)
    try:
        client = tr.connect(tr.resolve_tracking_uri(args.tracking_uri))
        rows = store_progress(client, args.experiment, include_done=args.all)
    except tr.TrackingError as exc:
        print(f"dava-progress: error: {exc}", file=sys.stderr)
        return 2
    if not rows:
        what = "runs" if args.all else "RUNNING runs (--all shows finished ones)"
        print(f"dava-progress: no {what} at {tr.store_label(client.tracking_uri)}")
        return 0
    print(format_table(rows))
    stale = sum(r.stale for r in rows)
    if stale:
        print(f"\n{stale} stale run(s): RUNNING in the store, nothing logged for ten epochs' "
              "time. If their processes are gone (a killed session; `ps` tells it from a paused "
              "or starved one), the same training command resumes them from their last "
              "checkpoint.")
    return 0


if __name__ == "__main__":
    sys.exit(main())
