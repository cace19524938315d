"""What the student perceives of the ball and the goal (paper: Noise Modeling).

    dp = (|v_h| / c_vel + c_min) * N(0, I)

with v_h the object's velocity relative to the head camera, in the camera frame. Ball detections
arrive at ~10 Hz: each world's next update is `period +- jitter` control steps after the last, with a
random phase drawn at reset; between updates, and whenever the ball is outside the camera's field of
view (or beyond its range), the ball observation is zeros. The goal is observed every step with the
same noise model. Observations are (x, y) in the robot base frame.

The camera frame is the head-camera site's: x forward along the optical axis, y left, z up.
"""

from __future__ import annotations

import dataclasses

import warp as wp

from warpkick.kernels.geometry import quat_rotate_inv
from warpkick.kernels.random import STREAM_PERCEPTION, normal, rng_key, uniform
from warpkick.kernels.types import Ball, Camera, Clock, Perception, Robot


@wp.func
def in_fov(p_cam: wp.vec3, tan_half_hfov: float, tan_half_vfov: float, max_range: float) -> bool:
    x = p_cam[0]
    if x <= 1.0e-6:
        return False
    return (
        wp.abs(p_cam[1]) <= tan_half_hfov * x and wp.abs(p_cam[2]) <= tan_half_vfov * x and wp.length(p_cam) <= max_range
    )


@wp.func
def velocity_in_camera(
    camera_rot: wp.mat33, camera_pos: wp.vec3, camera_lin_vel: wp.vec3, camera_ang_vel: wp.vec3,
    obj_pos: wp.vec3, obj_vel: wp.vec3,
) -> wp.vec3:
    relative = obj_vel - camera_lin_vel - wp.cross(camera_ang_vel, obj_pos - camera_pos)
    return wp.transpose(camera_rot) * relative


@wp.func
def noisy_in_base(key: wp.uint32, first_index: int, obj_pos: wp.vec3, sigma: float,
                  base_pos: wp.vec3, base_quat: wp.quat) -> wp.vec2:
    n = wp.vec3(normal(key, first_index), normal(key, first_index + 1), normal(key, first_index + 2))
    p = quat_rotate_inv(base_quat, obj_pos + sigma * n - base_pos)
    return wp.vec2(p[0], p[1])


@wp.kernel
def perceive(
    # In:
    seed: int,
    counter: wp.array(dtype=int),
    episode_step: wp.array(dtype=int),
    ball_pos: wp.array(dtype=wp.vec3),
    ball_vel: wp.array(dtype=wp.vec3),
    goal_pos: wp.vec2,
    base_pos: wp.array(dtype=wp.vec3),
    base_quat: wp.array(dtype=wp.quat),
    camera_pos: wp.array(dtype=wp.vec3),
    camera_rot: wp.array(dtype=wp.mat33),
    camera_lin_vel: wp.array(dtype=wp.vec3),
    camera_ang_vel: wp.array(dtype=wp.vec3),
    c_vel: float,
    c_min: float,
    tan_half_hfov: float,
    tan_half_vfov: float,
    max_range: float,
    ball_period_steps: int,
    ball_period_jitter: int,
    # In/Out:
    ball_next_update: wp.array(dtype=int),
    # Out:
    ball_in_fov: wp.array(dtype=float),
    ball_obs_base: wp.array(dtype=wp.vec2),
    goal_obs_base: wp.array(dtype=wp.vec2),
):
    w = wp.tid()
    key = rng_key(seed, STREAM_PERCEPTION, counter[0], w)
    cam_rot = camera_rot[w]
    cam_pos = camera_pos[w]

    ball = ball_pos[w]
    visible = in_fov(wp.transpose(cam_rot) * (ball - cam_pos), tan_half_hfov, tan_half_vfov, max_range)
    ball_in_fov[w] = wp.where(visible, 1.0, 0.0)

    obs = wp.vec2(0.0, 0.0)
    t = episode_step[w]
    if t >= ball_next_update[w]:
        span = 2 * ball_period_jitter + 1
        jitter = wp.min(int(uniform(key, 100) * float(span)), span - 1) - ball_period_jitter
        ball_next_update[w] = t + wp.max(ball_period_steps + jitter, 1)
        if visible:
            v_h = velocity_in_camera(cam_rot, cam_pos, camera_lin_vel[w], camera_ang_vel[w], ball, ball_vel[w])
            obs = noisy_in_base(key, 0, ball, wp.length(v_h) / c_vel + c_min, base_pos[w], base_quat[w])
    ball_obs_base[w] = obs

    goal = wp.vec3(goal_pos[0], goal_pos[1], 0.0)
    v_goal = velocity_in_camera(cam_rot, cam_pos, camera_lin_vel[w], camera_ang_vel[w], goal, wp.vec3(0.0))
    goal_obs_base[w] = noisy_in_base(key, 3, goal, wp.length(v_goal) / c_vel + c_min, base_pos[w], base_quat[w])


@wp.kernel
def reset_perception(
    # In:
    seed: int,
    counter: wp.array(dtype=int),
    reset: wp.array(dtype=bool),
    ball_period_steps: int,
    # Out:
    ball_next_update: wp.array(dtype=int),
):
    """A fresh random phase: the first ball update of the episode comes in [0, period) steps."""
    w = wp.tid()
    if not reset[w]:
        return
    key = rng_key(seed, STREAM_PERCEPTION, counter[0], w)
    ball_next_update[w] = wp.min(int(uniform(key, 101) * float(ball_period_steps)), ball_period_steps - 1)


@wp.kernel
def ball_visibility(
    # In:
    ball_pos: wp.array(dtype=wp.vec3),
    camera_pos: wp.array(dtype=wp.vec3),
    camera_rot: wp.array(dtype=wp.mat33),
    tan_half_hfov: float,
    tan_half_vfov: float,
    max_range: float,
    # Out:
    ball_in_fov: wp.array(dtype=float),
):
    """1 where the true ball is in the head camera's field of view (the head-tracking reward)."""
    w = wp.tid()
    p_cam = wp.transpose(camera_rot[w]) * (ball_pos[w] - camera_pos[w])
    ball_in_fov[w] = wp.where(in_fov(p_cam, tan_half_hfov, tan_half_vfov, max_range), 1.0, 0.0)


# --- launchers --------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class PerceptionParams:
    """The camera's view and the detector's timing and noise (`PerceptionConfig`, in kernel units)."""

    tan_half_hfov: float
    tan_half_vfov: float
    max_range: float
    """Beyond this distance [m] the detector sees no ball."""
    ball_period_steps: int
    """Control steps between ball detections (10 Hz at 50 Hz control: 5)."""
    ball_period_jitter: int
    c_vel: float
    c_min: float

    @property
    def fov(self) -> tuple[float, float, float]:
        return self.tan_half_hfov, self.tan_half_vfov, self.max_range


def reset_detections(mask: wp.array, p: PerceptionParams, seed: int, clock: Clock, perception: Perception) -> None:
    wp.launch(reset_perception, dim=mask.shape[0], device=mask.device,
              inputs=[seed, clock.counter, mask, p.ball_period_steps], outputs=[perception.ball_next_update])


def visibility(p: PerceptionParams, ball: Ball, camera: Camera, perception: Perception) -> None:
    """Whether the true ball is in view now (the head-tracking reward's input)."""
    wp.launch(ball_visibility, dim=ball.ball_pos.shape[0], device=ball.ball_pos.device, inputs=[
        ball.ball_pos, camera.camera_pos, camera.camera_rot, *p.fov,
    ], outputs=[perception.ball_in_fov])


def sense(p: PerceptionParams, seed: int, clock: Clock, goal_pos: wp.vec2, robot: Robot, ball: Ball, camera: Camera,
          perception: Perception) -> None:
    """This step's noisy, delayed ball and goal observations."""
    wp.launch(perceive, dim=ball.ball_pos.shape[0], device=ball.ball_pos.device, inputs=[
        seed, clock.counter, clock.episode_step, ball.ball_pos, ball.ball_vel, goal_pos, robot.base_pos,
        robot.base_quat, camera.camera_pos, camera.camera_rot, camera.camera_lin_vel, camera.camera_ang_vel, p.c_vel,
        p.c_min, *p.fov, p.ball_period_steps, p.ball_period_jitter,
    ], outputs=[perception.ball_next_update, perception.ball_in_fov, perception.ball_obs_base,
                perception.goal_obs_base])
