"""Odometry data: rollouts of a shipped policy through the deploy runtime in the C MuJoCo backend.

A trajectory is `cycles` cycles of one task from a standing start; when a cycle ends (or after
`cycle_s`) the next ball is placed near the robot:

- `chase`: the robot starts uniform in [-3, 3]^2, each ball 0.5-4 m from it (uniform by area, any
  direction); a cycle ends when the robot comes within 0.5 m of the ball.
- `kick`: as the grid protocol starts a trial, the first ball uniform over the grid's region and the
  robot 0.5-2 m from it with any heading; each next ball 0.5-2 m from the robot inside the grid's
  region. A cycle ends when the ball, kicked (the evaluation's kick, `trials.TrialRecorder`), has
  stopped, scored or left the field.

The command and the actuation delay are drawn per trajectory as in the chase protocol. Every tick
records the odometry's input frame (what the robot measures itself) and the true trunk pose (x, y,
yaw); each trajectory also its kicks. A trajectory whose robot falls is dropped.
"""

from __future__ import annotations

import math
import time

import numpy as np

from warpkick.common.exported import ExportedPolicy
from warpkick.common.grid import GRID_ROBOT_ANNULUS, GRID_X, GRID_Y
from warpkick.deploy.backends.mujoco_sim import MujocoBackend, robot_state
from warpkick.deploy.frames import yaw_of
from warpkick.deploy.odometry.model import features
from warpkick.deploy.runtime import ManualClock, Runtime
from warpkick.deploy.trials import (
    CHASE_ROBOT_ANNULUS,
    REACH_DISTANCE,
    TrialRecorder,
    annulus_point,
    sample_command,
)

BALL_STOPPED = 0.1
"""A kicked ball slower than this [m/s] has stopped."""


class ChaseCycles:
    """Where a chase trajectory's balls go and when its cycles end."""

    kicked = False

    def __init__(self, backend: MujocoBackend):
        self.backend = backend

    def first(self, rng: np.random.Generator) -> tuple[tuple[float, float, float], np.ndarray]:
        """The robot's start pose and the first ball."""
        start = np.array([rng.uniform(-3.0, 3.0), rng.uniform(-3.0, 3.0)])
        yaw = rng.uniform(-math.pi, math.pi)
        return (start[0], start[1], yaw), self.ball_near(rng, start)

    def ball_near(self, rng: np.random.Generator, robot_xy: np.ndarray) -> np.ndarray:
        return annulus_point(rng, robot_xy, *CHASE_ROBOT_ANNULUS)

    def begin(self) -> None:
        pass

    def ended(self, runtime: Runtime) -> bool:
        return bool(np.linalg.norm(self.backend.ball_pos()[:2] - self.backend.base_pos()[:2]) < REACH_DISTANCE)


class KickCycles:
    """Where a kick trajectory's balls go and when its cycles end."""

    def __init__(self, backend: MujocoBackend):
        self.backend = backend

    def first(self, rng: np.random.Generator) -> tuple[tuple[float, float, float], np.ndarray]:
        ball = np.array([rng.uniform(*GRID_X), rng.uniform(*GRID_Y)])
        x, y = annulus_point(rng, ball, *GRID_ROBOT_ANNULUS)
        return (x, y, rng.uniform(-math.pi, math.pi)), ball

    def ball_near(self, rng: np.random.Generator, robot_xy: np.ndarray) -> np.ndarray:
        """0.5-2 m from the robot inside the grid's region (a robot beyond it: anywhere in the region)."""
        for _ in range(100):
            p = annulus_point(rng, robot_xy, *GRID_ROBOT_ANNULUS)
            if GRID_X[0] <= p[0] <= GRID_X[1] and GRID_Y[0] <= p[1] <= GRID_Y[1]:
                return p
        return np.array([rng.uniform(*GRID_X), rng.uniform(*GRID_Y)])

    def begin(self) -> None:
        self.trial = TrialRecorder(self.backend, horizon=2**62)  # the cycle's time limit is record's

    @property
    def kicked(self) -> bool:
        return self.trial.result["kicked"]

    def ended(self, runtime: Runtime) -> bool:
        self.trial(runtime)
        r = self.trial.result
        stopped = r["kicked"] and np.linalg.norm(self.backend.ball_vel()[:2]) < BALL_STOPPED
        return bool(r["success"] or r["ball_out"] or stopped)


CYCLES = {"chase": ChaseCycles, "kick": KickCycles}
TASKS = tuple(CYCLES)


def record(policy: ExportedPolicy, trajectories: int, cycles: int, seed: int, task: str = "chase",
           cycle_s: float = 10.0, progress=print) -> dict[str, np.ndarray]:
    """`trajectories` rollouts of `task` cycles; returns frames (N, FEATURE_DIM), poses (N, 3), offsets
    (T + 1,) of each trajectory in them, and the kicks (T,) of each."""
    if task not in CYCLES:
        raise ValueError(f"unknown odometry task {task!r}; choose one of {', '.join(TASKS)}")
    meta = policy.metadata
    clock = ManualClock()
    backend = MujocoBackend(meta.training_config(), clock)
    runtime = Runtime(policy, backend, clock, sample_command(np.random.default_rng(seed), meta))
    task_cycles = CYCLES[task](backend)
    rng = np.random.default_rng(seed)
    frames, poses, offsets, kicks, dropped = [], [], [0], [], 0
    cycle_ticks = int(round(cycle_s / meta.control_dt))
    t0 = time.time()
    while len(kicks) < trajectories:
        robot_pose, ball = task_cycles.first(rng)
        backend.reset(robot_pose, ball, int(rng.integers(meta.delay_substeps[0], meta.delay_substeps[1] + 1)),
                      seed=int(rng.integers(2**31)))
        runtime.reset(sample_command(rng, meta))
        task_cycles.begin()
        traj_frames, traj_poses = [], []
        state = {"cycle": 0, "cycle_start": 0, "fell": False, "kicks": 0}

        def after_tick(rt, state=state, traj_frames=traj_frames, traj_poses=traj_poses):
            s = robot_state(backend, clock.now())
            traj_frames.append(features(s.gravity_base, s.ang_vel_base, s.joint_pos, s.joint_vel))
            base = backend.base_pos()
            traj_poses.append((base[0], base[1], yaw_of(backend.base_quat())))
            if base[2] < backend.cfg.task.terminate_height:
                state["fell"] = True
                return True
            k = rt.tick_index - 1
            if task_cycles.ended(rt) or k - state["cycle_start"] >= cycle_ticks:
                state["kicks"] += task_cycles.kicked
                state["cycle"] += 1
                state["cycle_start"] = k
                if state["cycle"] == cycles:
                    return True
                backend.place_ball(task_cycles.ball_near(rng, base[:2]))
                task_cycles.begin()
            return False

        runtime.run(cycles * cycle_ticks + 1, after_tick)
        if state["fell"] or state["cycle"] < cycles:
            dropped += 1
            continue
        frames.append(np.array(traj_frames, np.float32))
        poses.append(np.array(traj_poses, np.float64))
        offsets.append(offsets[-1] + len(traj_frames))
        kicks.append(state["kicks"])
        n = len(kicks)
        if n % 20 == 0 or n == trajectories:
            rate = n / (time.time() - t0)
            progress(f"[odometry record] {task}: {n}/{trajectories} trajectories ({offsets[-1]} ticks, {dropped} "
                     f"dropped, {sum(kicks)} kicks), {rate:.2f}/s, ETA {(trajectories - n) / rate:.0f} s", flush=True)
    return {"frames": np.concatenate(frames), "poses": np.concatenate(poses), "offsets": np.array(offsets),
            "kicks": np.array(kicks), "dropped": np.array(dropped), "control_dt": np.array(meta.control_dt),
            "wall_time_s": np.array(time.time() - t0), "policy": np.array(str(policy.path)), "seed": np.array(seed),
            "task": np.array(task)}


def concatenate(recordings: list[dict]) -> dict[str, np.ndarray]:
    """One training set of recordings of the same control period (e.g. chase and kick)."""
    dts = {float(r["control_dt"]) for r in recordings}
    if len(dts) != 1:
        raise ValueError(f"recordings of different control periods {sorted(dts)} cannot train one odometry")
    offsets = [np.zeros(1, np.int64)]
    for r in recordings:
        offsets.append(offsets[-1][-1] + r["offsets"][1:])
    return {"frames": np.concatenate([r["frames"] for r in recordings]),
            "poses": np.concatenate([r["poses"] for r in recordings]), "offsets": np.concatenate(offsets),
            "kicks": np.concatenate([r["kicks"] for r in recordings]), "control_dt": np.array(dts.pop()),
            "wall_time_s": np.array(sum(float(r["wall_time_s"]) for r in recordings))}
