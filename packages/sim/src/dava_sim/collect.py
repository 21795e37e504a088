"""``dava-collect``: run the scripted expert on the training layouts and write the HDF5 dataset.

The train split holds 12 episodes per motion on the training layouts (positions jittered by
``jitter`` metres, from ``seed``); the val split holds ``val_per_motion`` episodes per motion at
untrained positions drawn with a seed disjoint from training and evaluation seeds. The same
seed gives identical arrays (checked by :func:`dava_sim.dataset.array_checksum`).

Usage::

    dava-collect                                  # data/tooluse.h5, seed 0
    dava-collect --out data/s1.h5 --seed 1 --image-size 64

``dava-dagger`` (``dava_core.training.dagger``) adds training episodes in which a trained policy
drives the arm and the expert's plan is the label (``policy_demos_per_layout``).
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import sys
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np
from tqdm import tqdm

from .dataset import DatasetError, Episode, read_attrs, write_dataset
from .env import CONTROL_DT, PHYSICS_DT, PRIVILEGED_KEYS, ToolUseEnv
from .expert import PHASES, ActionNoise, Perturbation, run_episode
from .layouts import MOTIONS, Layout, sample_test_layouts, training_layouts

# The modules whose code determines a dataset's content.
_SIM_SOURCES = ("scene.py", "env.py", "expert.py", "ik.py", "layouts.py", "camera.py",
                "success.py", "collect.py")
# Validation layouts are drawn from seeds far from the evaluator's so they never coincide.
VAL_SEED_OFFSET = 900_000


def val_layout_seed(collection_seed: int, motion: str) -> int:
    """Seed of the validation layouts of ``motion`` in a dataset collected with
    ``collection_seed`` (by the motion's place in :data:`MOTIONS`, so that a dataset of a subset
    of the motions has the same validation layouts for each as the full one)."""
    return VAL_SEED_OFFSET + 100 * int(collection_seed) + MOTIONS.index(motion)


@dataclass(frozen=True)
class CollectConfig:
    """What to collect. ``image_size`` is the square model image side in pixels."""

    out: Path = Path("data/tooluse.h5")
    seed: int = 0
    image_size: int = 64
    # [m] uniform noise on the trained positions: a person placing the bottle "at the same
    # spot" varies by a few cm; 2 cm spreads the 12 episodes of a motion over 12 distinct
    # places around the 4 nominal ones (0.5 cm: the models memorised 4 positions).
    jitter: float = 0.02
    val_per_motion: int = 2
    motions: tuple[str, ...] = MOTIONS
    require_success: bool = True  # an expert failure aborts (no partial file is left)
    limit: int = 0  # train layouts per motion, 0 = all 12 (smaller only for smoke tests)
    # demonstrations per training layout, each at its own jittered position (2: 24 per motion)
    demos_per_layout: int = 1
    # [rad] std of the smooth offset added to the executed arm command of training episodes
    # (DART; dava_sim.expert.ActionNoise): the labels stay the plan, so the data shows how to
    # return to it. 0 = clean demonstrations. Validation episodes are always clean.
    action_noise: float = 0.0
    noise_retries: int = 4  # a perturbed demo the expert fails is redone with new noise
    # Policy-driven training episodes (DAgger-style; dava-dagger): K more per training layout,
    # drawn after all the others (so the clean episodes equal a file collected without them),
    # each driven by a trained policy outside precise phases, labelled with the expert's plan.
    policy_demos_per_layout: int = 0
    policy_share: float = 1.0  # fraction of the policy's deviation from the plan executed
    policy_source: str = ""  # which checkpoint drove them (name and sha256), for provenance

    def validate(self) -> None:
        if self.image_size < 16 or self.image_size > 512:
            raise ValueError(f"image_size={self.image_size}: use 16..512 pixels (default 64)")
        if not 0.0 <= self.jitter <= 0.03:
            raise ValueError(f"jitter={self.jitter}: use 0..0.03 m (default 0.02)")
        if not 0 <= self.limit <= 12:
            raise ValueError(f"limit={self.limit}: use 0 (all 12 training layouts) to 12")
        if not 1 <= self.demos_per_layout <= 8:
            raise ValueError(f"demos_per_layout={self.demos_per_layout}: use 1..8")
        if not 0.0 <= self.action_noise <= 0.2:
            raise ValueError(f"action_noise={self.action_noise}: use 0..0.2 rad (0 = clean)")
        if not 0 <= self.policy_demos_per_layout <= 8:
            raise ValueError(f"policy_demos_per_layout={self.policy_demos_per_layout}: use 0..8")
        if not 0.0 < self.policy_share <= 1.0:
            raise ValueError(f"policy_share={self.policy_share}: use a fraction in (0, 1]")
        if self.policy_demos_per_layout and not self.policy_source:
            raise ValueError("policy_demos_per_layout > 0 needs the policy that drives them: "
                             "collect them with dava-dagger --checkpoint CKPT")
        if self.val_per_motion < 0:
            raise ValueError(f"val_per_motion={self.val_per_motion}: must be >= 0")
        unknown = [m for m in self.motions if m not in MOTIONS]
        if unknown:
            raise ValueError(f"unknown motion(s) {unknown}; valid motions: {', '.join(MOTIONS)}")
        if Path(self.out).suffix not in (".h5", ".hdf5"):
            raise ValueError(f"out={self.out}: the dataset file must end in .h5 or .hdf5")


@dataclass(frozen=True)
class _Planned:
    """One episode to demonstrate: what drives the arm besides the plan."""

    motion: str
    layout: Layout
    seed: int
    action_noise: float = 0.0  # DART std [rad], 0 = none
    policy_driven: bool = False


# A factory of the policy's drive for one try of a policy-driven episode: (try index) ->
# Perturbation. A fresh one per try, so the policy's recurrent state starts at every reset.
PolicyDrive = Callable[[int], Perturbation]


def _episode_plan(cfg: CollectConfig) -> dict[str, list[_Planned]]:
    """Every episode of each split, in a fixed order. Policy-driven episodes are drawn last, so
    the others do not depend on them."""
    rng = np.random.default_rng(cfg.seed)
    train, val = [], []
    for motion in cfg.motions:
        for _ in range(cfg.demos_per_layout):
            layouts = training_layouts(motion, jitter=cfg.jitter, rng=rng)
            for layout in layouts[: cfg.limit or None]:
                train.append(_Planned(motion, layout, int(rng.integers(2**31)),
                                      cfg.action_noise))
        val_seed = val_layout_seed(cfg.seed, motion)
        for layout in sample_test_layouts(motion, cfg.val_per_motion, seed=val_seed):
            val.append(_Planned(motion, layout, int(rng.integers(2**31))))
    for motion in cfg.motions:
        for _ in range(cfg.policy_demos_per_layout):
            layouts = training_layouts(motion, jitter=cfg.jitter, rng=rng)
            for layout in layouts[: cfg.limit or None]:
                train.append(_Planned(motion, layout, int(rng.integers(2**31)),
                                      policy_driven=True))
    return {"train": train, "val": val}


def _demonstrate(env: ToolUseEnv, ep: _Planned, retries: int,
                 policy_drive: PolicyDrive | None) -> tuple[dict, int]:
    """One expert episode and its number of tries. A perturbed one the expert fails is redone
    (the plan and layout stay) up to ``retries`` times: with fresh noise, or with the policy's
    drive for that try (:func:`dava_core.training.dagger.policy_drive` halves its share)."""
    perturbed = ep.action_noise > 0 or ep.policy_driven
    for attempt in range(retries + 1 if perturbed else 1):
        perturb: Perturbation | None = None
        if ep.policy_driven:
            assert policy_drive is not None  # checked by collect()
            perturb = policy_drive(attempt)
        elif ep.action_noise > 0:
            perturb = ActionNoise(ep.action_noise, np.random.default_rng([ep.seed, attempt]))
        rec = run_episode(env, ep.motion, rng=np.random.default_rng(ep.seed), layout=ep.layout,
                          noise=perturb)
        if rec["success"]:
            break
    return rec, attempt + 1


def _run(plan: list[_Planned], env: ToolUseEnv, cfg: CollectConfig, bar: tqdm,
         policy_drive: PolicyDrive | None, tries: dict[int, int]) -> Iterator[Episode]:
    for ep in plan:
        rec, n = _demonstrate(env, ep, cfg.noise_retries, policy_drive)
        if ep.policy_driven:
            tries[n] = tries.get(n, 0) + 1
        if cfg.require_success and not rec["success"]:
            how = (f" with action noise {ep.action_noise} rad" if ep.action_noise else
                   f" driven by {cfg.policy_source}" if ep.policy_driven else "")
            if how:
                how += f", {cfg.noise_retries + 1} tries"
            fix = (" or a smaller --action-noise" if ep.action_noise else
                   " or a smaller --policy-share" if ep.policy_driven else "")
            raise RuntimeError(
                f"the scripted expert failed a {ep.motion} episode at layout "
                f"{ep.layout.to_dict()} (seed {ep.seed}{how}); nothing was written. Re-run "
                f"with another --seed{fix}, or report it."
            )
        bar.update(1)
        yield Episode(
            motion=ep.motion,
            image=rec["image"],
            joint=rec["joint"],
            action=rec["action"],
            phase=rec["phase"],
            privileged={k: rec[k] for key in PRIVILEGED_KEYS for k in (key, f"{key}_uv")},
            layout=ep.layout.to_dict(),
            seed=ep.seed,
            success=bool(rec["success"]),
        )


def _config_attr(cfg: CollectConfig) -> dict[str, object]:
    """The generating config as stored in the file; the output path is left out so that a
    file's content (and checksum) does not depend on where it was written."""
    return {k: (list(v) if isinstance(v, tuple) else v)
            for k, v in dataclasses.asdict(cfg).items() if k != "out"}


def sim_source_hash() -> str:
    """SHA-256 (16 hex) of the simulator's source: a changed scene, expert or layout set makes
    an existing dataset stale even when the config is the same."""
    h = hashlib.sha256()
    for name in _SIM_SOURCES:
        h.update((Path(__file__).parent / name).read_bytes())
    return h.hexdigest()[:16]


def is_up_to_date(cfg: CollectConfig) -> bool:
    """True when ``cfg.out`` is a readable dataset of this schema made from the same config,
    MuJoCo version and simulator source."""
    try:
        attrs = read_attrs(cfg.out)
    except DatasetError:
        return False
    return (attrs.get("config") == _config_attr(cfg)
            and attrs.get("mujoco_version") == mujoco.__version__
            and attrs.get("sim_source_hash") == sim_source_hash())


def collect(cfg: CollectConfig, progress: bool = True, skip_existing: bool = False,
            policy_drive: PolicyDrive | None = None,
            tries: dict[int, int] | None = None) -> Path:
    """Collect the dataset described by ``cfg``; returns the written path.

    With ``skip_existing`` an up-to-date file (same config, schema and MuJoCo) is kept as is.
    ``policy_drive`` drives the policy-driven episodes (``cfg.policy_demos_per_layout``);
    ``tries``, if given, receives {number of tries: policy-driven episodes that took it}.
    """
    cfg.validate()
    if cfg.policy_demos_per_layout and policy_drive is None:
        raise ValueError("policy_demos_per_layout > 0 needs a policy_drive (dava-dagger builds "
                         "it from a checkpoint)")
    if skip_existing and is_up_to_date(cfg):
        return Path(cfg.out)
    plan = _episode_plan(cfg)
    first = plan["train"][0].layout
    env = ToolUseEnv(first, image_size=(cfg.image_size, cfg.image_size))
    attrs = {
        "mujoco_version": mujoco.__version__,
        "sim_source_hash": sim_source_hash(),
        "control_hz": round(1.0 / CONTROL_DT),
        "physics_dt": PHYSICS_DT,
        "image_height": cfg.image_size,
        "image_width": cfg.image_size,
        "camera": env.camera_info(),
        "config": _config_attr(cfg),
        "seed": cfg.seed,
        "phase_names": list(PHASES),
        "joint_names": [f"arm_{i}" for i in range(7)] + ["gripper_opening"],
    }
    total = sum(len(p) for p in plan.values())
    try:
        with tqdm(total=total, desc="collect", unit="ep", disable=not progress) as bar:
            return write_dataset(
                cfg.out, attrs,
                {split: _run(p, env, cfg, bar, policy_drive, tries if tries is not None else {})
                 for split, p in plan.items()}
            )
    finally:
        env.close()


def build_parser(prog: str = "dava-collect", description: str | None = None
                 ) -> argparse.ArgumentParser:
    """The collection options (``dava-dagger`` adds its own to these)."""
    d = CollectConfig()
    p = argparse.ArgumentParser(prog=prog, description=description or __doc__.split("\n")[0])
    p.add_argument("--out", type=Path, default=d.out, help=f"output HDF5 file ({d.out})")
    p.add_argument("--seed", type=int, default=d.seed)
    p.add_argument("--image-size", type=int, default=d.image_size)
    p.add_argument("--jitter", type=float, default=d.jitter, help="position noise [m]")
    p.add_argument("--val-per-motion", type=int, default=d.val_per_motion)
    p.add_argument("--motions", nargs="+", default=list(d.motions), help=", ".join(MOTIONS))
    p.add_argument("--limit", type=int, default=d.limit,
                   help="train layouts per motion (0 = all 12)")
    p.add_argument("--demos-per-layout", type=int, default=d.demos_per_layout,
                   help=f"demonstrations per training layout ({d.demos_per_layout})")
    p.add_argument("--action-noise", type=float, default=d.action_noise,
                   help=f"DART noise on the executed arm command [rad] ({d.action_noise})")
    p.add_argument("--allow-failures", action="store_true",
                   help="keep episodes the expert failed (flagged success=False)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--skip-existing", action="store_true",
                   help="keep an existing file made from the same config")
    return p


def config_from_args(a: argparse.Namespace, **extra: object) -> CollectConfig:
    """The :class:`CollectConfig` of parsed :func:`build_parser` options (``extra`` adds
    fields)."""
    return CollectConfig(out=a.out, seed=a.seed, image_size=a.image_size, jitter=a.jitter,
                         val_per_motion=a.val_per_motion, limit=a.limit, motions=tuple(a.motions),
                         demos_per_layout=a.demos_per_layout, action_noise=a.action_noise,
                         require_success=not a.allow_failures, **extra)  # type: ignore[arg-type]


def _parse(argv: list[str] | None) -> tuple[CollectConfig, argparse.Namespace]:
    a = build_parser().parse_args(argv)
    return config_from_args(a), a


def main(argv: list[str] | None = None) -> int:
    cfg, args = _parse(argv)
    fresh = not is_up_to_date(cfg)
    try:
        path = collect(cfg, progress=not args.quiet, skip_existing=args.skip_existing)
    except (ValueError, DatasetError, RuntimeError) as exc:
        print(f"dava-collect: error: {exc}", file=sys.stderr)
        return 2
    print(f"dava-collect: {'kept up-to-date' if args.skip_existing and not fresh else 'wrote'} "
          f"{path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
