"""Physics of the model and the core: PD holding, landing, C MuJoCo vs mujoco-warp, resets, health."""

from __future__ import annotations

import mujoco
import mujoco_warp as mjw
import numpy as np
import pytest
import warp as wp

from warpkick.kernels import control, health
from warpkick.kernels.types import vecj
from warpkick.sim import scene, t1
from warpkick.sim.core import SimCore
from warpkick.stages import default_config

# Trunk height band of a robot dropped at the default pose and settling on both feet over 0.5 s:
# the default pose stands the trunk at 0.670 m; the legs give under load and the drop adds a dip.
LANDING_BAND = (0.62, 0.70)


BACKENDS = ("mujoco_warp", "mujoco")


def core_config(nworld: int, randomize: bool = False, backend: str = "mujoco_warp", **sim):
    cfg = default_config("chase", "cpu", smoke=True)
    cfg.sim.nworld = nworld
    cfg.sim.device = "cpu"
    cfg.sim.backend = backend
    cfg.randomization.enabled = randomize
    for k, v in sim.items():
        setattr(cfg.sim, k, v)
    return cfg


def joint_addresses(m: mujoco.MjModel) -> tuple[np.ndarray, np.ndarray]:
    return (np.array([m.joint(n).qposadr[0] for n in t1.JOINT_NAMES]),
            np.array([m.joint(n).dofadr[0] for n in t1.JOINT_NAMES]))


def c_pd_step(m, d, qadr, dadr, target=t1.DEFAULT_JOINT_POS) -> None:
    """The PD law of `kernels.control.pd_torque` in NumPy, then one C MuJoCo step."""
    tau = t1.KP * (target - d.qpos[qadr]) - t1.KD * d.qvel[dadr]
    d.ctrl[:] = np.clip(tau, -t1.EFFORT_LIMIT, t1.EFFORT_LIMIT)
    mujoco.mj_step(m, d)


def floor_contacts(m: mujoco.MjModel, d: mujoco.MjData) -> set[str]:
    floor = m.geom(scene.FLOOR).id
    out = set()
    for c in d.contact[: d.ncon]:
        if floor in (c.geom[0], c.geom[1]):
            out.add(m.geom(int(c.geom[1] if c.geom[0] == floor else c.geom[0])).name)
    return out


FEET = {g for pair in t1.FOOT_GEOMS for g in pair}


# --- holding and landing ------------------------------------------------------------------------

def fixed_base_model() -> mujoco.MjModel:
    spec = t1.t1_spec(fixed_base=True)
    spec.option.timestep = 0.002
    return spec.compile()


def test_pd_holds_default_pose_with_base_fixed_c_mujoco():
    m = fixed_base_model()
    d = mujoco.MjData(m)
    qadr, dadr = joint_addresses(m)
    d.qpos[qadr] = t1.DEFAULT_JOINT_POS
    for _ in range(1000):  # 2 s under gravity
        c_pd_step(m, d, qadr, dadr)
    assert np.abs(d.qpos[qadr] - t1.DEFAULT_JOINT_POS).max() < 0.05


def test_pd_holds_default_pose_with_base_fixed_mujoco_warp():
    m = fixed_base_model()
    mjd = mujoco.MjData(m)
    qadr, dadr = joint_addresses(m)
    mjd.qpos[qadr] = t1.DEFAULT_JOINT_POS
    model, data = mjw.put_model(m), mjw.put_data(m, mjd, nworld=2)
    n = 2
    target = wp.array(np.tile(t1.DEFAULT_JOINT_POS, (n, 1)), dtype=vecj)
    kp = wp.array(np.tile(t1.KP, (n, 1)), dtype=vecj)
    kd = wp.array(np.tile(t1.KD, (n, 1)), dtype=vecj)
    torque, power, delay = wp.zeros(n, dtype=vecj), wp.zeros(n, dtype=float), wp.zeros(n, dtype=int)
    qadr_w, dadr_w = wp.array(qadr, dtype=int), wp.array(dadr, dtype=int)
    for _ in range(500):  # 1 s
        wp.launch(control.pd_torque, dim=n, inputs=[qadr_w, dadr_w, vecj(*t1.EFFORT_LIMIT.tolist()), data.qpos,
                                                    data.qvel, 0, 1, target, target, kp, kd, delay],
                  outputs=[data.ctrl, torque, power])
        mjw.step(model, data)
    q = data.qpos.numpy()[:, qadr]
    assert np.abs(q - t1.DEFAULT_JOINT_POS).max() < 0.05


def test_dropped_robot_lands_on_both_feet_c_mujoco():
    m = scene.soccer_model(default_config("chase", "cpu", smoke=True).scene)
    d = mujoco.MjData(m)
    d.qpos[:] = t1.standing_qpos(m, clearance=0.02)
    qadr, dadr = joint_addresses(m)
    heights = []
    for step in range(250):  # 0.5 s
        c_pd_step(m, d, qadr, dadr)
        touching = floor_contacts(m, d)
        assert touching <= FEET | {scene.BALL}, f"step {step}: {touching - FEET} touches the floor"
        if step >= 50:
            heights.append(d.qpos[2])
    assert {g for g in touching if g in FEET} == FEET
    assert LANDING_BAND[0] < min(heights) and max(heights) < LANDING_BAND[1]


@pytest.mark.parametrize("backend", BACKENDS)
def test_dropped_robot_lands_on_both_feet_in_the_core(backend):
    core = SimCore(core_config(2, backend=backend))
    core.reset(qpos=t1.standing_qpos(core.mjm, clearance=0.02))
    core.state.actuation.action.zero_()
    heights = []
    for step in range(25):  # 0.5 s of 50 Hz control steps
        core.control_step()
        assert core.state.contacts.collision_count.numpy().sum() == 0, f"step {step}: a non-foot robot geom touches something"
        if step >= 5:
            heights.append(core.view.qpos.numpy()[:, 2])
    assert np.all(core.state.contacts.foot_contact_count.numpy() > 0)
    heights = np.array(heights)
    assert LANDING_BAND[0] < heights.min() and heights.max() < LANDING_BAND[1]


def test_mujoco_warp_agrees_with_c_mujoco_over_100_steps():
    """Same T1 + ball model and start (robot dropped 2 cm, ball rolling at 1 m/s), the same PD law.

    mujoco-warp runs in float32 with its own solver implementation, C MuJoCo in float64; both use
    Newton with 4 iterations. Over 0.2 s with the feet landing (contacts appear) float32 rounding
    alone separates them by ~1e-6 (measured); 1e-4 m / rad leaves room for rounding growth through
    the contact transients while any modelling difference (a wrong gain, a missing pair, another
    integrator) shows up at 1e-3 or more."""
    cfg = core_config(1)
    m = scene.soccer_model(cfg.scene, cfg.sim)
    qpos0 = t1.standing_qpos(m, clearance=0.02)
    ball = m.joint(scene.BALL_JOINT)
    qpos0[ball.qposadr[0]: ball.qposadr[0] + 3] = (1.0, 0.3, cfg.scene.ball_radius)
    qvel0 = np.zeros(m.nv)
    qvel0[ball.dofadr[0]] = 1.0
    d = mujoco.MjData(m)
    d.qpos[:], d.qvel[:] = qpos0, qvel0
    qadr, dadr = joint_addresses(m)
    for _ in range(100):
        c_pd_step(m, d, qadr, dadr)

    core = SimCore(cfg)
    core.reset(qpos=qpos0, qvel=qvel0)
    for _ in range(10):  # 10 control steps x 10 substeps, zero action -> default pose targets
        core.control_step()
    q_warp = core.view.qpos.numpy()[0]
    assert np.abs(q_warp[:3] - d.qpos[:3]).max() < 1e-4
    assert np.abs(q_warp[qadr] - d.qpos[qadr]).max() < 1e-4
    b = ball.qposadr[0]
    assert np.abs(q_warp[b:b + 3] - d.qpos[b:b + 3]).max() < 1e-4
    assert d.qpos[b] > 1.1  # the ball did roll


# --- resets and randomization -------------------------------------------------------------------

@pytest.mark.parametrize("backend", BACKENDS)
def test_reset_by_mask_changes_exactly_the_masked_worlds(backend):
    core = SimCore(core_config(6, backend=backend))
    core.reset()
    for _ in range(3):
        core.control_step()
    before_q, before_v = core.view.qpos.numpy().copy(), core.view.qvel.numpy().copy()
    target = t1.standing_qpos(core.mjm, clearance=0.1)
    mask = np.array([True, False, True, False, False, True])
    core.reset(mask, qpos=target)
    q, v = core.view.qpos.numpy(), core.view.qvel.numpy()
    np.testing.assert_allclose(q[mask], np.tile(target, (3, 1)), atol=1e-6)
    assert np.all(v[mask] == 0)
    np.testing.assert_array_equal(q[~mask], before_q[~mask])
    np.testing.assert_array_equal(v[~mask], before_v[~mask])
    assert np.all(core.state.clock.episode_step.numpy()[mask] == 0) and np.all(core.state.clock.episode_step.numpy()[~mask] == 3)


def subtree_masses(core: SimCore) -> np.ndarray:
    """(nworld, nbody) subtree masses, a constant the backend derived from each world's masses."""
    if core.backend == "mujoco_warp":
        return core.physics.model.body_subtreemass.numpy()
    return np.stack([m.body_subtreemass for m in core.physics.models])


@pytest.mark.parametrize("backend", BACKENDS)
def test_randomization_is_per_world_in_range_and_reproducible(backend):
    cfg = core_config(16, randomize=True, backend=backend)
    r = cfg.randomization
    a, b, c = SimCore(cfg, seed=3), SimCore(cfg, seed=3), SimCore(cfg, seed=4)
    m0 = a.mjm
    ix = a.index
    fields = a.physics.model_fields
    mass = fields.body_mass.numpy()
    scale = mass / np.where(m0.body_mass > 0, m0.body_mass, 1.0)[None]
    robot = [i for i in range(1, m0.nbody) if m0.body_rootid[i] == ix.trunk_body]
    links = [i for i in robot if i != ix.trunk_body]
    assert np.all((scale[:, ix.trunk_body] >= r.trunk_mass_scale[0]) & (scale[:, ix.trunk_body] <= r.trunk_mass_scale[1]))
    assert np.all((scale[:, links] >= r.link_mass_scale[0]) & (scale[:, links] <= r.link_mass_scale[1]))
    assert np.all((scale[:, ix.ball_body] >= r.ball_mass_scale[0]) & (scale[:, ix.ball_body] <= r.ball_mass_scale[1]))
    assert len(np.unique(mass[:, ix.trunk_body])) == 16  # every world differs
    offset = fields.body_ipos.numpy()[:, ix.trunk_body] - m0.body_ipos[ix.trunk_body]
    assert np.all(np.abs(offset) <= r.trunk_com_offset[1] + 1e-6)
    np.testing.assert_allclose(a.state.world.trunk_com_offset.numpy(), offset, atol=1e-6)
    friction = fields.dof_frictionloss.numpy()[:, ix.joint_dofadr]
    assert np.all((friction >= r.joint_friction[0]) & (friction <= r.joint_friction[1]))
    foot = fields.pair_friction.numpy()[:, ix.foot_pairs, 0] / m0.pair_friction[ix.foot_pairs, 0]
    assert np.all((foot >= r.foot_friction_scale[0]) & (foot <= r.foot_friction_scale[1]))
    # the derived constants follow each world's masses (MuJoCo's set_const)
    np.testing.assert_allclose(subtree_masses(a)[:, ix.trunk_body], mass[:, robot].sum(1), rtol=1e-5)
    # inertia scaled with mass
    np.testing.assert_allclose(fields.body_inertia.numpy()[:, ix.trunk_body] / m0.body_inertia[ix.trunk_body],
                               np.repeat(scale[:, ix.trunk_body:ix.trunk_body + 1], 3, 1), rtol=1e-5)
    for name in ("body_mass", "body_ipos", "dof_frictionloss", "pair_friction"):
        np.testing.assert_array_equal(getattr(fields, name).numpy(), getattr(b.physics.model_fields, name).numpy())
        assert not np.array_equal(getattr(fields, name).numpy(), getattr(c.physics.model_fields, name).numpy())
    # per-episode actuation draws
    a.reset()
    kp = a.state.actuation.kp.numpy() / t1.KP
    assert np.all((kp >= r.kp_scale[0]) & (kp <= r.kp_scale[1])) and len(np.unique(kp[:, 0])) == 16
    delay = a.state.actuation.delay_substeps.numpy()
    lo, hi = cfg.control.delay_substeps
    assert np.all((delay >= lo) & (delay <= hi)) and len(np.unique(delay)) > 1


@pytest.mark.parametrize("backend", BACKENDS)
def test_push_moves_the_trunk(backend):
    cfg = core_config(2, randomize=True, backend=backend)
    cfg.randomization.push_interval_s = 0.1
    cfg.randomization.push_duration_s = 0.1
    cfg.randomization.push_force_std = 150.0
    pushed = SimCore(cfg)
    cfg_still = core_config(2, randomize=True, backend=backend)
    cfg_still.randomization.push_interval_s = 0.0
    still = SimCore(cfg_still)
    for core in (pushed, still):
        core.reset()
        for _ in range(10):
            core.control_step()
    force = pushed.state.pushes.push_force.numpy()
    assert np.all(np.linalg.norm(force[:, :2], axis=1) > 0)
    trunk = pushed.index.trunk_body
    xfrc = (pushed.physics.data.xfrc_applied.numpy()[:, trunk] if backend == "mujoco_warp"
            else np.stack([d.xfrc_applied[trunk] for d in pushed.physics.datas]))
    np.testing.assert_allclose(xfrc[:, :3], force, atol=1e-5)
    moved = np.linalg.norm(pushed.view.qpos.numpy()[:, :2] - still.view.qpos.numpy()[:, :2], axis=1)
    assert np.all(moved > 0.02)


# --- health -------------------------------------------------------------------------------------

def test_contact_buffer_overflow_is_an_error_that_says_what_to_do():
    core = SimCore(core_config(2, nconmax=2))
    core.reset()
    core.control_step()
    with pytest.raises(RuntimeError, match="nconmax"):
        core.read_health()


def test_constraint_overflow_flags_the_world():
    core = SimCore(core_config(2, njmax=8))
    core.reset()
    core.control_step()
    assert np.all(core.state.health.bad.numpy() != 0)
    bad, _ = core.read_health()
    assert bad == 2


def test_c_mujoco_flags_a_world_it_restarted_after_an_unstable_step():
    core = SimCore(core_config(3, backend="mujoco"))
    core.reset()
    core.control_step()
    qvel = core.view.qvel.numpy()
    qvel[1, 10] = 1e12  # beyond MuJoCo's bound on a velocity: it warns and restarts the world
    core.control_step()
    assert core.state.health.bad.numpy().tolist() == [0, health.BAD_UNSTABLE, 0]
    assert core.read_health() == (1, 0)


def test_c_mujoco_flags_a_world_whose_arena_overflowed(monkeypatch):
    from warpkick.sim.physics import cmujoco

    monkeypatch.setattr(cmujoco, "ARENA_BYTES", 12_000)  # too small for a standing robot's contacts
    core = SimCore(core_config(2, backend="mujoco"))
    core.reset()
    core.control_step()
    assert np.all(core.state.health.bad.numpy() & health.BAD_CONSTRAINTS)
