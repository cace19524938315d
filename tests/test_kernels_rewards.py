"""Every reward term against its NumPy formula; sums, weights, gradients and the single table."""

from __future__ import annotations

import numpy as np
import pytest
import reference as ref
import warp as wp
from kernel_utils import arr, launch, vj

from warpkick import stages
from warpkick.kernels import rewards
from warpkick.kernels.types import NUM_JOINTS
from warpkick.sim import t1

N = 48
DT = 0.02
PARAMS = dict(control_dt=DT, tracking_sigma=0.25, base_height_target=0.68, swing_period=0.2, feet_distance_ref=0.2,
              max_ball_speed_reward=6.0, min_ball_speed_reward=-0.5, ball_credit_steps=2,
              default_joint_pos=t1.DEFAULT_JOINT_POS.astype(np.float64),
              joint_lower=t1.JOINT_RANGE[:, 0].astype(np.float64), joint_upper=t1.JOINT_RANGE[:, 1].astype(np.float64),
              effort_limit=t1.EFFORT_LIMIT.astype(np.float64),
              upper_body_mask=np.array([float(n in t1.UPPER_BODY_JOINTS) for n in t1.JOINT_NAMES]),
              left_shoulder_pitch=t1.JOINT_NAMES.index("Left_Shoulder_Pitch"),
              right_shoulder_pitch=t1.JOINT_NAMES.index("Right_Shoulder_Pitch"), goal_pos=np.array([7.0, 0.0]))

def fields() -> dict[str, tuple[str, object]]:
    """Every field the reward terms may read: name -> (its group in `RewardInputs`, its declaration)."""
    return {name: (group, f) for group, struct in rewards.RewardInputs.vars.items()
            for name, f in struct.type.fields.items()}


def random_state(seed: int) -> dict[str, np.ndarray]:
    """Random values of every field of `RewardInputs`' groups (by its declaration), then plausible ones
    where a term needs them."""
    rng = np.random.default_rng(seed)
    s = {}
    for name, (_, f) in fields().items():
        shape = (N, *f.shape)
        if f.dtype is int:
            s[name] = rng.integers(0, 3 if f.shape else 4, shape)
        elif f.dtype is float:
            s[name] = rng.uniform(-1, 1, shape)
        else:
            s[name] = rng.normal(size=(*shape, f.dtype._length_))
    s["base_quat"] = ref.random_quat(rng, N)
    s["base_pos"][:, 2] = rng.uniform(0.4, 0.8, N)
    s["gait_phase"] = rng.uniform(0, 1, N)
    s["gait_frequency"] = np.where(rng.uniform(size=N) < 0.2, 0.0, rng.uniform(1, 2, N))
    s["ball_in_fov"] = (rng.uniform(size=N) < 0.5).astype(float)
    s["torque"] = rng.uniform(-1.5, 1.5, (N, NUM_JOINTS)) * t1.EFFORT_LIMIT
    s["joint_pos"] = t1.DEFAULT_JOINT_POS + rng.normal(scale=1.0, size=(N, NUM_JOINTS))
    s["feet_yaw"] = rng.uniform(-np.pi, np.pi, (N, 2))
    s["ball_vel"] *= 4.0
    s["power_abs"] = rng.uniform(0.0, 800.0, N)
    s["ball_pos"][: N // 4, :2] = s["base_pos"][: N // 4, :2] + rng.uniform(-0.35, 0.35, (N // 4, 2))  # near the ball
    return s


def to_warp(s: dict, requires_grad: bool = False) -> tuple[rewards.RewardInputs, dict[str, wp.array]]:
    """The kernel's input struct from `random_state`'s values, and the arrays by field name."""
    inputs, arrays = rewards.RewardInputs(), {}
    groups = {group: struct.type() for group, struct in rewards.RewardInputs.vars.items()}
    for name, (group, f) in fields().items():
        grad = requires_grad and f.dtype is not int
        x = np.asarray(s[name], dtype=np.int32 if f.dtype is int else np.float32)
        arrays[name] = wp.array(x, dtype=f.dtype, shape=(N, *f.shape), device="cpu", requires_grad=grad)
        setattr(groups[group], name, arrays[name])
    for group, value in groups.items():
        setattr(inputs, group, value)
    return inputs, arrays


def params_struct(params: dict = PARAMS) -> rewards.RewardParams:
    p = rewards.RewardParams()
    for k, v in params.items():
        setattr(p, k, wp.vec2(*v) if k == "goal_pos" else vj(v) if isinstance(v, np.ndarray) else v)
    return p


def run(s: dict, weights: np.ndarray, only_positive: int, requires_grad=False, params: dict = PARAMS):
    inputs, arrays = to_warp(s, requires_grad)
    outs = [wp.zeros((N, rewards.NUM_TERMS), dtype=float, requires_grad=requires_grad)] + [
        wp.zeros(N, dtype=float, requires_grad=requires_grad) for _ in range(3)]
    wp.launch(rewards.compute_rewards, dim=N, device="cpu",
              inputs=[inputs, params_struct(params), arr(weights), only_positive], outputs=outs)
    return arrays, outs


CHASE, KICK = stages.stage("chase").reward_weights, stages.stage("kick").reward_weights

# the paper's ball-velocity term: unbounded below, credited always
PAPER_BALL_VELOCITY = {**PARAMS, "min_ball_speed_reward": -1e30, "ball_credit_steps": 0}


@pytest.mark.parametrize("params", [PARAMS, PAPER_BALL_VELOCITY], ids=["bounded-windowed", "paper"])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_every_term_equals_its_formula(seed, params):
    s = random_state(seed)
    weights = rewards.step_weights(KICK, DT)
    _, (terms, task, regu, total) = run(s, weights, 0, params=params)
    expected = ref.reward_terms(s, params)
    got = terms.numpy()
    for i, name in enumerate(rewards.TERM_NAMES):
        np.testing.assert_allclose(got[:, i], expected[name], rtol=2e-4, atol=1e-4 * max(1.0, np.abs(expected[name]).max()),
                                   err_msg=name)
    is_task = np.array([t.group == "task" for t in rewards.REWARD_TABLE])
    np.testing.assert_allclose(task.numpy(), got[:, is_task] @ weights[is_task], rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(regu.numpy(), got[:, ~is_task] @ weights[~is_task], rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(total.numpy(), task.numpy() + regu.numpy(), rtol=1e-5, atol=1e-6)
    near = got[:, rewards.TERM_NAMES.index("power_near_ball")]
    assert (near > 0).any() and (near == 0).any()  # both sides of the 0.5 m radius were drawn


def test_only_positive_clips_the_total_not_the_parts():
    s = random_state(3)
    _, (_, task, regu, total) = run(s, rewards.step_weights(CHASE, DT), 1)
    raw = task.numpy() + regu.numpy()
    assert np.any(raw < 0)
    np.testing.assert_allclose(total.numpy(), np.maximum(raw, 0.0), atol=1e-6)


def test_weights_are_the_papers_scaled_by_dt_and_overridable():
    chase = dict(zip(rewards.TERM_NAMES, rewards.step_weights(CHASE, DT) / DT))
    kick = dict(zip(rewards.TERM_NAMES, rewards.step_weights(KICK, DT) / DT))
    assert chase["chase_lin_vel"] == pytest.approx(2.0) and kick["chase_lin_vel"] == pytest.approx(2.0)
    assert chase["feet_swing"] == pytest.approx(3.0) and kick["feet_swing"] == pytest.approx(3.0)
    # the paper's kick weights where ours keep the chase gait and tracking (the `paper` variant uses them)
    assert stages.PAPER_KICK_WEIGHTS == {"chase_lin_vel": 0.5, "chase_ang_vel": 0.5, "feet_swing": 0.0,
                                            "arm_swing": 0.0}
    assert chase["ball_velocity"] == 0.0 and kick["ball_velocity"] == pytest.approx(4.0)
    assert chase["feet_yaw"] == pytest.approx(-1.0) and kick["feet_yaw"] == 0.0
    assert chase["base_height"] == pytest.approx(-20.0) and chase["torque"] == pytest.approx(-2e-4)
    over = dict(zip(rewards.TERM_NAMES, rewards.step_weights(KICK, DT, {"ball_velocity": 5.0}) / DT))
    assert over["ball_velocity"] == pytest.approx(5.0) and over["survival"] == pytest.approx(1.0)
    with pytest.raises(ValueError, match="unknown reward terms"):
        rewards.step_weights(KICK, DT, {"ball_speed": 1.0})
    with pytest.raises(ValueError, match="stage 'distill' scores with its teacher's reward weights"):
        stages.stage("distill").scoring_stage()
    assert len(rewards.REWARD_TABLE) == 28 and "| `ball_velocity` | task | 0 | 4 |" in stages.reward_table_markdown()


SMOOTH = {"chase_lin_vel": ["base_lin_vel_world"], "chase_ang_vel": ["base_ang_vel_base"],
          "ball_velocity": ["ball_vel", "ball_pos"], "base_height": ["base_pos"], "orientation": ["gravity_base"],
          "torque": ["torque"], "action_rate": ["action", "action_prev"], "lin_vel_z": ["base_lin_vel_base"],
          "joint_acceleration": ["joint_vel"], "base_acceleration": ["base_lin_vel_world"],
          "upper_body_symmetry": ["joint_pos"]}


@pytest.mark.parametrize("term", sorted(SMOOTH))
def test_smooth_terms_are_differentiable(term):
    s = random_state(4)
    s["torque"] = np.clip(s["torque"], -0.9 * t1.EFFORT_LIMIT, 0.9 * t1.EFFORT_LIMIT)
    s["ball_vel"] *= 0.2  # stay below the 6 m/s cap, where ball_velocity is smooth
    k = rewards.TERM_NAMES.index(term)
    weights = np.zeros(rewards.NUM_TERMS, np.float32)
    weights[k] = 1.0
    tape = wp.Tape()
    with tape:
        inputs, (_terms, task, regu, _total) = run(s, weights, 0, requires_grad=True, params=PAPER_BALL_VELOCITY)
    out = task if rewards.REWARD_TABLE[k].group == "task" else regu
    tape.backward(grads={out: wp.ones(N, dtype=float, device="cpu")})
    for name in SMOOTH[term]:
        grad = inputs[name].grad.numpy().reshape(N, -1)
        x = s[name].reshape(N, -1)
        for col in range(min(x.shape[1], 3)):
            eps = 1e-3
            hi, lo = {**s}, {**s}
            hi[name] = x.copy()
            lo[name] = x.copy()
            hi[name][:, col] += eps
            lo[name][:, col] -= eps
            hi[name] = hi[name].reshape(s[name].shape)
            lo[name] = lo[name].reshape(s[name].shape)
            fd = (ref.reward_terms(hi, PAPER_BALL_VELOCITY)[term] - ref.reward_terms(lo, PAPER_BALL_VELOCITY)[term]) / (
                2 * eps)
            np.testing.assert_allclose(grad[:, col], fd, rtol=2e-2, atol=2e-3 * max(1.0, np.abs(fd).max()),
                                       err_msg=f"d {term} / d {name}[{col}]")


def test_gait_phase_advances_and_wraps():
    n = 5
    freq = np.array([0.0, 1.0, 1.5, 2.0, 1.2])
    phase = arr(np.array([0.3, 0.99, 0.5, 0.0, 0.25]))
    obs = wp.zeros(n, dtype=wp.vec2)
    launch(rewards.advance_gait, n, [arr(freq), DT], [phase, obs])
    expected = np.mod(np.array([0.3, 0.99, 0.5, 0.0, 0.25]) + DT * freq, 1.0)
    np.testing.assert_allclose(phase.numpy(), expected, atol=1e-6)
    on = (freq > 0)[:, None]
    np.testing.assert_allclose(obs.numpy(), on * np.stack([np.cos(2 * np.pi * expected), np.sin(2 * np.pi * expected)], 1),
                               atol=1e-5)
