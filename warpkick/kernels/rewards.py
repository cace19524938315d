"""The reward table (paper: Summary of Reward Functions) and the kernel that evaluates it.

`REWARD_TABLE` is the single source of every term: its name, its `@wp.func`, whether it is a task or a
regularization term, and its formula. Each stage weighs the terms by name (`warpkick.stages`: its
`reward_weights`; `--task.reward-weights NAME W` overrides one); the env, the docs and the notebooks all
read the table. As in Booster Gym the weights are per second: the per-step reward is sum_i w_i * dt * r_i.

`compute_rewards` evaluates all terms for all worlds in one pass and writes the raw term values
(nworld, nterms), the weighted task sum and the weighted regularization sum (kept apart for the
constrained `adapt` stage) and their total.

Notation: v the base linear velocity (world xy for tracking, base frame for v_z), w the base angular
velocity in the base frame, g gravity in the base frame, q / qdot / tau joint positions, velocities and
PD torques, a the action, phi the gait phase in [0, 1), d the ball->goal unit vector.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping

import numpy as np
import warp as wp

from warpkick.kernels.geometry import to_heading_frame, wrap_to_pi, yaw_of
from warpkick.kernels.types import (
    NUM_JOINTS,
    Actuation,
    Ball,
    ChaseTarget,
    Commands,
    Contacts,
    Perception,
    Robot,
    per_world,
    state_group,
    vecj,
)


@wp.struct
class RewardInputs:
    """The state groups a reward term may read (`s.robot.joint_vel[w]`, ...): a term over a new field of
    one of them is that field's declaration and the term, nothing else."""

    robot: Robot
    ball: Ball
    commands: Commands
    perception: Perception
    actuation: Actuation
    contacts: Contacts
    target: ChaseTarget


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
    goal_pos: wp.vec2


@wp.func
def base_yaw(s: RewardInputs, w: int) -> float:
    return yaw_of(s.robot.base_quat[w])


@wp.func
def feet_contact(s: RewardInputs, w: int) -> wp.vec2:
    """(left, right) 1 where the foot touches the floor."""
    c = s.contacts.foot_contact_count
    return wp.vec2(wp.where(c[w, 0] > 0, 1.0, 0.0), wp.where(c[w, 1] > 0, 1.0, 0.0))


# --- task terms ---------------------------------------------------------------------------------


@wp.func
def chase_lin_vel(s: RewardInputs, w: int, p: RewardParams) -> float:
    v = s.robot.base_lin_vel_world[w]
    e = s.target.target_lin_vel_world[w] - wp.vec2(v[0], v[1])
    return wp.exp(-wp.dot(e, e) / p.tracking_sigma)


@wp.func
def chase_ang_vel(s: RewardInputs, w: int, p: RewardParams) -> float:
    e = s.target.target_yaw_rate[w] - s.robot.base_ang_vel_base[w][2]
    return wp.exp(-e * e / p.tracking_sigma)


@wp.func
def in_swing(phase: float, center: float, frequency: float, swing_period: float) -> bool:
    return wp.abs(phase - center) < 0.5 * swing_period and frequency > 1.0e-8


@wp.func
def feet_swing(s: RewardInputs, w: int, p: RewardParams) -> float:
    phase, frequency, contact = s.commands.gait_phase[w], s.commands.gait_frequency[w], feet_contact(s, w)
    left = in_swing(phase, 0.25, frequency, p.swing_period) and contact[0] < 0.5
    right = in_swing(phase, 0.75, frequency, p.swing_period) and contact[1] < 0.5
    return wp.where(left, 1.0, 0.0) + wp.where(right, 1.0, 0.0)


@wp.func
def arm_swing(s: RewardInputs, w: int, p: RewardParams) -> float:
    # while a leg swings forward the opposite arm swings forward (negative shoulder-pitch velocity)
    phase, frequency, qd = s.commands.gait_phase[w], s.commands.gait_frequency[w], s.robot.joint_vel[w]
    right_arm_fwd = qd[p.right_shoulder_pitch] < 0.0
    left_arm_fwd = qd[p.left_shoulder_pitch] < 0.0
    left = in_swing(phase, 0.25, frequency, p.swing_period) and right_arm_fwd
    right = in_swing(phase, 0.75, frequency, p.swing_period) and left_arm_fwd
    return wp.where(left, 1.0, 0.0) + wp.where(right, 1.0, 0.0)


@wp.func
def head_tracking_ball(s: RewardInputs, w: int, p: RewardParams) -> float:
    return s.perception.ball_in_fov[w]


@wp.func
def ball_velocity(s: RewardInputs, w: int, p: RewardParams) -> float:
    """The paper's min(6, v . d), floored at `min_ball_speed_reward` and, when `ball_credit_steps` > 0,
    zero unless the robot touched the ball within that many steps (see TaskConfig.ball_velocity_*)."""
    if p.ball_credit_steps > 0 and s.ball.steps_since_touch[w] > p.ball_credit_steps:
        return 0.0
    ball, vel = s.ball.ball_pos[w], s.ball.ball_vel[w]
    to_goal = p.goal_pos - wp.vec2(ball[0], ball[1])
    d = to_goal / wp.max(wp.length(to_goal), 1.0e-6)
    v = wp.dot(wp.vec2(vel[0], vel[1]), d)
    return wp.clamp(v, p.min_ball_speed_reward, p.max_ball_speed_reward)


# --- regularization terms -----------------------------------------------------------------------


@wp.func
def survival(s: RewardInputs, w: int, p: RewardParams) -> float:
    return 1.0


@wp.func
def base_height(s: RewardInputs, w: int, p: RewardParams) -> float:
    e = p.base_height_target - s.robot.base_pos[w][2]
    return e * e


@wp.func
def orientation(s: RewardInputs, w: int, p: RewardParams) -> float:
    g = s.robot.gravity_base[w]
    return g[0] * g[0] + g[1] * g[1]


@wp.func
def torque(s: RewardInputs, w: int, p: RewardParams) -> float:
    tau = s.actuation.torque[w]
    return wp.dot(tau, tau)


@wp.func
def torque_tiredness(s: RewardInputs, w: int, p: RewardParams) -> float:
    tau = s.actuation.torque[w]
    r = float(0.0)
    for j in range(NUM_JOINTS):
        x = wp.min(wp.abs(tau[j] / p.effort_limit[j]), 1.0)
        r += x * x
    return r


@wp.func
def power(s: RewardInputs, w: int, p: RewardParams) -> float:
    tau, qd = s.actuation.torque[w], s.robot.joint_vel[w]
    r = float(0.0)
    for j in range(NUM_JOINTS):
        r += wp.max(tau[j] * qd[j], 0.0)
    return r


NEAR_BALL_DISTANCE = 0.5
"""[m] The radius around the ball of `power_near_ball` and of the evaluation's energy metric (the paper's)."""


@wp.func
def near_ball(s: RewardInputs, w: int, p: RewardParams) -> float:
    """1 while the ball is within 0.5 m of the base (xy): the steps the evaluation's energy metric averages
    over. No stage weighs it; N-P3O's `power_near_ball/near_ball` limit divides by it (`np3o.term_limits`)."""
    d = s.ball.ball_pos[w] - s.robot.base_pos[w]
    if wp.length(wp.vec2(d[0], d[1])) < wp.static(NEAR_BALL_DISTANCE):
        return 1.0
    return 0.0


@wp.func
def power_near_ball(s: RewardInputs, w: int, p: RewardParams) -> float:
    """The joints' mechanical power while the ball is within 0.5 m of the base (xy), 0 elsewhere: over
    `near_ball`, the evaluation's energy metric. No stage weighs it; N-P3O can constrain it
    (`np3o.term_limits`)."""
    return near_ball(s, w, p) * s.actuation.power_abs[w]


@wp.func
def lin_vel_z(s: RewardInputs, w: int, p: RewardParams) -> float:
    v = s.robot.base_lin_vel_base[w]
    return v[2] * v[2]


@wp.func
def ang_vel_xy(s: RewardInputs, w: int, p: RewardParams) -> float:
    omega = s.robot.base_ang_vel_base[w]
    return omega[0] * omega[0] + omega[1] * omega[1]


@wp.func
def ang_speed(s: RewardInputs, w: int, p: RewardParams) -> float:
    """The trunk's angular speed squared, yaw included: the quantity of the evaluation's max angular
    velocity. No stage weighs it; N-P3O can constrain it (`np3o.term_limits`)."""
    omega = s.robot.base_ang_vel_base[w]
    return wp.dot(omega, omega)


@wp.func
def joint_velocity(s: RewardInputs, w: int, p: RewardParams) -> float:
    qd = s.robot.joint_vel[w]
    return wp.dot(qd, qd)


@wp.func
def joint_acceleration(s: RewardInputs, w: int, p: RewardParams) -> float:
    acc = (s.robot.joint_vel[w] - s.robot.joint_vel_prev[w]) / p.control_dt
    return wp.dot(acc, acc)


@wp.func
def base_acceleration(s: RewardInputs, w: int, p: RewardParams) -> float:
    lin = (s.robot.base_lin_vel_world[w] - s.robot.base_lin_vel_world_prev[w]) / p.control_dt
    ang = (s.robot.base_ang_vel_world[w] - s.robot.base_ang_vel_world_prev[w]) / p.control_dt
    return wp.dot(lin, lin) + wp.dot(ang, ang)


@wp.func
def action_rate(s: RewardInputs, w: int, p: RewardParams) -> float:
    da = s.actuation.action[w] - s.robot.action_prev[w]
    return wp.dot(da, da)


@wp.func
def upper_body_symmetry(s: RewardInputs, w: int, p: RewardParams) -> float:
    q = s.robot.joint_pos[w]
    r = float(0.0)
    for j in range(NUM_JOINTS):
        e = q[j] - p.default_joint_pos[j]
        r += p.upper_body_mask[j] * e * e
    return r


@wp.func
def joint_pos_limits(s: RewardInputs, w: int, p: RewardParams) -> float:
    q = s.robot.joint_pos[w]
    r = float(0.0)
    for j in range(NUM_JOINTS):
        if q[j] > p.joint_upper[j] or q[j] < p.joint_lower[j]:
            r += 1.0
    return r


@wp.func
def collision(s: RewardInputs, w: int, p: RewardParams) -> float:
    return float(s.contacts.collision_count[w])


@wp.func
def feet_slip(s: RewardInputs, w: int, p: RewardParams) -> float:
    contact, left, right = feet_contact(s, w), s.robot.feet_vel[w, 0], s.robot.feet_vel[w, 1]
    return contact[0] * wp.dot(left, left) + contact[1] * wp.dot(right, right)


@wp.func
def feet_yaw(s: RewardInputs, w: int, p: RewardParams) -> float:
    yaw, feet = base_yaw(s, w), s.robot.feet_yaw[w]
    el = wrap_to_pi(feet[0] - yaw)
    er = wrap_to_pi(feet[1] - yaw)
    return el * el + er * er


@wp.func
def feet_roll(s: RewardInputs, w: int, p: RewardParams) -> float:
    roll = s.robot.feet_roll[w]
    return wp.dot(roll, roll)


@wp.func
def feet_distance(s: RewardInputs, w: int, p: RewardParams) -> float:
    lateral = to_heading_frame(base_yaw(s, w), s.robot.feet_pos[w, 0] - s.robot.feet_pos[w, 1])[1]
    return wp.max(p.feet_distance_ref - wp.abs(lateral), 0.0)


@dataclasses.dataclass(frozen=True)
class RewardTerm:
    name: str
    func: object
    group: str  # "task" | "regularization"
    formula: str


T, R = "task", "regularization"
REWARD_TABLE: tuple[RewardTerm, ...] = (
    RewardTerm("chase_lin_vel", chase_lin_vel, T, "exp(-|v_target - v_xy|^2 / sigma)"),
    RewardTerm("chase_ang_vel", chase_ang_vel, T, "exp(-(w_target - w_z)^2 / sigma)"),
    RewardTerm("feet_swing", feet_swing, T, "sum_feet 1[swing window of phi] * 1[foot off the floor]"),
    RewardTerm("arm_swing", arm_swing, T, "sum 1[leg swing window] * 1[opposite arm swings forward]"),
    RewardTerm("head_tracking_ball", head_tracking_ball, T, "1[ball in the head camera's FOV]"),
    RewardTerm("ball_velocity", ball_velocity, T, "clip(v_ball_xy . d, v_min, 6) [* 1[touched within the window]]"),
    RewardTerm("survival", survival, R, "1"),
    RewardTerm("base_height", base_height, R, "(h_des - h)^2"),
    RewardTerm("orientation", orientation, R, "|g_xy|^2"),
    RewardTerm("torque", torque, R, "|tau|^2"),
    RewardTerm("torque_tiredness", torque_tiredness, R, "|tau / tau_max|^2"),
    RewardTerm("power", power, R, "sum_j max(tau_j qdot_j, 0)"),
    RewardTerm("near_ball", near_ball, R, "1[|ball - base|_xy < 0.5 m]"),
    RewardTerm("power_near_ball", power_near_ball, R, "1[|ball - base|_xy < 0.5 m] sum_j |tau_j qdot_j| (substep mean)"),
    RewardTerm("lin_vel_z", lin_vel_z, R, "v_z^2"),
    RewardTerm("ang_vel_xy", ang_vel_xy, R, "|w_xy|^2"),
    RewardTerm("ang_speed", ang_speed, R, "|w|^2"),
    RewardTerm("joint_velocity", joint_velocity, R, "|qdot|^2"),
    RewardTerm("joint_acceleration", joint_acceleration, R, "|(qdot - qdot_prev) / dt|^2"),
    RewardTerm("base_acceleration", base_acceleration, R, "|dv/dt|^2 + |dw/dt|^2 (world)"),
    RewardTerm("action_rate", action_rate, R, "|a_t - a_{t-1}|^2"),
    RewardTerm("upper_body_symmetry", upper_body_symmetry, R, "|q - q_0|^2 over arms and waist"),
    RewardTerm("joint_pos_limits", joint_pos_limits, R, "sum_j 1[q_j > q_max] + 1[q_j < q_min]"),
    RewardTerm("collision", collision, R, "number of non-foot robot contacts (floor, self)"),
    RewardTerm("feet_slip", feet_slip, R, "sum_feet 1[stance] |v_foot|^2"),
    RewardTerm("feet_yaw", feet_yaw, R, "sum_feet wrap(yaw_foot - yaw_base)^2"),
    RewardTerm("feet_roll", feet_roll, R, "sum_feet roll_foot^2"),
    RewardTerm("feet_distance", feet_distance, R, "max(d_ref - d_feet_lateral, 0)"),
)
del T, R

TERM_NAMES: tuple[str, ...] = tuple(t.name for t in REWARD_TABLE)
NUM_TERMS = len(REWARD_TABLE)
_FUNCS = [t.func for t in REWARD_TABLE]
_IS_TASK = [t.group == "task" for t in REWARD_TABLE]


def step_weights(weights: Mapping[str, float], control_dt: float,
                 overrides: Mapping[str, float] | None = None) -> np.ndarray:
    """Per-step weights w_i * dt in table order from weights per second by name (a term not named weighs 0),
    with `overrides` {name: weight per second} applied."""
    given = {**weights, **(overrides or {})}
    unknown = sorted(set(given) - set(TERM_NAMES))
    if unknown:
        raise ValueError(f"unknown reward terms {unknown}; the table has: {', '.join(TERM_NAMES)}")
    return np.array([given.get(name, 0.0) * control_dt for name in TERM_NAMES], dtype=np.float32)


def markdown_table(columns: Mapping[str, Mapping[str, float]]) -> str:
    """The table as Markdown with a column of weights per second for each design (blank: not named)."""
    rows = [f"| term | group | {' | '.join(columns)} | formula |", "|---|---|" + "---|" * len(columns) + "---|"]
    for t in REWARD_TABLE:
        weights = " | ".join(f"{w[t.name]:g}" if t.name in w else "" for w in columns.values())
        rows.append(f"| `{t.name}` | {t.group} | {weights} | {t.formula} |")
    return "\n".join(rows)


@state_group
class Scores:
    """One reward design's scores of the current state (the env's own, and any other design a tool adds)."""

    terms = per_world(float, "every term's raw value r_i, REWARD_TABLE order", NUM_TERMS)
    task_reward = per_world(float, "sum of the task terms' w_i dt r_i")
    regularization_reward = per_world(float, "sum of the regularization terms' w_i dt r_i")
    reward = per_world(float, "their total, clipped at zero where the design says so (what the learner gets)")


@wp.kernel
def compute_rewards(
    # In:
    s: RewardInputs,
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
    task = float(0.0)
    regularization = float(0.0)
    for i in range(wp.static(NUM_TERMS)):
        r = wp.static(_FUNCS[i])(s, w, params)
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


# --- launchers --------------------------------------------------------------------------------------


def gait(control_dt: float, commands: Commands) -> None:
    wp.launch(advance_gait, dim=commands.gait_phase.shape[0], device=commands.gait_phase.device,
              inputs=[commands.gait_frequency, control_dt], outputs=[commands.gait_phase, commands.gait_obs])


def score(s: RewardInputs, params: RewardParams, step_weight: wp.array, only_positive: bool, out: Scores) -> None:
    wp.launch(compute_rewards, dim=out.reward.shape[0], device=out.reward.device,
              inputs=[s, params, step_weight, int(only_positive)],
              outputs=[out.terms, out.task_reward, out.regularization_reward, out.reward])
