"""Fit and evaluate a composed Hydra config: the library steps ``dava-train`` and ``dava-tune``
compose, so that both train and evaluate a config in exactly the same way.

``cfg`` is the composed config of ``dava_core/conf`` (``model``, ``data``, ``trainer``, ``eval``).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from dava_core.experiments import config as dc

JOINT_DIM = 8  # 7 arm angles + gripper opening (dava_sim's joint vector)


def fit_from_config(cfg: Any, out_dir: Path, *, logger: Any, callbacks: Sequence[Any] = (),
                    progress_bar: bool = False, ckpt_path: Path | None = None
                    ) -> tuple[Path, Any]:
    """Train ``cfg.model`` on ``cfg.data`` with ``cfg.trainer``; checkpoints under
    ``out_dir/checkpoints``. Returns (path of the last checkpoint, the Lightning trainer)."""
    from dava_core.training.train import fit_model

    callbacks = [*callbacks, *success_curve_callbacks(cfg), *attention_probe_callbacks(cfg)]
    return fit_model(cfg.model, cfg.data, cfg.trainer, out_dir, int(cfg.seed), logger=logger,
                     callbacks=callbacks, progress_bar=progress_bar, ckpt_path=ckpt_path,
                     restart_check=restart_check(cfg))


def restart_check(cfg: Any) -> Any:
    """The factory of ``trainer.restart_check_epoch``'s check (None when it is 0): the
    attention probe's bottle R^2 against ``trainer.restart_min_object_r2``."""
    t = cfg.trainer
    if not int(t.get("restart_check_epoch", 0) or 0):
        return None
    from dava_core.analysis.attention_targets import ObjectFoundCheck

    return ObjectFoundCheck.factory(str(cfg.data.path), int(t.restart_check_epoch),
                                    float(t.restart_min_object_r2))


def attention_probe_callbacks(cfg: Any) -> list[Any]:
    """Where the heads look (``eval.attention_probe_every_n_epochs`` > 0) for ``cfg``."""
    every = int(cfg.eval.get("attention_probe_every_n_epochs", 0) or 0)
    if not every:
        return []
    from dava_core.analysis.attention_targets import AttentionProbeCallback

    return [AttentionProbeCallback(str(cfg.data.path), every)]


def success_curve_callbacks(cfg: Any) -> list[Any]:
    """The closed-loop success curve (``eval.curve_every_n_epochs`` > 0) for ``cfg``."""
    e = cfg.eval
    if not int(e.curve_every_n_epochs):
        return []
    from dava_core.evaluation.success_curve import SuccessCurveCallback

    return [SuccessCurveCallback(int(e.curve_every_n_epochs), int(e.curve_trials_per_motion),
                                 list(e.motions), collection_seed=collection_seed(cfg),
                                 image_size=(int(cfg.data.image_height),
                                             int(cfg.data.image_width)),
                                 horizon_margin=float(e.horizon_margin))]


def collection_seed(cfg: Any) -> int:
    """The collection seed of ``cfg.data.path``: it seeds the selection layouts (the val
    split's sampler, :mod:`dava_core.evaluation.layout_sets`)."""
    from dava_core.evaluation.layout_sets import dataset_collection_seed

    return dataset_collection_seed(cfg.data.path)


def policy_from_config(cfg: Any, ckpt: Path | None) -> tuple[Any, tuple[int, int]]:
    """The policy to evaluate and the model image size (H, W): the checkpoint's model on the
    trainer's device, or, when ``ckpt`` is None, the reference cell ``cfg.model.name`` (the
    scripted expert, or the mean plan of ``cfg.data.path``)."""
    if ckpt is None:
        size = (int(cfg.data.image_height), int(cfg.data.image_width))
        if str(cfg.model.name) == dc.MEAN_PLAN:
            from dava_core.evaluation.mean_plan import MeanPlanPolicy

            return MeanPlanPolicy.from_dataset(cfg.data.path), size
        if str(cfg.model.name) != dc.EXPERT:
            raise ValueError(f"model {cfg.model.name!r} is trained: give its checkpoint")
        from dava_core.evaluation.expert_policy import ExpertPolicy

        return ExpertPolicy(), size
    import torch

    from dava_core.evaluation.policy import load_policy

    device = "cuda" if str(cfg.trainer.accelerator) in ("auto", "gpu", "cuda") and \
        torch.cuda.is_available() else "cpu"
    policy = load_policy(ckpt, device=device, joint_dim=JOINT_DIM,
                         joint_feedback=float(cfg.eval.joint_feedback),
                         joint_input=str(cfg.eval.get("joint_input", "measured")))
    size = policy.module.hparams.get("image_size") or (cfg.data.image_height,
                                                       cfg.data.image_width)
    return policy, (int(size[0]), int(size[1]))


def evaluate_from_config(cfg: Any, policy: Any, image_size: tuple[int, int], out_dir: Path,
                         *, videos: int, progress: bool = False) -> Any:
    """The ``cfg.eval`` protocol (the seeded layouts of ``eval.layout_set``, or ``eval.layouts``
    files) for ``policy``; writes trials.csv / metrics.json (and ``videos`` MP4s per motion) to
    ``out_dir``. Returns the :class:`dava_core.evaluation.rollout.EvalResult`."""
    from dava_core.evaluation.layout_sets import layout_set
    from dava_core.evaluation.rollout import default_horizon, run_protocol

    e = cfg.eval
    motions = list(e.motions)
    layouts = None
    if e.layouts is not None:
        from dava_core.experiments.evaluate_cli import parse_layout_specs

        layouts, motions = parse_layout_specs([str(e.layouts)], motions)
    elif str(e.layout_set) != "test":
        layouts = layout_set(str(e.layout_set), int(e.trials_per_motion), motions,
                             eval_seed=int(e.seed), collection_seed=collection_seed(cfg))
    horizons = {m: default_horizon(m, float(e.horizon_margin)) for m in motions}
    return run_protocol(policy, int(e.seed), n_trials=int(e.trials_per_motion), motions=motions,
                        layouts=layouts, horizons=horizons, batch_size=int(e.batch_size),
                        out_dir=out_dir, videos_per_motion=videos, progress=progress,
                        image_size=image_size)
