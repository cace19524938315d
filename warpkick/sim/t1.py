"""The Booster T1 humanoid, built in code with `mujoco.MjSpec`.

The numbers below are the T1's physical parameters as Booster Robotics publish them (Apache-2.0) in
their T1 description: link offsets, joint axes, ranges and effort limits and the inertials from
`T1_serial.urdf` (the MJCF's trunk has no inertial, so MuJoCo would infer 15.3 kg from its geoms
instead of the real 11.7 kg), and the primitive collision capsules/spheres of `T1_serial.xml`.
The default pose and the PD gains are those of Booster's deploy config for the real robot.

Joints, actuators and `JOINT_NAMES` follow the SDK's serial order: head yaw, head pitch, left arm x4,
right arm x4, waist, left leg x6, right leg x6. That is the depth-first order of the body tree below,
so MuJoCo's qpos/qvel/ctrl order equals it (a test checks this).

Collisions are filtered explicitly: every geom has contype = conaffinity = 0 and the contacts that
exist are `<pair>`s, so no pair is ever generated twice. The scene adds them: the robot against the
floor and the ball, and against itself the pairs `self_collision_pairs` picks from the compiled
robot (by default every pair the real body has, as MuJoCo's own filter would give them).
"""

from __future__ import annotations

import dataclasses
import typing

import mujoco
import numpy as np

from warpkick.config import JOINT_GROUP_NAMES, SelfCollisions


@dataclasses.dataclass(frozen=True)
class Joint:
    name: str
    axis: tuple[float, float, float]
    range: tuple[float, float]
    effort: float  # N m, the URDF's effort limit; torques are clipped to it
    kp: float  # N m / rad, real-robot PD gain
    kd: float  # N m s / rad
    default: float  # rad, standing pose


@dataclasses.dataclass(frozen=True)
class Inertial:
    mass: float
    com: tuple[float, float, float]
    # ixx, iyy, izz, ixy, ixz, iyz about the CoM, in the link frame (URDF order re-arranged for MuJoCo)
    inertia: tuple[float, float, float, float, float, float]


@dataclasses.dataclass(frozen=True)
class Geom:
    name: str
    kind: str  # "capsule" | "sphere"
    size: tuple[float, ...]  # MuJoCo size: capsule (radius, half-length), sphere (radius,)
    pos: tuple[float, float, float]
    quat: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)


@dataclasses.dataclass(frozen=True)
class Link:
    name: str
    parent: str | None
    pos: tuple[float, float, float]  # joint origin in the parent link frame
    rpy: tuple[float, float, float]
    inertial: Inertial
    joint: Joint | None = None
    collision: tuple[Geom, ...] = ()
    visual: tuple[Geom, ...] = ()


_X, _Y, _Z = (1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)
# capsule orientations of the reference MJCF: along y (arms) and along x (feet)
_ALONG_Y = (0.707105, 0.707108, 0.0, 0.0)
_ALONG_X = (0.707105, 0.0, 0.707108, 0.0)
_ARM_KP, _ARM_KD = 20.0, 0.5
_HEAD_KP, _HEAD_KD = 20.0, 0.2


def _arm(side: str) -> list[Link]:
    s = 1.0 if side == "Left" else -1.0
    p = "L" if side == "Left" else "R"
    lo = side.lower()
    shoulder_roll = (-1.74, 1.57) if s > 0 else (-1.57, 1.74)
    elbow_yaw = (-2.44, 0.0) if s > 0 else (0.0, 2.44)
    return [
        Link(f"A{p}1", "Trunk", (0.0575, s * 0.1063, 0.219), (0.0, 0.00088113, 0.0),
             Inertial(0.53, (-0.000677, s * 0.044974, 0.0), (0.001293, 0.000293, 0.001367, -0.000017, 0.0, 0.0)),
             Joint(f"{side}_Shoulder_Pitch", _Y, (-3.31, 1.22), 18.0, _ARM_KP, _ARM_KD, 0.2),
             visual=(Geom(f"{lo}_shoulder_visual", "sphere", (0.04,), (0.0, s * 0.03, 0.0)),)),
        Link(f"A{p}2", f"A{p}1", (0.0, s * 0.047, 0.0), (0.0, 0.0, 0.0),
             Inertial(0.160, (0.003862, s * 0.037976, 0.0), (0.000345, 0.000177, 0.000401, s * 0.000008, 0.0, 0.0)),
             Joint(f"{side}_Shoulder_Roll", _X, shoulder_roll, 18.0, _ARM_KP, _ARM_KD, -s * 1.35),
             visual=(Geom(f"{lo}_upper_arm_visual", "capsule", (0.035, 0.03), (0.0, s * 0.03, 0.0), _ALONG_Y),)),
        Link(f"A{p}3", f"A{p}2", (0.00025, s * 0.0605, 0.0), (0.0, 0.0, 0.0),
             Inertial(1.02, (0.0, s * 0.085353, -0.000099), (0.012869, 0.000621, 0.012798, 0.0, 0.0, -s * 0.000024)),
             Joint(f"{side}_Elbow_Pitch", _Y, (-2.27, 2.27), 18.0, _ARM_KP, _ARM_KD, 0.0),
             collision=(Geom(f"{lo}_forearm", "capsule", (0.03, 0.075), (0.0, s * 0.05, 0.0), _ALONG_Y),)),
        Link(f"{lo}_hand_link", f"A{p}3", (0.0, s * 0.1471, 0.0), (0.0, 0.0, 0.0),
             Inertial(0.327214390850251, (-0.000108, s * 0.109573, 0.000591),
                      (0.008159, 0.000215, 0.008131, -s * 0.000003, 0.0, s * 0.000017)),
             Joint(f"{side}_Elbow_Yaw", _Z, elbow_yaw, 18.0, _ARM_KP, _ARM_KD, -s * 0.5),
             collision=(Geom(f"{lo}_hand", "capsule", (0.03, 0.0875), (0.0, s * 0.13, 0.0), _ALONG_Y),)),
    ]


def _leg(side: str) -> list[Link]:
    """The two legs differ in a few inertials (the URDF's right leg is not an exact mirror)."""
    s = 1.0 if side == "Left" else -1.0
    lo = side.lower()
    left = s > 0
    hip_roll = (-0.2, 1.57) if left else (-1.57, 0.2)
    hip_pitch_inertial = (
        Inertial(1.021, (0.000534, -0.007296, -0.018083), (0.001805, 0.001421, 0.001292, 0.000006, -0.000015, 0.000080))
        if left else
        Inertial(1.021, (0.000534, 0.007514, -0.018082), (0.001805, 0.001421, 0.001292, -0.000008, -0.000015, -0.000085))
    )
    hip_roll_inertial = Inertial(
        0.385, (0.001101 if left else 0.001099, 0.000024, -0.053750 if left else -0.053748),
        (0.001517, 0.001743, 0.000515, 0.0, 0.000017, 0.0))
    hip_yaw_inertial = (
        Inertial(2.166, (-0.007233, 0.000206, -0.089184), (0.025108, 0.025733, 0.002787, -0.000007, 0.002094, -0.000050))
        if left else
        Inertial(2.17, (-0.007191, -0.000149, -0.089220), (0.025137, 0.025762, 0.002787, 0.000006, 0.002086, 0.000044))
    )
    shank_inertial = (
        Inertial(1.73, (-0.006012, 0.000259, -0.124318), (0.034618, 0.034539, 0.001934, 0.000011, 0.001561, 0.000197))
        if left else
        Inertial(1.79, (-0.005741, -0.000541, -0.122602), (0.035098, 0.034958, 0.002039, -0.000009, 0.001554, -0.000086))
    )
    foot_com_x = -0.000249 if left else -0.000248
    return [
        Link(f"Hip_Pitch_{side}", "Waist", (0.0, s * 0.106, 0.0), (0.0, 0.0, 0.0), hip_pitch_inertial,
             Joint(f"{side}_Hip_Pitch", _Y, (-1.8, 1.57), 45.0, 200.0, 5.0, -0.2),
             visual=(Geom(f"{lo}_hip_visual", "sphere", (0.05,), (0.0, 0.0, -0.01)),)),
        Link(f"Hip_Roll_{side}", f"Hip_Pitch_{side}", (0.0, 0.0, -0.02), (0.0, 0.0, 0.0), hip_roll_inertial,
             Joint(f"{side}_Hip_Roll", _X, hip_roll, 30.0, 200.0, 5.0, 0.0),
             collision=(Geom(f"{lo}_thigh", "capsule", (0.05, 0.08), (0.0, 0.0, -0.08)),)),
        Link(f"Hip_Yaw_{side}", f"Hip_Roll_{side}", (0.0, 0.0, -0.081854), (0.0, 0.0, 0.0), hip_yaw_inertial,
             Joint(f"{side}_Hip_Yaw", _Z, (-1.0, 1.0), 30.0, 200.0, 5.0, 0.0),
             visual=(Geom(f"{lo}_thigh_visual", "capsule", (0.055, 0.05), (-0.007, 0.0, -0.08)),)),
        Link(f"Shank_{side}", f"Hip_Yaw_{side}", (-0.014, 0.0, -0.134), (0.0, 0.0, 0.0), shank_inertial,
             Joint(f"{side}_Knee_Pitch", _Y, (0.0, 2.34), 60.0, 200.0, 5.0, 0.4),
             collision=(Geom(f"{lo}_calf", "capsule", (0.05, 0.075), (0.0, 0.0, -0.12)),)),
        Link(f"Ankle_Cross_{side}", f"Shank_{side}", (0.0, 0.0, -0.28), (0.0, 0.0, 0.0),
             Inertial(0.073, (-0.003722, 0.0, -0.007981), (0.000012, 0.000029, 0.000025, 0.0, 0.000003, 0.0)),
             Joint(f"{side}_Ankle_Pitch", _Y, (-0.87, 0.35), 20.0, 50.0, 3.0, -0.25)),
        Link(f"{lo}_foot_link", f"Ankle_Cross_{side}", (0.0, s * 0.00025, -0.012), (0.0, 0.0, 0.0),
             Inertial(0.685, (foot_com_x, 0.0, -0.009140), (0.002214, 0.002385, 0.002671, 0.0, -0.000114, 0.0)),
             Joint(f"{side}_Ankle_Roll", _X, (-0.44, 0.44), 15.0, 50.0, 3.0, 0.0),
             collision=(Geom(f"{lo}_foot_1", "capsule", (0.02, 0.0915), (0.01, 0.035, -0.01), _ALONG_X),
                        Geom(f"{lo}_foot_2", "capsule", (0.02, 0.0915), (0.01, -0.035, -0.01), _ALONG_X))),
    ]


LINKS: tuple[Link, ...] = (
    Link("Trunk", None, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0),
         Inertial(11.7, (0.0551365401093076, -1.42058017623659e-06, 0.105062332707657),
                  (0.0915287235057927, 0.076778716903413, 0.0556171053368987,
                   -4.25369739206781e-07, 0.000646360369011163, 5.82340020271393e-07)),
         collision=(Geom("torso_left", "capsule", (0.09, 0.09), (0.055, 0.022, 0.1), (0.997189, -0.074930, 0.0, 0.0)),
                    Geom("torso_right", "capsule", (0.09, 0.09), (0.055, -0.022, 0.1), (0.997189, 0.074930, 0.0, 0.0)))),
    Link("H1", "Trunk", (0.0625, 0.0, 0.243), (0.0, 0.0, 0.0),
         Inertial(0.443910, (-0.000508, -0.001403, 0.057432), (0.000224, 0.000241, 0.000150, 0.000003, 0.000001, -0.000002)),
         Joint("AAHead_yaw", _Z, (-1.57, 1.57), 7.0, _HEAD_KP, _HEAD_KD, 0.0),
         visual=(Geom("neck_visual", "capsule", (0.03, 0.02), (0.0, 0.0, 0.03)),)),
    Link("H2", "H1", (0.0, 0.0, 0.06185), (0.0, 0.0, 0.0),
         Inertial(0.631019, (0.007802, 0.001262, 0.098631), (0.002025, 0.001920, 0.001739, -0.000025, 0.000046, 0.000036)),
         Joint("Head_pitch", _Y, (-0.35, 1.22), 7.0, _HEAD_KP, _HEAD_KD, 0.0),
         collision=(Geom("head", "sphere", (0.08,), (0.01, 0.0, 0.11)),)),
    *_arm("Left"),
    *_arm("Right"),
    Link("Waist", "Trunk", (0.0625, 0.0, -0.1155), (0.0, 0.0, 0.0),
         Inertial(2.581, (0.002284, 0.000003, 0.007301), (0.005289, 0.005299, 0.004821, 0.0, 0.000207, 0.000001)),
         Joint("Waist", _Z, (-1.57, 1.57), 30.0, 200.0, 5.0, 0.0),
         visual=(Geom("pelvis_visual", "capsule", (0.07, 0.08), (0.0, 0.0, 0.0), _ALONG_Y),)),
    *_leg("Left"),
    *_leg("Right"),
)

JOINTS: tuple[Joint, ...] = tuple(link.joint for link in LINKS if link.joint is not None)
JOINT_NAMES: tuple[str, ...] = tuple(j.name for j in JOINTS)
NUM_JOINTS = len(JOINTS)

DEFAULT_JOINT_POS = np.array([j.default for j in JOINTS], dtype=np.float32)
KP = np.array([j.kp for j in JOINTS], dtype=np.float32)
KD = np.array([j.kd for j in JOINTS], dtype=np.float32)
EFFORT_LIMIT = np.array([j.effort for j in JOINTS], dtype=np.float32)
JOINT_RANGE = np.array([j.range for j in JOINTS], dtype=np.float32)

# Joint friction and damping of the reference MJCF's joint defaults; armature (reflected rotor inertia)
# likewise. These are passive and act in addition to the PD torque.
JOINT_ARMATURE = 0.01
JOINT_DAMPING = 0.01

TRUNK = "Trunk"
HEAD = "H2"
FEET = ("left_foot_link", "right_foot_link")
FOOT_GEOMS = (("left_foot_1", "left_foot_2"), ("right_foot_1", "right_foot_2"))
LEG_GEOMS = ("left_thigh", "right_thigh", "left_calf", "right_calf")
BODY_GEOMS = ("torso_left", "torso_right", "head", "left_forearm", "right_forearm", "left_hand", "right_hand")
UPPER_BODY_JOINTS = tuple(n for n in JOINT_NAMES if "Shoulder" in n or "Elbow" in n or n == "Waist")
SHOULDER_PITCH = ("Left_Shoulder_Pitch", "Right_Shoulder_Pitch")
HEAD_JOINTS = ("AAHead_yaw", "Head_pitch")
JOINT_GROUPS = {
    "legs": tuple(n for n in JOINT_NAMES if "Hip" in n or "Knee" in n or "Ankle" in n),
    "waist": ("Waist",),
    "arms": tuple(n for n in JOINT_NAMES if "Shoulder" in n or "Elbow" in n),
    "head": HEAD_JOINTS,
}
"""The joints by limb, each joint in one group: what per-group options (a warm start's std scale) and logs
(DAgger's action error) name."""
assert sorted(n for g in JOINT_GROUPS.values() for n in g) == sorted(JOINT_NAMES)
assert tuple(JOINT_GROUPS) == JOINT_GROUP_NAMES

IMU_SITE = "imu"
HEAD_CAMERA = "head_camera"
# Booster's description has no camera frame. The ZED 2i sits in the front of the head; this places its
# optical centre on the head sphere's front surface at eye height, looking along the head's +x.
HEAD_CAMERA_POS = (0.09, 0.0, 0.11)

COLLISION_GEOMS = (*BODY_GEOMS, *LEG_GEOMS, *FOOT_GEOMS[0], *FOOT_GEOMS[1])
"""The robot's 15 collision primitives (the reference MJCF's class "collision" geoms), by name: what the
scene's contact pairs name, in warpkick's model and in a user's T1 MJCF alike."""

LISTED_SELF_PAIRS: tuple[tuple[str, str], ...] = (
    ("left_foot_2", "right_foot_1"),
    ("left_foot_2", "right_calf"),
    ("right_foot_1", "left_calf"),
    ("left_calf", "right_calf"),
    ("left_thigh", "right_thigh"),
    ("left_thigh", "right_calf"),
    ("left_calf", "right_thigh"),
    ("left_hand", "head"),
    ("right_hand", "head"),
    ("left_hand", "torso_left"),
    ("right_hand", "torso_left"),
    ("left_hand", "torso_right"),
    ("right_hand", "torso_right"),
)
"""The 13 self-contacts of the reference MJCF's `<contact>` list (its right_foot_2 - left_calf read as the
inner sole capsule, right_foot_1, as its mirror pair has it), of the 100 pairs its geoms can form: the legs
pass through each other wherever these do not meet. The model of runs saved before
`sim.self_collisions` existed."""

SELF_COLLISIONS: tuple[str, ...] = typing.get_args(SelfCollisions)
"""The named sets of robot self-contacts (`sim.self_collisions`):
- full: every pair of collision geoms that can touch, as MuJoCo's default filter gives them (not on one
  body, not a body and its parent): the robot's own body, as Booster's MJCF and Booster Gym simulate it;
- legs: every such pair among the thighs, calves and feet, with the arm pairs as `listed` (fewer pairs);
- listed: `LISTED_SELF_PAIRS` alone;
- none: no self-contacts (a speed or ablation study)."""


def self_collision_pairs(model: mujoco.MjModel, selection: str) -> tuple[tuple[str, str], ...]:
    """The self-contact pairs of `selection` (one of `SELF_COLLISIONS`) for the robot in `model`, by geom
    name, in `COLLISION_GEOMS` order. Whether two geoms can touch follows MuJoCo's collision filter
    (`filterparent`): not when their bodies are welded together (one weld body), nor when one weld body is
    the other's parent, unless that parent is the world."""
    if selection not in SELF_COLLISIONS:
        raise ValueError(f"self-collisions {selection!r}: choose one of {', '.join(SELF_COLLISIONS)}")
    if selection == "none":
        return ()
    if selection == "listed":
        return LISTED_SELF_PAIRS
    weld = model.body_weldid

    def can_touch(a: str, b: str) -> bool:
        wa, wb = weld[model.geom(a).bodyid[0]], weld[model.geom(b).bodyid[0]]
        parent_a, parent_b = weld[model.body_parentid[wa]], weld[model.body_parentid[wb]]
        return wa != wb and not (wa != 0 and wb != 0 and (wa == parent_b or wb == parent_a))

    names = COLLISION_GEOMS
    full = tuple((a, b) for i, a in enumerate(names) for b in names[i + 1:] if can_touch(a, b))
    if selection == "full":
        return full
    legs = set(LEG_GEOMS) | set(FOOT_GEOMS[0]) | set(FOOT_GEOMS[1])
    arm_pairs = tuple(p for p in LISTED_SELF_PAIRS if not set(p) <= legs)
    return tuple(p for p in full if set(p) <= legs) + arm_pairs


_COLLISION_RGBA = (0.8, 0.3, 0.2, 0.4)
_VISUAL_RGBA = (0.75, 0.75, 0.78, 1.0)


def rpy_to_quat(rpy: tuple[float, float, float]) -> np.ndarray:
    """URDF fixed-axis roll-pitch-yaw to a MuJoCo (w, x, y, z) quaternion."""
    quat = np.zeros(4)
    mujoco.mju_euler2Quat(quat, np.asarray(rpy, dtype=np.float64), "XYZ")
    return quat


_GEOM_TYPES = {"capsule": mujoco.mjtGeom.mjGEOM_CAPSULE, "sphere": mujoco.mjtGeom.mjGEOM_SPHERE}


def _add_geom(body: mujoco.MjsBody, geom: Geom, *, group: int, rgba) -> None:
    size = list(geom.size) + [0.0] * (3 - len(geom.size))
    body.add_geom(name=geom.name, type=_GEOM_TYPES[geom.kind], size=size, pos=geom.pos, quat=geom.quat,
                  contype=0, conaffinity=0, group=group, rgba=rgba, density=0.0)


def _trunk_visuals(body: mujoco.MjsBody) -> None:
    body.add_geom(name="trunk_visual", type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.075, 0.1, 0.15], pos=[0.06, 0.0, 0.12],
                  contype=0, conaffinity=0, group=2, rgba=_VISUAL_RGBA, density=0.0)


def _foot_visual(body: mujoco.MjsBody) -> None:
    # the sole spans x in [-0.1015, 0.1215], y in [-0.05, 0.05] (Booster Gym's feet_edge_pos), bottom at z = -0.03
    body.add_geom(name=f"{body.name}_sole_visual", type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.1115, 0.05, 0.01],
                  pos=[0.01, 0.0, -0.02], contype=0, conaffinity=0, group=2, rgba=(0.2, 0.2, 0.2, 1.0), density=0.0)


def t1_spec(fixed_base: bool = False) -> mujoco.MjSpec:
    """A free-floating T1 with 23 PD-driven joints, as an `MjSpec` to compose into a scene.

    `fixed_base` bolts the trunk to the world at 1.2 m instead (a test stand: no free joint).

    Actuators are plain motors whose control is the joint torque (computed by the Warp PD kernel every
    physics substep), with `ctrlrange` = the effort limit. The trunk carries an IMU site; the head a
    camera site and a MuJoCo camera (looking along the head's +x, for rendering).
    """
    spec = mujoco.MjSpec()
    spec.modelname = "booster_t1"
    spec.compiler.degree = False
    spec.compiler.autolimits = True
    bodies: dict[str, mujoco.MjsBody] = {}
    for link in LINKS:
        parent = spec.worldbody if link.parent is None else bodies[link.parent]
        pos = (0.0, 0.0, 1.2 if fixed_base else 0.7) if link.parent is None else link.pos
        body = parent.add_body(name=link.name, pos=pos, quat=rpy_to_quat(link.rpy))
        body.explicitinertial = True
        body.mass = link.inertial.mass
        body.ipos = link.inertial.com
        body.fullinertia = link.inertial.inertia
        if link.joint is None:
            if not fixed_base:
                body.add_freejoint(name="root")
        else:
            j = link.joint
            body.add_joint(name=j.name, type=mujoco.mjtJoint.mjJNT_HINGE, axis=j.axis, range=j.range,
                           limited=mujoco.mjtLimited.mjLIMITED_TRUE, armature=JOINT_ARMATURE, damping=JOINT_DAMPING,
                           actfrcrange=(-j.effort, j.effort), actfrclimited=mujoco.mjtLimited.mjLIMITED_TRUE)
        for geom in link.collision:
            _add_geom(body, geom, group=3, rgba=_COLLISION_RGBA)
        for geom in link.visual:
            _add_geom(body, geom, group=2, rgba=_VISUAL_RGBA)
        bodies[link.name] = body
    _trunk_visuals(bodies[TRUNK])
    for foot in FEET:
        _foot_visual(bodies[foot])
    add_sensors_and_motors(spec)
    return spec


def add_sensors_and_motors(spec: mujoco.MjSpec) -> None:
    """What the env reads and drives on a T1 body tree: the trunk's IMU site, the head's camera site and
    camera, and one torque motor per joint in `JOINT_NAMES` order (ctrl = joint torque, range = effort)."""
    trunk, head = spec.body(TRUNK), spec.body(HEAD)
    trunk.add_site(name=IMU_SITE, pos=(0.0, 0.0, 0.0))
    head.add_site(name=HEAD_CAMERA, pos=HEAD_CAMERA_POS)
    # MuJoCo cameras look along their -z with +y up: -z = head +x, +y = head +z.
    head.add_camera(name=HEAD_CAMERA, pos=HEAD_CAMERA_POS, quat=_camera_quat(), fovy=70.0)
    for j in JOINTS:
        spec.add_actuator(name=j.name, target=j.name, trntype=mujoco.mjtTrn.mjTRN_JOINT,
                          ctrlrange=(-j.effort, j.effort), ctrllimited=mujoco.mjtLimited.mjLIMITED_TRUE,
                          gainprm=[1.0] + [0.0] * 9)


def _camera_quat() -> np.ndarray:
    # columns of the camera's rotation in the head frame: x_cam = -y_head, y_cam = +z_head, z_cam = -x_head
    rot = np.array([[0.0, 0.0, -1.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, rot.flatten())
    return quat


def standing_qpos(model: mujoco.MjModel, clearance: float = 0.0) -> np.ndarray:
    """qpos of `model` with the robot at the default pose, upright, its lowest sole point `clearance`
    above the floor (z = 0)."""
    qpos = model.qpos0.copy()
    root = model.joint("root").qposadr[0]
    qpos[root: root + 7] = (0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0)
    for name, q in zip(JOINT_NAMES, DEFAULT_JOINT_POS):
        qpos[model.joint(name).qposadr[0]] = q
    data = mujoco.MjData(model)
    data.qpos[:] = qpos
    mujoco.mj_kinematics(model, data)
    lowest = min(_capsule_bottom(model, data, g) for pair in FOOT_GEOMS for g in pair)
    qpos[root + 2] = clearance - lowest
    return qpos


def _capsule_bottom(model: mujoco.MjModel, data: mujoco.MjData, name: str) -> float:
    geom = model.geom(name)
    radius, half_length = geom.size[0], geom.size[1]
    axis_z = data.geom_xmat[geom.id].reshape(3, 3)[2, 2]
    return float(data.geom_xpos[geom.id][2] - abs(axis_z) * half_length - radius)
