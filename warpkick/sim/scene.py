"""The RoboCup field: floor, goals, ball and the T1, composed as one `MjSpec`.

World frame: z up, +x toward the opponent goal at x = +field_length/2. The floor is an infinite plane
(robots may start past the end lines); field lines are visual only. Every contact is an explicit pair
(all geoms have contype = conaffinity = 0): the robot's feet, legs, arms, torso and head touch the
floor; the ball touches the floor (condim 6: rolling friction), the feet, the legs and the goal frames;
the robot touches itself in the pairs of `sim.self_collisions` (`t1.self_collision_pairs`). The robot is
warpkick's T1 (`warpkick.sim.t1`) or, with `sim.robot_mjcf`, a user's T1 MJCF (`warpkick.sim.mjcf`).
"""

from __future__ import annotations

import mujoco

from warpkick.config import SceneConfig, SimConfig
from warpkick.sim import mjcf, t1

FLOOR = "floor"
BALL = "ball"
BALL_JOINT = "ball_root"
GOAL_GEOMS = ("goal_post_left", "goal_post_right", "goal_crossbar",
              "own_goal_post_left", "own_goal_post_right", "own_goal_crossbar")

# robot geoms that rest on / may hit the floor (the feet, and what touches it when the robot falls)
ROBOT_FLOOR_GEOMS = (*t1.FOOT_GEOMS[0], *t1.FOOT_GEOMS[1], *t1.LEG_GEOMS, *t1.BODY_GEOMS)
BALL_ROBOT_GEOMS = (*t1.FOOT_GEOMS[0], *t1.FOOT_GEOMS[1], *t1.LEG_GEOMS)

_LINE_RGBA = (0.95, 0.95, 0.95, 1.0)
_LINE_HALF_WIDTH = 0.025


def soccer_spec(scene: SceneConfig, sim: SimConfig | None = None) -> mujoco.MjSpec:
    """The field, both goals, a ball and a T1. `sim` sets the timestep, solver iterations, the robot's model
    and its self-contacts."""
    sim = sim or SimConfig()
    spec = mjcf.robot_spec(sim.robot_mjcf) if sim.robot_mjcf else t1.t1_spec()
    robot = spec.copy().compile()
    spec.modelname = "warpkick_soccer"
    spec.option.timestep = sim.dt
    spec.option.iterations = sim.solver_iterations
    spec.option.ls_iterations = sim.ls_iterations
    spec.visual.global_.offwidth = 1280
    spec.visual.global_.offheight = 720
    spec.visual.map.shadowclip = 0.3  # shadows near the camera only: the default streaks the far field black
    world = spec.worldbody
    world.add_light(name="sun", pos=(0.0, 0.0, 12.0), dir=(0.0, 0.0, -1.0),
                    type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL)
    world.add_geom(name=FLOOR, type=mujoco.mjtGeom.mjGEOM_PLANE, size=(0.0, 0.0, 0.05), contype=0, conaffinity=0,
                   rgba=(0.2, 0.45, 0.2, 1.0))
    _add_field_lines(world, scene)
    _add_goals(world, scene)
    ball = world.add_body(name=BALL, pos=(1.0, 0.0, scene.ball_radius))
    ball.add_freejoint(name=BALL_JOINT)
    ball.explicitinertial = True
    ball.mass = scene.ball_mass
    ball.ipos = (0.0, 0.0, 0.0)
    # thin-shelled sphere: I = 2/3 m r^2
    inertia = 2.0 / 3.0 * scene.ball_mass * scene.ball_radius**2
    ball.inertia = (inertia, inertia, inertia)
    ball.add_geom(name=BALL, type=mujoco.mjtGeom.mjGEOM_SPHERE, size=(scene.ball_radius, 0.0, 0.0),
                  contype=0, conaffinity=0, rgba=(0.95, 0.95, 0.95, 1.0), density=0.0)
    _add_pairs(spec, scene)
    for g1, g2 in t1.self_collision_pairs(robot, sim.self_collisions):
        spec.add_pair(name=f"{g1}__{g2}", geomname1=g1, geomname2=g2, condim=3)
    return spec


def _add_field_lines(world: mujoco.MjsBody, scene: SceneConfig) -> None:
    half_l, half_w = scene.field_length / 2, scene.field_width / 2
    lines = {
        "line_touch_left": ((0.0, half_w, 0.0), (half_l, _LINE_HALF_WIDTH)),
        "line_touch_right": ((0.0, -half_w, 0.0), (half_l, _LINE_HALF_WIDTH)),
        "line_goal_opponent": ((half_l, 0.0, 0.0), (_LINE_HALF_WIDTH, half_w)),
        "line_goal_own": ((-half_l, 0.0, 0.0), (_LINE_HALF_WIDTH, half_w)),
        "line_half": ((0.0, 0.0, 0.0), (_LINE_HALF_WIDTH, half_w)),
    }
    for name, (pos, (hx, hy)) in lines.items():
        world.add_geom(name=name, type=mujoco.mjtGeom.mjGEOM_BOX, size=(hx, hy, 0.001), pos=(pos[0], pos[1], 0.001),
                       contype=0, conaffinity=0, group=2, rgba=_LINE_RGBA)


def _add_goals(world: mujoco.MjsBody, scene: SceneConfig) -> None:
    post_y = scene.goal_width / 2 + scene.post_radius
    for prefix, x in (("", scene.goal_x), ("own_", -scene.goal_x)):
        # posts stand on the goal line, behind it so that the line is the goal's front face
        px = x + (scene.post_radius if x > 0 else -scene.post_radius)
        for side, y in (("left", post_y), ("right", -post_y)):
            world.add_geom(name=f"{prefix}goal_post_{side}", type=mujoco.mjtGeom.mjGEOM_CAPSULE,
                           fromto=(px, y, 0.0, px, y, scene.goal_height), size=(scene.post_radius, 0.0, 0.0),
                           contype=0, conaffinity=0, rgba=(1.0, 1.0, 1.0, 1.0))
        world.add_geom(name=f"{prefix}goal_crossbar", type=mujoco.mjtGeom.mjGEOM_CAPSULE,
                       fromto=(px, -post_y, scene.goal_height, px, post_y, scene.goal_height),
                       size=(scene.post_radius, 0.0, 0.0), contype=0, conaffinity=0, rgba=(1.0, 1.0, 1.0, 1.0))


def _add_pairs(spec: mujoco.MjSpec, scene: SceneConfig) -> None:
    foot_friction = (scene.foot_friction, scene.foot_friction, 0.005, 0.0001, 0.0001)
    for geom in ROBOT_FLOOR_GEOMS:
        is_foot = geom in t1.FOOT_GEOMS[0] + t1.FOOT_GEOMS[1]
        spec.add_pair(name=f"{geom}__{FLOOR}", geomname1=geom, geomname2=FLOOR, condim=3,
                      friction=foot_friction if is_foot else (1.0, 1.0, 0.005, 0.0001, 0.0001))
    roll = scene.ball_rolling_friction
    spec.add_pair(name=f"{BALL}__{FLOOR}", geomname1=BALL, geomname2=FLOOR, condim=6,
                  friction=(scene.ball_friction, scene.ball_friction, 0.005, roll, roll))
    for geom in BALL_ROBOT_GEOMS:
        spec.add_pair(name=f"{BALL}__{geom}", geomname1=BALL, geomname2=geom, condim=3,
                      friction=(scene.ball_friction, scene.ball_friction, 0.005, 0.0001, 0.0001))
    for geom in GOAL_GEOMS:
        spec.add_pair(name=f"{BALL}__{geom}", geomname1=BALL, geomname2=geom, condim=3,
                      friction=(scene.ball_friction, scene.ball_friction, 0.005, 0.0001, 0.0001))


def soccer_model(scene: SceneConfig, sim: SimConfig | None = None) -> mujoco.MjModel:
    return soccer_spec(scene, sim).compile()
