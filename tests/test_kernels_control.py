"""Random numbers, actions -> targets, PD torque and chase commands against NumPy references."""

from __future__ import annotations

import numpy as np
import pytest
import reference as ref
import warp as wp
from kernel_utils import arr, launch, vec_arr, vj

from warpkick.kernels import commands, control
from warpkick.kernels.random import STREAM_COMMANDS, normal, rng_key, uniform
from warpkick.kernels.types import NUM_JOINTS, vecj
from warpkick.sim import t1

SEEDS = [0, 1, 7]


@wp.kernel
def _draw(seed: int, stream: int, counter: int, out_u: wp.array2d(dtype=float), out_n: wp.array2d(dtype=float)):
    w, i = wp.tid()
    key = rng_key(seed, stream, counter, w)
    out_u[w, i] = uniform(key, i)
    out_n[w, i] = normal(key, i)


@pytest.mark.parametrize("seed", SEEDS)
def test_random_draws_equal_the_numpy_pcg(seed):
    u, n = wp.zeros((64, 16), dtype=float), wp.zeros((64, 16), dtype=float)
    launch(_draw, (64, 16), [seed, 3, 12345], [u, n])
    key = ref.rng_key(seed, 3, 12345, np.arange(64))[:, None]
    idx = np.arange(16)[None]
    np.testing.assert_allclose(u.numpy(), ref.uniform(key, idx), atol=1e-7)
    np.testing.assert_allclose(n.numpy(), ref.normal(key, idx), atol=2e-5)


def test_random_draws_are_uniform_and_normal_and_keyed():
    u, n = wp.zeros((4096, 8), dtype=float), wp.zeros((4096, 8), dtype=float)
    launch(_draw, (4096, 8), [0, 1, 0], [u, n])
    assert abs(u.numpy().mean() - 0.5) < 0.01 and abs(u.numpy().var() - 1 / 12) < 0.003
    assert abs(n.numpy().mean()) < 0.02 and abs(n.numpy().std() - 1) < 0.02
    u2 = wp.zeros((4096, 8), dtype=float)
    launch(_draw, (4096, 8), [0, 1, 1], [u2, n])  # next counter: new numbers
    assert abs(np.corrcoef(u.numpy().ravel(), u2.numpy().ravel())[0, 1]) < 0.02


@pytest.mark.parametrize("seed", SEEDS)
def test_actions_to_targets(seed):
    rng = np.random.default_rng(seed)
    n = 16
    a = rng.normal(scale=2.0, size=(n, NUM_JOINTS))
    prev = rng.normal(size=(n, NUM_JOINTS))
    q_target_prev, q_target = vec_arr(np.zeros((n, NUM_JOINTS))), vec_arr(prev)
    power = arr(np.ones(n))
    launch(control.actions_to_targets, n, [vec_arr(a), vj(t1.DEFAULT_JOINT_POS), 0.7, 1.5],
           [q_target_prev, q_target, power])
    np.testing.assert_allclose(q_target.numpy(), t1.DEFAULT_JOINT_POS + 0.7 * np.clip(a, -1.5, 1.5), atol=1e-6)
    np.testing.assert_allclose(q_target_prev.numpy(), prev, atol=1e-7)
    assert np.all(power.numpy() == 0)


@pytest.mark.parametrize("seed", SEEDS)
def test_pd_torque_with_delay_and_clipping(seed):
    rng = np.random.default_rng(seed)
    n, nq, nv = 8, 30, 29
    qpos, qvel = rng.normal(size=(n, nq)), rng.normal(scale=3.0, size=(n, nv))
    qadr, dadr = np.arange(7, 30), np.arange(6, 29)
    target, target_prev = rng.normal(size=(n, NUM_JOINTS)), rng.normal(size=(n, NUM_JOINTS))
    kp = t1.KP * rng.uniform(0.9, 1.1, size=(n, NUM_JOINTS))
    kd = t1.KD * rng.uniform(0.9, 1.1, size=(n, NUM_JOINTS))
    delay = rng.integers(0, 4, size=n)
    substep = 2
    ctrl, torque, power = wp.zeros((n, NUM_JOINTS), dtype=float), wp.zeros(n, dtype=vecj), arr(np.full(n, 0.5))
    launch(control.pd_torque, n, [arr(qadr, int), arr(dadr, int), vj(t1.EFFORT_LIMIT), arr(qpos), arr(qvel), substep,
                                  10, vec_arr(target), vec_arr(target_prev), vec_arr(kp), vec_arr(kd),
                                  arr(delay, int)], [ctrl, torque, power])
    active = np.where((substep < delay)[:, None], target_prev, target)
    tau = ref.pd_torque(qpos[:, qadr], qvel[:, dadr], active, kp, kd, t1.EFFORT_LIMIT)
    np.testing.assert_allclose(ctrl.numpy(), tau, rtol=1e-5, atol=1e-4)
    np.testing.assert_allclose(torque.numpy(), tau, rtol=1e-5, atol=1e-4)
    assert np.any(np.abs(tau) == t1.EFFORT_LIMIT)  # the clip was exercised
    np.testing.assert_allclose(power.numpy(), 0.5 + np.abs(tau * qvel[:, dadr]).sum(1) / 10, rtol=1e-5)


@pytest.mark.parametrize("seed", SEEDS)
def test_chase_commands(seed):
    rng = np.random.default_rng(seed)
    n = 64
    base_pos, ball_pos = rng.uniform(-5, 5, size=(n, 3)), rng.uniform(-5, 5, size=(n, 3))
    ball_pos[0] = base_pos[0]  # the robot on the ball: no direction
    quat = ref.random_quat(rng, n)
    lin, yaw = rng.uniform(0.4, 1.0, n), rng.uniform(0.5, 1.0, n)
    out = [wp.zeros(n, dtype=wp.vec2), wp.zeros(n, dtype=float), wp.zeros(n, dtype=float)]
    launch(commands.chase_commands, n, [vec_arr(base_pos), vec_arr(quat), vec_arr(ball_pos), wp.vec2(7.0, 0.0),
                                        arr(lin), arr(yaw), 0.1, commands.APPROACH_BALL, 1.0, 0.6], out)
    v_ref, w_ref, theta_ref = ref.chase_commands(base_pos, quat, ball_pos, lin, yaw, 0.1)
    np.testing.assert_allclose(out[0].numpy(), v_ref, atol=1e-5)
    np.testing.assert_allclose(out[1].numpy(), w_ref, atol=1e-6)
    np.testing.assert_allclose(out[2].numpy(), theta_ref, atol=1e-4)
    # the target points at the ball; the turn goes the short way round
    r = (ball_pos - base_pos)[1:, :2]
    cos = np.sum(out[0].numpy()[1:] * r, 1) / (np.linalg.norm(r, axis=1) * lin[1:])
    np.testing.assert_allclose(cos, 1.0, atol=1e-5)
    theta = out[2].numpy()
    assert np.all(np.abs(theta) <= np.pi + 1e-6)
    big = np.abs(theta) > 0.1
    np.testing.assert_array_equal(np.sign(out[1].numpy()[big]), np.sign(theta[big]))


@pytest.mark.parametrize("seed", SEEDS)
def test_behind_ball_commands(seed):
    rng = np.random.default_rng(seed)
    n = 256
    base_pos, ball_pos = rng.uniform(-5, 5, size=(n, 3)), rng.uniform(-5, 5, size=(n, 3))
    quat = ref.random_quat(rng, n)
    lin, yaw = rng.uniform(0.4, 1.0, n), rng.uniform(0.5, 1.0, n)
    goal = np.array([7.0, 0.0])
    out = [wp.zeros(n, dtype=wp.vec2), wp.zeros(n, dtype=float), wp.zeros(n, dtype=float)]
    launch(commands.chase_commands, n, [vec_arr(base_pos), vec_arr(quat), vec_arr(ball_pos), wp.vec2(*goal),
                                        arr(lin), arr(yaw), 0.1, commands.APPROACH_BEHIND_BALL, 1.5, 0.6], out)
    v_ref, w_ref, theta_ref = ref.chase_commands(base_pos, quat, ball_pos, lin, yaw, 0.1, goal, 1.5, 0.6)
    np.testing.assert_allclose(out[0].numpy(), v_ref, atol=1e-5)
    np.testing.assert_allclose(out[1].numpy(), w_ref, atol=1e-6)
    np.testing.assert_allclose(out[2].numpy(), theta_ref, atol=1e-4)


def test_behind_ball_approach_leads_round_the_ball_and_through_it_toward_the_goal():
    goal, ball = np.array([7.0, 0.0]), np.array([2.0, 0.0])
    dt, speed = 0.02, 1.0

    def walk(start):
        p, path = np.array(start, float), []
        for _ in range(1500):
            r = ref.approach_point(p[None], ball[None], goal[None], 2.5, 0.8)[0] - p
            p = p + speed * dt * r / np.linalg.norm(r)
            path.append(p.copy())
            if np.linalg.norm(p - ball) < 0.25:
                break
        return np.array(path)

    arrival_cos = []
    for r in (1.0, 2.0):
        for angle in np.linspace(-np.pi, np.pi, 24, endpoint=False):
            path = walk(ball + r * np.array([np.cos(angle), np.sin(angle)]))
            assert np.linalg.norm(path[-1] - ball) < 0.25  # it gets to the ball
            heading = path[-1] - path[-8]
            arrival_cos.append(heading[0] / np.linalg.norm(heading))
            # never through the ball on the way round: within 0.3 m of it only from behind
            near = np.linalg.norm(path - ball, axis=1) < 0.3
            assert np.all(path[near, 0] < ball[0])
    assert min(arrival_cos) > 0.9 and np.mean(arrival_cos) > 0.98  # arrives moving toward the goal


@pytest.mark.parametrize("seed", SEEDS)
def test_sample_commands_draws_magnitudes_and_restarts_the_gait(seed):
    n = 64
    reset = np.ones(n, bool)
    reset[::5] = False
    ones = lambda dtype=float: arr(np.ones(n), dtype)
    lin, yaw, freq, phase = ones(), ones(), ones(), ones()
    gait, command = vec_arr(np.ones((n, 2))), vec_arr(np.ones((n, 3)))
    launch(commands.sample_commands, n, [seed, arr([4], int), arr(reset, bool), wp.vec2(0.4, 1.0), wp.vec2(0.5, 1.0),
                                         wp.vec2(1.2, 2.0)], [lin, yaw, freq, phase, gait, command])
    key = ref.rng_key(seed, STREAM_COMMANDS, 4, np.arange(n))
    lin_ref, yaw_ref = ref.uniform_range(key, 0, 0.4, 1.0), ref.uniform_range(key, 1, 0.5, 1.0)
    np.testing.assert_allclose(lin.numpy()[reset], lin_ref[reset], atol=1e-6)
    np.testing.assert_allclose(freq.numpy()[reset], ref.uniform_range(key, 2, 1.2, 2.0)[reset], atol=1e-6)
    cmd_ref = np.stack([lin_ref, np.zeros(n), yaw_ref], 1)
    np.testing.assert_allclose(command.numpy()[reset], cmd_ref[reset], atol=1e-6)
    assert np.all(phase.numpy()[reset] == 0) and np.all(gait.numpy()[reset] == [1.0, 0.0])
    assert np.all(lin.numpy()[~reset] == 1) and np.all(command.numpy()[~reset] == 1)  # other worlds untouched
