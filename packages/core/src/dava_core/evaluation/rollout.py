"""Closed-loop MuJoCo rollouts: the evaluator behind Table I (DESIGN, "Evaluation protocol").

At every control step the policy sees the 64x64 head-camera image and the current joints of
every trial of a batch (ONE ``policy.step`` call for the batch), predicts the next joint
targets, and each trial's :class:`dava_sim.env.ToolUseEnv` applies them (one 10 Hz step).
Success is the simulator's own verdict (:mod:`dava_sim.success`, the predicates the scripted
expert is checked with), judged at the final frame; :mod:`dava_core.evaluation.rollout_outcome`
adds a failure reason.

::

    result = evaluate(policy, layouts, "picking")            # one motion, any layouts
    result = run_protocol(policy, seed=0, out_dir="eval/")   # 30 + 30 + 30 seeded trials
    result.metrics()   # {"success/picking/count": 29.0, ".../trials": 30.0, ".../rate": ...}
    result.write_csv("trials.csv")

Both are pure functions of (policy, layouts, horizon): no global state, nothing logged; the
caller (training's evaluation after fit, ``dava-eval``) decides where results go.

Horizons: ``round(1.2 x demonstration length)`` control steps, i.e. 72 / 72 / 144 for
picking / dragging / consecutive (demonstrations: 60 / 60 / 120 frames); the same margin as
``eval.horizon_margin`` in the Hydra config.

Evaluation layouts (``protocol_layouts``): ``dava_sim.layouts.sample_test_layouts`` with seed
``EVAL_SEED_OFFSET + 100 * seed + motion index`` = 500000 + ..., for ``0 <= seed < 4000``.
Training layouts are the fixed positions of ``training_layouts`` (plus jitter), which every
sampled test position keeps >= 3 cm away from; validation layouts use seeds
``900000 + 100 * seed + motion index`` (``dava_sim.collect.VAL_SEED_OFFSET``), so the two
seed ranges never meet.

Policies that need the simulator (the scripted expert) implement the bind hook
(:class:`EnvBoundPolicy`); a policy with ``needs_images = False`` gets black images and the
envs skip rendering (videos still render).
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np
from dava_sim.env import ToolUseEnv
from dava_sim.expert import EPISODE_LENGTH
from dava_sim.layouts import MOTIONS, Layout, LayoutError, sample_test_layouts, validate_layout
from tqdm.auto import tqdm

from dava_core.evaluation.attention_record import AttentionRecorder
from dava_core.evaluation.policy import Policy
from dava_core.evaluation.results import EvalResult, TrialRecord
from dava_core.evaluation.rollout_outcome import OutcomeMonitor
from dava_core.evaluation.rollout_video import VIDEO_SIZE, TrialVideo

JOINT_DIM = 8  # 7 arm angles [rad] + gripper opening [m]
DEFAULT_IMAGE_SIZE = (64, 64)  # (H, W) for a policy that does not say (the expert)
HORIZON_MARGIN = 1.2
EVAL_SEED_OFFSET = 500_000
_SEED_STRIDE = 100  # seeds of one protocol seed: offset + stride * seed + motion index
MAX_PROTOCOL_SEED = 4000  # 500000 + 100 * 4000 = 900000, where validation seeds begin
STATE_PREFIX = "state/"


def default_horizon(motion: str, margin: float = HORIZON_MARGIN) -> int:
    """Control steps of a trial: ``round(margin x demonstration frames)`` (72 / 72 / 144)."""
    if motion not in MOTIONS:
        raise ValueError(f"unknown motion {motion!r}; valid motions: {', '.join(MOTIONS)}")
    return int(round(margin * EPISODE_LENGTH[motion]))


def eval_layout_seed(seed: int, motion: str) -> int:
    """Layout-sampler seed of ``motion`` for protocol seed ``seed`` (see module doc)."""
    if not 0 <= seed < MAX_PROTOCOL_SEED:
        raise ValueError(f"evaluation seed {seed}: use 0 <= seed < {MAX_PROTOCOL_SEED} (larger "
                         "seeds would reach the validation layouts' seed range)")
    if motion not in MOTIONS:
        raise ValueError(f"unknown motion {motion!r}; valid motions: {', '.join(MOTIONS)}")
    return EVAL_SEED_OFFSET + _SEED_STRIDE * seed + MOTIONS.index(motion)


def protocol_layouts(seed: int, n_trials: int = 30,
                     motions: Sequence[str] = MOTIONS) -> dict[str, list[Layout]]:
    """The seeded, untrained evaluation layouts of each motion (``n_trials`` each)."""
    return {m: sample_test_layouts(m, n_trials, seed=eval_layout_seed(seed, m)) for m in motions}


@runtime_checkable
class EnvBoundPolicy(Protocol):
    """A privileged policy (e.g. :class:`dava_core.evaluation.expert_policy.ExpertPolicy`): the
    evaluator calls ``bind(envs, motion)`` with the batch's freshly reset envs, then
    ``reset(len(envs))``."""

    def bind(self, envs: Sequence[ToolUseEnv], motion: str) -> None: ...


# ---------------------------------------------------------------------------------- results


def check_layouts(layouts: Sequence[Layout], what: str = "layouts") -> list[Layout]:
    """Every layout simulable (``validate_layout``), else :class:`LayoutError` naming it."""
    layouts = list(layouts)
    if not layouts:
        raise LayoutError(f"{what}: no layouts to evaluate")
    for i, lay in enumerate(layouts):
        if not isinstance(lay, Layout):
            raise LayoutError(f"{what}[{i}]: expected a dava_sim Layout, got {type(lay).__name__}")
        try:
            validate_layout(lay)
        except LayoutError as exc:
            raise LayoutError(f"{what}[{i}]: {exc}") from exc
    return layouts


def check_policy(policy: Policy) -> None:
    """The policy drives this robot: ``reset``/``step`` present, ``joint_dim`` (if any) == 8."""
    for name in ("reset", "step"):
        if not callable(getattr(policy, name, None)):
            raise TypeError(f"{type(policy).__name__} is not a Policy: no {name}() method")
    jd = getattr(policy, "joint_dim", None)
    if jd is not None and int(jd) != JOINT_DIM:
        raise ValueError(f"the policy predicts {jd} joints, the robot has {JOINT_DIM} "
                         "(7 arm angles + gripper opening); use a checkpoint trained on this "
                         "robot's dataset")


def _check_output(next_joint: Any, batch: int, step: int) -> np.ndarray:
    arr = np.asarray(next_joint)
    if arr.shape != (batch, JOINT_DIM):
        raise ValueError(f"policy.step returned joints of shape {arr.shape} at step {step}, "
                         f"expected ({batch}, {JOINT_DIM})")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"policy.step returned non-finite joints at step {step}")
    return arr.astype(np.float64)


# ---------------------------------------------------------------------------------- evaluate


# on_step(t, trial indices of the batch, its envs, their outcome monitors): see evaluate()
StepHook = Callable[[int, Sequence[int], Sequence[ToolUseEnv], Sequence[OutcomeMonitor]], None]


def evaluate(
    policy: Policy,
    layouts: Sequence[Layout],
    motion: str,
    horizon: int | None = None,
    batch_size: int = 30,
    video_dir: str | Path | None = None,
    videos_per_motion: int = 2,
    record_states: str | Path | None = None,
    progress: bool = True,
    image_size: tuple[int, int] | None = None,
    video_size: int = VIDEO_SIZE,
    on_step: StepHook | None = None,
) -> EvalResult:
    """Run ``policy`` closed loop from every layout for ``horizon`` control steps.

    Trials advance ``batch_size`` at a time, one env per trial, one ``policy.step`` per
    control step for the whole batch: image uint8 (B,H,W,3) with (H,W) = ``image_size`` (None:
    the policy's own ``image_size``, the size its checkpoint was trained on, else 64x64), joint
    float32 (B,8) raw -> next joint targets (B,8) raw. ``horizon`` None:
    :func:`default_horizon`. With ``video_dir``, the first ``videos_per_motion`` trials are
    written to ``<video_dir>/<motion>_trial<k>.mp4`` (``horizon + 1`` frames of
    ``video_size``^2, attention points from ``info["coords"]`` (B,N,2) over the heads'
    ``info["heatmaps"]`` (B,N,h,w) when the policy gives them). With
    ``record_states``, every ``info`` key starting with ``state/`` and the attention record
    (:mod:`dava_core.evaluation.attention_record`: head coordinates, targets' projections, motion
    segment) are saved to that compressed ``.npz`` as (trials, horizon, ...) arrays, with
    ``layout_index`` (trials,). ``on_step(t, trial indices, envs, monitors)`` is called at
    every control step t of every batch, after the outcome monitors have seen the scene and
    before the policy acts (an analysis that reads the scene at a given step).

    Raises :class:`LayoutError` / ``ValueError`` / ``TypeError`` on bad layouts, motion,
    horizon or policy before any trial runs.
    """
    t_start = time.perf_counter()
    if motion not in MOTIONS:
        raise ValueError(f"unknown motion {motion!r}; valid motions: {', '.join(MOTIONS)}")
    layouts = check_layouts(layouts, f"{motion} layouts")
    check_policy(policy)
    horizon = default_horizon(motion) if horizon is None else int(horizon)
    if horizon < 1:
        raise ValueError(f"horizon={horizon}: must be >= 1 control step")
    if batch_size < 1:
        raise ValueError(f"batch_size={batch_size}: must be >= 1")
    n = len(layouts)
    n_videos = min(max(int(videos_per_motion), 0), n) if video_dir is not None else 0
    needs_images = bool(getattr(policy, "needs_images", True))
    bind = policy.bind if isinstance(policy, EnvBoundPolicy) else None

    image_size = tuple(image_size or getattr(policy, "image_size", DEFAULT_IMAGE_SIZE))
    records: list[TrialRecord] = []
    videos: list[Path] = []
    states: dict[str, list[np.ndarray]] = {}
    timing: dict[str, list[float]] = {k: [] for k in ("policy", "physics", "render", "video",
                                                      "batch")}
    pool: list[ToolUseEnv] = []
    bar = tqdm(total=n * horizon, desc=f"eval {motion}", unit="step", disable=not progress,
               leave=False)
    try:
        for start in range(0, n, batch_size):
            idx = list(range(start, min(start + batch_size, n)))
            while len(pool) < len(idx):
                pool.append(ToolUseEnv(layouts[idx[len(pool)]], image_size=image_size,
                                       render=False))
            envs = pool[:len(idx)]
            for env, i in zip(envs, idx, strict=True):
                env.reset(layouts[i])
            recs, vids, st = _run_batch(policy, envs, idx, motion, horizon, bind, needs_images,
                                        n_videos, video_dir, video_size,
                                        record_states is not None, timing, bar, on_step)
            records += [_record(motion, i, layouts[i], horizon, o, env, v)
                        for i, o, env, v in zip(idx, *recs, strict=True)]
            videos += vids
            for k, v in st.items():
                states.setdefault(k, []).append(v)
            bar.set_postfix(success=f"{sum(r.success for r in records)}/{len(records)}")
    finally:
        bar.close()
        for env in pool:
            env.close()

    saved: dict[str, Path] = {}
    if record_states is not None:
        saved[motion] = _save_states(record_states, states, [r.layout_index for r in records])
    return EvalResult(records=records, horizons={motion: horizon}, videos=videos, states=saved,
                      timing={k: np.asarray(v) for k, v in timing.items()},
                      wall_s=time.perf_counter() - t_start)


def _run_batch(policy: Policy, envs: list[ToolUseEnv], idx: list[int], motion: str,
               horizon: int, bind: Any, needs_images: bool, n_videos: int,
               video_dir: str | Path | None, video_size: int, want_states: bool,
               timing: dict[str, list[float]], bar: Any, on_step: StepHook | None = None
               ) -> tuple[tuple[list[Any], list[ToolUseEnv], list[str | None]], list[Path],
                          dict[str, np.ndarray]]:
    """Advance one batch of freshly reset envs for ``horizon`` steps (see :func:`evaluate`)."""
    b = len(envs)
    if bind is not None:
        bind(envs, motion)
    policy.reset(b)
    monitors = [OutcomeMonitor(motion) for _ in envs]
    h, w = envs[0].image_size
    images = np.zeros((b, h, w, 3), np.uint8)
    vdir = Path(video_dir) if video_dir is not None else None
    recorders = {j: TrialVideo(vdir / f"{motion}_trial{i:03d}.mp4", video_size)
                 for j, i in enumerate(idx) if vdir is not None and i < n_videos}
    step_states: dict[str, list[np.ndarray]] = {}
    record = AttentionRecorder(b) if want_states else None

    def render_images() -> None:
        if needs_images:
            for j, env in enumerate(envs):
                images[j] = env.render()

    t0 = time.perf_counter()
    render_images()
    t_render = time.perf_counter() - t0
    for t in range(horizon):
        for mon, env in zip(monitors, envs, strict=True):
            mon.update(env)
        if on_step is not None:
            on_step(t, idx, envs, monitors)
        joints = np.stack([env.joint() for env in envs]).astype(np.float32)
        t0 = time.perf_counter()
        out, info = policy.step(images, joints)
        t1 = time.perf_counter()
        target = _check_output(out, b, t)
        coords = info.get("coords") if isinstance(info, Mapping) else None
        heat = info.get("heatmaps") if isinstance(info, Mapping) else None
        for j, rec in recorders.items():
            rec.add(envs[j].render(video_size, video_size),
                    None if coords is None else np.asarray(coords)[j],
                    None if heat is None else np.asarray(heat)[j])
        if record is not None:
            record.add(envs, info)
            for k, v in info.items():
                if k.startswith(STATE_PREFIX):
                    step_states.setdefault(k, []).append(np.asarray(v).copy())
        t2 = time.perf_counter()
        for j, env in enumerate(envs):
            env.step(target[j])
        t3 = time.perf_counter()
        render_images()
        t4 = time.perf_counter()
        for key, val in (("policy", t1 - t0), ("video", t2 - t1), ("physics", t3 - t2),
                         ("render", t_render), ("batch", b)):
            timing[key].append(val)
        t_render = t4 - t3
        bar.update(b)
    outcomes = [mon.finish(env) for mon, env in zip(monitors, envs, strict=True)]
    videos: list[Path] = []
    names: list[str | None] = [None] * b
    for j, rec in recorders.items():
        o = outcomes[j]
        videos.append(rec.finish(envs[j].render(video_size, video_size), o.success,
                                 o.failure_reason))
        names[j] = str(videos[-1])
    states = {k: np.stack(v, axis=1) for k, v in step_states.items()}  # (B, T, ...)
    if record is not None:
        states.update(record.arrays())
    return (outcomes, list(envs), names), videos, states


def _record(motion: str, i: int, layout: Layout, horizon: int, o: Any, env: ToolUseEnv,
            video: str | None) -> TrialRecord:
    return TrialRecord(
        motion=motion, trial=i, layout_index=i, layout=layout.to_dict(), success=o.success,
        steps=horizon, first_success_step=o.first_success_frame,
        failure_reason=o.failure_reason,
        object_pos=tuple(float(v) for v in o.object_pos),  # type: ignore[arg-type]
        object_quat=tuple(float(v) for v in o.object_quat),  # type: ignore[arg-type]
        object_grasped_ever=o.object_grasped_ever, object_picked_ever=o.object_picked_ever,
        tool_grasped_ever=o.tool_grasped_ever, tool_held_at_end=o.tool_held_at_end,
        reached_close_ever=o.reached_close_ever, events=list(env.event_log),
        mujoco_warnings=env.warnings(), video=video,
        first_close=o.first_close, pick_close=o.pick_close,
    )


def _save_states(path: str | Path, states: dict[str, list[np.ndarray]],
                 layout_index: list[int]) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    arrays = {k: np.concatenate(v, axis=0) for k, v in states.items()}
    np.savez_compressed(path, layout_index=np.asarray(layout_index),
                        **arrays)  # type: ignore[arg-type]  # numpy stubs: **kwds as bool
    return path if path.suffix == ".npz" else path.with_name(path.name + ".npz")


# ---------------------------------------------------------------------------------- protocol


def run_protocol(
    policy: Policy,
    seed: int,
    n_trials: int = 30,
    motions: Sequence[str] = MOTIONS,
    layouts: Mapping[str, Sequence[Layout]] | None = None,
    horizons: Mapping[str, int] | None = None,
    batch_size: int = 30,
    out_dir: str | Path | None = None,
    videos_per_motion: int = 2,
    record_states: bool = False,
    progress: bool = True,
    image_size: tuple[int, int] | None = None,
) -> EvalResult:
    """The DESIGN protocol: ``n_trials`` seeded untrained layouts per motion, each evaluated.

    ``layouts``: per-motion layout sets to use instead of the seeded ones (e.g. from
    ``dava_sim.layouts.load_layouts``); ``horizons``: per-motion overrides of
    :func:`default_horizon`. With ``out_dir``: ``trials.csv``, ``metrics.json``,
    ``videos/<motion>_trial<k>.mp4`` and (``record_states``) ``states_<motion>.npz``.
    Every motion's layouts are checked before the first trial runs.
    """
    unknown = [m for m in motions if m not in MOTIONS]
    if unknown:
        raise ValueError(f"unknown motion(s) {unknown}; valid motions: {', '.join(MOTIONS)}")
    check_policy(policy)
    if layouts is None:
        sets = protocol_layouts(seed, n_trials, motions)
    else:
        missing = [m for m in motions if m not in layouts]
        if missing:
            raise ValueError(f"no layouts given for motion(s) {missing}")
        sets = {m: check_layouts(layouts[m], f"{m} layouts") for m in motions}
    out = Path(out_dir) if out_dir is not None else None
    results = []
    for m in motions:
        results.append(evaluate(
            policy, sets[m], m, horizon=(horizons or {}).get(m), batch_size=batch_size,
            video_dir=out / "videos" if out is not None else None,
            videos_per_motion=videos_per_motion,
            record_states=out / f"states_{m}.npz" if out is not None and record_states else None,
            progress=progress, image_size=image_size))
    result = EvalResult.concat(results)
    if out is not None:
        result.write_csv(out / "trials.csv")
        (out / "metrics.json").write_text(json.dumps(result.metrics(), indent=1))
    return result
