"""The robot's self-contacts: generated as the real body has them, in named sets, and acting in the physics;
a user's T1 MJCF (the maker's) as the scene's robot."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from warpkick.config import SceneConfig, SimConfig, StageConfig
from warpkick.sim import mjcf, scene, t1

LEFT_LEG = ("left_thigh", "left_calf", *t1.FOOT_GEOMS[0])
RIGHT_LEG = ("right_thigh", "right_calf", *t1.FOOT_GEOMS[1])


@pytest.fixture(scope="module")
def robot() -> mujoco.MjModel:
    return t1.t1_spec().compile()


def as_set(pairs) -> set[frozenset[str]]:
    return {frozenset(p) for p in pairs}


def maker_dynamic_pairs(path) -> set[frozenset[str]]:
    """The self-contact pairs MuJoCo's own filter lets through in the maker's MJCF as written (contype /
    conaffinity of its collision class, a body and its parent excluded): with every margin overridden to
    10 m, each pair that passes the filter makes a contact. Its explicit pairs (against a ground it does
    not define) and its visual meshes (whose files it does not ship) are left out."""
    spec = mujoco.MjSpec.from_file(str(path))
    for element in [g for g in spec.geoms if g.type == mujoco.mjtGeom.mjGEOM_MESH] + [*spec.meshes, *spec.pairs]:
        spec.delete(element)
    m = spec.compile()
    m.opt.enableflags |= mujoco.mjtEnableBit.mjENBL_OVERRIDE
    m.opt.o_margin = 10.0
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    return {frozenset((m.geom(c.geom[0]).name, m.geom(c.geom[1]).name)) for c in d.contact[: d.ncon]}


def test_full_self_collisions_are_the_makers_dynamic_pairs(robot, reference_dir):
    maker = maker_dynamic_pairs(reference_dir / "T1_serial.xml")
    assert len(maker) == 100
    assert as_set(t1.self_collision_pairs(robot, "full")) == maker
    theirs = mjcf.robot_spec(reference_dir / "T1_serial.xml").compile()
    assert as_set(t1.self_collision_pairs(theirs, "full")) == maker


def test_full_pairs_follow_mujocos_filter(robot):
    full = as_set(t1.self_collision_pairs(robot, "full"))
    assert frozenset(("left_foot_1", "left_foot_2")) not in full  # one body
    assert frozenset(("left_forearm", "left_hand")) not in full  # a body and its parent
    assert frozenset(("left_thigh", "left_calf")) in full  # two joints apart
    assert frozenset(("head", "torso_left")) in full  # the neck body between them has no geom
    assert as_set(t1.LISTED_SELF_PAIRS) <= full


def test_named_sets(robot):
    full = as_set(t1.self_collision_pairs(robot, "full"))
    legs = as_set(t1.self_collision_pairs(robot, "legs"))
    leg_geoms = set(LEFT_LEG + RIGHT_LEG)
    assert {p for p in full if p <= leg_geoms} <= legs <= full
    assert legs - {p for p in full if p <= leg_geoms} == {p for p in as_set(t1.LISTED_SELF_PAIRS) if not p <= leg_geoms}
    assert t1.self_collision_pairs(robot, "listed") == t1.LISTED_SELF_PAIRS
    assert t1.self_collision_pairs(robot, "none") == ()
    with pytest.raises(ValueError, match="full, legs, listed, none"):
        t1.self_collision_pairs(robot, "all")


@pytest.mark.parametrize("selection", t1.SELF_COLLISIONS)
def test_the_scene_adds_the_selected_pairs_once(robot, selection):
    m = scene.soccer_model(SceneConfig(), SimConfig(self_collisions=selection))
    robot_geoms = set(t1.COLLISION_GEOMS)
    named = [(m.geom(int(a)).name, m.geom(int(b)).name) for a, b in zip(m.pair_geom1, m.pair_geom2)]
    self_pairs = [p for p in named if set(p) <= robot_geoms]
    assert len(as_set(self_pairs)) == len(self_pairs)
    assert as_set(self_pairs) == as_set(t1.self_collision_pairs(robot, selection))


def swing_across(selection: str) -> float:
    """A kick-like swing of the left leg across the right one (hip forward, inward and yawed, knee bent) on a
    test stand, 2 s under the PD law: the deepest penetration [m] (negative distance) between the legs."""
    spec = t1.t1_spec(fixed_base=True)
    for g1, g2 in t1.self_collision_pairs(spec.copy().compile(), selection):
        spec.add_pair(geomname1=g1, geomname2=g2, condim=3)
    m = spec.compile()
    d = mujoco.MjData(m)
    qpos = np.array([m.joint(n).qposadr[0] for n in t1.JOINT_NAMES])
    qvel = np.array([m.joint(n).dofadr[0] for n in t1.JOINT_NAMES])
    d.qpos[qpos] = t1.DEFAULT_JOINT_POS
    swing = {"Left_Hip_Pitch": -1.2, "Left_Knee_Pitch": 1.8, "Left_Hip_Roll": -0.2, "Left_Hip_Yaw": 0.8}
    target = np.array([swing.get(n, q) for n, q in zip(t1.JOINT_NAMES, t1.DEFAULT_JOINT_POS)])
    for _ in range(int(2.0 / m.opt.timestep)):
        d.ctrl[:] = np.clip(t1.KP * (target - d.qpos[qpos]) - t1.KD * d.qvel[qvel], -t1.EFFORT_LIMIT, t1.EFFORT_LIMIT)
        mujoco.mj_step(m, d)
    return min(mujoco.mj_geomDistance(m, d, m.geom(a).id, m.geom(b).id, 0.1, None)
               for a in LEFT_LEG for b in RIGHT_LEG)


def test_a_leg_swung_across_the_other_is_stopped_by_the_contact():
    assert swing_across("none") < -0.04  # without self-contacts the foot ends inside the other calf
    assert swing_across("full") > -0.005


def test_runs_saved_before_self_collisions_keep_the_listed_pairs():
    saved = StageConfig().to_dict()
    del saved["sim"]["self_collisions"]
    assert StageConfig.from_dict(saved).sim.self_collisions == "listed"
    assert StageConfig.from_dict(StageConfig().to_dict()).sim.self_collisions == "full"


def test_the_makers_mjcf_is_the_scenes_robot_as_written(reference_dir):
    path = reference_dir / "T1_serial.xml"
    ours = scene.soccer_model(SceneConfig(), SimConfig())
    theirs = scene.soccer_model(SceneConfig(), SimConfig(robot_mjcf=str(path)))
    assert (theirs.nq, theirs.nv, theirs.nu, theirs.npair) == (ours.nq, ours.nv, ours.nu, ours.npair)
    assert np.all(theirs.geom_contype == 0) and np.all(theirs.geom_conaffinity == 0)
    assert [theirs.actuator(i).name for i in range(theirs.nu)] == list(t1.JOINT_NAMES)
    assert theirs.site(t1.IMU_SITE) and theirs.camera(t1.HEAD_CAMERA)
    # the file's trunk has no inertial: MuJoCo infers its mass from the collision capsules, as in the file
    assert theirs.body(t1.TRUNK).mass[0] == pytest.approx(15.27, abs=0.01)
    assert ours.body(t1.TRUNK).mass[0] == pytest.approx(11.7)
    for name in ("Shank_Left", "left_foot_link", "H2"):
        assert theirs.body(name).mass[0] == pytest.approx(ours.body(name).mass[0], rel=1e-4)


def test_an_mjcf_that_is_no_t1_is_refused_with_what_it_lacks(tmp_path):
    path = tmp_path / "arm.xml"
    path.write_text('<mujoco><worldbody><body name="Trunk"><freejoint/><geom size="0.1"/>'
                    '<body name="H1"><joint name="AAHead_yaw"/><geom size="0.05"/></body></body></worldbody></mujoco>')
    with pytest.raises(mjcf.MjcfError, match="lacks joint Head_pitch.*geom torso_left"):
        mjcf.robot_spec(path)
    with pytest.raises(mjcf.MjcfError, match="is no file"):
        mjcf.robot_spec(tmp_path / "missing.xml")
