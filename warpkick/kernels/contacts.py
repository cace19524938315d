"""Who touches what: foot contacts, penalized collisions and ball touches from MJWarp's contact list."""

from __future__ import annotations

from typing import TYPE_CHECKING

import warp as wp

from warpkick.kernels.types import Contacts, RobotModel

if TYPE_CHECKING:
    import mujoco_warp as mjw

# geom classes (the sim builds a per-geom table of these)
GEOM_OTHER = 0
GEOM_FLOOR = 1
GEOM_LEFT_FOOT = 2
GEOM_RIGHT_FOOT = 3
GEOM_ROBOT = 4  # any other robot geom: legs, arms, torso, head
GEOM_BALL = 5
GEOM_GOAL = 6


@wp.func
def is_robot(c: int) -> bool:
    return c == GEOM_LEFT_FOOT or c == GEOM_RIGHT_FOOT or c == GEOM_ROBOT


@wp.kernel
def classify_contacts(
    # Model:
    geom_class: wp.array(dtype=int),
    # Data in:
    nacon: wp.array(dtype=int),
    contact_geom: wp.array(dtype=wp.vec2i),
    contact_worldid: wp.array(dtype=int),
    # Out (zeroed before the launch):
    foot_contact_count: wp.array2d(dtype=int),
    collision_count: wp.array(dtype=int),
):
    """One thread per contact slot. A collision is a robot geom other than a foot touching the floor, or
    the robot touching itself; the ball touching the robot is not one (`count_ball_touches`)."""
    i = wp.tid()
    if i >= nacon[0]:
        return
    g = contact_geom[i]
    w = contact_worldid[i]
    a = geom_class[g[0]]
    b = geom_class[g[1]]
    if a == GEOM_FLOOR or b == GEOM_FLOOR:
        other = wp.where(a == GEOM_FLOOR, b, a)
        if other == GEOM_LEFT_FOOT:
            wp.atomic_add(foot_contact_count, w, 0, 1)
        elif other == GEOM_RIGHT_FOOT:
            wp.atomic_add(foot_contact_count, w, 1, 1)
        elif other == GEOM_ROBOT:
            wp.atomic_add(collision_count, w, 1)
    elif is_robot(a) and is_robot(b):
        wp.atomic_add(collision_count, w, 1)


@wp.kernel
def count_ball_touches(
    # Model:
    geom_class: wp.array(dtype=int),
    # Data in:
    nacon: wp.array(dtype=int),
    contact_geom: wp.array(dtype=wp.vec2i),
    contact_worldid: wp.array(dtype=int),
    # In/Out (zeroed at the start of a control step):
    ball_robot_count: wp.array(dtype=int),
):
    """Adds the ball-robot contacts of one physics substep: launched after every substep, because a
    kick's contact can last less than a control step and be over by its last substep."""
    i = wp.tid()
    if i >= nacon[0]:
        return
    g = contact_geom[i]
    a = geom_class[g[0]]
    b = geom_class[g[1]]
    if (a == GEOM_BALL and is_robot(b)) or (b == GEOM_BALL and is_robot(a)):
        wp.atomic_add(ball_robot_count, contact_worldid[i], 1)


# --- launchers --------------------------------------------------------------------------------------


def classify(m: RobotModel, d: mjw.Data, c: Contacts) -> None:
    """Foot contacts and penalized collisions of the current contact list."""
    c.foot_contact_count.zero_()
    c.collision_count.zero_()
    wp.launch(classify_contacts, dim=d.naconmax, device=c.collision_count.device, inputs=[
        m.geom_class, d.nacon, d.contact.geom, d.contact.worldid,
    ], outputs=[c.foot_contact_count, c.collision_count])


def add_ball_touches(m: RobotModel, d: mjw.Data, c: Contacts) -> None:
    """Adds the current contact list's ball-robot contacts to `ball_robot_count`."""
    wp.launch(count_ball_touches, dim=d.naconmax, device=c.ball_robot_count.device, inputs=[
        m.geom_class, d.nacon, d.contact.geom, d.contact.worldid,
    ], outputs=[c.ball_robot_count])
