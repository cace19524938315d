"""The state a world restarts from: robot at its placement, near the default pose; ball at rest."""

from __future__ import annotations

import dataclasses

import warp as wp

from warpkick.kernels.ball import place_ball_at_rest
from warpkick.kernels.geometry import quat_from_yaw
from warpkick.kernels.random import STREAM_INIT_STATE, normal, rng_key
from warpkick.kernels.types import NUM_JOINTS, Clock, PhysicsView, Placement, RobotModel, vecj


@wp.kernel
def write_reset_state(
    # Model:
    joint_qposadr: wp.array(dtype=int),
    joint_dofadr: wp.array(dtype=int),
    ball_qposadr: int,
    ball_dofadr: int,
    default_joint_pos: vecj,
    joint_lower: vecj,
    joint_upper: vecj,
    standing_height: float,
    ball_radius: float,
    # In:
    seed: int,
    counter: wp.array(dtype=int),
    reset: wp.array(dtype=bool),
    robot_xy: wp.array(dtype=wp.vec2),
    robot_yaw: wp.array(dtype=float),
    ball_xy: wp.array(dtype=wp.vec2),
    joint_pos_std: float,
    base_lin_vel_std: float,
    # Out:
    qpos: wp.array2d(dtype=float),
    qvel: wp.array2d(dtype=float),
):
    """Joints at the default pose + N(0, std) (within range), horizontal base velocity N(0, std)."""
    w = wp.tid()
    if not reset[w]:
        return
    key = rng_key(seed, STREAM_INIT_STATE, counter[0], w)
    xy = robot_xy[w]
    q = quat_from_yaw(robot_yaw[w])
    qpos[w, 0] = xy[0]
    qpos[w, 1] = xy[1]
    qpos[w, 2] = standing_height
    for k in range(4):
        qpos[w, 3 + k] = q[k]
    for k in range(6):
        qvel[w, k] = 0.0
    qvel[w, 0] = base_lin_vel_std * normal(key, NUM_JOINTS)
    qvel[w, 1] = base_lin_vel_std * normal(key, NUM_JOINTS + 1)
    for j in range(NUM_JOINTS):
        qj = default_joint_pos[j] + joint_pos_std * normal(key, j)
        qpos[w, joint_qposadr[j]] = wp.clamp(qj, joint_lower[j], joint_upper[j])
        qvel[w, joint_dofadr[j]] = 0.0
    place_ball_at_rest(qpos, qvel, w, ball_qposadr, ball_dofadr, ball_xy[w], ball_radius)


@wp.kernel
def copy_masked_rows(mask: wp.array(dtype=bool), src: wp.array2d(dtype=float), dst: wp.array2d(dtype=float)):
    """dst[w] = src[w] for the worlds in the mask."""
    w, i = wp.tid()
    if mask[w]:
        dst[w, i] = src[w, i]


# --- launchers --------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class StartParams:
    """How far a new episode's state is from the default pose at rest."""

    ball_radius: float
    joint_pos_std: float
    """[rad] per joint (0: exactly the default pose)."""
    base_lin_vel_std: float
    """[m/s] per horizontal axis."""


def write_start_state(m: RobotModel, view: PhysicsView, mask: wp.array, p: StartParams, seed: int, clock: Clock,
                      placement: Placement, ball_origin: wp.array) -> None:
    """qpos / qvel of the masked worlds at their placement (`write_reset_state`)."""
    wp.launch(write_reset_state, dim=mask.shape[0], device=mask.device, inputs=[
        m.joint_qposadr, m.joint_dofadr, m.ball_qposadr, m.ball_dofadr, m.default_joint_pos, m.joint_lower,
        m.joint_upper, m.standing_height, p.ball_radius, seed, clock.counter, mask, placement.robot_xy,
        placement.robot_yaw, ball_origin, p.joint_pos_std, p.base_lin_vel_std,
    ], outputs=[view.qpos, view.qvel])


def write_rows(mask: wp.array, qpos: wp.array, qvel: wp.array, view: PhysicsView) -> None:
    """Copy (nworld, nq) / (nworld, nv) states into the masked worlds (for tests and tools)."""
    wp.launch(copy_masked_rows, dim=view.qpos.shape, device=mask.device, inputs=[mask, qpos], outputs=[view.qpos])
    wp.launch(copy_masked_rows, dim=view.qvel.shape, device=mask.device, inputs=[mask, qvel], outputs=[view.qvel])
