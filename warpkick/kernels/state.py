"""The task's view of the simulator: per-world robot, ball and camera state in named frames.

`extract_state` reads the physics view (`types.PhysicsView`, whichever backend filled it) after a
control step's physics and writes everything that rewards, commands, perception and observations
read, so those kernels never touch the simulator's layout.
"""

from __future__ import annotations

import warp as wp

from warpkick.kernels.geometry import quat_rotate, quat_rotate_inv, roll_of, yaw_of
from warpkick.kernels.types import NUM_JOINTS, Ball, Camera, PhysicsView, Robot, RobotModel, vecj


@wp.kernel
def extract_state(
    # Model:
    joint_qposadr: wp.array(dtype=int),
    joint_dofadr: wp.array(dtype=int),
    ball_qposadr: int,
    ball_dofadr: int,
    # Physics view in:
    qpos: wp.array2d(dtype=float),
    qvel: wp.array2d(dtype=float),
    view_feet_pos: wp.array2d(dtype=wp.vec3),
    view_feet_quat: wp.array2d(dtype=wp.quat),
    view_feet_vel: wp.array2d(dtype=wp.vec3),
    view_camera_pos: wp.array(dtype=wp.vec3),
    view_camera_rot: wp.array(dtype=wp.mat33),
    view_camera_lin_vel: wp.array(dtype=wp.vec3),
    view_camera_ang_vel: wp.array(dtype=wp.vec3),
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

    feet_yaw_w = wp.vec2()
    feet_roll_w = wp.vec2()
    for i in range(2):
        feet_pos[w, i] = view_feet_pos[w, i]
        feet_vel[w, i] = view_feet_vel[w, i]
        feet_yaw_w[i] = yaw_of(view_feet_quat[w, i])
        feet_roll_w[i] = roll_of(view_feet_quat[w, i])
    feet_yaw[w] = feet_yaw_w
    feet_roll[w] = feet_roll_w

    ball_pos[w] = wp.vec3(qpos[w, ball_qposadr], qpos[w, ball_qposadr + 1], qpos[w, ball_qposadr + 2])
    ball_vel[w] = wp.vec3(qvel[w, ball_dofadr], qvel[w, ball_dofadr + 1], qvel[w, ball_dofadr + 2])

    camera_pos[w] = view_camera_pos[w]
    camera_rot[w] = view_camera_rot[w]
    camera_lin_vel[w] = view_camera_lin_vel[w]
    camera_ang_vel[w] = view_camera_ang_vel[w]


def extract(m: RobotModel, view: PhysicsView, robot: Robot, ball: Ball, camera: Camera) -> None:
    wp.launch(extract_state, dim=view.qpos.shape[0], device=view.qpos.device, inputs=[
        m.joint_qposadr, m.joint_dofadr, m.ball_qposadr, m.ball_dofadr, view.qpos, view.qvel, view.feet_pos,
        view.feet_quat, view.feet_vel, view.camera_pos, view.camera_rot, view.camera_lin_vel, view.camera_ang_vel,
    ], outputs=[
        robot.base_pos, robot.base_quat, robot.base_lin_vel_world, robot.base_ang_vel_world, robot.base_lin_vel_base,
        robot.base_ang_vel_base, robot.gravity_base, robot.joint_pos, robot.joint_vel, robot.feet_pos,
        robot.feet_vel, robot.feet_yaw, robot.feet_roll, ball.ball_pos, ball.ball_vel, camera.camera_pos,
        camera.camera_rot, camera.camera_lin_vel, camera.camera_ang_vel,
    ])
