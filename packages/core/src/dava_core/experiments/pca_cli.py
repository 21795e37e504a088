"""``dava-pca``: the paper's Fig. 9 for a checkpoint or a tracked run
(:mod:`dava_core.analysis.lstm_pca` computes and draws it).

::

    dava-pca --run-id <Active+Layered run> --out reports/table1-quick32/lstm_pca.png
    dava-pca --checkpoint last.ckpt --tools squeegee l_hook rake long_t --trials 5
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path

from dava_core.analysis.lstm_pca import lstm_slices, plot_pca, project_states, record_drags


def newest_run(experiment: str, model: str = "active_layered") -> str:
    """The run id of the Table I report's ``model`` run (seed 0) of ``experiment``."""
    from dava_core.experiments import tracking as tr
    from dava_core.experiments.report import load_runs, select_runs

    used, _ = select_runs(load_runs(tr.connect(), experiment))
    rows = used[(used["model"] == model) & (used["seed"].fillna(0) == 0)]
    if rows.empty:
        raise SystemExit(f"dava-pca: error: experiment {experiment!r} has no finished {model} "
                         "run of seed 0; run `make table` first")
    return str(rows.iloc[0]["run_id"])


def main(argv: Sequence[str] | None = None) -> int:
    from dava_sim.layouts import LayoutError
    from dava_sim.scene import TOOL_NAMES

    p = argparse.ArgumentParser(prog="dava-pca", description=__doc__.splitlines()[0])
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--checkpoint", type=Path, help="a family model's last.ckpt")
    src.add_argument("--run-id", help="MLflow run whose checkpoint to use")
    p.add_argument("--tools", nargs="+", default=list(TOOL_NAMES),
                   help=f"tools to drag with ({', '.join(TOOL_NAMES)})")
    p.add_argument("--trials", type=int, default=5, help="drags per tool (5)")
    p.add_argument("--seed", type=int, default=1000, help="test-layout seed (1000)")
    p.add_argument("--out", type=Path, default=Path("lstm_pca.png"), help="figure path")
    p.add_argument("--tracking-uri", default=None)
    a = p.parse_args(argv)
    import dava_baselines  # noqa: F401

    import dava_core.models.family  # noqa: F401
    from dava_core.evaluation.policy import CheckpointError, ModelPolicy, load_module
    from dava_core.experiments.evaluate_cli import EvalInputError, download_checkpoint

    try:
        if a.trials < 1:
            raise ValueError(f"--trials must be >= 1, got {a.trials}")
        with tempfile.TemporaryDirectory(prefix="dava-pca-") as tmp:
            ckpt = a.checkpoint or download_checkpoint(a.run_id, Path(tmp), None,
                                                       a.tracking_uri)
            module = load_module(ckpt)
            slices = lstm_slices(module)
            states = record_drags(ModelPolicy(module), a.tools, a.trials, a.seed, Path(tmp))
        proj = project_states(states, slices)
        name = getattr(module, "model_name", "model")
        plot_pca(proj, a.out, f"{name}: LSTM states while dragging ({a.trials} trials per "
                              "tool, mean; o = initial state)")
    except (CheckpointError, EvalInputError, LayoutError, ValueError) as exc:
        print(f"dava-pca: error: {exc}", file=sys.stderr)
        return 2
    print(f"dava-pca: wrote {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
