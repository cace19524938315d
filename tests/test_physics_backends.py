"""The two physics backends are the same simulation: `mujoco_warp` (MJWarp, float32) and `mujoco` (C
MuJoCo, float64, PD in its actuators), from the same states, with the same actions and randomization.

Tolerances. From the same state both engines solve the same contact problem; when their Newton
solvers converge they agree to float32 rounding: over one control step (4 substeps of 5 ms, contacts
and randomization on) positions agree to ~4e-6 and velocities to ~3e-4 (measured, 48 states), so 1e-4
and 2e-3 leave room while a modelling difference (a gain, a pair, a friction, a delay, a frame) shows
at 1e-2 or more. With the training solver (4 iterations) a state whose solve is cut off before it
converges ends where each implementation's iterations happen to be after 4 steps (seen: 1e-2 m and a
few rad/s in some of those states, from a cold start): that is compared statistically, by evaluating
a policy on both backends (`test_the_chase_teacher_reaches_the_ball_as_often_on_both_backends`).
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from warpkick.common.checkpoint import load_checkpoint
from warpkick.common.policy import load_policy
from warpkick.config import StageConfig
from warpkick.eval.__main__ import main as eval_main
from warpkick.kernels.rewards import TERM_NAMES
from warpkick.sim.env import StrikerEnv
from warpkick.sim.physics.cmujoco import ModelArrays
from warpkick.stages import default_config

CHASE = "checkpoints/chase/checkpoint.pt"
NWORLD = 48


def kick_config(backend: str, nworld: int = NWORLD, converged: bool = False,
                self_collisions: str = "full") -> StageConfig:
    """The kick task with randomization and pushes on, at the chase teacher's control settings."""
    teacher = StageConfig.from_dict(load_checkpoint(CHASE)["config"])
    cfg = default_config("kick", "cpu", smoke=True)
    cfg.sim.nworld, cfg.sim.device, cfg.sim.backend = nworld, "cpu", backend
    cfg.sim.dt, cfg.sim.substeps = teacher.sim.dt, teacher.sim.substeps
    cfg.control.delay_substeps = teacher.control.delay_substeps
    cfg.randomization.push_interval_s = 0.5
    cfg.sim.self_collisions = self_collisions
    if converged:
        cfg.sim.solver_iterations, cfg.sim.ls_iterations = 50, 50
    return cfg


@pytest.fixture(scope="module")
def recorded_states():
    """(qpos, qvel) of NWORLD states from the chase teacher's rollout (with exploration noise, on the listed
    self-contacts) in the kick task: every state in which the ball touched the robot, the rest spread over
    the rollout."""
    env = StrikerEnv(kick_config("mujoco", nworld=16, self_collisions="listed"))
    policy = load_policy(CHASE).module
    env.reset()
    torch.manual_seed(0)
    touching, others = [], []
    with torch.no_grad():
        for t in range(300):
            env.step(policy(env.observations["teacher"]) + 0.1 * torch.randn(env.nworld, env.num_actions))
            q, v = env.physics["qpos"].numpy(), env.physics["qvel"].numpy()
            touches = env.core.state.contacts.ball_robot_count.numpy()
            touching += [(q[w].copy(), v[w].copy()) for w in np.flatnonzero(touches)]
            if t % 20 == 19:
                others += [(q[w].copy(), v[w].copy()) for w in range(env.nworld)]
    rng = np.random.default_rng(0)
    states = touching[:NWORLD // 4] + [others[i] for i in rng.permutation(len(others))]
    states = states[:NWORLD]
    assert len(touching) > 0 and len(states) == NWORLD
    return np.stack([s[0] for s in states]), np.stack([s[1] for s in states])


def one_step(backend: str, qpos: np.ndarray, qvel: np.ndarray, actions: torch.Tensor,
             self_collisions: str) -> dict[str, np.ndarray]:
    env = StrikerEnv(kick_config(backend, converged=True, self_collisions=self_collisions), history=True)
    env.reset()
    env.set_state(qpos, qvel)
    obs, reward, done, _ = env.step(actions)
    core = env.core.state
    return {"qpos": env.physics["qpos"].numpy().copy(), "qvel": env.physics["qvel"].numpy().copy(),
            "teacher": obs.numpy().copy(), "history": env.observations["history"].numpy().copy(),
            "reward": reward.numpy().copy(), "terms": env.scorer.scores.terms.numpy().copy(),
            "task_reward": env.task_reward.numpy().copy(), "done": done.numpy().copy(),
            "feet": core.contacts.foot_contact_count.numpy().copy(),
            "collisions": core.contacts.collision_count.numpy().copy(),
            "ball_touches": core.contacts.ball_robot_count.numpy().copy(),
            "torque": core.actuation.torque.numpy().copy(), "power": core.actuation.power_abs.numpy().copy()}


@pytest.mark.parametrize(("self_collisions", "qpos_atol"), [("listed", 1e-4), ("full", 5e-4)])
def test_one_control_step_is_the_same_on_both_backends(recorded_states, self_collisions, qpos_atol):
    """With the full self-contacts one world of the 48 (self, ball and floor contacts at once) ends its step
    0.36 mm apart in the ball's height on the two backends, each solver at 50 iterations: the bound is 5e-4
    there, 1e-4 with the listed pairs."""
    qpos, qvel = recorded_states
    actions = 0.3 * torch.randn(NWORLD, 23, generator=torch.Generator().manual_seed(1))
    a = one_step("mujoco_warp", qpos, qvel, actions, self_collisions)
    b = one_step("mujoco", qpos, qvel, actions, self_collisions)
    assert a["feet"].sum() > 0 and a["ball_touches"].sum() > 0  # contacts of both kinds: not vacuous
    for name in ("feet", "collisions", "ball_touches", "done"):
        np.testing.assert_array_equal(a[name], b[name], err_msg=name)
    np.testing.assert_allclose(a["qpos"], b["qpos"], atol=qpos_atol)
    np.testing.assert_allclose(a["qvel"], b["qvel"], atol=2e-3)
    np.testing.assert_allclose(a["teacher"], b["teacher"], atol=1e-3)
    np.testing.assert_allclose(a["history"], b["history"], atol=1e-3)
    np.testing.assert_allclose(a["torque"], b["torque"], atol=0.05)  # N m, of tens: the PD of the same state
    np.testing.assert_allclose(a["power"], b["power"], rtol=1e-3, atol=0.05)
    np.testing.assert_allclose(a["reward"], b["reward"], atol=1e-5)
    np.testing.assert_allclose(a["task_reward"], b["task_reward"], atol=1e-5)
    scale = np.abs(a["terms"]).max(0) + 1e-6  # raw terms range over orders of magnitude (accelerations)
    np.testing.assert_array_less(np.abs(a["terms"] - b["terms"]).max(0) / scale, 1e-3,
                                 err_msg=f"terms {TERM_NAMES}")


def test_every_world_gets_the_same_randomized_model_on_both_backends():
    a, b = StrikerEnv(kick_config("mujoco_warp", 8)), StrikerEnv(kick_config("mujoco", 8))
    mjw_model, c_models = a.core.physics.model, b.core.physics.models
    for name in ModelArrays.NAMES:
        np.testing.assert_array_equal(getattr(mjw_model, name).numpy(), getattr(b.core.physics.model_fields, name).numpy(),
                                      err_msg=name)
        c_values = np.stack([getattr(m, name) for m in c_models]).reshape(getattr(mjw_model, name).numpy().shape)
        np.testing.assert_allclose(getattr(mjw_model, name).numpy(), c_values, rtol=1e-6, err_msg=name)
    for name in ("body_subtreemass", "body_invweight0", "dof_invweight0"):  # derived by each set_const
        c_values = np.stack([getattr(m, name) for m in c_models]).reshape(getattr(mjw_model, name).numpy().shape)
        np.testing.assert_allclose(getattr(mjw_model, name).numpy(), c_values, rtol=1e-4, err_msg=name)
    np.testing.assert_array_equal(a.state.core.world.trunk_mass_scale.numpy(), b.state.core.world.trunk_mass_scale.numpy())
    a.reset(), b.reset()
    for name in ("kp", "kd", "delay_substeps"):
        np.testing.assert_array_equal(getattr(a.state.core.actuation, name).numpy(),
                                      getattr(b.state.core.actuation, name).numpy(), err_msg=name)
    kp = a.state.core.actuation.kp.numpy()
    np.testing.assert_allclose(np.stack([m.actuator_gainprm[:, 0] for m in c_models]), kp, rtol=1e-6)
    np.testing.assert_allclose(np.stack([m.actuator_biasprm[:, 1] for m in c_models]), -kp, rtol=1e-6)


@pytest.mark.slow
def test_the_chase_teacher_reaches_the_ball_as_often_on_both_backends(tmp_path):
    """The GPU-trained teacher on the same 200 chase trials (10 s) with the training solver: reach within
    10 s on the two backends within 2 points (4 minutes on 2 cores, most of it mujoco-warp's)."""
    reach = {}
    for backend in ("mujoco", "mujoco_warp"):
        out = tmp_path / backend
        assert eval_main(["--checkpoint", CHASE, "--protocol", "chase", "--trials", "200", "--episode-s", "10",
                          "--device", "cpu", "--backend", backend, "--seed", "0", "--out", str(out)]) == 0
        import json

        overall = json.loads((out / "metrics.json").read_text())["overall"]
        reach[backend] = overall["reach_10s"]
        assert overall["fall_rate"] <= 0.02
    assert abs(reach["mujoco"] - reach["mujoco_warp"]) <= 0.02, reach


def test_c_mujoco_leaves_idle_worlds_as_they_are_and_steps_the_others_as_before():
    """`idle_worlds` (an evaluation's finished trials): C MuJoCo stops stepping those worlds; the others move
    exactly as they do in an env where every world steps."""
    envs = []
    for idle in (np.array([True, False, True, False]), None):
        cfg = default_config("kick", "cpu", smoke=True)
        cfg.sim.nworld, cfg.sim.backend = 4, "mujoco"
        env = StrikerEnv(cfg)
        env.reset()
        start = env.core.physics.view.qpos.numpy().copy()
        if idle is not None:
            env.idle_worlds(idle)
        for _ in range(5):
            env.step(torch.zeros(4, StrikerEnv.num_actions))
        envs.append((start, env.core.physics.view.qpos.numpy().copy()))
    (start, idled), (start_all, stepped) = envs
    np.testing.assert_array_equal(start, start_all)
    assert (np.abs(stepped - start_all).max(axis=1) > 1e-3).all()  # every world moves where none is idle
    np.testing.assert_array_equal(idled[[0, 2]], start[[0, 2]])
    np.testing.assert_array_equal(idled[[1, 3]], stepped[[1, 3]])
