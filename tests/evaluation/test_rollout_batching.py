"""Batched evaluation of N trials gives exactly the results of N single-trial runs."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from dava_core.evaluation.policy import ModelPolicy
from dava_core.evaluation.results import EvalResult
from dava_core.evaluation.rollout import evaluate, protocol_layouts

N = 5
HORIZON = 20


def _frame(res: EvalResult) -> pd.DataFrame:
    return res.to_dataframe().drop(columns=["video"])


@pytest.mark.parametrize("motion", ["picking", "dragging"])
def test_batched_equals_single_trials(reactive, tmp_path, motion: str) -> None:
    layouts = protocol_layouts(3, N, [motion])[motion]
    full = evaluate(reactive, layouts, motion, horizon=HORIZON, batch_size=N, progress=False,
                    record_states=tmp_path / "batched.npz")
    uneven = evaluate(reactive, layouts, motion, horizon=HORIZON, batch_size=2, progress=False)
    singles = [evaluate(reactive, [lay], motion, horizon=HORIZON, batch_size=1, progress=False,
                        record_states=tmp_path / f"single{i}.npz")
               for i, lay in enumerate(layouts)]
    one_by_one = _frame(EvalResult.concat(singles))
    one_by_one["trial"] = one_by_one["layout_index"] = range(N)
    pd.testing.assert_frame_equal(_frame(full), one_by_one, check_exact=True)
    pd.testing.assert_frame_equal(_frame(uneven), _frame(full), check_exact=True)
    # the recorded internal states too, step by step
    batched = np.load(full.states[motion])
    assert batched["state/h"].shape == (N, HORIZON, 4)
    assert batched["state/c"].shape == (N, HORIZON, 2)
    np.testing.assert_array_equal(batched["layout_index"], np.arange(N))
    for i in range(N):
        single = np.load(tmp_path / f"single{i}.npz")
        for key in ("state/h", "state/c"):
            np.testing.assert_array_equal(batched[key][i], single[key][0])


def test_batched_model_policy_equals_single_trials() -> None:
    """An (untrained) Active+Layered network: the batched torch forward is row-exact too."""
    import torch
    from dava_core.models.registry import build_module

    torch.manual_seed(0)
    policy = ModelPolicy(build_module("active_layered", joint_dim=8, image_size=[32, 32]), "cpu")
    layouts = protocol_layouts(4, 3, ["picking"])["picking"]
    kw = dict(horizon=6, progress=False, image_size=(32, 32))
    full = evaluate(policy, layouts, "picking", batch_size=3, **kw)
    singles = EvalResult.concat([evaluate(policy, [lay], "picking", batch_size=1, **kw)
                                 for lay in layouts])
    a, b = _frame(full), _frame(singles)
    b["trial"] = b["layout_index"] = range(3)
    pd.testing.assert_frame_equal(a, b, check_exact=True)


def test_policy_is_fed_the_image_size_its_checkpoint_was_trained_on() -> None:
    """Vanilla FCN has a fixed-size head: evaluating a 32x32 model without naming the size
    renders 32x32 frames (the size its hparams carry), not the 64x64 default."""
    import dava_baselines  # noqa: F401  (registers the baselines)
    from dava_core.models.registry import build_module

    policy = ModelPolicy(build_module("vanilla_fcn", joint_dim=8, image_size=[32, 32]), "cpu")
    assert policy.image_size == (32, 32)
    lay = protocol_layouts(0, 1, ["picking"])["picking"]
    res = evaluate(policy, lay, "picking", horizon=3, batch_size=1, progress=False)
    assert res.counts()["picking"][1] == 1


def test_the_step_hook_sees_every_step_of_every_batch_before_the_policy_acts(reactive) -> None:
    """``on_step``: once per control step and batch, with the batch's trial indices, its envs
    (the scene the policy is about to act on: the joints it will be given) and the monitors,
    which have seen that scene; the results are those of a run without the hook."""
    layouts = protocol_layouts(3, N, ["picking"])["picking"]
    calls: list[tuple[int, tuple[int, ...]]] = []
    joints: dict[tuple[int, int], np.ndarray] = {}

    def hook(t, idx, envs, monitors) -> None:
        assert len(idx) == len(envs) == len(monitors)
        calls.append((t, tuple(idx)))
        for i, env in zip(idx, envs, strict=True):
            joints[(t, i)] = env.joint().copy()

    with_hook = evaluate(reactive, layouts, "picking", horizon=HORIZON, batch_size=2,
                         progress=False, on_step=hook)
    assert calls == [(t, idx) for idx in ((0, 1), (2, 3), (4,)) for t in range(HORIZON)]
    plain = evaluate(reactive, layouts, "picking", horizon=HORIZON, batch_size=2,
                     progress=False)
    pd.testing.assert_frame_equal(_frame(with_hook), _frame(plain), check_exact=True)
    # the scene at step t is the one after t commands: step 1's joints moved from step 0's
    assert any(not np.array_equal(joints[(0, i)], joints[(1, i)]) for i in range(N))
