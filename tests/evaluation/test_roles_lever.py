"""``dava-roles --lever``: Table II of a lever's runs, read on the selection layouts, with a
tracked evaluation read through its source run's checkpoint."""

from __future__ import annotations

from pathlib import Path

import pandas as pd
import pytest
from dava_core.experiments import tracking as tr
from dava_core.experiments.report import ReportError
from dava_core.experiments.roles_report import DEMOS, runs_for_roles, write_roles


def _run(client, exp, *, model="active_layered", seed=0, lever="", layout_set="selection",
         source="", checksum="", ckpt=None) -> str:
    tags = {tr.TAG_MODEL: model, tr.TAG_SEED: str(seed), tr.TAG_LAYOUT_SET: layout_set,
            tr.TAG_DATASET_CHECKSUM: checksum, **({tr.TAG_LEVER: lever} if lever else {}),
            **({tr.TAG_SOURCE_RUN: source} if source else {})}
    run_id = client.create_run(exp, tags=tags).info.run_id
    tr.log_metrics(client, run_id, tr.success_metrics({"picking": (1, 2)}))
    if ckpt is not None:
        client.log_artifact(run_id, str(ckpt), "checkpoints")
    client.set_terminated(run_id, status="FINISHED")
    return run_id


def test_roles_of_a_lever_read_its_runs_on_the_selection_layouts(tiny_checkpoint,
                                                                 checkpoint_store,
                                                                 tmp_path: Path) -> None:
    from dava_sim.dataset import array_checksum

    uri, data, client, exp = checkpoint_store(tmp_path, "levers")
    sum_ = array_checksum(data)
    fit = _run(client, exp, lever="L", checksum=sum_, ckpt=tiny_checkpoint)
    # a table fit re-evaluated as the lever's seed 1 (dava-eval --track): no checkpoint itself
    table_fit = _run(client, exp, lever="", layout_set="test", seed=1, checksum=sum_,
                     ckpt=tiny_checkpoint)
    evaluation = _run(client, exp, lever="L", seed=1, source=table_fit, checksum=sum_)
    _run(client, exp, lever="other", checksum=sum_, ckpt=tiny_checkpoint)
    _run(client, exp, model="vanilla_fcn", lever="L", checksum=sum_)  # no heads: not read

    used = runs_for_roles(client, "levers", "L")
    assert sorted(zip(used["run_id"], used["checkpoint_run"], strict=True)) == sorted(
        [(fit, fit), (evaluation, table_fit)])
    # without --lever: the Table I runs (test layouts) of the experiment, the table fit only
    assert list(runs_for_roles(client, "levers")["run_id"]) == [table_fit]

    md, csv = write_roles(client, "levers", data, tmp_path / "reports", trials=1, lever="L")
    assert md.parent == tmp_path / "reports" / "levers-L"
    frame = pd.read_csv(csv)
    assert set(frame["source"]) == {DEMOS, "closed loop (selection layouts)"}
    assert sorted(frame["run_id"].unique()) == sorted([fit, evaluation])
    for _, rows in frame.groupby(["run_id", "source"]):
        assert list(rows["head"]) == [0, 1, 2, 3]
    text = md.read_text()
    assert "lever `L`" in text
    assert f"MLflow run `{evaluation}` (evaluates the checkpoint of run `{table_fit}`)" in text

    with pytest.raises(ReportError, match="no run of lever 'nope'"):
        runs_for_roles(client, "levers", "nope")
    _run(client, exp, model="vanilla_fcn", lever="headless", checksum=sum_)
    with pytest.raises(ReportError, match=r"\+lever=headless eval.layout_set=selection"):
        runs_for_roles(client, "levers", "headless")
