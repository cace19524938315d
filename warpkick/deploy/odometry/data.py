"""Odometry data: rollouts of a shipped policy through the deploy runtime in the C MuJoCo backend.

A trajectory is `cycles` chase cycles from a standing start: a ball is placed 0.5-4 m from the robot
(uniform by area, any direction); when the robot comes within 0.5 m of it (or after `cycle_s`) the
next ball is placed. The command and the actuation delay are drawn per trajectory as in the chase
protocol. Every tick records the odometry's input frame (what the robot measures itself) and the
true trunk pose (x, y, yaw). A trajectory whose robot falls is dropped.
"""

from __future__ import annotations

import math
import time

import numpy as np

from warpkick.common.exported import ExportedPolicy
from warpkick.deploy.backends.mujoco_sim import MujocoBackend, robot_state
from warpkick.deploy.frames import yaw_of
from warpkick.deploy.odometry.model import features
from warpkick.deploy.runtime import ManualClock, Runtime
from warpkick.deploy.trials import CHASE_ROBOT_ANNULUS, REACH_DISTANCE, annulus_point, sample_command


def record(policy: ExportedPolicy, trajectories: int, cycles: int, seed: int, cycle_s: float = 10.0,
           progress=print) -> dict[str, np.ndarray]:
    """`trajectories` rollouts; returns frames (N, FEATURE_DIM), poses (N, 3), offsets (T + 1,) of
    each trajectory in them, and the number of cycles each completed."""
    meta = policy.metadata
    clock = ManualClock()
    backend = MujocoBackend(meta.training_config(), clock)
    runtime = Runtime(policy, backend, clock, sample_command(np.random.default_rng(seed), meta))
    rng = np.random.default_rng(seed)
    frames, poses, offsets, completed, dropped = [], [], [0], [], 0
    cycle_ticks = int(round(cycle_s / meta.control_dt))
    t0 = time.time()
    while len(completed) < trajectories:
        start = np.array([rng.uniform(-3.0, 3.0), rng.uniform(-3.0, 3.0)])
        yaw = rng.uniform(-math.pi, math.pi)
        backend.reset((start[0], start[1], yaw), annulus_point(rng, start, *CHASE_ROBOT_ANNULUS),
                      int(rng.integers(meta.delay_substeps[0], meta.delay_substeps[1] + 1)),
                      seed=int(rng.integers(2**31)))
        runtime.reset(sample_command(rng, meta))
        traj_frames, traj_poses = [], []
        state = {"cycle": 0, "cycle_start": 0, "fell": False}

        def after_tick(rt, state=state, traj_frames=traj_frames, traj_poses=traj_poses):
            s = robot_state(backend, clock.now())
            traj_frames.append(features(s.gravity_base, s.ang_vel_base, s.joint_pos, s.joint_vel))
            base = backend.base_pos()
            traj_poses.append((base[0], base[1], yaw_of(backend.base_quat())))
            if base[2] < backend.cfg.task.terminate_height:
                state["fell"] = True
                return True
            k = rt.tick_index - 1
            near = np.linalg.norm(backend.ball_pos()[:2] - base[:2]) < REACH_DISTANCE
            if near or k - state["cycle_start"] >= cycle_ticks:
                state["cycle"] += 1
                state["cycle_start"] = k
                if state["cycle"] == cycles:
                    return True
                backend.place_ball(annulus_point(rng, base[:2], *CHASE_ROBOT_ANNULUS))
            return False

        runtime.run(cycles * cycle_ticks + 1, after_tick)
        if state["fell"] or state["cycle"] < cycles:
            dropped += 1
            continue
        frames.append(np.array(traj_frames, np.float32))
        poses.append(np.array(traj_poses, np.float64))
        offsets.append(offsets[-1] + len(traj_frames))
        completed.append(state["cycle"])
        n = len(completed)
        if n % 20 == 0 or n == trajectories:
            rate = n / (time.time() - t0)
            progress(f"[odometry record] {n}/{trajectories} trajectories ({offsets[-1]} ticks, {dropped} dropped), "
                     f"{rate:.2f}/s, ETA {(trajectories - n) / rate:.0f} s", flush=True)
    return {"frames": np.concatenate(frames), "poses": np.concatenate(poses), "offsets": np.array(offsets),
            "dropped": np.array(dropped), "control_dt": np.array(meta.control_dt), "wall_time_s": np.array(time.time() - t0),
            "policy": np.array(str(policy.path)), "seed": np.array(seed)}
