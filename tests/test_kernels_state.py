"""The state the task reads, and the contact classes, against C MuJoCo on the same states, for both
physics backends."""

from __future__ import annotations

import mujoco
import mujoco_warp
import numpy as np
import pytest
import reference as ref

from warpkick.kernels import contacts
from warpkick.sim import scene, t1
from warpkick.sim.env import StrikerEnv
from warpkick.stages import default_config


@pytest.fixture(scope="module", params=["mujoco_warp", "mujoco"])
def stepped_env(request):
    cfg = default_config("kick", "cpu", smoke=True)
    cfg.sim.nworld, cfg.sim.device = 6, "cpu"
    cfg.randomization.enabled = False  # C MuJoCo below uses the nominal model
    cfg.sim.backend = request.param
    env = StrikerEnv(cfg)
    env.reset()
    rng = np.random.default_rng(0)
    import torch

    for _ in range(8):
        env.step(torch.tensor(rng.normal(scale=0.3, size=(6, 23)), dtype=torch.float32))
    env.task.read_state()  # the state of the current Data, as the next step's rewards will see it
    return env


def c_mujoco_state(env, w):
    m = env.core.mjm
    d = mujoco.MjData(m)
    d.qpos[:] = env.core.view.qpos.numpy()[w]
    d.qvel[:] = env.core.view.qvel.numpy()[w]
    mujoco.mj_forward(m, d)
    return m, d


@pytest.mark.parametrize("w", [0, 3, 5])
def test_extract_state_matches_c_mujoco(stepped_env, w):
    env, task = stepped_env, stepped_env.state.task
    m, d = c_mujoco_state(env, w)
    quat = d.qpos[3:7]
    np.testing.assert_allclose(task.robot.base_pos.numpy()[w], d.qpos[:3], atol=1e-5)
    np.testing.assert_allclose(task.robot.base_quat.numpy()[w], quat / np.linalg.norm(quat), atol=1e-5)
    np.testing.assert_allclose(task.robot.base_lin_vel_base.numpy()[w], ref.rotate_inv(quat, d.qvel[:3]), atol=1e-4)
    np.testing.assert_allclose(task.robot.base_ang_vel_world.numpy()[w], ref.rotate(quat, d.qvel[3:6]), atol=1e-4)
    np.testing.assert_allclose(task.robot.gravity_base.numpy()[w], ref.rotate_inv(quat, [0, 0, -1.0]), atol=1e-5)
    qadr = [m.joint(n).qposadr[0] for n in t1.JOINT_NAMES]
    np.testing.assert_allclose(task.robot.joint_pos.numpy()[w], d.qpos[qadr], atol=1e-6)
    for i, foot in enumerate(t1.FEET):
        b = m.body(foot).id
        vel = np.zeros(6)
        mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_XBODY, b, vel, 0)  # (rot, lin) at the body frame
        np.testing.assert_allclose(task.robot.feet_pos.numpy()[w, i], d.xpos[b], atol=1e-5)
        np.testing.assert_allclose(task.robot.feet_vel.numpy()[w, i], vel[3:], atol=2e-4)
        np.testing.assert_allclose(task.robot.feet_yaw.numpy()[w, i], ref.yaw_of(d.xquat[b]), atol=1e-4)
        np.testing.assert_allclose(task.robot.feet_roll.numpy()[w, i], ref.roll_of(d.xquat[b]), atol=1e-4)
    cam = m.site(t1.HEAD_CAMERA).id
    np.testing.assert_allclose(task.camera.camera_pos.numpy()[w], d.site_xpos[cam], atol=1e-5)
    np.testing.assert_allclose(task.camera.camera_rot.numpy()[w], d.site_xmat[cam].reshape(3, 3), atol=1e-5)
    vel = np.zeros(6)
    mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_SITE, cam, vel, 0)
    np.testing.assert_allclose(task.camera.camera_lin_vel.numpy()[w], vel[3:], atol=2e-4)
    np.testing.assert_allclose(task.camera.camera_ang_vel.numpy()[w], vel[:3], atol=2e-4)
    ball = m.joint(scene.BALL_JOINT)
    np.testing.assert_allclose(task.ball.ball_pos.numpy()[w], d.qpos[ball.qposadr[0]: ball.qposadr[0] + 3], atol=1e-5)


def reference_counts(klass: np.ndarray, contact_list) -> tuple[np.ndarray, int, int]:
    """(foot-floor contacts per foot, penalized collisions, ball-robot contacts) of a C MuJoCo contact list."""
    feet, collisions, ball = np.zeros(2, int), 0, 0
    robot = {contacts.GEOM_LEFT_FOOT, contacts.GEOM_RIGHT_FOOT, contacts.GEOM_ROBOT}
    for c in contact_list:
        a, b = klass[c.geom[0]], klass[c.geom[1]]
        if contacts.GEOM_FLOOR in (a, b):
            other = b if a == contacts.GEOM_FLOOR else a
            if other in (contacts.GEOM_LEFT_FOOT, contacts.GEOM_RIGHT_FOOT):
                feet[other - contacts.GEOM_LEFT_FOOT] += 1
            elif other == contacts.GEOM_ROBOT:
                collisions += 1
        elif a in robot and b in robot:
            collisions += 1
        elif contacts.GEOM_BALL in (a, b) and (a in robot or b in robot):
            ball += 1
    return feet, collisions, ball


def test_contact_classes_match_the_c_mujoco_contact_list(stepped_env):
    env, core = stepped_env, stepped_env.core
    counts, klass = core.state.contacts, core.index.geom_class
    if core.backend == "mujoco_warp":
        physics = core.physics
        mujoco_warp.forward(physics.model, physics.data)  # collide the current state, as mj_forward does below
        contacts.classify(core.m, physics.data, counts)
        counts.ball_robot_count.zero_()
        contacts.add_ball_touches(core.m, physics.data, counts)
        ball_touches = counts.ball_robot_count.numpy()
        lists = [c_mujoco_state(env, w)[1] for w in range(env.nworld)]
    else:  # the counts of the last substep's contacts, which each world's Data still holds
        lists = core.physics.datas
        ball_touches = core.physics.values.numpy()[:, -1, core.physics.layout.ball_robot].round().astype(int)
    assert counts.foot_contact_count.numpy().sum() > 0  # the robots stand: the comparison is not vacuous
    for w, d in enumerate(lists):
        feet, collisions, ball = reference_counts(klass, d.contact[: d.ncon])
        np.testing.assert_array_equal(counts.foot_contact_count.numpy()[w], feet)
        assert counts.collision_count.numpy()[w] == collisions and ball_touches[w] == ball
    m = core.mjm
    assert klass[m.geom(scene.FLOOR).id] == contacts.GEOM_FLOOR and klass[m.geom(scene.BALL).id] == contacts.GEOM_BALL
    assert klass[m.geom("left_foot_2").id] == contacts.GEOM_LEFT_FOOT and klass[m.geom("head").id] == contacts.GEOM_ROBOT
    assert klass[m.geom("goal_post_left").id] == contacts.GEOM_GOAL
