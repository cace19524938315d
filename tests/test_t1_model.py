"""The T1 built in code matches Booster's description: joints, masses, inertials, kinematics, contacts."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import mujoco
import numpy as np
import pytest
import torch

from warpkick.config import SceneConfig
from warpkick.sim import scene, t1


@pytest.fixture(scope="module")
def model() -> mujoco.MjModel:
    return t1.t1_spec().compile()


@pytest.fixture(scope="module")
def urdf(reference_dir):
    root = ET.parse(reference_dir / "T1_serial.urdf").getroot()
    links = {link.get("name"): link for link in root.findall("link")}
    joints = [j for j in root.findall("joint") if j.get("type") == "revolute"]
    return links, joints


def floats(text: str) -> np.ndarray:
    return np.array([float(x) for x in text.split()])


def test_joint_order_is_the_sdk_serial_order(model):
    names = [model.joint(i).name for i in range(1, model.njnt)]
    assert tuple(names) == t1.JOINT_NAMES
    assert [model.actuator(i).name for i in range(model.nu)] == list(t1.JOINT_NAMES)
    assert names[:2] == ["AAHead_yaw", "Head_pitch"]
    assert [n.split("_")[0] for n in names[2:10]] == ["Left"] * 4 + ["Right"] * 4
    assert names[10] == "Waist"
    assert all("Left" in n for n in names[11:17]) and all("Right" in n for n in names[17:23])
    # qpos/qvel/ctrl follow the same order
    assert np.all(np.diff([model.joint(n).qposadr[0] for n in t1.JOINT_NAMES]) == 1)
    assert [model.actuator_trnid[i, 0] for i in range(model.nu)] == [model.joint(n).id for n in t1.JOINT_NAMES]


def test_joints_match_urdf(model, urdf):
    _, joints = urdf
    assert [j.get("name") for j in joints] == list(t1.JOINT_NAMES)
    for j in joints:
        jm = model.joint(j.get("name"))
        lim = j.find("limit")
        np.testing.assert_allclose(jm.axis, floats(j.find("axis").get("xyz")))
        np.testing.assert_allclose(jm.range, [float(lim.get("lower")), float(lim.get("upper"))])
        effort = float(lim.get("effort"))
        np.testing.assert_allclose(model.actuator(j.get("name")).ctrlrange, [-effort, effort])
        np.testing.assert_allclose(model.jnt_actfrcrange[jm.id], [-effort, effort])
    assert model.body(t1.TRUNK).name == "Trunk"


def test_masses_and_inertials_match_urdf(model, urdf):
    links, _ = urdf
    total = 0.0
    for name, link in links.items():
        inertial = link.find("inertial")
        mass = float(inertial.find("mass").get("value"))
        total += mass
        b = model.body(name)
        assert b.mass[0] == pytest.approx(mass, rel=1e-9), name
        np.testing.assert_allclose(b.ipos, floats(inertial.find("origin").get("xyz")), atol=1e-9, err_msg=name)
        i = inertial.find("inertia").attrib
        tensor = np.array([[i["ixx"], i["ixy"], i["ixz"]], [i["ixy"], i["iyy"], i["iyz"]],
                           [i["ixz"], i["iyz"], i["izz"]]], dtype=float)
        rot = np.zeros(9)
        mujoco.mju_quat2Mat(rot, b.iquat)
        rot = rot.reshape(3, 3)
        np.testing.assert_allclose(rot @ np.diag(b.inertia) @ rot.T, tensor, atol=1e-8, err_msg=name)
    assert model.body(t1.TRUNK).mass[0] == pytest.approx(11.7)
    assert model.body_mass.sum() == pytest.approx(total, rel=1e-9)


def reference_fk(reference_dir, q: np.ndarray) -> dict[str, np.ndarray]:
    import pytorch_kinematics as pk

    chain = pk.build_chain_from_urdf((reference_dir / "T1_serial.urdf").read_bytes()).to(dtype=torch.float64)
    names = chain.get_joint_parameter_names()
    theta = torch.tensor([[q[t1.JOINT_NAMES.index(n)] for n in names]], dtype=torch.float64)
    return {k: v.get_matrix()[0, :3, 3].numpy() for k, v in chain.forward_kinematics(theta).items()}


@pytest.mark.parametrize("seed", [None, 0, 1, 2])
def test_forward_kinematics_within_1mm_of_urdf(model, reference_dir, seed):
    if seed is None:
        q = np.zeros(t1.NUM_JOINTS)
    else:
        q = np.random.default_rng(seed).uniform(t1.JOINT_RANGE[:, 0], t1.JOINT_RANGE[:, 1])
    data = mujoco.MjData(model)
    data.qpos[:] = 0.0
    data.qpos[3] = 1.0  # trunk at the origin, like the URDF's base link
    for name, value in zip(t1.JOINT_NAMES, q):
        data.qpos[model.joint(name).qposadr[0]] = value
    mujoco.mj_kinematics(model, data)
    ref = reference_fk(reference_dir, q)
    for b in range(1, model.nbody):
        name = model.body(b).name
        assert np.abs(data.xpos[b] - ref[name]).max() < 1e-3, name


def test_collision_geoms_match_reference_mjcf(model, reference_dir):
    ref = ET.parse(reference_dir / "T1_serial.xml").getroot()
    ref_geoms = {g.get("name"): g for g in ref.iter("geom") if g.get("class") == "collision"}
    ours = {model.geom(i).name for i in range(model.ngeom) if model.geom_group[i] == 3}
    assert ours == set(ref_geoms)
    for name, g in ref_geoms.items():
        size = floats(g.get("size"))
        np.testing.assert_allclose(model.geom(name).size[: len(size)], size, err_msg=name)
        np.testing.assert_allclose(model.geom(name).pos, floats(g.get("pos")), err_msg=name)


def test_contacts_are_explicit_pairs_each_listed_once():
    m = scene.soccer_model(SceneConfig())
    assert np.all(m.geom_contype == 0) and np.all(m.geom_conaffinity == 0)
    pairs = {frozenset((int(a), int(b))) for a, b in zip(m.pair_geom1, m.pair_geom2)}
    assert len(pairs) == m.npair
    data = mujoco.MjData(m)
    data.qpos[:] = t1.standing_qpos(m, clearance=-0.002)
    mujoco.mj_forward(m, data)
    touching = [frozenset((int(c.geom[0]), int(c.geom[1]))) for c in data.contact[: data.ncon]]
    foot = {m.geom(g).id for pair in t1.FOOT_GEOMS for g in pair}
    floor = m.geom(scene.FLOOR).id
    soles = {next(iter(set(c) - {floor})) for c in touching if floor in c and (set(c) - {floor}) <= foot}
    assert soles == foot  # all four sole capsules touch the floor, through their pair
    assert all(floor in c or m.geom(scene.BALL).id in c for c in touching)  # nothing else touches


def test_default_pose_gains_and_limits_beside_the_model():
    assert len(t1.JOINTS) == t1.NUM_JOINTS == 23
    assert np.all(t1.DEFAULT_JOINT_POS >= t1.JOINT_RANGE[:, 0]) and np.all(t1.DEFAULT_JOINT_POS <= t1.JOINT_RANGE[:, 1])
    effort = dict(zip(t1.JOINT_NAMES, t1.EFFORT_LIMIT))
    assert effort["Left_Hip_Pitch"] == 45 and effort["Left_Hip_Roll"] == 30 and effort["Left_Hip_Yaw"] == 30
    assert effort["Left_Knee_Pitch"] == 60 and effort["Left_Ankle_Pitch"] == 20 and effort["Left_Ankle_Roll"] == 15
    assert effort["Waist"] == 30 and effort["Left_Elbow_Yaw"] == 18 and effort["AAHead_yaw"] == 7


def test_gains_and_pose_match_booster_deploy_config(reference_dir):
    text = (reference_dir / "booster_deploy_T1.yaml").read_text()
    common = text[text.index("common:"): text.index("policy:")]

    def block(key):
        s = common[common.index(key + ":"):]
        return np.array([float(x) for x in s[s.index("[") + 1: s.index("]")].replace("\n", " ").split(",") if x.strip()])

    np.testing.assert_allclose(t1.KP, block("stiffness"))
    np.testing.assert_allclose(t1.KD, block("damping"))
    np.testing.assert_allclose(t1.DEFAULT_JOINT_POS, block("default_qpos"), atol=1e-7)


def test_head_camera_looks_along_the_head_x_axis(model):
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    cam = model.camera(t1.HEAD_CAMERA).id
    head = model.body(t1.HEAD).id
    forward_cam = -data.cam_xmat[cam].reshape(3, 3)[:, 2]
    np.testing.assert_allclose(forward_cam, data.xmat[head].reshape(3, 3)[:, 0], atol=1e-6)
    assert model.site(t1.IMU_SITE).bodyid[0] == model.body(t1.TRUNK).id
