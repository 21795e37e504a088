"""The restart check (trainer.restart_check_epoch): a fit whose heads cannot tell where the
object is starts again from the next attempt's seed; a fit that passes is unchanged.

The synthetic object never moves, so its R^2 is 0 whatever the heads do: a minimum of 0.05
always fails and one of -1 always passes."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from dava_core.analysis.attention_targets import ObjectFoundCheck
from dava_core.training.config import TrainerConfig
from dava_core.training.restart import attempt_seed, read_attempt, write_attempt
from dava_core.training.train import fit_model
from lightning.pytorch.loggers import Logger

TRAINER = {"max_epochs": 2, "accelerator": "cpu", "checkpoint_every_n_epochs": 1}


class Recorder(Logger):
    """A Lightning logger that keeps what it is given."""

    def __init__(self) -> None:
        super().__init__()
        self.metrics: list[tuple[int | None, dict[str, float]]] = []

    name = "recorder"
    version = "0"

    def log_hyperparams(self, params, *args, **kwargs) -> None:
        pass

    def log_metrics(self, metrics, step=None) -> None:
        self.metrics.append((step, dict(metrics)))


def _weights(ckpt: Path) -> dict[str, torch.Tensor]:
    return torch.load(ckpt, map_location="cpu", weights_only=False)["state_dict"]


def _same(a: dict[str, torch.Tensor], b: dict[str, torch.Tensor]) -> bool:
    return a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


@pytest.fixture(scope="module")
def data(tmp_path_factory, synth_writer) -> Path:
    return synth_writer(tmp_path_factory.mktemp("restart"), lengths=(6, 6, 6), val_lengths=(6,))


def _fit(data: Path, out: Path, seed: int, logger=False, **trainer) -> Path:
    check = None
    if trainer.get("restart_check_epoch"):
        check = ObjectFoundCheck.factory(str(data), trainer["restart_check_epoch"],
                                         trainer["restart_min_object_r2"])
    ckpt, _ = fit_model("active_single", {"path": data, "batch_size": 2}, {**TRAINER, **trainer},
                        out, seed, logger=logger, progress_bar=False, restart_check=check)
    return ckpt


def test_a_failing_check_restarts_from_the_next_seed_until_the_last_attempt(tmp_path,
                                                                          data) -> None:
    rec = Recorder()
    ckpt = _fit(data, tmp_path / "run", 3, logger=rec, restart_check_epoch=1,
                restart_min_object_r2=0.05, max_restarts=2)
    assert read_attempt(tmp_path / "run") == 2
    checks = [(step, m) for step, m in rec.metrics if "restart/failed" in m]
    # attempts 0 and 1 were checked and failed; the last one trains on unchecked
    assert [step for step, _ in checks] == [0, 1]
    assert all(m["restart/failed"] == 1.0 and m["restart/object_r2"] == 0.0 for _, m in checks)
    # the weights are those of a plain fit from the last attempt's seed, trained to the end
    plain = _fit(data, tmp_path / "plain", attempt_seed(3, 2))
    assert _same(_weights(ckpt), _weights(plain))
    assert torch.load(ckpt, map_location="cpu", weights_only=False)["epoch"] == 1  # 2 epochs
    # the failed attempts left no checkpoint behind: only the last attempt's
    names = sorted(p.name for p in (tmp_path / "run" / "checkpoints").iterdir())
    assert names == sorted(p.name for p in (tmp_path / "plain" / "checkpoints").iterdir())


def test_a_resumed_fit_goes_on_in_its_attempt_within_the_same_budget(tmp_path, data) -> None:
    """A fit killed in attempt 1 of max_restarts=1 resumes as attempt 1, the last: no check
    runs again, however low its R^2 (the budget counts from the first attempt)."""
    out = tmp_path / "run"
    ckpt = _fit(data, out, 3, max_epochs=1)  # attempt 1's first epoch, as if killed there
    write_attempt(out, 1)
    resumed, _ = fit_model(
        "active_single", {"path": data, "batch_size": 2},
        {**TRAINER, "max_epochs": 3, "restart_check_epoch": 2, "max_restarts": 1},
        out, 3, progress_bar=False, ckpt_path=ckpt,
        restart_check=ObjectFoundCheck.factory(str(data), 2, 0.05))
    assert read_attempt(out) == 1
    assert torch.load(resumed, map_location="cpu", weights_only=False)["epoch"] == 2  # 3 epochs


def test_a_passing_check_changes_nothing(tmp_path, data) -> None:
    rec = Recorder()
    ckpt = _fit(data, tmp_path / "run", 0, logger=rec, restart_check_epoch=1,
                restart_min_object_r2=-1.0)
    assert read_attempt(tmp_path / "run") == 0
    assert [m["restart/failed"] for _, m in rec.metrics if "restart/failed" in m] == [0.0]
    plain = _fit(data, tmp_path / "plain", 0)
    assert _same(_weights(ckpt), _weights(plain))
    assert not (tmp_path / "plain" / "restart.json").exists()  # no check, no record


def test_a_different_seed_gives_different_weights(tmp_path, data) -> None:
    """What the restart equality above rests on: the attempt's seed decides the weights."""
    a = _fit(data, tmp_path / "a", attempt_seed(3, 2))
    b = _fit(data, tmp_path / "b", 3)
    assert not _same(_weights(a), _weights(b))


def test_a_check_without_its_factory_is_refused_before_training(tmp_path, data) -> None:
    with pytest.raises(ValueError, match="needs a restart_check"):
        fit_model("active_single", {"path": data, "batch_size": 2},
                  {**TRAINER, "restart_check_epoch": 1}, tmp_path / "run", progress_bar=False)
    assert not (tmp_path / "run").exists()


def test_the_hydra_pipeline_passes_the_object_check(tmp_path, data) -> None:
    from dava_core.experiments.pipeline import restart_check
    from omegaconf import OmegaConf

    cfg = OmegaConf.create({"data": {"path": str(data)},
                            "trainer": {"restart_check_epoch": 3, "restart_min_object_r2": 0.1}})
    check = restart_check(cfg)()
    assert isinstance(check, ObjectFoundCheck) and (check.epoch, check.minimum) == (3, 0.1)
    cfg.trainer.restart_check_epoch = 0
    assert restart_check(cfg) is None


def test_bad_restart_settings_name_the_key() -> None:
    with pytest.raises(ValueError, match="restart_check_epoch"):
        TrainerConfig(max_epochs=10, restart_check_epoch=10)
    with pytest.raises(ValueError, match="restart_check_epoch"):
        TrainerConfig(restart_check_epoch=-1)
    with pytest.raises(ValueError, match="max_restarts"):
        TrainerConfig(restart_check_epoch=5, max_restarts=-1)
    with pytest.raises(ValueError, match="restart_min_object_r2"):
        TrainerConfig(restart_min_object_r2=1.5)
    with pytest.raises(ValueError, match="attempt"):
        attempt_seed(0, -1)


def test_the_attempt_record_round_trips_and_a_corrupt_one_is_named(tmp_path) -> None:
    assert read_attempt(tmp_path) == 0  # none recorded: the first attempt
    write_attempt(tmp_path / "run", 2)
    assert read_attempt(tmp_path / "run") == 2
    (tmp_path / "run" / "restart.json").write_text("{not json")
    with pytest.raises(ValueError, match="restart.json"):
        read_attempt(tmp_path / "run")


def test_the_object_check_names_a_dataset_without_object_projections() -> None:
    with pytest.raises(ValueError, match=r"x\.h5: the restart check needs >= 3 episodes"):
        ObjectFoundCheck([], 1, 0.05, source="x.h5")
