"""Simulation backend: the project's soccer scene in C MuJoCo on the CPU, stepped between the
runtime's ticks as the robot's physics would run.

The model is `warpkick.sim.scene.soccer_model` with the policy's training config (dt, substeps, ball,
field, solver), so it is the scene training used, with nominal dynamics. Time is the runtime's clock
(a `ManualClock`): `read_state` first steps the physics until it has caught up with the clock, one
substep at a time with the PD law of `warpkick.kernels.control.pd_torque`: tau = kp (q* - q) - kd q',
clipped to the effort limits, where for the first `delay_substeps` substeps after a new target the
previous one still acts (the actuation delay). `damp()` is the robot's damping mode: kp = 0. After a
`read_state`, `power_abs` is the mean over its substeps of sum_j |tau_j qdot_j| [W], as the env's actuation has it.

State as `warpkick.kernels.state.extract_state` reads it: joints in the SDK order, the IMU's gravity
direction and gyro in the trunk frame, and for a teacher the privileged parts of its observation
(nominal mass and CoM, no pushes). A simulated ball detector gives the student's detections ~10 Hz with
jitter and a random phase, as a pixel centre + surface depth for the runtime to invert, with the errors of
`detector_model`: 'training', the training perception's paper terms (`warpkick.kernels.perception`: only
while the true ball is in the field of view, position noise (|v_head| / c_vel + c_min) N(0, I), then
projected); 'camera', a stereo camera's own (`camera_detector`: latency, pixel and depth noise, misses).
"""

from __future__ import annotations

import math
from typing import Literal

import mujoco
import numpy as np

from warpkick.config import StageConfig
from warpkick.deploy.backends.camera_detector import CameraNoise, ImageHistory, noisy_detection
from warpkick.deploy.frames import quat_rotate_inv
from warpkick.deploy.perception import CameraIntrinsics, in_field_of_view, project_ball
from warpkick.deploy.runtime import ManualClock
from warpkick.deploy.types import BallDetection, RobotState
from warpkick.sim import scene, t1

DOWN = np.array([0.0, 0.0, -1.0], np.float32)


class MujocoBackend:
    def __init__(self, cfg: StageConfig, clock: ManualClock, camera: CameraIntrinsics | None = None,
                 detector: bool = False, seed: int = 0, detector_model: Literal["training", "camera"] = "training",
                 camera_noise: CameraNoise | None = None):
        self.cfg = cfg
        self.clock = clock
        self.model = scene.soccer_model(cfg.scene, cfg.sim)
        self.data = mujoco.MjData(self.model)
        m = self.model
        self.joint_qposadr = np.array([m.joint(n).qposadr[0] for n in t1.JOINT_NAMES])
        self.joint_dofadr = np.array([m.joint(n).dofadr[0] for n in t1.JOINT_NAMES])
        self.trunk_body = m.body(t1.TRUNK).id
        ball_joint = m.joint(scene.BALL_JOINT)
        self.ball_qposadr, self.ball_dofadr = int(ball_joint.qposadr[0]), int(ball_joint.dofadr[0])
        self.camera_site = m.site(t1.HEAD_CAMERA).id
        self.ball_geom = m.geom(scene.BALL).id
        robot_root = m.body(t1.TRUNK).id
        self.robot_geoms = {g for g in range(m.ngeom) if m.body_rootid[m.geom_bodyid[g]] == robot_root}
        self.standing_qpos = t1.standing_qpos(m, clearance=0.005)
        self.goal_xyz = np.array([cfg.scene.goal_x, 0.0, 0.0], np.float32)
        self.nominal = {
            "body_mass": np.zeros(1, np.float32), "body_com": np.zeros(3, np.float32),
            "push_force": np.zeros(2, np.float32), "push_torque": np.zeros(3, np.float32),
            "ball_mass": np.array([m.body_mass[m.body(scene.BALL).id]], np.float32),
            "ball_friction": np.array([m.pair_friction[m.pair(f"{scene.BALL}__{scene.FLOOR}").id, 0]], np.float32),
        }
        self.effort_limit = t1.EFFORT_LIMIT.astype(np.float64)
        p = cfg.perception
        if detector_model not in ("training", "camera"):
            raise ValueError(f"detector_model must be 'training' or 'camera', got {detector_model!r}")
        self.detector = detector
        self.detector_model = detector_model
        self.camera_noise = camera_noise or CameraNoise()
        self.images = ImageHistory(int(math.ceil(self.camera_noise.latency_s[1] / cfg.sim.control_dt)) + 2)
        self.camera = camera or CameraIntrinsics.from_fov(p.hfov_deg, p.vfov_deg, 1280, 720)
        self.ball_period_ticks = max(1, round(1.0 / (p.ball_rate_hz * cfg.sim.control_dt)))
        self.rng = np.random.default_rng(seed)
        self.reset((0.0, 0.0, 0.0), (1.0, 0.0))

    # --- episodes ------------------------------------------------------------------------------

    def reset(self, robot_pose: tuple[float, float, float], ball_xy: tuple[float, float], delay_substeps: int = 0,
              seed: int | None = None) -> None:
        """The robot standing at the default pose at (x, y, yaw), the ball at rest at ball_xy; time 0 is now."""
        if not 0 <= delay_substeps < self.cfg.sim.substeps:
            raise ValueError(f"delay_substeps must be in [0, {self.cfg.sim.substeps}), got {delay_substeps}")
        if seed is not None:
            self.rng = np.random.default_rng(seed)
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        qpos = self.standing_qpos.copy()
        x, y, yaw = robot_pose
        qpos[0:2] = (x, y)
        qpos[3:7] = (math.cos(0.5 * yaw), 0.0, 0.0, math.sin(0.5 * yaw))
        b = self.ball_qposadr
        qpos[b:b + 7] = (ball_xy[0], ball_xy[1], self.cfg.scene.ball_radius, 1.0, 0.0, 0.0, 0.0)
        d.qpos[:] = qpos
        d.qvel[:] = 0.0
        mujoco.mj_forward(m, d)
        self.t0 = self.clock.now()
        self.target = self.target_prev = t1.DEFAULT_JOINT_POS.astype(np.float64)
        self.kp = t1.KP.astype(np.float64)
        self.kd = t1.KD.astype(np.float64)
        self.delay_substeps = delay_substeps
        self.substeps_since_target = 0
        self.damping = False
        self.ticks_read = 0
        self.images.clear()
        self.next_detection_tick = min(int(self.rng.uniform() * self.ball_period_ticks), self.ball_period_ticks - 1)
        self.ball_robot_contact = False
        self.power_abs = 0.0

    # --- the backend interface -----------------------------------------------------------------

    def read_state(self) -> RobotState:
        dt = self.model.opt.timestep
        power, substeps = 0.0, 0
        while self.data.time + dt <= self.clock.now() - self.t0 + 1e-9:  # every whole substep up to now
            power += self.substep()
            substeps += 1
        self.power_abs = power / max(substeps, 1)
        self.ball_robot_contact = self._ball_touches_robot()
        detections = self._detect() if self.detector else ()
        self.ticks_read += 1
        return robot_state(self, self.clock.now(), detections)

    def send_targets(self, q_target: np.ndarray, kp: np.ndarray, kd: np.ndarray) -> None:
        if self.damping:
            return
        self.target_prev = self.target
        self.target = np.asarray(q_target, np.float64)
        self.kp = np.asarray(kp, np.float64)
        self.kd = np.asarray(kd, np.float64)
        self.substeps_since_target = 0

    def damp(self) -> None:
        self.damping = True
        self.kp = np.zeros_like(self.kp)

    # --- physics -------------------------------------------------------------------------------

    def substep(self) -> float:
        """One physics substep; returns its mechanical joint power sum_j |tau_j qdot_j| [W]."""
        d = self.data
        target = self.target_prev if self.substeps_since_target < self.delay_substeps else self.target
        q, qd = d.qpos[self.joint_qposadr], d.qvel[self.joint_dofadr]
        d.ctrl[:] = np.clip(self.kp * (target - q) - self.kd * qd, -self.effort_limit, self.effort_limit)
        power = float(np.abs(d.ctrl * qd).sum())
        mujoco.mj_step(self.model, d)
        self.substeps_since_target += 1
        return power

    def _ball_touches_robot(self) -> bool:
        d = self.data
        for i in range(d.ncon):
            g1, g2 = d.contact.geom[i]
            if (g1 == self.ball_geom and g2 in self.robot_geoms) or (g2 == self.ball_geom and g1 in self.robot_geoms):
                return True
        return False

    # --- truth, for the protocols and the odometry's labels --------------------------------------

    def base_pos(self) -> np.ndarray:
        return self.data.qpos[0:3].copy()

    def base_quat(self) -> np.ndarray:
        q = self.data.qpos[3:7]
        return q / np.linalg.norm(q)

    def ball_pos(self) -> np.ndarray:
        return self.data.qpos[self.ball_qposadr:self.ball_qposadr + 3].copy()

    def ball_vel(self) -> np.ndarray:
        return self.data.qvel[self.ball_dofadr:self.ball_dofadr + 3].copy()

    def place_ball(self, xy: tuple[float, float]) -> None:
        b, v = self.ball_qposadr, self.ball_dofadr
        self.data.qpos[b:b + 7] = (xy[0], xy[1], self.cfg.scene.ball_radius, 1.0, 0.0, 0.0, 0.0)
        self.data.qvel[v:v + 6] = 0.0

    # --- the simulated ball detector -----------------------------------------------------------

    def _detect(self) -> tuple[BallDetection, ...]:
        tick = self.ticks_read
        m, d = self.model, self.data
        mujoco.mj_kinematics(m, d)
        cam_pos, cam_rot = d.site_xpos[self.camera_site].copy(), d.site_xmat[self.camera_site].reshape(3, 3).copy()
        ball = self.ball_pos()
        now = self.clock.now()
        if self.detector_model == "camera":
            self.images.record(now, cam_rot.T @ (ball - cam_pos))
        if tick < self.next_detection_tick:
            return ()
        p = self.cfg.perception
        jitter = int(self.rng.integers(-p.ball_period_jitter, p.ball_period_jitter + 1))
        self.next_detection_tick = tick + max(self.ball_period_ticks + jitter, 1)
        if self.detector_model == "camera":
            return self._camera_detection(now)
        mujoco.mj_comPos(m, d)
        mujoco.mj_comVel(m, d)
        if not in_field_of_view(cam_rot.T @ (ball - cam_pos), p):
            return ()
        velocity = np.zeros(6)  # (angular, linear) of the camera site, world frame
        mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_SITE, self.camera_site, velocity, 0)
        relative = self.ball_vel() - velocity[3:] - np.cross(velocity[:3], ball - cam_pos)
        sigma = np.linalg.norm(cam_rot.T @ relative) / p.c_vel + p.c_min
        noisy = ball + sigma * self.rng.standard_normal(3)
        pixel = project_ball(cam_rot.T @ (noisy - cam_pos), self.camera, self.cfg.scene.ball_radius)
        if pixel is None:
            return ()
        return (BallDetection(now, *pixel),)

    def _camera_detection(self, now: float) -> tuple[BallDetection, ...]:
        """The camera's detection of its image of `latency` ago (`camera_detector`), stamped then."""
        taken = now - self.rng.uniform(*self.camera_noise.latency_s)
        pixel = noisy_detection(self.images.at(taken), self.camera, self.camera_noise, self.rng,
                                self.cfg.scene.ball_radius)
        return () if pixel is None else (BallDetection(taken, *pixel),)


def robot_state(backend: MujocoBackend, stamp: float, detections: tuple[BallDetection, ...] = ()) -> RobotState:
    """The sensors and the privileged state of the simulated robot (float32, as extract_state)."""
    qpos, qvel = backend.data.qpos, backend.data.qvel
    quat = np.asarray(qpos[3:7], np.float32)
    quat = quat / np.linalg.norm(quat)
    base = np.asarray(qpos[0:3], np.float32)
    ball = np.asarray(qpos[backend.ball_qposadr:backend.ball_qposadr + 3], np.float32)
    ball_vel = np.asarray(qvel[backend.ball_dofadr:backend.ball_dofadr + 3], np.float32)
    privileged = {
        **backend.nominal,
        "base_linear_velocity": quat_rotate_inv(quat, np.asarray(qvel[0:3], np.float32)),
        "base_height": np.array([base[2]], np.float32),
        "ball_position": quat_rotate_inv(quat, ball - base)[:2],
        "goal_position": quat_rotate_inv(quat, backend.goal_xyz - base)[:2],
        "ball_velocity": quat_rotate_inv(quat, ball_vel)[:2],
    }
    return RobotState(
        stamp=stamp, joint_pos=np.asarray(qpos[backend.joint_qposadr], np.float32),
        joint_vel=np.asarray(qvel[backend.joint_dofadr], np.float32), gravity_base=quat_rotate_inv(quat, DOWN),
        ang_vel_base=np.asarray(qvel[3:6], np.float32), detections=detections, privileged=privileged)
