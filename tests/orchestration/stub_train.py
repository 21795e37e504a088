"""A stand-in for ``dava-train``: the real Hydra tree, validation, MLflow cells and sweeps,
with training replaced by a fake loss curve, so orchestration is tested on its own.

``STUB_FAIL=<model>-s<seed>`` makes that job raise mid-training.
"""

from __future__ import annotations

import os
from pathlib import Path

import hydra
from dava_core import config as dc
from dava_core import tracking as tr
from omegaconf import DictConfig


@hydra.main(version_base="1.3", config_path="pkg://dava_core.conf", config_name="config")
def main(cfg: DictConfig) -> None:
    dc.check_or_exit(cfg, check_dataset=False)
    client = tr.connect(cfg.tracking.uri, timeout_s=cfg.tracking.check_timeout_s)
    cell = tr.open_cell(client, cfg.tracking.experiment, model=cfg.model.name, seed=cfg.seed,
                        cfg=cfg, preset=cfg.preset, sweep=cfg.sweep_name,
                        skip_finished=cfg.tracking.skip_finished, resume=cfg.tracking.resume)
    Path(cfg.paths.output_dir, "cell.txt").write_text(f"{cell.action} {cell.run_id}\n")
    if cell.action == "skip":
        return
    with tr.run_guard(client, cell.run_id):
        for epoch in range(cfg.trainer.max_epochs):
            tr.log_metrics(client, cell.run_id, {tr.VAL_LOSS_JOINT: 1.0 / (epoch + 1)}, epoch)
            if os.environ.get("STUB_FAIL") == tr.run_name(cfg.model.name, cfg.seed):
                raise RuntimeError("injected failure")
        n = cfg.eval.trials_per_motion
        tr.log_metrics(client, cell.run_id, tr.success_metrics({m: (n // 2, n)
                                                                 for m in cfg.eval.motions}))


if __name__ == "__main__":
    main()
