"""The reward table (paper: Summary of Reward Functions) and the kernel that evaluates it.

`REWARD_TABLE` is the single source of every term: its name, its `@wp.func`, its weight in `chase` and
in `kick`, whether it is a task or a regularization term, and its formula. The env, the docs and the
notebooks all read it; changing a weight here (or `--task.reward-weights NAME W`) is all it takes.
As in Booster Gym the weights are per second: the per-step reward is sum_i w_i * dt * r_i.

`compute_rewards` evaluates all terms for all worlds in one pass and writes the raw term values
(nworld, nterms), the weighted task sum and the weighted regularization sum (kept apart for the
constrained `adapt` stage) and their total.

Notation: v the base linear velocity (world xy for tracking, base frame for v_z), w the base angular
velocity in the base frame, g gravity in the base frame, q / qdot / tau joint positions, velocities and
PD torques, a the action, phi the gait phase in [0, 1), d the ball->goal unit vector.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import warp as wp

from warpkick.kernels.geometry import to_heading_frame, wrap_to_pi, yaw_of
from warpkick.kernels.types import NUM_JOINTS, vecj


@wp.struct
class RewardState:
    target_lin_vel_world: wp.vec2
    target_yaw_rate: float
    base_lin_vel_world: wp.vec3
    base_lin_vel_world_prev: wp.vec3
    base_ang_vel_world: wp.vec3
    base_ang_vel_world_prev: wp.vec3
    base_lin_vel_base: wp.vec3
    base_ang_vel_base: wp.vec3
    base_height: float
    base_yaw: float
    gravity_base: wp.vec3
    joint_pos: vecj
    joint_vel: vecj
    joint_vel_prev: vecj
    torque: vecj
    action: vecj
    action_prev: vecj
    feet_contact: wp.vec2
    left_foot_pos: wp.vec3
    right_foot_pos: wp.vec3
    left_foot_vel: wp.vec3
    right_foot_vel: wp.vec3
    feet_yaw: wp.vec2
    feet_roll: wp.vec2
    collisions: float
    gait_phase: float
    gait_frequency: float
    ball_in_fov: float
    ball_pos: wp.vec3
    ball_vel: wp.vec3
    steps_since_touch: int
    goal_pos: wp.vec2


@wp.struct
class RewardParams:
    control_dt: float
    tracking_sigma: float
    base_height_target: float
    swing_period: float
    feet_distance_ref: float
    max_ball_speed_reward: float
    min_ball_speed_reward: float
    ball_credit_steps: int
    default_joint_pos: vecj
    joint_lower: vecj
    joint_upper: vecj
    effort_limit: vecj
    upper_body_mask: vecj
    left_shoulder_pitch: int
    right_shoulder_pitch: int


# --- task terms ---------------------------------------------------------------------------------


@wp.func
def chase_lin_vel(s: RewardState, p: RewardParams) -> float:
    e = s.target_lin_vel_world - wp.vec2(s.base_lin_vel_world[0], s.base_lin_vel_world[1])
    return wp.exp(-wp.dot(e, e) / p.tracking_sigma)


@wp.func
def chase_ang_vel(s: RewardState, p: RewardParams) -> float:
    e = s.target_yaw_rate - s.base_ang_vel_base[2]
    return wp.exp(-e * e / p.tracking_sigma)


@wp.func
def in_swing(phase: float, center: float, frequency: float, swing_period: float) -> bool:
    return wp.abs(phase - center) < 0.5 * swing_period and frequency > 1.0e-8


@wp.func
def feet_swing(s: RewardState, p: RewardParams) -> float:
    left = in_swing(s.gait_phase, 0.25, s.gait_frequency, p.swing_period) and s.feet_contact[0] < 0.5
    right = in_swing(s.gait_phase, 0.75, s.gait_frequency, p.swing_period) and s.feet_contact[1] < 0.5
    return wp.where(left, 1.0, 0.0) + wp.where(right, 1.0, 0.0)


@wp.func
def arm_swing(s: RewardState, p: RewardParams) -> float:
    # while a leg swings forward the opposite arm swings forward (negative shoulder-pitch velocity)
    right_arm_fwd = s.joint_vel[p.right_shoulder_pitch] < 0.0
    left_arm_fwd = s.joint_vel[p.left_shoulder_pitch] < 0.0
    left = in_swing(s.gait_phase, 0.25, s.gait_frequency, p.swing_period) and right_arm_fwd
    right = in_swing(s.gait_phase, 0.75, s.gait_frequency, p.swing_period) and left_arm_fwd
    return wp.where(left, 1.0, 0.0) + wp.where(right, 1.0, 0.0)


@wp.func
def head_tracking_ball(s: RewardState, p: RewardParams) -> float:
    return s.ball_in_fov


@wp.func
def ball_velocity(s: RewardState, p: RewardParams) -> float:
    """The paper's min(6, v . d), floored at `min_ball_speed_reward` and, when `ball_credit_steps` > 0,
    zero unless the robot touched the ball within that many steps (see TaskConfig.ball_velocity_*)."""
    if p.ball_credit_steps > 0 and s.steps_since_touch > p.ball_credit_steps:
        return 0.0
    to_goal = s.goal_pos - wp.vec2(s.ball_pos[0], s.ball_pos[1])
    d = to_goal / wp.max(wp.length(to_goal), 1.0e-6)
    v = wp.dot(wp.vec2(s.ball_vel[0], s.ball_vel[1]), d)
    return wp.clamp(v, p.min_ball_speed_reward, p.max_ball_speed_reward)


# --- regularization terms -----------------------------------------------------------------------


@wp.func
def survival(s: RewardState, p: RewardParams) -> float:
    return 1.0


@wp.func
def base_height(s: RewardState, p: RewardParams) -> float:
    e = p.base_height_target - s.base_height
    return e * e


@wp.func
def orientation(s: RewardState, p: RewardParams) -> float:
    return s.gravity_base[0] * s.gravity_base[0] + s.gravity_base[1] * s.gravity_base[1]


@wp.func
def torque(s: RewardState, p: RewardParams) -> float:
    return wp.dot(s.torque, s.torque)


@wp.func
def torque_tiredness(s: RewardState, p: RewardParams) -> float:
    r = float(0.0)
    for j in range(NUM_JOINTS):
        x = wp.min(wp.abs(s.torque[j] / p.effort_limit[j]), 1.0)
        r += x * x
    return r


@wp.func
def power(s: RewardState, p: RewardParams) -> float:
    r = float(0.0)
    for j in range(NUM_JOINTS):
        r += wp.max(s.torque[j] * s.joint_vel[j], 0.0)
    return r


@wp.func
def lin_vel_z(s: RewardState, p: RewardParams) -> float:
    return s.base_lin_vel_base[2] * s.base_lin_vel_base[2]


@wp.func
def ang_vel_xy(s: RewardState, p: RewardParams) -> float:
    return s.base_ang_vel_base[0] * s.base_ang_vel_base[0] + s.base_ang_vel_base[1] * s.base_ang_vel_base[1]


@wp.func
def joint_velocity(s: RewardState, p: RewardParams) -> float:
    return wp.dot(s.joint_vel, s.joint_vel)


@wp.func
def joint_acceleration(s: RewardState, p: RewardParams) -> float:
    acc = (s.joint_vel - s.joint_vel_prev) / p.control_dt
    return wp.dot(acc, acc)


@wp.func
def base_acceleration(s: RewardState, p: RewardParams) -> float:
    lin = (s.base_lin_vel_world - s.base_lin_vel_world_prev) / p.control_dt
    ang = (s.base_ang_vel_world - s.base_ang_vel_world_prev) / p.control_dt
    return wp.dot(lin, lin) + wp.dot(ang, ang)


@wp.func
def action_rate(s: RewardState, p: RewardParams) -> float:
    da = s.action - s.action_prev
    return wp.dot(da, da)


@wp.func
def upper_body_symmetry(s: RewardState, p: RewardParams) -> float:
    r = float(0.0)
    for j in range(NUM_JOINTS):
        e = s.joint_pos[j] - p.default_joint_pos[j]
        r += p.upper_body_mask[j] * e * e
    return r


@wp.func
def joint_pos_limits(s: RewardState, p: RewardParams) -> float:
    r = float(0.0)
    for j in range(NUM_JOINTS):
        if s.joint_pos[j] > p.joint_upper[j] or s.joint_pos[j] < p.joint_lower[j]:
            r += 1.0
    return r


@wp.func
def collision(s: RewardState, p: RewardParams) -> float:
    return s.collisions


@wp.func
def feet_slip(s: RewardState, p: RewardParams) -> float:
    return s.feet_contact[0] * wp.dot(s.left_foot_vel, s.left_foot_vel) + s.feet_contact[1] * wp.dot(
        s.right_foot_vel, s.right_foot_vel
    )


@wp.func
def feet_yaw(s: RewardState, p: RewardParams) -> float:
    el = wrap_to_pi(s.feet_yaw[0] - s.base_yaw)
    er = wrap_to_pi(s.feet_yaw[1] - s.base_yaw)
    return el * el + er * er


@wp.func
def feet_roll(s: RewardState, p: RewardParams) -> float:
    return wp.dot(s.feet_roll, s.feet_roll)


@wp.func
def feet_distance(s: RewardState, p: RewardParams) -> float:
    lateral = to_heading_frame(s.base_yaw, s.left_foot_pos - s.right_foot_pos)[1]
    return wp.max(p.feet_distance_ref - wp.abs(lateral), 0.0)


@dataclasses.dataclass(frozen=True)
class RewardTerm:
    name: str
    func: object
    chase: float
    kick: float
    group: str  # "task" | "regularization"
    formula: str
    paper_kick: float | None = None
    """The paper's kick weight where ours differs (the `paper` variant of the kick stage uses it)."""

    def weight(self, stage: str) -> float:
        if stage not in STAGE_COLUMNS:
            raise ValueError(f"the reward table has no column for stage {stage!r}; it has {', '.join(STAGE_COLUMNS)}")
        return self.chase if stage == "chase" else self.kick


STAGE_COLUMNS = ("chase", "kick")


# The kick column keeps the chase gait and tracking weights where the paper's table drops them (its
# values in `paper_kick`): under the paper's, the stand its kick design teaches (checkpoints/kick-paper)
# is worth more than walking to the ball, and the tracking terms are too weak to lead round it to the
# kick side (the reward landscape: `python -m warpkick.eval.landscape`, tests/test_landscape.py).
T, R = "task", "regularization"
REWARD_TABLE: tuple[RewardTerm, ...] = (
    RewardTerm("chase_lin_vel", chase_lin_vel, 2.0, 2.0, T, "exp(-|v_target - v_xy|^2 / sigma)", paper_kick=0.5),
    RewardTerm("chase_ang_vel", chase_ang_vel, 2.0, 2.0, T, "exp(-(w_target - w_z)^2 / sigma)", paper_kick=0.5),
    RewardTerm("feet_swing", feet_swing, 3.0, 3.0, T, "sum_feet 1[swing window of phi] * 1[foot off the floor]",
               paper_kick=0.0),
    RewardTerm("arm_swing", arm_swing, 1.0, 1.0, T, "sum 1[leg swing window] * 1[opposite arm swings forward]",
               paper_kick=0.0),
    RewardTerm("head_tracking_ball", head_tracking_ball, 1.0, 1.0, T, "1[ball in the head camera's FOV]"),
    RewardTerm("ball_velocity", ball_velocity, 0.0, 4.0, T,
               "clip(v_ball_xy . d, v_min, 6) [* 1[touched within the window]]"),
    RewardTerm("survival", survival, 1.0, 1.0, R, "1"),
    RewardTerm("base_height", base_height, -20.0, -20.0, R, "(h_des - h)^2"),
    RewardTerm("orientation", orientation, -5.0, -5.0, R, "|g_xy|^2"),
    RewardTerm("torque", torque, -2e-4, -2e-4, R, "|tau|^2"),
    RewardTerm("torque_tiredness", torque_tiredness, -1e-2, -1e-2, R, "|tau / tau_max|^2"),
    RewardTerm("power", power, -2e-4, -2e-4, R, "sum_j max(tau_j qdot_j, 0)"),
    RewardTerm("lin_vel_z", lin_vel_z, -2.0, -2.0, R, "v_z^2"),
    RewardTerm("ang_vel_xy", ang_vel_xy, -0.2, -0.2, R, "|w_xy|^2"),
    RewardTerm("joint_velocity", joint_velocity, -1e-4, -1e-4, R, "|qdot|^2"),
    RewardTerm("joint_acceleration", joint_acceleration, -1e-7, -1e-7, R, "|(qdot - qdot_prev) / dt|^2"),
    RewardTerm("base_acceleration", base_acceleration, -1e-4, -1e-4, R, "|dv/dt|^2 + |dw/dt|^2 (world)"),
    RewardTerm("action_rate", action_rate, -1.0, -1.0, R, "|a_t - a_{t-1}|^2"),
    RewardTerm("upper_body_symmetry", upper_body_symmetry, -0.5, -0.5, R, "|q - q_0|^2 over arms and waist"),
    RewardTerm("joint_pos_limits", joint_pos_limits, -1.0, -1.0, R, "sum_j 1[q_j > q_max] + 1[q_j < q_min]"),
    RewardTerm("collision", collision, -1.0, -1.0, R, "number of non-foot robot contacts (floor, self)"),
    RewardTerm("feet_slip", feet_slip, -0.1, -0.1, R, "sum_feet 1[stance] |v_foot|^2"),
    RewardTerm("feet_yaw", feet_yaw, -1.0, 0.0, R, "sum_feet wrap(yaw_foot - yaw_base)^2"),
    RewardTerm("feet_roll", feet_roll, -0.1, -0.1, R, "sum_feet roll_foot^2"),
    RewardTerm("feet_distance", feet_distance, -1.0, -1.0, R, "max(d_ref - d_feet_lateral, 0)"),
)
del T, R

TERM_NAMES: tuple[str, ...] = tuple(t.name for t in REWARD_TABLE)
NUM_TERMS = len(REWARD_TABLE)
_FUNCS = [t.func for t in REWARD_TABLE]
_IS_TASK = [t.group == "task" for t in REWARD_TABLE]


def step_weights(stage: str, control_dt: float, overrides: dict[str, float] | None = None) -> np.ndarray:
    """Per-step weights w_i * dt of a stage, with `overrides` {name: weight per second} applied."""
    overrides = dict(overrides or {})
    unknown = sorted(set(overrides) - set(TERM_NAMES))
    if unknown:
        raise ValueError(f"unknown reward terms {unknown}; the table has: {', '.join(TERM_NAMES)}")
    return np.array([overrides.get(t.name, t.weight(stage)) * control_dt for t in REWARD_TABLE], dtype=np.float32)


def paper_kick_weights() -> dict[str, float]:
    """The paper's kick weights where the kick column differs from them."""
    return {t.name: t.paper_kick for t in REWARD_TABLE if t.paper_kick is not None}


def markdown_table() -> str:
    """The table as Markdown, for the docs and notebooks."""
    rows = ["| term | group | chase | kick | kick (paper) | formula |", "|---|---|---|---|---|---|"]
    rows += [f"| `{t.name}` | {t.group} | {t.chase:g} | {t.kick:g} | {'' if t.paper_kick is None else f'{t.paper_kick:g}'}"
             f" | {t.formula} |" for t in REWARD_TABLE]
    return "\n".join(rows)


@wp.kernel
def compute_rewards(
    # In: commands and task state
    target_lin_vel_world: wp.array(dtype=wp.vec2),
    target_yaw_rate: wp.array(dtype=float),
    base_pos: wp.array(dtype=wp.vec3),
    base_quat: wp.array(dtype=wp.quat),
    base_lin_vel_world: wp.array(dtype=wp.vec3),
    base_lin_vel_world_prev: wp.array(dtype=wp.vec3),
    base_ang_vel_world: wp.array(dtype=wp.vec3),
    base_ang_vel_world_prev: wp.array(dtype=wp.vec3),
    base_lin_vel_base: wp.array(dtype=wp.vec3),
    base_ang_vel_base: wp.array(dtype=wp.vec3),
    gravity_base: wp.array(dtype=wp.vec3),
    joint_pos: wp.array(dtype=vecj),
    joint_vel: wp.array(dtype=vecj),
    joint_vel_prev: wp.array(dtype=vecj),
    torque_in: wp.array(dtype=vecj),
    action: wp.array(dtype=vecj),
    action_prev: wp.array(dtype=vecj),
    foot_contact_count: wp.array2d(dtype=int),
    feet_pos: wp.array2d(dtype=wp.vec3),
    feet_vel: wp.array2d(dtype=wp.vec3),
    feet_yaw_in: wp.array(dtype=wp.vec2),
    feet_roll_in: wp.array(dtype=wp.vec2),
    collision_count: wp.array(dtype=int),
    gait_phase: wp.array(dtype=float),
    gait_frequency: wp.array(dtype=float),
    ball_in_fov: wp.array(dtype=float),
    ball_pos: wp.array(dtype=wp.vec3),
    ball_vel: wp.array(dtype=wp.vec3),
    steps_since_touch: wp.array(dtype=int),
    goal_pos: wp.vec2,
    params: RewardParams,
    step_weight: wp.array(dtype=float),
    only_positive: int,
    # Out:
    terms: wp.array2d(dtype=float),
    task_reward: wp.array(dtype=float),
    regularization_reward: wp.array(dtype=float),
    reward: wp.array(dtype=float),
):
    w = wp.tid()
    s = RewardState()
    s.target_lin_vel_world = target_lin_vel_world[w]
    s.target_yaw_rate = target_yaw_rate[w]
    s.base_lin_vel_world = base_lin_vel_world[w]
    s.base_lin_vel_world_prev = base_lin_vel_world_prev[w]
    s.base_ang_vel_world = base_ang_vel_world[w]
    s.base_ang_vel_world_prev = base_ang_vel_world_prev[w]
    s.base_lin_vel_base = base_lin_vel_base[w]
    s.base_ang_vel_base = base_ang_vel_base[w]
    s.base_height = base_pos[w][2]
    s.base_yaw = yaw_of(base_quat[w])
    s.gravity_base = gravity_base[w]
    s.joint_pos = joint_pos[w]
    s.joint_vel = joint_vel[w]
    s.joint_vel_prev = joint_vel_prev[w]
    s.torque = torque_in[w]
    s.action = action[w]
    s.action_prev = action_prev[w]
    s.feet_contact = wp.vec2(
        wp.where(foot_contact_count[w, 0] > 0, 1.0, 0.0), wp.where(foot_contact_count[w, 1] > 0, 1.0, 0.0)
    )
    s.left_foot_pos = feet_pos[w, 0]
    s.right_foot_pos = feet_pos[w, 1]
    s.left_foot_vel = feet_vel[w, 0]
    s.right_foot_vel = feet_vel[w, 1]
    s.feet_yaw = feet_yaw_in[w]
    s.feet_roll = feet_roll_in[w]
    s.collisions = float(collision_count[w])
    s.gait_phase = gait_phase[w]
    s.gait_frequency = gait_frequency[w]
    s.ball_in_fov = ball_in_fov[w]
    s.ball_pos = ball_pos[w]
    s.ball_vel = ball_vel[w]
    s.steps_since_touch = steps_since_touch[w]
    s.goal_pos = goal_pos

    task = float(0.0)
    regularization = float(0.0)
    for i in range(wp.static(NUM_TERMS)):
        r = wp.static(_FUNCS[i])(s, params)
        terms[w, i] = r
        if wp.static(_IS_TASK[i]):
            task += step_weight[i] * r
        else:
            regularization += step_weight[i] * r
    task_reward[w] = task
    regularization_reward[w] = regularization
    total = task + regularization
    if only_positive != 0:
        total = wp.max(total, 0.0)
    reward[w] = total


@wp.kernel
def advance_gait(
    # In:
    gait_frequency: wp.array(dtype=float),
    control_dt: float,
    # In/Out:
    gait_phase: wp.array(dtype=float),
    # Out:
    gait_obs: wp.array(dtype=wp.vec2),
):
    """phi <- (phi + dt f) mod 1; the policy sees (cos 2 pi phi, sin 2 pi phi), zero when f = 0."""
    w = wp.tid()
    f = gait_frequency[w]
    phase = wp.mod(gait_phase[w] + control_dt * f, 1.0)
    gait_phase[w] = phase
    on = wp.where(f > 1.0e-8, 1.0, 0.0)
    gait_obs[w] = on * wp.vec2(wp.cos(6.283185307179586 * phase), wp.sin(6.283185307179586 * phase))
