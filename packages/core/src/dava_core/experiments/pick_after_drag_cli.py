"""``dava-pick-after-drag``: why a checkpoint's consecutive pick fails, the state or the scene
(:mod:`dava_core.analysis.pick_after_drag` measures it).

::

    dava-pick-after-drag --run-id <run> --data data/quick32.h5 --out reports/pick-after-drag/s0
    dava-pick-after-drag --checkpoint last.ckpt --data data/quick32.h5 --trials 10

Writes ``trials.csv`` (one row per consecutive trial: verdict, the scene at the pick's start,
where the pick closed, and the fresh pick's verdict in that scene) and ``summary.md`` under
``--out``. On the selection layouts by default: it is a diagnosis that levers are chosen by.
About a minute per 30 trials on one thread at 32x32.
"""

from __future__ import annotations

import argparse
import gc
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path

import pandas as pd

from dava_core.analysis.pick_after_drag import HEAD_STEPS, PICK_START, PickAfterDrag


def trials_frame(res: PickAfterDrag) -> pd.DataFrame:
    """One row per consecutive trial, with the fresh pick's verdict (empty where skipped)."""
    fresh = dict(zip(res.scene_indices, res.fresh, strict=True))
    rows = []
    for t in res.trials:
        rows.append(dict(trial=t.index, success=t.success, failure_reason=t.failure_reason,
                         dragged_by_pick_start=t.dragged, tool_held=t.tool_held,
                         object_x=round(t.object_xy[0], 4), object_y=round(t.object_xy[1], 4),
                         tool_x=round(t.tool_xy[0], 4), tool_y=round(t.tool_xy[1], 4),
                         tool_yaw=round(t.tool_yaw, 4), close_xy_cm=t.close_xy_cm,
                         close_dz_cm=t.close_dz_cm, fresh_pick=fresh.get(t.index),
                         skipped=res.skipped.get(t.index)))
    return pd.DataFrame(rows)


def summary_markdown(res: PickAfterDrag, source: str, layout_set: str,
                     provenance: str = "") -> str:
    """The summary as a short markdown page; ``provenance``: a line naming the commits."""
    s = res.summary()
    n = int(s["scenes"])
    lines = [f"# The pick after the drag: {source}", "", *([provenance, ""] if provenance else []),
             f"Layouts: `{layout_set}`. Consecutive in the loop: "
             f"{int(s['consecutive_success'])}/{int(s['consecutive_trials'])}; the bottle in the "
             f"close range by frame {PICK_START}: {int(s['dragged_by_pick_start'])}.", "",
             "| in the scenes the drags left | successes |", "| --- | --- |",
             f"| the pick in the loop (state carried from the drag) | "
             f"{int(s['in_loop_success'])}/{n} |",
             f"| a fresh pick (reset state) | {int(s['fresh_success'])}/{n} |",
             f"| ordinary picking layouts, as many | {int(s['picking_success'])}/"
             f"{int(s['picking_trials'])} |", ""]
    if res.head_error_px:
        lines += [f"Heads' median distance from their targets over the first {HEAD_STEPS} "
                  "steps [px of the model image]:", "",
                  "| where | " + " | ".join(next(iter(res.head_error_px.values()))) + " |",
                  "| --- |" + " --- |" * len(next(iter(res.head_error_px.values())))]
        for where, errs in res.head_error_px.items():
            lines.append(f"| {where} | " + " | ".join(f"{v:.2f}" for v in errs.values()) + " |")
        lines.append("")
    lines += ["A fresh pick about as good as the pick in the loop, and both below the ordinary "
              "picking layouts, say the scene fails, not the state carried from the drag.", ""]
    return "\n".join(lines)


def _provenance(run_id: str | None, tracking_uri: str | None) -> str:
    """"Measured at <commit> (dirty?); the run trained at <commit>": what a committed summary
    must name."""
    from mlflow.exceptions import MlflowException

    from dava_core.experiments import tracking as tr

    commit, dirty = tr.git_state()
    line = f"Measured with the code of commit `{commit[:12]}`{' (dirty tree)' if dirty else ''}"
    if run_id:
        try:
            tags = tr.connect(tracking_uri).get_run(run_id).data.tags
            line += f"; run `{run_id}` trained at `{tags.get(tr.TAG_GIT_COMMIT, '?')[:12]}`"
        except (MlflowException, OSError):  # the checkpoint came from it: best effort now
            line += f"; run `{run_id}`"
    return line + "."


def main(argv: Sequence[str] | None = None) -> int:
    from dava_sim.dataset import DatasetError
    from dava_sim.layouts import LayoutError

    p = argparse.ArgumentParser(prog="dava-pick-after-drag", description=__doc__.splitlines()[0])
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--checkpoint", type=Path, help="a model's last.ckpt")
    src.add_argument("--run-id", help="MLflow run whose checkpoint to use")
    p.add_argument("--data", type=Path, required=True,
                   help="the training dataset (.h5): its collection seed seeds the selection set")
    p.add_argument("--layout-set", choices=("selection", "test"), default="selection",
                   help="the seeded layouts (selection: where levers are chosen; default)")
    p.add_argument("--trials", type=int, default=30, help="consecutive trials (30)")
    p.add_argument("--out", type=Path, default=Path("pick-after-drag"), help="output folder")
    p.add_argument("--threads", type=int, default=1, help="torch CPU threads (1)")
    p.add_argument("--tracking-uri", default=None)
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    a = p.parse_args(argv)
    import torch

    from dava_core.analysis.pick_after_drag import pick_after_drag
    from dava_core.evaluation.layout_sets import dataset_collection_seed, layout_set
    from dava_core.evaluation.policy import CheckpointError, load_policy
    from dava_core.experiments.evaluate_cli import EvalInputError, download_checkpoint

    try:
        if a.trials < 1:
            raise ValueError(f"--trials must be >= 1, got {a.trials}")
        if a.threads < 1:
            raise ValueError(f"--threads must be >= 1, got {a.threads}")
        if not a.data.is_file():
            raise ValueError(f"--data {a.data}: no such dataset file (run `make collect`)")
        torch.set_num_threads(a.threads)
        lays = layout_set(a.layout_set, a.trials, ("consecutive", "picking"), eval_seed=0,
                          collection_seed=dataset_collection_seed(a.data))
        with tempfile.TemporaryDirectory(prefix="dava-pick-after-drag-") as tmp:
            ckpt = a.checkpoint or download_checkpoint(a.run_id, Path(tmp), None,
                                                       a.tracking_uri)
            policy = load_policy(ckpt)
        res = pick_after_drag(policy, lays["consecutive"], lays["picking"],
                              progress=not a.quiet)
        del policy
        gc.collect()  # free the renderers' GL contexts now, not in the interpreter's teardown
    except (CheckpointError, EvalInputError, LayoutError, DatasetError, ValueError) as exc:
        print(f"dava-pick-after-drag: error: {exc}", file=sys.stderr)
        return 2
    a.out.mkdir(parents=True, exist_ok=True)
    trials_frame(res).to_csv(a.out / "trials.csv", index=False)
    page = summary_markdown(res, a.run_id or str(a.checkpoint), a.layout_set,
                            _provenance(a.run_id, a.tracking_uri))
    (a.out / "summary.md").write_text(page)
    print(page)
    print(f"dava-pick-after-drag: wrote {a.out / 'trials.csv'} and {a.out / 'summary.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
