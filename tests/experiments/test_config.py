"""The Hydra tree: every preset and sweep composes; every bad config gets its one message."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
from dava_core.experiments import config as dc
from dava_core.experiments import tracking as tr
from dava_sim.dataset import Episode, write_dataset
from hydra import compose, initialize_config_dir, initialize_config_module
from hydra.core.hydra_config import HydraConfig
from hydra.errors import ConfigCompositionException, MissingConfigException
from omegaconf import DictConfig, OmegaConf


def _compose(name: str, overrides: list[str], out: Path, sweeps: bool = False) -> DictConfig:
    init = (initialize_config_dir(str(dc.sweeps_dir()), version_base="1.3") if sweeps
            else initialize_config_module(dc.CONF_MODULE, version_base="1.3"))
    with init:
        cfg = compose(name, overrides, return_hydra_config=True)
    cfg.hydra.runtime.output_dir = str(out)
    HydraConfig.instance().set_config(cfg)  # what @hydra.main does: ${hydra:...} resolves
    return cfg


@pytest.mark.parametrize("preset", dc.PRESETS)
def test_every_preset_composes_and_validates(preset: str, tmp_path: Path) -> None:
    cfg = _compose("config", [f"experiment={preset}"], tmp_path)
    plain = OmegaConf.masked_copy(cfg, [k for k in cfg if k != "hydra"])
    resolved = OmegaConf.to_container(plain, resolve=True)
    assert "hydra" not in resolved
    assert cfg.preset == preset and cfg.model.name == "active_layered"
    assert cfg.paths.output_dir == str(tmp_path)
    assert Path(cfg.data.path).is_absolute() and cfg.data.path.endswith(".h5")
    dc.validate(cfg, check_dataset=False)


def test_paper_preset_has_the_papers_settings(tmp_path: Path) -> None:
    cfg = _compose("config", ["experiment=paper"], tmp_path)
    assert (cfg.trainer.max_epochs, cfg.data.batch_size, cfg.trainer.lr) == (15000, 5, 1e-3)
    assert cfg.eval.trials_per_motion == 30


def test_quick_and_cpu_train_on_the_quick_dataset(tmp_path: Path) -> None:
    # `make collect` writes data/quick.h5 (24 demonstrations per motion) and data/quick32.h5 (the
    # same at 32x32, `make table`'s); the paper preset keeps the paper's 12 in data/tooluse.h5;
    # quick, quick32 and cpu take the picking episodes three times per epoch
    for preset, name, picking in (("quick", "quick", 3), ("cpu", "quick", 3),
                                  ("quick32", "quick32", 3), ("paper", "tooluse", 1)):
        cfg = _compose("config", [f"experiment={preset}"], tmp_path)
        assert cfg.data.name == name and cfg.data.path.endswith(f"data/{name}.h5")
        assert cfg.data.image_height == cfg.data.image_width == (32 if name == "quick32" else 64)
        assert dict(cfg.data.motion_repeat) == {"picking": picking, "dragging": 1,
                                                "consecutive": 1}


@pytest.mark.parametrize("model", dc.known_models())
def test_every_model_composes(model: str, tmp_path: Path) -> None:
    cfg = _compose("config", [f"model={model}"], tmp_path)
    assert cfg.model.name == model
    dc.validate(cfg, check_dataset=False)
    if model == "active_layered":
        m = cfg.model
        assert (m.q_dim, m.v_dim, m.heads, m.shared_hidden, m.modal_hidden) == (10, 10, 4, 20, 30)
        assert (m.query, m.predictor) == ("active", "layered")
        # the paper's loss weights under the paper preset; the quick recipe drops the attention
        # terms for the attention family only (conf/recipe/quick/<model>.yaml)
        paper = _compose("config", [f"model={model}", "experiment=paper"], tmp_path).model
        assert (paper.alpha_feat, paper.alpha_coord, paper.alpha_joint) == (0.001, 0.0001, 0.9)
    if model in ("active_layered", "active_single", "passive_layered", "passive_single"):
        # every attention variant takes the shared recipe file (recipe/shared/attention_family)
        # under quick, and cpu takes quick's (conf/recipe/cpu/<model>.yaml includes them)
        assert (cfg.model.alpha_feat, cfg.model.alpha_coord, cfg.model.alpha_joint,
                cfg.model.query_norm, cfg.model.value_activation) == (0.0, 0.0, 0.9, 3.16, "tanh")
        cpu = _compose("config", [f"model={model}", "experiment=cpu"], tmp_path).model
        assert (cpu.alpha_feat, cpu.alpha_coord, cpu.alpha_joint, cpu.query_norm,
                cpu.value_activation) == (0.0, 0.0, 0.9, 3.16, "tanh")
        paper = _compose("config", [f"model={model}", "experiment=paper"], tmp_path).model
        assert paper.query_norm is None  # the paper's unbounded queries
        assert paper.value_activation == "linear"  # the model's default, as printed
    if model == "fcn_attention":  # a baseline keeps its own losses in every preset
        assert cfg.model.alpha_coord == 0.1
    # a recipe file may set data keys for its model: FCN Attention trains without the image
    # hold (recipe/quick/fcn_attention.yaml), in quick and in cpu; every other model keeps it
    for preset in ("quick", "cpu"):
        hold = _compose("config", [f"model={model}", f"experiment={preset}"], tmp_path
                        ).data.augment.image_hold
        assert hold == (0.0 if model == "fcn_attention" else 0.5), (preset, hold)
    override = _compose("config", [f"model={model}", "data.augment.image_hold=0.25"], tmp_path)
    assert override.data.augment.image_hold == 0.25  # the command line still wins


@pytest.mark.parametrize("sweep", ["table1", "table1_slurm"])
@pytest.mark.parametrize("preset", dc.PRESETS)
def test_every_sweep_composes(sweep: str, preset: str, tmp_path: Path) -> None:
    cfg = _compose(sweep, [f"experiment={preset}"], tmp_path, sweeps=True)
    params = cfg.hydra.sweeper.params
    assert params.model.split(",") == list(dc.sweep_models())
    assert params.seed.split(",") == ["0", "1", "2"]
    assert cfg.sweep_name == "table1" and cfg.tracking.experiment == f"table1-{preset}"
    launcher = cfg.hydra.launcher._target_
    if sweep == "table1":
        assert launcher.endswith("JoblibLauncher") and cfg.hydra.launcher.n_jobs == 2
        assert cfg.torch_threads == max(1, (os.cpu_count() or 1) // 2)
    else:
        assert launcher.endswith("SlurmLauncher") and cfg.hydra.launcher.gpus_per_node == 1
        assert cfg.torch_threads == cfg.hydra.launcher.cpus_per_task
    dc.validate(cfg, check_dataset=False)


@pytest.mark.parametrize("model", [m for m in dc.known_models() if m not in dc.REFERENCES])
def test_quick32_target_is_quick32_plus_the_attention_target_where_a_model_has_heads(
        model: str, tmp_path: Path) -> None:
    plain = _compose("config", ["experiment=quick32", f"model={model}"], tmp_path)
    target = _compose("config", ["experiment=quick32_target", f"model={model}"], tmp_path)
    assert target.preset == "quick32_target" and target.data.name == "quick32"
    for group in ("data", "trainer", "eval"):
        assert OmegaConf.to_container(target[group]) == OmegaConf.to_container(plain[group])
    a, b = OmegaConf.to_container(plain.model), OmegaConf.to_container(target.model)
    changed = {k for k in a.keys() | b.keys() if a.get(k) != b.get(k)}
    if model == "vanilla_fcn":  # no heads: nothing to pull
        assert changed == set()
    else:
        assert changed == {"alpha_target", "target_heads"}
        assert b["alpha_target"] == 1.0 and b["target_heads"] == ["object", "tool_handle"]
    dc.validate(target, check_dataset=False)


@pytest.mark.parametrize("epochs", [200, 400])
@pytest.mark.parametrize("model", [m for m in dc.known_models() if m not in dc.REFERENCES])
def test_quick32_target_eN_is_quick32_target_in_N_epochs(model: str, epochs: int,
                                                         tmp_path: Path) -> None:
    base = _compose("config", ["experiment=quick32_target", f"model={model}"], tmp_path)
    long = _compose("config", [f"experiment=quick32_target_e{epochs}", f"model={model}"],
                    tmp_path)
    assert long.preset == f"quick32_target_e{epochs}" and long.trainer.max_epochs == epochs
    long.trainer.max_epochs = base.trainer.max_epochs
    for group in ("data", "model", "trainer", "eval"):
        assert OmegaConf.to_container(long[group]) == OmegaConf.to_container(base[group])
    dc.validate(long, check_dataset=False)


@pytest.mark.parametrize("epochs", [200, 400])
def test_quick32_target_eN_trains_what_lever_attention_target_eN_measured(
        epochs: int, tmp_path: Path) -> None:
    """The preset's Active+Layered is the lever's fit: the same data, model and trainer keys."""
    preset = _compose("table1", [f"experiment=quick32_target_e{epochs}", "model=active_layered"],
                      tmp_path, sweeps=True)
    lever = _compose("table1", ["experiment=quick32", "model=active_layered",
                                f"+lever=attention_target_e{epochs}"], tmp_path, sweeps=True)
    for group in ("data", "model", "trainer"):
        assert OmegaConf.to_container(preset[group]) == OmegaConf.to_container(lever[group])


LEVERS = sorted(p.stem for p in (dc.sweeps_dir() / "lever").glob("*.yaml"))


@pytest.mark.parametrize("lever", LEVERS)
def test_every_lever_file_composes_tags_its_runs_and_changes_the_recipe(lever: str,
                                                                         tmp_path: Path) -> None:
    base = ["experiment=quick32", "model=active_layered"]
    plain = _compose("table1", base, tmp_path, sweeps=True)
    cfg = _compose("table1", [*base, f"+lever={lever}"], tmp_path, sweeps=True)
    assert plain.tracking.lever is None and cfg.tracking.lever  # every lever run is tagged

    def recipe(c: DictConfig) -> dict:
        return {k: OmegaConf.to_container(c[k]) for k in ("data", "model", "trainer")}

    assert recipe(cfg) != recipe(plain), f"lever {lever} changes nothing"
    dc.validate(cfg, check_dataset=False)


def test_the_lever_group_is_not_empty() -> None:
    assert {"tail_skip_drag", "restart_check", "attention_target"} <= set(LEVERS)


@pytest.mark.parametrize("model", [m for m in dc.known_models() if m not in dc.REFERENCES])
def test_model_config_flows_straight_into_build_module(model: str, tmp_path: Path) -> None:
    """The yaml keys are the modules' own field names: every key reaches the module."""
    from dava_core.models.registry import build_module

    # joint_residual: a switch every model takes (the family and both baselines)
    cfg = _compose("config", [f"model={model}", "model.joint_residual=true"], tmp_path)
    arch, loss = dc.module_kwargs(cfg.model)
    assert arch["joint_residual"] is True
    module = build_module(model, joint_dim=8, model=arch, loss=loss, image_size=[64, 64])
    assert module.model.cfg.joint_residual
    for key, value in {**arch, **loss}.items():
        source = module.hparams["model"] if key in arch else module.hparams["loss"]
        assert source[key] == value, key
    set_keys = {k for k, v in OmegaConf.to_container(cfg.model).items() if v is not None}
    assert set_keys - {"name"} == set(arch) | set(loss)  # every key goes to one of the two


@pytest.mark.parametrize("overrides, message", [
    (["model.heads=0"], r"model.heads must be > 0, got 0 \(model 'active_layered'\)"),
    (["model.query_norm=0"], "model.query_norm must be > 0 or null"),
    (["model=fcn_attention", "model.strides=[2,1]"], "model.strides needs 3 entries"),
    (["model.strides=[2,2]"], r"model.strides must be empty \(stride 2 at every layer\) or one"),
    (["model.value_activation=relu"], "model.value_activation must be one of linear, tanh"),
    (["model.action_chunk=0"], "model.action_chunk must be an integer >= 1"),
    (["model=vanilla_fcn", "model.chunk_decay=-1"], "model.chunk_decay must be >= 0"),
    (["model.alpha_joint=-1"], "model.alpha_joint must be >= 0"),
    (["model=vanilla_fcn", "model.alpha_image=-0.5"], "model.alpha_image must be >= 0"),
])
def test_model_values_are_checked_by_the_module_config(overrides: list[str], message: str,
                                                       tmp_path: Path) -> None:
    cfg = _compose("config", overrides, tmp_path)
    with pytest.raises(dc.ConfigError, match=message):
        dc.validate(cfg, check_dataset=False)


@pytest.mark.parametrize("overrides, key, keys_class", [
    (["model.rnn_units=64"], "model.rnn_units", "ActiveLayeredKeys"),
    (["model=vanilla_fcn", "model.query_norm=3"], "model.query_norm", "VanillaFcnKeys"),
    (["model=vanilla_fcn", "model.q_dim=3"], "model.q_dim", "VanillaFcnKeys"),
    (["model=fcn_attention", "model.value_activation=tanh"], "model.value_activation",
     "FcnAttentionKeys"),
    (["model=expert", "model.heads=4"], "model.heads", "ExpertKeys"),
    (["model=mean_plan", "model.heads=4"], "model.heads", "MeanPlanKeys"),
])
def test_a_key_the_model_does_not_have_is_refused_at_composition(
        overrides: list[str], key: str, keys_class: str) -> None:
    """Each model's keys are its own config classes' (model_schema/<name>): a key of another
    model fails composition, naming the key and the model's keys."""
    with initialize_config_module(dc.CONF_MODULE, version_base="1.3"):
        with pytest.raises(ConfigCompositionException) as info:
            compose("config", overrides)
    text = f"{info.value} {info.value.__cause__}"
    assert f"'{key}'" in text and keys_class in text


def test_a_model_key_is_typed_by_its_module_config() -> None:
    with initialize_config_module(dc.CONF_MODULE, version_base="1.3"):
        with pytest.raises(ConfigCompositionException, match="model.heads=abc"):
            compose("config", ["model.heads=abc"])
        cfg = compose("config", ["model=vanilla_fcn"])
    # every key of the model at its default, from its own config classes
    from dava_baselines.loss import VanillaLossConfig
    from dava_baselines.vanilla_fcn import VanillaFCNConfig

    want = {**VanillaFCNConfig().to_dict(), **VanillaLossConfig().to_dict()}
    got = OmegaConf.to_container(cfg.model)
    assert got.pop("name") == "vanilla_fcn"
    assert set(got) == set(want) and got["rnn_units"] == 50  # conf/model/vanilla_fcn.yaml's


def test_the_expert_needs_no_dataset(tmp_path: Path) -> None:
    cfg = _compose("config", ["model=expert", "data.path=/nonexistent.h5"], tmp_path)
    dc.validate(cfg)


def test_the_blind_reference_needs_its_dataset(tmp_path: Path) -> None:
    """The mean plan is the dataset's: a missing file stops it at start-up, naming data.path;
    the expert on the selection set needs the dataset too (its collection seed seeds the set)."""
    cfg = _compose("config", ["model=mean_plan", "data.path=/nonexistent.h5"], tmp_path)
    with pytest.raises(dc.ConfigError, match="dataset file /nonexistent.h5 does not exist"):
        dc.validate(cfg)
    cfg = _compose("config", ["model=expert", "data.path=/nonexistent.h5",
                              "eval.layout_set=selection"], tmp_path)
    with pytest.raises(dc.ConfigError, match="eval.layout_set=selection is seeded by the "
                                             "dataset's collection seed"):
        dc.validate(cfg)
    cfg = _compose("config", ["eval.layout_set=validation"], tmp_path)
    with pytest.raises(dc.ConfigError, match="eval.layout_set='validation': valid: test, "
                                             "selection"):
        dc.validate(cfg, check_dataset=False)
    cfg = _compose("config", ["eval.joint_feedback=1.5"], tmp_path)
    with pytest.raises(dc.ConfigError, match=r"eval.joint_feedback=1.5: must be in \[0, 1\]"):
        dc.validate(cfg, check_dataset=False)
    cfg = _compose("config", ["eval.joint_input=frozen"], tmp_path)
    with pytest.raises(dc.ConfigError, match="eval.joint_input='frozen': valid: measured, held"):
        dc.validate(cfg, check_dataset=False)
    cfg = _compose("config", ["eval.joint_input=held", "eval.joint_feedback=0.5"], tmp_path)
    with pytest.raises(dc.ConfigError, match="leave eval.joint_feedback at 1"):
        dc.validate(cfg, check_dataset=False)


def test_threads_are_divided_among_jobs() -> None:
    assert dc.threads_per_job(2, cpus=16) == 8
    assert dc.threads_per_job(3, cpus=2) == 1
    assert dc.threads_per_job(-1, cpus=8) == 1


def _dataset(path: Path, size: int) -> Path:
    t = 3
    ep = Episode(motion="picking", image=np.zeros((t, size, size, 3), np.uint8),
                 joint=np.zeros((t, 8), np.float32),
                 action=np.zeros((t, 8), np.float32), phase=np.zeros(t, np.int8),
                 privileged={}, layout={}, seed=0)
    attrs = dict(mujoco_version="3.17.0", control_hz=10, physics_dt=0.002, image_height=size,
                 image_width=size, camera={}, config={}, seed=0, phase_names=["neutral"])
    return write_dataset(path, attrs, {"train": [ep]})


def test_dataset_of_the_right_size_passes(tmp_path: Path) -> None:
    path = _dataset(tmp_path / "d.h5", 64)
    cfg = _compose("config", [f"data.path={path}"], tmp_path)
    dc.validate(cfg)


@pytest.mark.parametrize("override, message", [
    ("model.name=bogus", "unknown model 'bogus'; valid models: active_layered, active_single"),
    ("trainer.max_epochs=-5", "trainer.max_epochs must be a positive number of epochs, got -5"),
    ("trainer.lr=0", "trainer.lr must be > 0, got 0"),
    ("trainer.attention_lr_scale=0", "trainer.attention_lr_scale must be > 0, got 0"),
    ("model.query=passive", "model 'active_layered' needs query=active predictor=layered"),
    ("preset=huge",
     "unknown preset 'huge'; valid presets: smoke, quick, quick32, quick32_target, "
     "quick32_target_e200, quick32_target_e400, cpu, paper"),
    ("eval.motions=[picking,pushing]", "eval.motions has unknown motion(s) ['pushing']"),
    ("data.path=/nonexistent/tooluse.h5", "dataset file /nonexistent/tooluse.h5 does not exist"),
    # the augment amounts are AugmentConfig's own checks, named as the Hydra keys
    ("data.augment.joint_noise=-0.1", "data.augment.joint_noise must be >= 0 (0 = off), got -0.1"),
    ("data.augment.joint_dropout=1.5", "data.augment.joint_dropout is a probability in [0, 1]"),
    # the default preset (quick) holds images with p 0.5, so 0 steps is the contradiction
    ("data.augment.image_hold_steps=0", "data.augment.image_hold=0.5 needs image_hold_steps >= 1"),
    ("data.augment.image_hold_at=middle",
     "data.augment.image_hold_at must be one of start, stages"),
    ("data.motion_repeat.picking=0", "data.motion_repeat.picking must be a whole number >= 1"),
    ("data.frame_gain=-4", "data.frame_gain must be >= 0 (0 = frames as they are), got -4"),
])
def test_bad_config_gives_its_message(override: str, message: str, tmp_path: Path) -> None:
    cfg = _compose("config", [override], tmp_path)
    with pytest.raises(dc.ConfigError) as err:
        dc.validate(cfg)
    assert message in str(err.value)


def test_image_size_must_match_the_dataset(tmp_path: Path) -> None:
    path = _dataset(tmp_path / "small.h5", 8)
    cfg = _compose("config", [f"data.path={path}"], tmp_path)
    with pytest.raises(dc.ConfigError, match=r"is 64x64 but dataset .*small\.h5 holds 8x8 images; "
                                             r"set data\.image_height=8"):
        dc.validate(cfg)


def test_unknown_model_group_lists_the_options() -> None:
    with initialize_config_module(dc.CONF_MODULE, version_base="1.3"):
        with pytest.raises(MissingConfigException, match="(?s)model/bogus.*passive_single"):
            compose("config", ["model=bogus"])
        with pytest.raises(ConfigCompositionException, match="trainer.max_epochs"):
            compose("config", ["trainer.max_epochs=many"])  # the schema types every key
        with pytest.raises(ConfigCompositionException, match="model.dropout"):
            compose("config", ["model.dropout=0.1"])  # unknown keys are refused


def test_precision_auto_is_settled_before_the_cell_is_named(tmp_path: Path) -> None:
    """``trainer.precision=auto``: resolve_runtime writes what this machine computes in into
    the config (so the config hash, the params and the run say it); a wrong value is a
    ConfigError naming the key. The quick preset pins fp32 (the same fit on every CPU)."""
    from dava_core.training.precision import resolve_precision

    assert _compose("config", ["experiment=quick"], tmp_path).trainer.precision == "32-true"
    cfg = _compose("config", ["experiment=quick", "trainer.precision=auto"], tmp_path)
    assert cfg.trainer.precision == "auto"
    dc.validate(cfg, check_dataset=False)
    cfg = OmegaConf.masked_copy(cfg, [k for k in cfg if k != "hydra"])
    before = tr.config_hash(cfg)
    dc.resolve_runtime(cfg)
    assert cfg.trainer.precision == resolve_precision("auto", "cpu") != "auto"
    assert tr.config_hash(cfg) != before
    bad = _compose("config", ["trainer.precision=bf17"], tmp_path)
    with pytest.raises(dc.ConfigError, match="trainer.precision='bf17': valid: auto"):
        dc.validate(bad, check_dataset=False)


@pytest.mark.parametrize("overrides, message", [
    (["trainer.tbptt_steps=1"], "trainer.tbptt_steps must be a whole number of steps >= 2"),
    (["trainer.tbptt_steps=-4"], "trainer.tbptt_steps must be a whole number of steps >= 2"),
    (["trainer.tbptt_steps=40", "data.bucket_by_length=false"],
     "trainer.tbptt_steps > 0 needs data.bucket_by_length=true"),
])
def test_tbptt_steps_are_checked_at_start_up(overrides: list[str], message: str,
                                             tmp_path: Path) -> None:
    cfg = _compose("config", overrides, tmp_path)
    with pytest.raises(dc.ConfigError, match=message):
        dc.validate(cfg, check_dataset=False)
    dc.validate(_compose("config", ["trainer.tbptt_steps=40"], tmp_path), check_dataset=False)


def test_tail_hold_skip_names_motions(tmp_path: Path) -> None:
    cfg = _compose("config", ["data.augment.tail_hold_skip=[draging]"], tmp_path)
    with pytest.raises(dc.ConfigError, match="data.augment.tail_hold_skip: unknown motion"):
        dc.validate(cfg, check_dataset=False)
    dc.validate(_compose("config", ["data.augment.tail_hold_skip=[dragging]"], tmp_path),
                check_dataset=False)
