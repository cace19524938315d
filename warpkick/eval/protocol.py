"""The evaluation protocols (paper: Evaluations), every trial a world of one batched env.

- `grid`: the ball at each point of a 9 x 9 grid over [-1.5, 6.5] x [-4, 4] (1 m steps), `trials`
  random robot starts per point (0.5-2 m from the ball, any heading), as in the kick task.
- `real`: the paper's five real-world ball positions (given relative to the goal centre), the robot
  6.5 m in front of the goal facing it, 3 trials each, on the RoboCup Kid-Size field the paper's
  robot played on (9 x 6 m) rather than the Adult-Size one of training.
- `chase`: the chase task's own starts (ball anywhere in the ball region, robot 0.5-4 m away, any
  heading); what counts is reaching within 0.5 m of the ball inside 10 s, and falls.

A trial ends at its first fall, when the ball leaves the field, or after `episode_s` (no pushes, no
ball disturbances; the robot's dynamics are nominal unless `randomize`; the actuation delay is the
one the policy was trained with, always). A fixed seed gives the same trials, for a teacher and for a
student of it alike (the student's run inherits its teacher's task, scene and physics), so their rows
compare. The policy acts deterministically (the Gaussian's mean), on the observation group its stage
reads: a teacher the true state (`teacher`), a student its history of noisy perception (`history`,
which needs `--noisy-perception`, so every result says which it measured; teachers beside a student
in one evaluation still read the true state).
"""

from __future__ import annotations

import dataclasses
import time
import typing
from typing import Literal

import numpy as np
import torch
import warp as wp

from warpkick import stages
from warpkick.common import policy as policies
from warpkick.common.checkpoint import CheckpointError, load_checkpoint
from warpkick.common.grid import GRID_ROBOT_ANNULUS, GRID_STEP, GRID_X, GRID_Y, KICK_TRIAL_S, grid_positions
from warpkick.common.real_world import KID_SIZE_FIELD, REAL_WORLD_BALLS, REAL_WORLD_ROBOT_DISTANCE
from warpkick.config import PerceptionConfig, SelfCollisions, StageConfig
from warpkick.eval import metrics
from warpkick.eval.report import option_value
from warpkick.kernels import evaluation, rewards
from warpkick.render.record import Recorder
from warpkick.sim.core import resolve_device
from warpkick.sim.env import StrikerEnv


IDLE_EVERY = 10
"""Control steps between telling the env which trials have finished (C MuJoCo then stops stepping them)."""


def optional_fields(cls: type, name: str) -> type:
    """A dataclass with the fields of `cls`, each None unless given: overrides of some of its values."""
    hints = typing.get_type_hints(cls)
    return dataclasses.make_dataclass(name, [(f.name, hints[f.name] | None, dataclasses.field(default=None))
                                             for f in dataclasses.fields(cls)])


PerceptionOverrides = optional_fields(PerceptionConfig, "PerceptionOverrides")
"""`PerceptionConfig`'s fields, each optional: a student's perception changed at evaluation."""


def perception_overrides(cfg: EvalConfig) -> dict:
    """The perception fields the evaluation sets (`--perception.<field>`), by name."""
    return {k: v for k, v in dataclasses.asdict(cfg.perception).items() if v is not None}


@dataclasses.dataclass
class EvalConfig:
    checkpoint: str = ""
    """The checkpoint to evaluate."""
    compare: tuple[str, ...] = ()
    """More checkpoints evaluated with the same trials and put side by side in summary.md."""
    protocol: Literal["grid", "real", "chase"] = "grid"
    grid_x: tuple[float, float] = GRID_X
    grid_y: tuple[float, float] = GRID_Y
    grid_step: float = GRID_STEP
    trials: int = 50
    """Trials per ball position (grid), or in all (chase); the real-world protocol uses 3."""
    episode_s: float = KICK_TRIAL_S
    """Time limit of a trial [s] (chase: 10 s, the criterion's horizon)."""
    seed: int = 0
    noisy_perception: bool = False
    """Evaluate students (distill), which act from the noisy, 10 Hz, field-of-view-limited ball and the
    noisy goal: required when a checkpoint is a student, refused when none is; teachers compared with a
    student read the true state (as they were trained to)."""
    randomize: bool = False
    """Domain-randomize the robot's dynamics as in training (pushes stay off)."""
    device: str = "auto"
    backend: Literal["auto", "mujoco_warp", "mujoco"] = "auto"
    """The physics backend of the evaluation (`sim.backend`): auto is mujoco_warp on CUDA, C MuJoCo on a CPU."""
    out: str = ""
    """Output folder; default: eval-<protocol> beside the (first) checkpoint."""
    kick_speed: float = evaluation.KICK_SPEED
    """Ball speed [m/s] that marks a kick when reached within `touch_window` steps of a touch."""
    touch_window: int = evaluation.TOUCH_WINDOW
    near_distance: float = rewards.NEAR_BALL_DISTANCE
    """Energy is counted while the robot is within this distance [m] of the ball (paper: 0.5 m)."""
    perception: PerceptionOverrides = dataclasses.field(default_factory=PerceptionOverrides)
    """A student's perception in the trials, field by field (`warpkick.config.PerceptionConfig`), e.g.
    `--perception.c-vel 20` (half the velocity noise) or `--perception.ball-rate-hz 50`; a field not given
    keeps the value the student trained with. For students only (teachers read the true state)."""
    mjcf: str = ""
    """Run the trials on this T1 MJCF (sim-to-sim on the maker's `T1_serial.xml`, or yours) instead of warpkick's
    model, with the scene, ball and goals around it (`sim.robot_mjcf`); '' is the checkpoint's model."""
    self_collisions: SelfCollisions | None = None
    """The robot's self-contacts in the trials (`sim.self_collisions`: full, legs, listed, none); default: the
    checkpoint's (runs saved before the option existed: listed)."""
    video: int = 0
    """Render this many trials of the (first) checkpoint, one after another, to trials.mp4 (the renderer
    of `python -m warpkick.play`, which shows one trial with more options)."""


def eval_flags(c: dict) -> str:
    """The options that made an evaluation (its metrics.json `config`), as `python -m warpkick.eval` takes
    them: only those its protocol reads."""
    flags = f"--protocol {c['protocol']} --episode-s {c['episode_s']:g}"
    if c["protocol"] == "grid":
        flags += f" --trials {c['trials']} --grid-step {c['grid_step']:g}"
    elif c["protocol"] == "chase":
        flags += f" --trials {c['trials']}"
    flags += f" --seed {c['seed']}" + (" --noisy-perception" if c.get("noisy_perception") else "")
    flags += "".join(f" --perception.{k.replace('_', '-')} {option_value(v)}"
                     for k, v in (c.get("perception") or {}).items() if v is not None)
    flags += f" --mjcf {c['mjcf']}" if c.get("mjcf") else ""
    return flags + (f" --self-collisions {c['self_collisions']}" if c.get("self_collisions") else "")


@dataclasses.dataclass
class Trials:
    """Where each trial starts: per world, the ball (and for `real` the robot pose)."""

    ball_xy: np.ndarray  # (n, 2)
    robot_pose: np.ndarray | None  # (n, 3) x, y, yaw, or None: drawn around the ball
    position: np.ndarray  # (n,) index of the ball position
    positions: np.ndarray  # (npos, 2)
    grid_shape: tuple[int, int] | None  # (nx, ny) for the grid


def make_trials(cfg: EvalConfig, stage_cfg: StageConfig) -> Trials:
    half_l, half_w = stage_cfg.scene.field_length / 2, stage_cfg.scene.field_width / 2
    if cfg.trials < 1:
        raise ValueError("trials must be >= 1")
    if cfg.protocol == "grid":
        (x0, x1), (y0, y1) = cfg.grid_x, cfg.grid_y
        if cfg.grid_step <= 0 or x0 > x1 or y0 > y1:
            raise ValueError(f"grid x {cfg.grid_x}, y {cfg.grid_y}, step {cfg.grid_step} is not a valid grid")
        if x0 < -half_l or x1 > half_l or y0 < -half_w or y1 > half_w:
            raise ValueError(f"grid x {cfg.grid_x}, y {cfg.grid_y} leaves the {stage_cfg.scene.field_length} x "
                             f"{stage_cfg.scene.field_width} m field (x in +-{half_l}, y in +-{half_w})")
        positions, shape = grid_positions(cfg.grid_x, cfg.grid_y, cfg.grid_step)
        position = np.repeat(np.arange(len(positions)), cfg.trials)
        return Trials(positions[position], None, position, positions, shape)
    if cfg.protocol == "real":
        goal_x = stage_cfg.scene.goal_x
        positions = np.array([(goal_x - d, y) for d, y in REAL_WORLD_BALLS], dtype=np.float32)
        position = np.repeat(np.arange(len(positions)), 3)
        robot = np.tile(np.array([goal_x - REAL_WORLD_ROBOT_DISTANCE, 0.0, 0.0], np.float32), (len(position), 1))
        return Trials(positions[position], robot, position, positions, None)
    position = np.zeros(cfg.trials, dtype=np.int64)
    return Trials(np.zeros((cfg.trials, 2), np.float32), None, position, np.zeros((1, 2), np.float32), None)


def protocol_stage_config(cfg: EvalConfig, ckpt: dict) -> StageConfig:
    """The checkpoint's own training config (same dt, gains, action scale, delay) on the protocol's field."""
    stage_cfg = StageConfig.from_dict(ckpt["config"])
    if cfg.protocol == "real":
        stage_cfg.scene = dataclasses.replace(stage_cfg.scene, **KID_SIZE_FIELD)
        # the trials place the ball; the task's training region only has to lie inside the smaller field
        half_l, half_w = stage_cfg.scene.field_length / 2, stage_cfg.scene.field_width / 2
        (x0, x1), (y0, y1) = stage_cfg.task.ball_region_x, stage_cfg.task.ball_region_y
        stage_cfg.task.ball_region_x = (max(x0, -half_l), min(x1, half_l))
        stage_cfg.task.ball_region_y = (max(y0, -half_w), min(y1, half_w))
    return stage_cfg


def eval_stage_config(cfg: EvalConfig, base: StageConfig, nworld: int) -> StageConfig:
    """`base` (a `protocol_stage_config`) set up for evaluation: no pushes, trials end by themselves."""
    stage_cfg = StageConfig.from_dict(base.to_dict())
    stage_cfg.sim.nworld = nworld
    stage_cfg.sim.device = resolve_device(cfg.device)
    stage_cfg.sim.backend = cfg.backend
    stage_cfg.sim.robot_mjcf = cfg.mjcf or stage_cfg.sim.robot_mjcf
    stage_cfg.sim.self_collisions = cfg.self_collisions or stage_cfg.sim.self_collisions
    stage_cfg.perception = dataclasses.replace(stage_cfg.perception, **perception_overrides(cfg))
    stage_cfg.runner.seed = cfg.seed
    stage_cfg.task.episode_length_s = cfg.episode_s + 1.0  # trials end by themselves; no time-out resets
    stage_cfg.task.ball_push_interval_s = 0.0
    stage_cfg.randomization.enabled = cfg.randomize
    stage_cfg.randomization.push_interval_s = 0.0
    if cfg.protocol == "chase":
        stage_cfg.task.robot_annulus = (0.5, 4.0)
    else:
        stage_cfg.task.robot_annulus = GRID_ROBOT_ANNULUS
    return stage_cfg


def check_perception(cfg: EvalConfig, checkpoint_stages: dict[str, str]) -> None:
    """Refuse a student (of the checkpoints' path -> stage) without --noisy-perception, and
    --noisy-perception with no student to apply to."""
    students = {path: stage for path, stage in checkpoint_stages.items() if stages.stage(stage).noisy_perception}
    for path, stage in students.items():
        if not cfg.noisy_perception:
            raise CheckpointError(f"{path} is a {stage!r} student, which acts from noisy perception: pass "
                                  "--noisy-perception")
    if perception_overrides(cfg) and not cfg.noisy_perception:
        raise CheckpointError(f"--perception.{next(iter(perception_overrides(cfg))).replace('_', '-')} changes what "
                              "a student sees: it needs a student checkpoint and --noisy-perception (teachers read "
                              "the true state)")
    if cfg.noisy_perception and not students:
        raise CheckpointError(f"{', '.join(checkpoint_stages)}: teachers, which observe the true ball and goal; "
                              "--noisy-perception needs a student checkpoint (stage distill); evaluate teachers "
                              "without it")


def evaluated_policy(path: str, device: torch.device) -> tuple[dict, torch.nn.Module, str]:
    """The checkpoint, its deterministic policy on `device` and the observation group it reads."""
    ckpt = load_checkpoint(path)
    policy = policies.load_policy(path, stages=tuple(stages.STAGES), purpose="the evaluation")
    return ckpt, policy.module.to(device), stages.stage(ckpt["stage"]).observations["actor"]


def run_trials(path: str, cfg: EvalConfig, record_worlds: int = 0) -> dict:
    """Evaluate one checkpoint; returns the per-trial record and what is needed to report it."""
    device = torch.device(resolve_device(cfg.device))
    ckpt, policy, group = evaluated_policy(path, device)
    base = protocol_stage_config(cfg, ckpt)
    trials = make_trials(cfg, base)
    n = len(trials.position)
    stage_cfg = eval_stage_config(cfg, base, n)
    env = StrikerEnv(stage_cfg, history=group == "history")
    if cfg.protocol != "chase":
        env.fix_placements(trials.ball_xy, trials.robot_pose)
    recorder = Recorder(env, record_worlds) if record_worlds else None
    env.reset()
    robot, ball = env.state.task.robot, env.state.task.ball
    start = metrics.start_geometry(robot.base_pos.numpy(), robot.base_quat.numpy(), ball.ball_pos.numpy())
    if recorder:
        recorder.capture()
    record = evaluation.start(n, env.device)
    horizon = env.steps(cfg.episode_s)
    goal = wp.vec2(stage_cfg.scene.goal_x, 0.0)
    t0 = time.time()
    with torch.no_grad():
        for step in range(1, horizon + 1):
            env.step(policy(env.observations[group]))
            core, task = env.state.core, env.state.task
            evaluation.accumulate(task.robot, task.ball, core.actuation, core.contacts, task.episode,
                                  env.scorer.scores.regularization_reward, goal, step,
                                  stage_cfg.sim.control_dt, cfg.kick_speed, cfg.touch_window, cfg.near_distance, record)
            if recorder:
                recorder.capture()
            if env.skips_idle_worlds and step % IDLE_EVERY == 0:  # on a GPU, no host read for nothing
                finished = record.numpy()[:, evaluation.ACTIVE] == 0
                finished[:record_worlds] = False  # a recording goes on to its end
                env.idle_worlds(finished)
            if step % 50 == 0:
                active = int(record.numpy()[:, evaluation.ACTIVE].sum())
                rate = step * n / (time.time() - t0)
                print(f"[eval] {path}: step {step}/{horizon}, {active}/{n} trials running, "
                      f"{rate / 1e3:.1f}k env steps/s, ETA {(horizon - step) * n / rate:.0f} s", flush=True)
                if active == 0:
                    break
    wall = time.time() - t0
    health, _ = env.read_health()
    return {"record": record.numpy().copy(), "start": start, "trials": trials, "ckpt": ckpt, "stage_cfg": stage_cfg,
            "steps": step, "wall_time_s": wall, "bad_world_steps": health,
            "recording": recorder.recording() if recorder else None, "mjm": env.mjm, "device": str(device)}
