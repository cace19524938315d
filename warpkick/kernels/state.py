"""The task's view of the simulator: per-world robot, ball and camera state in named frames.

`extract_state` reads MJWarp's Data arrays after a control step's physics and writes everything that
rewards, commands, perception and observations read, so those kernels never touch MuJoCo's layout.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import warp as wp

from warpkick.kernels.geometry import quat_rotate, quat_rotate_inv, roll_of, yaw_of
from warpkick.kernels.types import NUM_JOINTS, Ball, Camera, Robot, RobotModel, vecj

if TYPE_CHECKING:
    import mujoco_warp as mjw


@wp.func
def point_velocity(cvel: wp.spatial_vector, subtree_com_root: wp.vec3, point: wp.vec3) -> wp.vec3:
    """World velocity of a point fixed to a body, from MuJoCo's com-based body velocity (rot:lin)."""
    ang = wp.spatial_top(cvel)
    lin = wp.spatial_bottom(cvel)
    return lin + wp.cross(ang, point - subtree_com_root)


@wp.kernel
def extract_state(
    # Model:
    joint_qposadr: wp.array(dtype=int),
    joint_dofadr: wp.array(dtype=int),
    trunk_body: int,
    foot_bodies: wp.vec2i,
    head_body: int,
    camera_site: int,
    ball_qposadr: int,
    ball_dofadr: int,
    # Data in:
    qpos: wp.array2d(dtype=float),
    qvel: wp.array2d(dtype=float),
    xpos: wp.array2d(dtype=wp.vec3),
    xquat: wp.array2d(dtype=wp.quat),
    cvel: wp.array2d(dtype=wp.spatial_vector),
    subtree_com: wp.array2d(dtype=wp.vec3),
    site_xpos: wp.array2d(dtype=wp.vec3),
    site_xmat: wp.array2d(dtype=wp.mat33),
    # Out:
    base_pos: wp.array(dtype=wp.vec3),
    base_quat: wp.array(dtype=wp.quat),
    base_lin_vel_world: wp.array(dtype=wp.vec3),
    base_ang_vel_world: wp.array(dtype=wp.vec3),
    base_lin_vel_base: wp.array(dtype=wp.vec3),
    base_ang_vel_base: wp.array(dtype=wp.vec3),
    gravity_base: wp.array(dtype=wp.vec3),
    joint_pos: wp.array(dtype=vecj),
    joint_vel: wp.array(dtype=vecj),
    feet_pos: wp.array2d(dtype=wp.vec3),
    feet_vel: wp.array2d(dtype=wp.vec3),
    feet_yaw: wp.array(dtype=wp.vec2),
    feet_roll: wp.array(dtype=wp.vec2),
    ball_pos: wp.array(dtype=wp.vec3),
    ball_vel: wp.array(dtype=wp.vec3),
    camera_pos: wp.array(dtype=wp.vec3),
    camera_rot: wp.array(dtype=wp.mat33),
    camera_lin_vel: wp.array(dtype=wp.vec3),
    camera_ang_vel: wp.array(dtype=wp.vec3),
):
    w = wp.tid()
    # free joint: qpos = (pos, quat w x y z), qvel = (linear velocity in world, angular velocity in body)
    p = wp.vec3(qpos[w, 0], qpos[w, 1], qpos[w, 2])
    q = wp.normalize(wp.quat(qpos[w, 3], qpos[w, 4], qpos[w, 5], qpos[w, 6]))
    v_world = wp.vec3(qvel[w, 0], qvel[w, 1], qvel[w, 2])
    omega_base = wp.vec3(qvel[w, 3], qvel[w, 4], qvel[w, 5])
    base_pos[w] = p
    base_quat[w] = q
    base_lin_vel_world[w] = v_world
    base_ang_vel_world[w] = quat_rotate(q, omega_base)
    base_lin_vel_base[w] = quat_rotate_inv(q, v_world)
    base_ang_vel_base[w] = omega_base
    gravity_base[w] = quat_rotate_inv(q, wp.vec3(0.0, 0.0, -1.0))

    jp = vecj()
    jv = vecj()
    for j in range(NUM_JOINTS):
        jp[j] = qpos[w, joint_qposadr[j]]
        jv[j] = qvel[w, joint_dofadr[j]]
    joint_pos[w] = jp
    joint_vel[w] = jv

    com_root = subtree_com[w, trunk_body]
    feet_yaw_w = wp.vec2()
    feet_roll_w = wp.vec2()
    for i in range(2):
        b = foot_bodies[i]
        feet_pos[w, i] = xpos[w, b]
        feet_vel[w, i] = point_velocity(cvel[w, b], com_root, xpos[w, b])
        feet_yaw_w[i] = yaw_of(xquat[w, b])
        feet_roll_w[i] = roll_of(xquat[w, b])
    feet_yaw[w] = feet_yaw_w
    feet_roll[w] = feet_roll_w

    ball_pos[w] = wp.vec3(qpos[w, ball_qposadr], qpos[w, ball_qposadr + 1], qpos[w, ball_qposadr + 2])
    ball_vel[w] = wp.vec3(qvel[w, ball_dofadr], qvel[w, ball_dofadr + 1], qvel[w, ball_dofadr + 2])

    cam = site_xpos[w, camera_site]
    camera_pos[w] = cam
    camera_rot[w] = site_xmat[w, camera_site]
    camera_lin_vel[w] = point_velocity(cvel[w, head_body], com_root, cam)
    camera_ang_vel[w] = wp.spatial_top(cvel[w, head_body])


def extract(m: RobotModel, d: mjw.Data, robot: Robot, ball: Ball, camera: Camera) -> None:
    wp.launch(extract_state, dim=d.qpos.shape[0], device=d.qpos.device, inputs=[
        m.joint_qposadr, m.joint_dofadr, m.trunk_body, m.foot_bodies, m.head_body, m.camera_site, m.ball_qposadr,
        m.ball_dofadr, d.qpos, d.qvel, d.xpos, d.xquat, d.cvel, d.subtree_com, d.site_xpos, d.site_xmat,
    ], outputs=[
        robot.base_pos, robot.base_quat, robot.base_lin_vel_world, robot.base_ang_vel_world, robot.base_lin_vel_base,
        robot.base_ang_vel_base, robot.gravity_base, robot.joint_pos, robot.joint_vel, robot.feet_pos,
        robot.feet_vel, robot.feet_yaw, robot.feet_roll, ball.ball_pos, ball.ball_vel, camera.camera_pos,
        camera.camera_rot, camera.camera_lin_vel, camera.camera_ang_vel,
    ])
