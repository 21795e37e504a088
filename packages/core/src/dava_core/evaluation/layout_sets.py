"""The three layout sets of the evaluation protocol (DESIGN, "Evaluation protocol").

===============  ==============================================================================
training         the paper's four positions per motion (``dava_sim.layouts.training_layouts``),
                 jittered by the dataset; the only layouts a model learns from
``selection``    where every lever, recipe and checkpoint is chosen, and where the success
                 curve runs during training: ``sample_test_layouts`` seeded by the dataset's
                 validation seeds (``dava_sim.collect.val_layout_seed``: 900000 + 100 x the
                 collection seed + motion index); the val split's episodes are its first ones
``test``         the committed tables only: seeds 500000 + 100 x ``eval.seed`` + motion index
                 (``dava_core.evaluation.rollout.eval_layout_seed``; ``eval.seed`` 1000 gives
                 600000 + motion index)
===============  ==============================================================================

Both sampled sets keep >= 3 cm from every training position and are drawn from disjoint seed
ranges (test seeds stop below 900000), so no layout is in two sets
(``tests/evaluation/test_layout_sets.py``). A lever measured on the test set is a choice made on
the test set: measure it with ``eval.layout_set=selection``.
"""

from __future__ import annotations

import os
from collections.abc import Sequence

from dava_sim.collect import val_layout_seed
from dava_sim.layouts import MOTIONS, Layout, sample_test_layouts

LAYOUT_SETS: tuple[str, ...] = ("test", "selection")


def check_layout_set(name: str) -> str:
    if name not in LAYOUT_SETS:
        raise ValueError(f"unknown layout set {name!r}; valid: {', '.join(LAYOUT_SETS)} "
                         "(selection: choose levers there; test: the committed tables)")
    return name


def layout_set_seed(name: str, motion: str, *, eval_seed: int, collection_seed: int) -> int:
    """The ``sample_test_layouts`` seed of ``motion`` in layout set ``name``."""
    from dava_core.evaluation.rollout import eval_layout_seed

    if check_layout_set(name) == "test":
        return eval_layout_seed(eval_seed, motion)
    if motion not in MOTIONS:
        raise ValueError(f"unknown motion {motion!r}; valid motions: {', '.join(MOTIONS)}")
    return val_layout_seed(collection_seed, motion)


def layout_set(name: str, n_trials: int, motions: Sequence[str] = MOTIONS, *,
               eval_seed: int, collection_seed: int) -> dict[str, list[Layout]]:
    """``{motion: n_trials layouts}`` of set ``name``. ``eval_seed`` picks the test set
    (``eval.seed``), ``collection_seed`` the selection set (the dataset's ``seed`` attribute);
    the other is unused."""
    return {m: sample_test_layouts(m, n_trials, seed=layout_set_seed(
        name, m, eval_seed=eval_seed, collection_seed=collection_seed)) for m in motions}


def dataset_collection_seed(path: str | os.PathLike[str]) -> int:
    """The collection seed a dataset records (its root ``seed`` attribute): the selection
    set's seed. Raises ``dava_sim.dataset.DatasetError`` for a file that is not a dataset."""
    from dava_sim.dataset import read_attrs

    return int(read_attrs(path).get("seed", 0))


def selection_layouts(collection_seed: int, n_trials: int,
                      motions: Sequence[str] = MOTIONS) -> dict[str, list[Layout]]:
    """The selection set of a dataset collected with ``collection_seed``; its first
    ``n`` layouts are the success curve's ``n`` (the sampler draws them in order)."""
    return layout_set("selection", n_trials, motions, eval_seed=0,
                      collection_seed=collection_seed)
