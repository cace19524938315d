"""Sim-to-sim: an exported policy driven by the deploy runtime in the C MuJoCo backend, on the
evaluation's protocols (`warpkick.eval.protocol`), one trial after another on the CPU.

- `chase`: the ball uniform in the task's ball region, the robot 0.5-4 m from it (uniform by area)
  with any heading, the command magnitudes and gait frequency uniform in the trained ranges, the
  actuation delay uniform in `delay_substeps` (default: the trained range). A trial reaches when the
  robot comes within 0.5 m of the ball inside `episode_s` (10 s); it ends at a fall (trunk below the
  task's termination height) or when the ball leaves the field.
- `grid`: the evaluation's grid (`warpkick.common.grid`: the ball at the 9 x 9 points of
  [-1.5, 6.5] x [-4, 4], the robot 0.5-2 m from it, uniform by area, with any heading), `trials` in all:
  every point floor(trials / 81) of them, and one more at trials mod 81 points the seed picks; 20 s.
- `real`: the paper's five ball positions x 3 trials, the robot 6.5 m in front of the goal facing it,
  20 s, on the RoboCup Kid-Size field the paper's robot played on (9 x 6 m, goal 2.6 x 1.2 m), as
  `python -m warpkick.eval --protocol real` has it.

The grid and the real-world protocol measure what the evaluation does (`warpkick.kernels.evaluation`):
success (the whole ball crosses the goal line between the posts and under the crossbar, also in the tick
of a fall), kick accuracy (the cosine between the ball's velocity and the ball->goal direction at the first
tick the ball, free of the robot, moves at >= 0.5 m/s within 10 ticks of a touch), falls, the ball's peak
speed and the mechanical joint power within 0.5 m of the ball. A trial ends at a fall (the trunk below the
task's termination height), when the ball leaves the field, or at the time limit.

A student observes what it would on the robot: the ball through simulated detections and the
runtime's perception transform, the goal through the learned odometry from the known start pose.
The odometry can also run beside a teacher (which sees the true goal) to measure its goal error.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import time
from pathlib import Path
from typing import Literal

import numpy as np

from warpkick.common.checkpoint import current_commit
from warpkick.common.exported import ExportedPolicy
from warpkick.common.grid import GRID_ROBOT_ANNULUS, GRID_STEP, GRID_X, GRID_Y, KICK_TRIAL_S, grid_positions
from warpkick.common.real_world import KID_SIZE_FIELD, REAL_WORLD_BALLS, REAL_WORLD_ROBOT_DISTANCE
from warpkick.config import SceneConfig, SelfCollisions, robot_description
from warpkick.deploy.backends.mujoco_sim import MujocoBackend
from warpkick.deploy.odometry.tracker import GoalTracker
from warpkick.deploy.runtime import Command, ManualClock, Runtime
from warpkick.deploy.trials import (
    CHASE_ROBOT_ANNULUS,
    TrialRecorder,
    annulus_point,
    sample_command,
)

REAL_TRIALS_PER_POSITION = 3


@dataclasses.dataclass
class Sim2SimConfig:
    policy: str
    """Exported policy (.onnx or .pt from `python -m warpkick.learn.policy export`)."""
    protocol: Literal["chase", "grid", "real"] = "chase"
    trials: int = 200
    """Trials in all, chase or grid (grid: floor(N / 81) at every point, one more at N mod 81 points drawn by
    the seed); the real-world protocol always runs 5 positions x 3."""
    episode_s: float = 0.0
    """Trial length [s]; 0 = the protocol's (chase 10 s, grid and real 20 s)."""
    delay_substeps: tuple[int, int] | None = None
    """Actuation delay range [substeps], drawn per trial; default: the range the policy was trained with."""
    odometry: str = ""
    """Exported odometry (.onnx/.pt); a student needs it for its goal input, beside a teacher it is measured."""
    mjcf: str = ""
    """Simulate this T1 MJCF (the maker's `T1_serial.xml`, or yours) instead of warpkick's model, with the scene
    around it (`sim.robot_mjcf`); '' is the model the policy was trained on."""
    self_collisions: SelfCollisions | None = None
    """The robot's self-contacts (`sim.self_collisions`); default: the policy's training config's."""
    detector: Literal["training", "camera"] = "training"
    """A student's simulated ball detector (`backends.mujoco_sim`): 'training', the perception formula it
    was trained with; 'camera', a stereo camera's own errors (`backends.camera_detector`: latency, pixel and
    depth noise, misses), so that the run is not the training formula checked against itself."""
    seed: int = 0
    out: str = ""
    """Output folder (metrics.json, summary.md, logs/); default: sim2sim-<protocol> beside the policy."""
    save_logs: int = 0
    """Save the tick logs of the first N trials to out/logs/."""
    overwrite: bool = False


@dataclasses.dataclass
class TrialSetup:
    robot_pose: tuple[float, float, float]
    ball_xy: tuple[float, float]
    command: Command
    delay_substeps: int
    position: int = 0


def trial_around(rng: np.random.Generator, ball: tuple[float, float], annulus: tuple[float, float], metadata,
                 delay: tuple[int, int], position: int = 0) -> TrialSetup:
    """The robot in `annulus` around the ball with any heading, a command and a delay, drawn in this order."""
    x, y = annulus_point(rng, ball, *annulus)
    robot = (float(x), float(y), rng.uniform(-math.pi, math.pi))
    return TrialSetup(robot, ball, sample_command(rng, metadata), int(rng.integers(delay[0], delay[1] + 1)), position)


def chase_trials(n: int, metadata, delay: tuple[int, int], seed: int) -> list[TrialSetup]:
    task = metadata.training_config().task
    rng = np.random.default_rng(seed)
    return [trial_around(rng, (rng.uniform(*task.ball_region_x), rng.uniform(*task.ball_region_y)),
                         CHASE_ROBOT_ANNULUS, metadata, delay) for _ in range(n)]


def grid_trials(n: int, metadata, delay: tuple[int, int], seed: int) -> list[TrialSetup]:
    """`n` trials over the evaluation's grid points, point by point: n // 81 at each, one more at n % 81
    points drawn by the seed."""
    if n < 1:
        raise ValueError(f"--trials must be >= 1, got {n}")
    positions, _ = grid_positions(GRID_X, GRID_Y, GRID_STEP)
    rng = np.random.default_rng(seed)
    per_point = np.full(len(positions), n // len(positions))
    per_point[rng.permutation(len(positions))[:n % len(positions)]] += 1
    return [trial_around(rng, (float(positions[p][0]), float(positions[p][1])), GRID_ROBOT_ANNULUS, metadata, delay,
                         position=int(p))
            for p in np.repeat(np.arange(len(positions)), per_point)]


def protocol_positions(protocol: str) -> list[tuple[float, float]]:
    """Each position index's ball: the grid's point on the field, the real-world protocol's (distance in front
    of the goal, lateral offset); none for chase."""
    if protocol == "grid":
        return [tuple(map(float, p)) for p in grid_positions(GRID_X, GRID_Y, GRID_STEP)[0]]
    return list(REAL_WORLD_BALLS) if protocol == "real" else []


def real_world_scene(scene: SceneConfig) -> SceneConfig:
    """`scene` on the Kid-Size field of the paper's real-world tests (ball and goals as they were)."""
    return dataclasses.replace(scene, **KID_SIZE_FIELD)


def real_trials(metadata, delay: tuple[int, int], seed: int) -> list[TrialSetup]:
    goal_x = real_world_scene(metadata.training_config().scene).goal_x
    rng = np.random.default_rng(seed)
    robot = (goal_x - REAL_WORLD_ROBOT_DISTANCE, 0.0, 0.0)
    return [TrialSetup(robot, (goal_x - d, y), sample_command(rng, metadata), int(rng.integers(delay[0], delay[1] + 1)),
                       position=i)
            for i, (d, y) in enumerate(REAL_WORLD_BALLS) for _ in range(REAL_TRIALS_PER_POSITION)]


def summarize(trials: list[dict], protocol: str, control_dt: float) -> dict:
    """The evaluation's metrics under its names (`warpkick.eval.metrics`), and for the grid and the real-world
    protocol per ball position."""
    n = len(trials)
    reached = [t for t in trials if t["reach_step"] is not None and t["reach_step"] * control_dt <= 10.0 + 1e-9]
    kicked = [t["kick_cos"] for t in trials if t["kicked"]]
    energy = [t["energy_j"] / (t["near_steps"] * control_dt) for t in trials if t["near_steps"]]
    out = {
        "trials": n, "reach_10s": len(reached) / n, "falls": sum(t["fell"] for t in trials),
        "fall_rate": sum(t["fell"] for t in trials) / n,
        "mean_reach_time_s": float(np.mean([t["reach_step"] * control_dt for t in reached])) if reached else None,
        "success_rate": sum(t["success"] for t in trials) / n,
        "kick_accuracy": float(np.mean(kicked)) if kicked else None, "kick_rate": len(kicked) / n,
        "max_ball_velocity": float(np.mean([t["max_ball_speed"] for t in trials])),
        "energy_j_per_s": float(np.mean(energy)) if energy else None,
        "late_ticks": sum(t["late_ticks"] for t in trials), "missed_ticks": sum(t["missed_ticks"] for t in trials),
        "safety_stops": sum(bool(t["stop_reason"]) for t in trials),
    }
    errors = [t["goal_error_m"] for t in trials if t.get("goal_error_m") is not None]
    if errors:
        out["odometry_goal_error_m"] = {"mean": float(np.mean(errors)), "std": float(np.std(errors))}
    positions = protocol_positions(protocol)
    if positions:
        out["per_position"] = [
            {"ball": list(ball), "trials": len(at), "success": sum(t["success"] for t in at),
             "falls": sum(t["fell"] for t in at)}
            for p, ball in enumerate(positions) if (at := [t for t in trials if t["position"] == p])]
    return out


def run(cfg: Sim2SimConfig, policy: ExportedPolicy, odometry=None, progress=print) -> dict:
    meta = policy.metadata
    stage_cfg = meta.training_config()
    stage_cfg.sim.robot_mjcf = cfg.mjcf or stage_cfg.sim.robot_mjcf
    stage_cfg.sim.self_collisions = cfg.self_collisions or stage_cfg.sim.self_collisions
    if cfg.protocol == "real":
        stage_cfg.scene = real_world_scene(stage_cfg.scene)
    delay = tuple(cfg.delay_substeps or meta.delay_substeps)
    if not 0 <= delay[0] <= delay[1] < meta.substeps:
        raise ValueError(f"delay_substeps {delay} must satisfy 0 <= lo <= hi < substeps = {meta.substeps}")
    episode_s = cfg.episode_s or (10.0 if cfg.protocol == "chase" else KICK_TRIAL_S)
    horizon = int(round(episode_s / meta.control_dt))
    setups = {"chase": lambda: chase_trials(cfg.trials, meta, delay, cfg.seed),
              "grid": lambda: grid_trials(cfg.trials, meta, delay, cfg.seed),
              "real": lambda: real_trials(meta, delay, cfg.seed)}[cfg.protocol]()
    clock = ManualClock()
    student = meta.input_name == "history"
    backend = MujocoBackend(stage_cfg, clock, detector=student, seed=cfg.seed, detector_model=cfg.detector)
    ball_input = goal_input = None
    if student:
        from warpkick.deploy.perception import BallObserver

        if odometry is None:
            raise ValueError(f"the {meta.stage!r} policy observes the goal: give --odometry (an exported odometry)")
        ball_input = BallObserver(backend.camera, stage_cfg.perception, meta.control_dt, stage_cfg.scene.ball_radius)
    tracker = None
    if odometry is not None:
        # beside a teacher the tracker runs too: its estimate is logged, the teacher sees the true goal
        tracker = goal_input = GoalTracker(odometry, goal_xy=(stage_cfg.scene.goal_x, 0.0))
    runtime = Runtime(policy, backend, clock, setups[0].command, ball_input=ball_input, goal_input=goal_input)
    trials, t0 = [], time.time()
    logs_dir = Path(cfg.out) / "logs" if cfg.save_logs else None
    for i, s in enumerate(setups):
        backend.reset(s.robot_pose, s.ball_xy, s.delay_substeps, seed=cfg.seed * 100_003 + i)
        if tracker is not None:
            tracker.start_pose = s.robot_pose
        runtime.reset(s.command)
        recorder = TrialRecorder(backend, horizon)
        stats = runtime.run(horizon + 1, recorder)
        result = {**recorder.result, "position": s.position, "robot_pose": list(s.robot_pose),
                  "ball": list(s.ball_xy), "command": dataclasses.asdict(s.command), "delay_substeps": s.delay_substeps,
                  "late_ticks": stats.late, "missed_ticks": stats.missed, "stop_reason": stats.stop_reason}
        if tracker is not None:
            result["goal_error_m"] = tracker.goal_error(backend.base_pos(), backend.base_quat())
        trials.append(result)
        if logs_dir is not None and i < cfg.save_logs:
            logs_dir.mkdir(parents=True, exist_ok=True)
            runtime.log.save(logs_dir / f"trial-{i:04d}.npz")
        if (i + 1) % 10 == 0 or i + 1 == len(setups):
            rate = (i + 1) / (time.time() - t0)
            s_ = summarize(trials, cfg.protocol, meta.control_dt)
            progress(f"[sim2sim] {cfg.protocol}: {i + 1}/{len(setups)} trials, reach {100 * s_['reach_10s']:.1f} %, "
                     f"success {100 * s_['success_rate']:.1f} %, falls {s_['falls']}, {rate:.2f} trials/s, "
                     f"ETA {(len(setups) - i - 1) / rate:.0f} s", flush=True)
    summary = summarize(trials, cfg.protocol, meta.control_dt)
    return {
        "policy": str(cfg.policy), "stage": meta.stage, "source_checkpoint": meta.source_checkpoint,
        "train_commit": meta.train_commit, "commit": current_commit(), "protocol": cfg.protocol,
        "hardware": f"cpu ({os.cpu_count()} cores), C MuJoCo, one trial at a time", "episode_s": episode_s,
        "delay_substeps": list(delay), "control_dt": meta.control_dt, "sim_dt": meta.sim_dt,
        "substeps": meta.substeps, "odometry": cfg.odometry or None, "detector": cfg.detector if student else None,
        "seed": cfg.seed,
        "robot_mjcf": stage_cfg.sim.robot_mjcf, "self_collisions": stage_cfg.sim.self_collisions,
        "field": {k: getattr(stage_cfg.scene, k) for k in KID_SIZE_FIELD},
        "wall_time_s": time.time() - t0, "summary": summary, "trials": trials,
    }


def summary_markdown(result: dict) -> str:
    s = result["summary"]
    rows = [("trials", s["trials"]), ("reach within 0.5 m in 10 s", f"{100 * s['reach_10s']:.1f} %"),
            ("falls", s["falls"]), ("success (goal)", f"{100 * s['success_rate']:.1f} %"),
            ("kick accuracy", "-" if s["kick_accuracy"] is None else f"{s['kick_accuracy']:.3f}"),
            ("kick rate", f"{100 * s['kick_rate']:.1f} %"), ("max ball velocity", f"{s['max_ball_velocity']:.2f} m/s"),
            ("energy within 0.5 m of the ball",
             "-" if s["energy_j_per_s"] is None else f"{s['energy_j_per_s']:.1f} J/s"),
            ("mean reach time", "-" if s["mean_reach_time_s"] is None else f"{s['mean_reach_time_s']:.2f} s"),
            ("late ticks / missed slots", f"{s['late_ticks']} / {s['missed_ticks']}"),
            ("safety stops", s["safety_stops"])]
    if "odometry_goal_error_m" in s:
        e = s["odometry_goal_error_m"]
        rows.append(("odometry goal error at the end", f"{e['mean']:.3f} +- {e['std']:.3f} m"))
    f = result["field"]
    lines = [f"# Sim-to-sim: `{result['policy']}` ({result['stage']}), {result['protocol']} protocol", "",
             (f"C MuJoCo through the deploy runtime, dt {result['sim_dt']} s x {result['substeps']}, actuation delay "
             f"{result['delay_substeps']} substeps, {result['episode_s']:g} s trials, seed {result['seed']}, field "
             f"{f['field_length']:g} x {f['field_width']:g} m (goal {f['goal_width']:g} x {f['goal_height']:g} m), "
             f"commit `{result['commit']}`, {result['hardware']}, {result['wall_time_s']:.0f} s; robot "
             f"{robot_description(result)}."), "",
             "| metric | value |", "|---|---|", *[f"| {k} | {v} |" for k, v in rows]]
    return "\n".join(lines) + "\n"


def write(result: dict, out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    (out / "metrics.json").write_text(json.dumps(result, indent=1))
    (out / "summary.md").write_text(summary_markdown(result))
