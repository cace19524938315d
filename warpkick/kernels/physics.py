"""How each physics backend fills the physics view (`types.PhysicsView`) and takes its controls.

- Both: `frames_from_data` writes the view's feet and camera frames from the simulator's kinematics
  (body and site poses, com-based velocities) of the current state, after every step and reset.
- `mujoco_warp`: `apply_trunk_wrench` writes the trunk push into `xfrc_applied`; the PD torque is
  `control.pd_torque`, launched before every substep; the contact classes come from its contact list
  (`contacts`).
- `mujoco` (C MuJoCo): each actuator is the PD law itself (gain kp, bias -kp q - kd qdot, force
  clamped to the effort limit), so a control step's substeps run without leaving C. `substep_targets`
  gives each substep's joint targets (the actuation delay's choice of `control.acting_target`), and
  `read_sensors` turns the sensor values that every substep recorded (`SensorLayout`) into the contact
  counts, the torque and the power.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Protocol

import warp as wp

from warpkick.kernels.control import acting_target
from warpkick.kernels.types import NUM_JOINTS, Actuation, Contacts, PhysicsView, Pushes, vecj

if TYPE_CHECKING:
    import mujoco_warp as mjw


class FrameSource(Protocol):
    """The kinematics `frames_from_data` reads, (nworld, ...) as in MJWarp's Data: its Data, or the C
    MuJoCo worlds' own arrays gathered in the same shapes."""

    qpos: wp.array
    xpos: wp.array
    xquat: wp.array
    cvel: wp.array
    subtree_com: wp.array
    site_xpos: wp.array
    site_xmat: wp.array


@wp.func
def point_velocity(cvel: wp.spatial_vector, subtree_com_root: wp.vec3, point: wp.vec3) -> wp.vec3:
    """World velocity of a point fixed to a body, from MuJoCo's com-based body velocity (rot:lin)."""
    ang = wp.spatial_top(cvel)
    lin = wp.spatial_bottom(cvel)
    return lin + wp.cross(ang, point - subtree_com_root)


@wp.kernel
def frames_from_data(
    # Model:
    trunk_body: int,
    foot_bodies: wp.vec2i,
    head_body: int,
    camera_site: int,
    # Data in:
    xpos: wp.array2d(dtype=wp.vec3),
    xquat: wp.array2d(dtype=wp.quat),
    cvel: wp.array2d(dtype=wp.spatial_vector),
    subtree_com: wp.array2d(dtype=wp.vec3),
    site_xpos: wp.array2d(dtype=wp.vec3),
    site_xmat: wp.array2d(dtype=wp.mat33),
    # Out:
    feet_pos: wp.array2d(dtype=wp.vec3),
    feet_quat: wp.array2d(dtype=wp.quat),
    feet_vel: wp.array2d(dtype=wp.vec3),
    camera_pos: wp.array(dtype=wp.vec3),
    camera_rot: wp.array(dtype=wp.mat33),
    camera_lin_vel: wp.array(dtype=wp.vec3),
    camera_ang_vel: wp.array(dtype=wp.vec3),
):
    w = wp.tid()
    com_root = subtree_com[w, trunk_body]
    for i in range(2):
        b = foot_bodies[i]
        feet_pos[w, i] = xpos[w, b]
        feet_quat[w, i] = xquat[w, b]
        feet_vel[w, i] = point_velocity(cvel[w, b], com_root, xpos[w, b])
    cam = site_xpos[w, camera_site]
    camera_pos[w] = cam
    camera_rot[w] = site_xmat[w, camera_site]
    camera_lin_vel[w] = point_velocity(cvel[w, head_body], com_root, cam)
    camera_ang_vel[w] = wp.spatial_top(cvel[w, head_body])


@wp.kernel
def apply_trunk_wrench(
    trunk_body: int,
    push_force: wp.array(dtype=wp.vec3),
    push_torque: wp.array(dtype=wp.vec3),
    xfrc_applied: wp.array2d(dtype=wp.spatial_vector),
):
    w = wp.tid()
    f = push_force[w]
    tau = push_torque[w]
    xfrc_applied[w, trunk_body] = wp.spatial_vector(f[0], f[1], f[2], tau[0], tau[1], tau[2])


@wp.kernel
def substep_targets(
    q_target: wp.array(dtype=vecj),
    q_target_prev: wp.array(dtype=vecj),
    delay_substeps: wp.array(dtype=int),
    # Out:
    targets: wp.array2d(dtype=vecj),
):
    """targets[w, k]: the joint targets acting in substep k (the previous step's during the delay)."""
    w, k = wp.tid()
    targets[w, k] = acting_target(k, delay_substeps[w], q_target[w], q_target_prev[w])


@wp.struct
class SensorLayout:
    """Where each quantity is in a substep's sensor values (C MuJoCo's `sensor_adr`)."""

    left_foot_floor: int
    right_foot_floor: int
    robot_floor: int
    robot_robot: int
    ball_robot: int
    actuator_force: int
    """The first of NUM_JOINTS consecutive values (joint order)."""
    joint_vel: int


@wp.func
def sensor_count(values: wp.array3d(dtype=float), w: int, k: int, adr: int) -> int:
    return int(values[w, k, adr] + 0.5)


@wp.kernel
def read_sensors(
    # Model:
    layout: SensorLayout,
    # In: every substep's sensor values, computed (as MuJoCo does) before the substep integrated
    values: wp.array3d(dtype=float),
    # Out:
    foot_contact_count: wp.array2d(dtype=int),
    collision_count: wp.array(dtype=int),
    ball_robot_count: wp.array(dtype=int),
    torque: wp.array(dtype=vecj),
    power_abs: wp.array(dtype=float),
):
    """As the `mujoco_warp` backend counts them: the contacts of the last substep, the ball touches summed
    over the substeps; the last substep's torque and the substep mean of sum_j |tau_j qdot_j|
    (`control.pd_torque`)."""
    w = wp.tid()
    last = values.shape[1] - 1
    left = sensor_count(values, w, last, layout.left_foot_floor)
    right = sensor_count(values, w, last, layout.right_foot_floor)
    foot_contact_count[w, 0] = left
    foot_contact_count[w, 1] = right
    collision_count[w] = (sensor_count(values, w, last, layout.robot_floor) - left - right
                          + sensor_count(values, w, last, layout.robot_robot))
    touches = int(0)
    power = float(0.0)
    tau = vecj()
    for k in range(values.shape[1]):
        touches += sensor_count(values, w, k, layout.ball_robot)
        for j in range(NUM_JOINTS):
            tau[j] = values[w, k, layout.actuator_force + j]
            power += wp.abs(tau[j] * values[w, k, layout.joint_vel + j])
    ball_robot_count[w] = touches
    torque[w] = tau
    power_abs[w] = power / float(values.shape[1])


# --- launchers --------------------------------------------------------------------------------------


def frames(trunk_body: int, foot_bodies: wp.vec2i, head_body: int, camera_site: int, d: FrameSource,
           view: PhysicsView) -> None:
    """The view's frames from the simulator's kinematics (of the current qpos / qvel)."""
    wp.launch(frames_from_data, dim=d.qpos.shape[0], device=d.qpos.device, inputs=[
        trunk_body, foot_bodies, head_body, camera_site, d.xpos, d.xquat, d.cvel, d.subtree_com, d.site_xpos,
        d.site_xmat,
    ], outputs=[view.feet_pos, view.feet_quat, view.feet_vel, view.camera_pos, view.camera_rot, view.camera_lin_vel,
                view.camera_ang_vel])


def trunk_wrench(trunk_body: int, pushes: Pushes, d: mjw.Data) -> None:
    """This step's trunk push into MJWarp's `xfrc_applied`."""
    wp.launch(apply_trunk_wrench, dim=pushes.push_force.shape[0], device=pushes.push_force.device,
              inputs=[trunk_body, pushes.push_force, pushes.push_torque], outputs=[d.xfrc_applied])


def targets_per_substep(a: Actuation, targets: wp.array) -> None:
    """Each substep's acting joint targets into `targets` (nworld, substeps)."""
    wp.launch(substep_targets, dim=targets.shape, device=targets.device,
              inputs=[a.q_target, a.q_target_prev, a.delay_substeps], outputs=[targets])


def from_sensors(layout: SensorLayout, values: wp.array, contacts: Contacts, a: Actuation) -> None:
    """Contacts, torque and power of a control step from its substeps' sensor values."""
    wp.launch(read_sensors, dim=values.shape[0], device=values.device, inputs=[layout, values], outputs=[
        contacts.foot_contact_count, contacts.collision_count, contacts.ball_robot_count, a.torque, a.power_abs,
    ])
