"""Per-trial evaluation metrics, accumulated on the device after every env step (paper: Evaluations).

A trial is one world from its reset until the first of: the ball leaves the field (scored or not),
a fall, or the time limit. While it is active, each step updates:

- success: the ball crossed the goal line between the posts (the `scored` flag of the ball logic),
  also in the step the robot falls
- kick: the first step the ball, free of the robot (no contact in that step), moves at >=
  `kick_speed` within `touch_window` steps of a robot touch; its velocity direction then gives the
  kick accuracy cos(v_ball, goal - ball) (taken once the ball has left the foot: while a foot still
  pushes it, its direction is the push's, not the kick's)
- max ball speed, max base angular speed (|w| in the base frame)
- energy: mechanical joint power (substep mean of sum |tau qdot|, W = J/s) summed over the steps with
  the robot within `near_distance` of the ball, and the number of those steps
- reach: the first step the robot is within `near_distance` of the ball (the chase metric)
- regularization: the env's weighted regularization reward summed over the trial's steps (with the
  survival bonus's share, N-P3O's cost per step: `eval.metrics.per_trial`)
"""

from __future__ import annotations

import warp as wp

from warpkick.kernels.episode import Episode
from warpkick.kernels.types import Actuation, Ball, Contacts, Robot

# columns of the per-trial record
ACTIVE = 0
SUCCESS = 1
KICKED = 2
KICK_COS = 3
MAX_BALL_SPEED = 4
MAX_ANG_SPEED = 5
ENERGY_J = 6
NEAR_STEPS = 7
FELL = 8
REACH_STEP = 9
LAST_TOUCH_STEP = 10
STEPS = 11
REGULARIZATION = 12
NUM_COLUMNS = 13

KICK_SPEED = 0.5
"""Ball speed [m/s] that marks a kick when reached, free of the robot, within `TOUCH_WINDOW` steps of a touch."""
TOUCH_WINDOW = 10
"""Control steps after a touch in which the ball reaching `KICK_SPEED` counts as a kick."""


@wp.kernel
def accumulate_trials(
    # In: the env state after a step (before it is read again)
    ball_pos: wp.array(dtype=wp.vec3),
    ball_vel: wp.array(dtype=wp.vec3),
    base_pos: wp.array(dtype=wp.vec3),
    base_ang_vel_base: wp.array(dtype=wp.vec3),
    power_abs: wp.array(dtype=float),
    regularization_reward: wp.array(dtype=float),
    ball_robot_count: wp.array(dtype=int),
    scored: wp.array(dtype=int),
    replaced: wp.array(dtype=int),
    done: wp.array(dtype=bool),
    time_out: wp.array(dtype=bool),
    goal_pos: wp.vec2,
    step: int,
    control_dt: float,
    kick_speed: float,
    touch_window: int,
    near_distance: float,
    # In/Out:
    record: wp.array2d(dtype=float),
):
    w = wp.tid()
    if record[w, ACTIVE] == 0.0:
        return
    if scored[w] != 0:
        record[w, SUCCESS] = 1.0
    if done[w]:
        # the world fell (or timed out) and has already been reset: its state is a new episode's
        record[w, ACTIVE] = 0.0
        if not time_out[w]:
            record[w, FELL] = 1.0
        return
    record[w, STEPS] = record[w, STEPS] + 1.0
    record[w, REGULARIZATION] = record[w, REGULARIZATION] + regularization_reward[w]
    in_contact = ball_robot_count[w] > 0
    if in_contact:
        record[w, LAST_TOUCH_STEP] = float(step)
    if replaced[w] != 0:
        # out of the field (a goal or a miss): the ball was re-placed, the trial is over
        record[w, ACTIVE] = 0.0
        return
    v = ball_vel[w]
    speed_xy = wp.length(wp.vec2(v[0], v[1]))
    record[w, MAX_BALL_SPEED] = wp.max(record[w, MAX_BALL_SPEED], wp.length(v))
    record[w, MAX_ANG_SPEED] = wp.max(record[w, MAX_ANG_SPEED], wp.length(base_ang_vel_base[w]))
    touched_recently = record[w, LAST_TOUCH_STEP] >= 0.0 and float(step) - record[w, LAST_TOUCH_STEP] <= float(
        touch_window)
    if record[w, KICKED] == 0.0 and touched_recently and not in_contact and speed_xy >= kick_speed:
        p = ball_pos[w]
        to_goal = goal_pos - wp.vec2(p[0], p[1])
        record[w, KICKED] = 1.0
        record[w, KICK_COS] = wp.dot(wp.vec2(v[0], v[1]), to_goal) / (speed_xy * wp.max(wp.length(to_goal), 1e-6))
    d = ball_pos[w] - base_pos[w]
    if wp.length(wp.vec2(d[0], d[1])) < near_distance:
        record[w, ENERGY_J] = record[w, ENERGY_J] + power_abs[w] * control_dt
        record[w, NEAR_STEPS] = record[w, NEAR_STEPS] + 1.0
        if record[w, REACH_STEP] < 0.0:
            record[w, REACH_STEP] = float(step)


@wp.kernel
def start_trials(record: wp.array2d(dtype=float)):
    w = wp.tid()
    for k in range(NUM_COLUMNS):
        record[w, k] = 0.0
    record[w, ACTIVE] = 1.0
    record[w, REACH_STEP] = -1.0
    record[w, LAST_TOUCH_STEP] = -1.0


# --- launchers --------------------------------------------------------------------------------------


def start(nworld: int, device) -> wp.array:
    """A fresh record, (nworld, NUM_COLUMNS): every trial active."""
    record = wp.zeros((nworld, NUM_COLUMNS), dtype=float, device=device)
    wp.launch(start_trials, dim=nworld, outputs=[record], device=device)
    return record


def accumulate(robot: Robot, ball: Ball, actuation: Actuation, contacts: Contacts, episode: Episode,
               regularization_reward: wp.array, goal_pos: wp.vec2, step: int, control_dt: float, kick_speed: float,
               touch_window: int, near_distance: float, record: wp.array) -> None:
    """Add env step `step` (1, 2, ...) of an env's state groups and its regularization reward to the record."""
    wp.launch(accumulate_trials, dim=record.shape[0], device=record.device, inputs=[
        ball.ball_pos, ball.ball_vel, robot.base_pos, robot.base_ang_vel_base, actuation.power_abs,
        regularization_reward, contacts.ball_robot_count, ball.scored, ball.replaced, episode.done, episode.time_out, goal_pos,
        step, control_dt, kick_speed, touch_window, near_distance,
    ], outputs=[record])
