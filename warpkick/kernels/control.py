"""Actions to joint targets, and the PD torque that runs every physics substep."""

from __future__ import annotations

from typing import TYPE_CHECKING

import warp as wp

from warpkick.kernels.types import NUM_JOINTS, Actuation, Clock, Pushes, RobotModel, vecj

if TYPE_CHECKING:
    import mujoco_warp as mjw


@wp.kernel
def actions_to_targets(
    # In:
    action: wp.array(dtype=vecj),
    default_joint_pos: vecj,
    action_scale: float,
    action_clip: float,
    # Out:
    q_target_prev: wp.array(dtype=vecj),
    q_target: wp.array(dtype=vecj),
    power_abs: wp.array(dtype=float),
):
    """q_target = q_default + scale * clip(action); the old target is kept for the actuation delay."""
    w = wp.tid()
    a = action[w]
    q = default_joint_pos
    for j in range(NUM_JOINTS):
        q[j] = default_joint_pos[j] + action_scale * wp.clamp(a[j], -action_clip, action_clip)
    q_target_prev[w] = q_target[w]
    q_target[w] = q
    power_abs[w] = 0.0


@wp.func
def acting_target(substep: int, delay_substeps: int, q_target: vecj, q_target_prev: vecj) -> vecj:
    """The joint targets acting in a substep: for the first `delay_substeps` substeps of a control step
    the previous step's still act (a per-world actuation delay)."""
    if substep < delay_substeps:
        return q_target_prev
    return q_target


@wp.kernel
def pd_torque(
    # Model:
    joint_qposadr: wp.array(dtype=int),
    joint_dofadr: wp.array(dtype=int),
    effort_limit: vecj,
    # Data in:
    qpos: wp.array2d(dtype=float),
    qvel: wp.array2d(dtype=float),
    # In:
    substep: int,
    substeps: int,
    q_target: wp.array(dtype=vecj),
    q_target_prev: wp.array(dtype=vecj),
    kp: wp.array(dtype=vecj),
    kd: wp.array(dtype=vecj),
    delay_substeps: wp.array(dtype=int),
    # Out:
    ctrl: wp.array2d(dtype=float),
    torque: wp.array(dtype=vecj),
    power_abs: wp.array(dtype=float),
):
    """tau = kp (q* - q) - kd qdot, clipped to the effort limit, written to ctrl (motor actuators),
    with the targets that act in this substep (`acting_target`). `power_abs` accumulates the substep
    mean of sum_j |tau_j qdot_j| [W]."""
    w = wp.tid()
    target = acting_target(substep, delay_substeps[w], q_target[w], q_target_prev[w])
    gains_p = kp[w]
    gains_d = kd[w]
    tau = vecj()
    power = float(0.0)
    for j in range(NUM_JOINTS):
        q = qpos[w, joint_qposadr[j]]
        qd = qvel[w, joint_dofadr[j]]
        t = wp.clamp(gains_p[j] * (target[j] - q) - gains_d[j] * qd, -effort_limit[j], effort_limit[j])
        tau[j] = t
        ctrl[w, j] = t
        power += wp.abs(t * qd)
    torque[w] = tau
    power_abs[w] = power_abs[w] + power / float(substeps)


@wp.kernel
def advance_counters(episode_step: wp.array(dtype=int), counter: wp.array(dtype=int)):
    """Steps since each world's reset, and the global step counter that keys random draws."""
    w = wp.tid()
    episode_step[w] = episode_step[w] + 1
    if w == 0:
        counter[0] = counter[0] + 1


@wp.kernel
def reset_actuation(
    mask: wp.array(dtype=bool),
    default_joint_pos: vecj,
    action: wp.array(dtype=vecj),
    q_target: wp.array(dtype=vecj),
    q_target_prev: wp.array(dtype=vecj),
    episode_step: wp.array(dtype=int),
    push_force: wp.array(dtype=wp.vec3),
    push_torque: wp.array(dtype=wp.vec3),
):
    """A reset world holds the default pose: zero action, both targets (current and delayed) default."""
    w = wp.tid()
    if not mask[w]:
        return
    action[w] = vecj()
    q_target[w] = default_joint_pos
    q_target_prev[w] = default_joint_pos
    episode_step[w] = 0
    push_force[w] = wp.vec3(0.0)
    push_torque[w] = wp.vec3(0.0)


# --- launchers --------------------------------------------------------------------------------------


def targets_from_actions(m: RobotModel, a: Actuation, action_scale: float, action_clip: float) -> None:
    wp.launch(actions_to_targets, dim=a.action.shape[0], device=a.action.device,
              inputs=[a.action, m.default_joint_pos, action_scale, action_clip],
              outputs=[a.q_target_prev, a.q_target, a.power_abs])


def pd_substep(m: RobotModel, d: mjw.Data, a: Actuation, substep: int, substeps: int) -> None:
    """The PD torques of one physics substep, into `d.ctrl`."""
    wp.launch(pd_torque, dim=a.action.shape[0], device=a.action.device, inputs=[
        m.joint_qposadr, m.joint_dofadr, m.effort_limit, d.qpos, d.qvel, substep, substeps, a.q_target,
        a.q_target_prev, a.kp, a.kd, a.delay_substeps,
    ], outputs=[d.ctrl, a.torque, a.power_abs])


def advance_clock(clock: Clock) -> None:
    wp.launch(advance_counters, dim=clock.episode_step.shape[0], device=clock.counter.device,
              inputs=[clock.episode_step, clock.counter])


def hold_default_pose(m: RobotModel, mask: wp.array, a: Actuation, clock: Clock, pushes: Pushes) -> None:
    """The actuation of a reset world (`reset_actuation`)."""
    wp.launch(reset_actuation, dim=a.action.shape[0], device=a.action.device, inputs=[mask, m.default_joint_pos],
              outputs=[a.action, a.q_target, a.q_target_prev, clock.episode_step, pushes.push_force,
                       pushes.push_torque])
