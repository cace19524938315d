"""What a simulated trial of the runtime draws and records, in `sim2sim` and the odometry's rollouts alike:
the chase protocol's robot annulus around the ball and reach distance, a point in an annulus, a command
from the policy's trained ranges, and the evaluation's per-trial metrics from the simulator's truth."""

from __future__ import annotations

import math

import numpy as np

from warpkick.deploy.backends.mujoco_sim import MujocoBackend
from warpkick.deploy.runtime import Command, Runtime

REACH_DISTANCE = 0.5
CHASE_ROBOT_ANNULUS = (0.5, 4.0)
KICK_SPEED = 0.5
TOUCH_WINDOW_TICKS = 10


def annulus_point(rng: np.random.Generator, center: np.ndarray, r_min: float, r_max: float) -> np.ndarray:
    """Uniform by area in r_min <= |p - center| <= r_max."""
    r = math.sqrt(rng.uniform(r_min**2, r_max**2))
    phi = rng.uniform(-math.pi, math.pi)
    return np.asarray(center) + r * np.array([math.cos(phi), math.sin(phi)])


def sample_command(rng: np.random.Generator, metadata) -> Command:
    return Command(rng.uniform(*metadata.lin_speed), rng.uniform(*metadata.yaw_rate),
                   rng.uniform(*metadata.gait_frequency))


class TrialRecorder:
    """The evaluation's per-trial metrics (`warpkick.kernels.evaluation`), from the simulator's truth
    after every tick."""

    def __init__(self, backend: MujocoBackend, horizon: int):
        cfg = backend.cfg
        self.backend = backend
        self.horizon = horizon
        self.goal_x, self.half_goal = cfg.scene.goal_x, 0.5 * cfg.scene.goal_width
        self.goal_height, self.radius = cfg.scene.goal_height, cfg.scene.ball_radius
        self.half_length, self.half_width = 0.5 * cfg.scene.field_length, 0.5 * cfg.scene.field_width
        self.terminate_height = cfg.task.terminate_height
        self.ball_prev = backend.ball_pos()
        self.result = {"reach_step": None, "fell": False, "success": False, "kicked": False, "kick_cos": None,
                       "max_ball_speed": 0.0, "ball_out": False, "steps": 0, "energy_j": 0.0, "near_steps": 0}
        self.last_touch = -1
        self.control_dt = cfg.sim.control_dt

    def __call__(self, runtime: Runtime) -> bool:
        """Record the state after tick k (the env's step k); True ends the trial."""
        k = runtime.tick_index - 1
        if k == 0:
            return False
        b, r = self.backend, self.result
        base, ball, ball_vel = b.base_pos(), b.ball_pos(), b.ball_vel()
        r["steps"] = k
        if self._scored(self.ball_prev, ball):
            r["success"] = True
        self.ball_prev = ball
        if base[2] < self.terminate_height:
            r["fell"] = True
            return True
        if b.ball_robot_contact:
            self.last_touch = k
        if abs(ball[0]) > self.half_length + self.radius or abs(ball[1]) > self.half_width + self.radius:
            r["ball_out"] = True
            return True
        speed_xy = float(np.linalg.norm(ball_vel[:2]))
        r["max_ball_speed"] = max(r["max_ball_speed"], float(np.linalg.norm(ball_vel)))
        touched_recently = self.last_touch >= 0 and k - self.last_touch <= TOUCH_WINDOW_TICKS
        if not r["kicked"] and touched_recently and not b.ball_robot_contact and speed_xy >= KICK_SPEED:
            to_goal = np.array([self.goal_x, 0.0]) - ball[:2]
            r["kicked"] = True
            r["kick_cos"] = float(ball_vel[:2] @ to_goal / (speed_xy * max(np.linalg.norm(to_goal), 1e-6)))
        if np.linalg.norm(ball[:2] - base[:2]) < REACH_DISTANCE:
            r["energy_j"] += b.power_abs * self.control_dt
            r["near_steps"] += 1
            if r["reach_step"] is None:
                r["reach_step"] = k
        return k >= self.horizon

    def _scored(self, a: np.ndarray, b: np.ndarray) -> bool:
        line = self.goal_x + self.radius
        if not (a[0] < line <= b[0]):
            return False
        c = a + (line - a[0]) / max(b[0] - a[0], 1e-9) * (b - a)
        return abs(c[1]) < self.half_goal and c[2] < self.goal_height
