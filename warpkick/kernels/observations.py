"""Observation groups (paper: Summary of Observation Space), written every step inside the env's graph.

The layouts below are the documentation: `(name, dims, scale, note)` in vector order. Three groups
(`Observations`): `teacher` (`TEACHER_LAYOUT`: proprioception, commands, gait and the privileged state;
the teacher's actor and critic read it), `student` (the newest `STUDENT_LAYOUT` frame: the same
proprioception, commands and gait plus the *perceived* ball and goal positions) and `history` (the
last `HISTORY_LENGTH` student frames in time order, oldest first, which the student policy reads).
The frames go into a ring buffer, and one copy per step puts them in time order.
Positions and velocities of the ball and goal are in the robot base frame, (x, y).
"""

from __future__ import annotations

import warp as wp

from warpkick.kernels.geometry import quat_rotate_inv
from warpkick.kernels.types import (
    NUM_JOINTS,
    Actuation,
    Ball,
    Commands,
    Perception,
    Pushes,
    Robot,
    RobotModel,
    WorldParams,
    per_world,
    state_group,
    vecj,
)

HISTORY_LENGTH = 50

JOINT_VEL_SCALE = 0.1
PUSH_FORCE_SCALE = 0.1
PUSH_TORQUE_SCALE = 0.5

_PROPRIO = (
    ("commands", 3, 1.0, "(v^x, v^y, w^z) magnitudes of the chase command"),
    ("gait_cycle", 2, 1.0, "(cos 2 pi phi, sin 2 pi phi)"),
    ("gravity", 3, 1.0, "gravity direction in the base frame (IMU)"),
    ("angular_velocity", 3, 1.0, "base frame [rad/s] (IMU)"),
    ("joint_position", NUM_JOINTS, 1.0, "q - q_default [rad]"),
    ("joint_velocity", NUM_JOINTS, JOINT_VEL_SCALE, "qdot [rad/s]"),
    ("previous_action", NUM_JOINTS, 1.0, "the action applied last step"),
)
TEACHER_LAYOUT = _PROPRIO + (
    ("body_mass", 1, 1.0, "trunk mass scale - 1"),
    ("body_com", 3, 1.0, "trunk CoM offset [m]"),
    ("base_linear_velocity", 3, 1.0, "base frame [m/s]"),
    ("base_height", 1, 1.0, "trunk height [m]"),
    ("push_force", 2, PUSH_FORCE_SCALE, "horizontal push on the trunk, world frame [N]"),
    ("push_torque", 3, PUSH_TORQUE_SCALE, "push torque on the trunk, world frame [N m]"),
    ("ball_position", 2, 1.0, "true ball, base frame [m]"),
    ("goal_position", 2, 1.0, "true goal centre, base frame [m]"),
    ("ball_velocity", 2, 1.0, "true ball velocity, base frame [m/s]"),
    ("ball_mass", 1, 1.0, "[kg]"),
    ("ball_friction", 1, 1.0, "sliding friction coefficient"),
)
STUDENT_LAYOUT = _PROPRIO + (
    ("noisy_ball_position", 2, 1.0, "perceived ball, base frame [m]; zeros between updates / out of view"),
    ("noisy_goal_position", 2, 1.0, "perceived goal centre, base frame [m]"),
)
TEACHER_DIM = sum(d for _, d, _, _ in TEACHER_LAYOUT)
STUDENT_DIM = sum(d for _, d, _, _ in STUDENT_LAYOUT)
PROPRIO_DIM = sum(d for _, d, _, _ in _PROPRIO)


GROUP_SHAPES = {"teacher": (TEACHER_DIM,), "student": (STUDENT_DIM,), "history": (HISTORY_LENGTH, STUDENT_DIM)}
GROUPS = tuple(GROUP_SHAPES)
GROUP_LAYOUTS = {"teacher": TEACHER_LAYOUT, "student": STUDENT_LAYOUT, "history": STUDENT_LAYOUT}
"""Each group's vector layout (a history's: one frame's)."""


@state_group
class Observations:
    """What the policies read, one field per group of `GROUP_SHAPES`, and the ring buffer behind `history`."""

    teacher = per_world(float, "the teacher's observation, TEACHER_LAYOUT", TEACHER_DIM)
    student = per_world(float, "the student's newest frame, STUDENT_LAYOUT", STUDENT_DIM)
    history = per_world(float, "the last HISTORY_LENGTH student frames in time order: [:, -1] is `student`",
                        HISTORY_LENGTH, STUDENT_DIM)
    history_ring = per_world(float, "the same frames as a ring buffer: the newest at history_head - 1",
                             HISTORY_LENGTH, STUDENT_DIM)
    history_head = per_world(int, "the ring's slot for the next frame")


def layout_slices(layout) -> dict[str, slice]:
    out, start = {}, 0
    for name, dim, _, _ in layout:
        out[name] = slice(start, start + dim)
        start += dim
    return out


@wp.func
def put_vec2(out: wp.array2d(dtype=float), w: int, o: int, v: wp.vec2, scale: float) -> int:
    out[w, o] = scale * v[0]
    out[w, o + 1] = scale * v[1]
    return o + 2


@wp.func
def put_vec3(out: wp.array2d(dtype=float), w: int, o: int, v: wp.vec3, scale: float) -> int:
    out[w, o] = scale * v[0]
    out[w, o + 1] = scale * v[1]
    out[w, o + 2] = scale * v[2]
    return o + 3


@wp.func
def put_vecj(out: wp.array2d(dtype=float), w: int, o: int, v: vecj, scale: float) -> int:
    for j in range(NUM_JOINTS):
        out[w, o + j] = scale * v[j]
    return o + NUM_JOINTS


@wp.func
def put_proprio(out: wp.array2d(dtype=float), w: int, command: wp.vec3, gait: wp.vec2, gravity: wp.vec3,
                ang_vel: wp.vec3, joint_pos_rel: vecj, joint_vel: vecj, action: vecj) -> int:
    o = put_vec3(out, w, 0, command, 1.0)
    o = put_vec2(out, w, o, gait, 1.0)
    o = put_vec3(out, w, o, gravity, 1.0)
    o = put_vec3(out, w, o, ang_vel, 1.0)
    o = put_vecj(out, w, o, joint_pos_rel, 1.0)
    o = put_vecj(out, w, o, joint_vel, JOINT_VEL_SCALE)
    return put_vecj(out, w, o, action, 1.0)


@wp.func
def xy_in_base(base_quat: wp.quat, v_world: wp.vec3) -> wp.vec2:
    v = quat_rotate_inv(base_quat, v_world)
    return wp.vec2(v[0], v[1])


@wp.kernel
def teacher_observation(
    # In:
    command: wp.array(dtype=wp.vec3),
    gait_obs: wp.array(dtype=wp.vec2),
    gravity_base: wp.array(dtype=wp.vec3),
    base_ang_vel_base: wp.array(dtype=wp.vec3),
    joint_pos: wp.array(dtype=vecj),
    joint_vel: wp.array(dtype=vecj),
    action: wp.array(dtype=vecj),
    default_joint_pos: vecj,
    trunk_mass_scale: wp.array(dtype=float),
    trunk_com_offset: wp.array(dtype=wp.vec3),
    base_pos: wp.array(dtype=wp.vec3),
    base_quat: wp.array(dtype=wp.quat),
    base_lin_vel_base: wp.array(dtype=wp.vec3),
    push_force: wp.array(dtype=wp.vec3),
    push_torque: wp.array(dtype=wp.vec3),
    ball_pos: wp.array(dtype=wp.vec3),
    ball_vel: wp.array(dtype=wp.vec3),
    goal_pos: wp.vec2,
    ball_mass: wp.array(dtype=float),
    ball_friction: wp.array(dtype=float),
    # Out:
    obs: wp.array2d(dtype=float),
):
    w = wp.tid()
    o = put_proprio(obs, w, command[w], gait_obs[w], gravity_base[w], base_ang_vel_base[w],
                    joint_pos[w] - default_joint_pos, joint_vel[w], action[w])
    q = base_quat[w]
    p = base_pos[w]
    obs[w, o] = trunk_mass_scale[w] - 1.0
    o = put_vec3(obs, w, o + 1, trunk_com_offset[w], 1.0)
    o = put_vec3(obs, w, o, base_lin_vel_base[w], 1.0)
    obs[w, o] = p[2]
    f = push_force[w]
    o = put_vec2(obs, w, o + 1, wp.vec2(f[0], f[1]), PUSH_FORCE_SCALE)
    o = put_vec3(obs, w, o, push_torque[w], PUSH_TORQUE_SCALE)
    o = put_vec2(obs, w, o, xy_in_base(q, ball_pos[w] - p), 1.0)
    o = put_vec2(obs, w, o, xy_in_base(q, wp.vec3(goal_pos[0], goal_pos[1], 0.0) - p), 1.0)
    o = put_vec2(obs, w, o, xy_in_base(q, ball_vel[w]), 1.0)
    obs[w, o] = ball_mass[w]
    obs[w, o + 1] = ball_friction[w]


@wp.kernel
def student_observation(
    # In:
    command: wp.array(dtype=wp.vec3),
    gait_obs: wp.array(dtype=wp.vec2),
    gravity_base: wp.array(dtype=wp.vec3),
    base_ang_vel_base: wp.array(dtype=wp.vec3),
    joint_pos: wp.array(dtype=vecj),
    joint_vel: wp.array(dtype=vecj),
    action: wp.array(dtype=vecj),
    default_joint_pos: vecj,
    ball_obs_base: wp.array(dtype=wp.vec2),
    goal_obs_base: wp.array(dtype=wp.vec2),
    # In/Out:
    history: wp.array3d(dtype=float),
    history_head: wp.array(dtype=int),
    # Out:
    obs: wp.array2d(dtype=float),
):
    """Writes the newest student frame to `obs` and into the ring buffer at `history_head`."""
    w = wp.tid()
    o = put_proprio(obs, w, command[w], gait_obs[w], gravity_base[w], base_ang_vel_base[w],
                    joint_pos[w] - default_joint_pos, joint_vel[w], action[w])
    o = put_vec2(obs, w, o, ball_obs_base[w], 1.0)
    put_vec2(obs, w, o, goal_obs_base[w], 1.0)
    head = history_head[w]
    for k in range(obs.shape[1]):
        history[w, head, k] = obs[w, k]
    history_head[w] = (head + 1) % history.shape[1]


@wp.kernel
def clear_history(
    # In:
    reset: wp.array(dtype=bool),
    # Out:
    history: wp.array3d(dtype=float),
    history_head: wp.array(dtype=int),
):
    w, t = wp.tid()
    if not reset[w]:
        return
    for k in range(history.shape[2]):
        history[w, t, k] = 0.0
    if t == 0:
        history_head[w] = 0


@wp.kernel
def ordered_history(
    # In:
    history: wp.array3d(dtype=float),
    history_head: wp.array(dtype=int),
    # Out:
    out: wp.array3d(dtype=float),
):
    """out[w, k] = the k-th oldest frame: out[w, H-1] is the newest."""
    w, k = wp.tid()
    src = (history_head[w] + k) % history.shape[1]
    for f in range(history.shape[2]):
        out[w, k, f] = history[w, src, f]


# --- launchers --------------------------------------------------------------------------------------


def clear(mask: wp.array, obs: Observations) -> None:
    """Empty the masked worlds' history (a new episode's starts from zeros)."""
    wp.launch(clear_history, dim=obs.history_ring.shape[:2], device=mask.device, inputs=[mask],
              outputs=[obs.history_ring, obs.history_head])


def observe(m: RobotModel, goal_pos: wp.vec2, robot: Robot, commands: Commands, a: Actuation, world: WorldParams,
            pushes: Pushes, ball: Ball, perception: Perception, obs: Observations, history: bool = True) -> None:
    """Every observation group of the current state; the ordered `history` only where `history` (the ring
    buffer behind it is always written, so that turning it on later finds the episode's frames)."""
    n, device = robot.base_pos.shape[0], robot.base_pos.device
    wp.launch(teacher_observation, dim=n, device=device, inputs=[
        commands.command, commands.gait_obs, robot.gravity_base, robot.base_ang_vel_base, robot.joint_pos,
        robot.joint_vel, a.action, m.default_joint_pos, world.trunk_mass_scale, world.trunk_com_offset,
        robot.base_pos, robot.base_quat, robot.base_lin_vel_base, pushes.push_force, pushes.push_torque,
        ball.ball_pos, ball.ball_vel, goal_pos, world.ball_mass, world.ball_friction,
    ], outputs=[obs.teacher])
    wp.launch(student_observation, dim=n, device=device, inputs=[
        commands.command, commands.gait_obs, robot.gravity_base, robot.base_ang_vel_base, robot.joint_pos,
        robot.joint_vel, a.action, m.default_joint_pos, perception.ball_obs_base, perception.goal_obs_base,
    ], outputs=[obs.history_ring, obs.history_head, obs.student])
    if history:
        wp.launch(ordered_history, dim=obs.history.shape[:2], device=device,
                  inputs=[obs.history_ring, obs.history_head], outputs=[obs.history])
