"""Chase commands (paper: Long-Distance Chasing): walk toward a target point, turn toward it.

    v_target = v^x * r / |r|                 (world xy), r = target - robot
    w_target = w^z * sign(theta)             theta = signed angle from the heading to r, in [-pi, pi]

The paper's target is the ball itself (`APPROACH_BALL`). `APPROACH_BEHIND_BALL` (the kick stage's
choice, see `TaskConfig.approach`) aims at the goal->ball line behind the ball so that the robot
arrives moving toward the goal (`approach_point`). `yaw_deadband` > 0 commands no turn while |theta|
is below it (0 is the paper's plain sign).
"""

from __future__ import annotations

import dataclasses

import warp as wp

from warpkick.kernels.geometry import wrap_to_pi, yaw_of
from warpkick.kernels.random import STREAM_COMMANDS, rng_key, uniform_range
from warpkick.kernels.types import Ball, ChaseTarget, Clock, Commands, Robot

APPROACH_BALL = 0
APPROACH_BEHIND_BALL = 1
APPROACH_MODES = {"ball": APPROACH_BALL, "behind_ball": APPROACH_BEHIND_BALL}


@wp.func
def approach_point(robot: wp.vec2, ball: wp.vec2, goal: wp.vec2, gain: float, clearance: float) -> wp.vec2:
    """The point to walk to so as to reach the ball moving toward the goal (all world xy).

    With d the ball->goal unit vector and the robot at `behind` along -d and `lateral` across d from
    the ball: behind the ball (behind > 0) aim at the kick line `gain * |lateral|` behind the ball,
    which slides onto the ball as the robot lines up (pure pursuit of the line); on the goal side
    (behind <= 0) aim beside and behind the ball, `clearance` along -d and across on the robot's side,
    so that the way round does not run through the ball."""
    to_goal = goal - ball
    d = to_goal / wp.max(wp.length(to_goal), 1.0e-6)
    across = wp.vec2(-d[1], d[0])
    rel = robot - ball
    behind = -wp.dot(rel, d)
    lateral = wp.dot(rel, across)
    if behind > 0.0:
        return ball - (gain * wp.abs(lateral)) * d
    side = wp.where(lateral >= 0.0, 1.0, -1.0)
    return ball + clearance * (side * across - d)


@wp.kernel
def chase_commands(
    # In:
    base_pos: wp.array(dtype=wp.vec3),
    base_quat: wp.array(dtype=wp.quat),
    ball_pos: wp.array(dtype=wp.vec3),
    goal_pos: wp.vec2,
    lin_speed: wp.array(dtype=float),
    yaw_rate: wp.array(dtype=float),
    yaw_deadband: float,
    approach: int,
    approach_gain: float,
    approach_clearance: float,
    # Out:
    target_lin_vel_world: wp.array(dtype=wp.vec2),
    target_yaw_rate: wp.array(dtype=float),
    heading_error: wp.array(dtype=float),
):
    """The targets the tracking rewards compare against, from the current robot and ball."""
    w = wp.tid()
    robot = wp.vec2(base_pos[w][0], base_pos[w][1])
    ball = wp.vec2(ball_pos[w][0], ball_pos[w][1])
    target = ball
    if approach == APPROACH_BEHIND_BALL:
        target = approach_point(robot, ball, goal_pos, approach_gain, approach_clearance)
    r_xy = target - robot
    dist = wp.length(r_xy)
    direction = wp.vec2(0.0, 0.0)
    if dist > 1.0e-4:
        direction = r_xy / dist
    yaw = yaw_of(base_quat[w])
    theta = wrap_to_pi(wp.atan2(direction[1], direction[0]) - yaw)
    if dist <= 1.0e-4:
        theta = 0.0
    turn = float(0.0)
    if wp.abs(theta) > yaw_deadband:
        turn = wp.sign(theta)
    v = lin_speed[w] * direction
    target_lin_vel_world[w] = v
    target_yaw_rate[w] = yaw_rate[w] * turn
    heading_error[w] = theta


@wp.kernel
def sample_commands(
    # In:
    seed: int,
    counter: wp.array(dtype=int),
    reset: wp.array(dtype=bool),
    lin_speed_range: wp.vec2,
    yaw_rate_range: wp.vec2,
    gait_frequency_range: wp.vec2,
    # Out:
    lin_speed: wp.array(dtype=float),
    yaw_rate: wp.array(dtype=float),
    gait_frequency: wp.array(dtype=float),
    gait_phase: wp.array(dtype=float),
    gait_obs: wp.array(dtype=wp.vec2),
    command: wp.array(dtype=wp.vec3),
):
    """Per-episode command magnitudes v^x, w^z and gait frequency, uniform in their ranges; phase 0.

    `command` is what the policy observes: the magnitudes (v^x, v^y, w^z). Their direction comes from
    the ball (and goal) position the policy sees (true for the teacher, perceived for the student);
    v^y is not used by the chase target and observed as 0."""
    w = wp.tid()
    if not reset[w]:
        return
    key = rng_key(seed, STREAM_COMMANDS, counter[0], w)
    lin_speed[w] = uniform_range(key, 0, lin_speed_range[0], lin_speed_range[1])
    yaw_rate[w] = uniform_range(key, 1, yaw_rate_range[0], yaw_rate_range[1])
    f = uniform_range(key, 2, gait_frequency_range[0], gait_frequency_range[1])
    gait_frequency[w] = f
    gait_phase[w] = 0.0
    gait_obs[w] = wp.where(f > 1.0e-8, wp.vec2(1.0, 0.0), wp.vec2(0.0, 0.0))  # (cos, sin) of phase 0
    command[w] = wp.vec3(lin_speed[w], 0.0, yaw_rate[w])


# --- launchers --------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class CommandRanges:
    """Each episode's command magnitudes and gait frequency are drawn uniformly from these."""

    lin_speed: tuple[float, float]
    """|v^x| [m/s]."""
    yaw_rate: tuple[float, float]
    """omega^z [rad/s]."""
    gait_frequency: tuple[float, float]
    """[Hz]."""


@dataclasses.dataclass(frozen=True)
class ApproachParams:
    """Where a reward design's tracking targets lead (`TaskConfig.approach*`, `yaw_deadband`)."""

    approach: str
    """A key of `APPROACH_MODES`."""
    gain: float
    clearance: float
    yaw_deadband: float


def sample(mask: wp.array, ranges: CommandRanges, seed: int, clock: Clock, c: Commands) -> None:
    """The masked worlds' new episode commands and gait."""
    wp.launch(sample_commands, dim=mask.shape[0], device=mask.device, inputs=[
        seed, clock.counter, mask, wp.vec2(*ranges.lin_speed), wp.vec2(*ranges.yaw_rate),
        wp.vec2(*ranges.gait_frequency),
    ], outputs=[c.lin_speed, c.yaw_rate, c.gait_frequency, c.gait_phase, c.gait_obs, c.command])


def chase(p: ApproachParams, goal_pos: wp.vec2, robot: Robot, ball: Ball, c: Commands, target: ChaseTarget) -> None:
    """The tracking targets of a reward design."""
    wp.launch(chase_commands, dim=robot.base_pos.shape[0], device=robot.base_pos.device, inputs=[
        robot.base_pos, robot.base_quat, ball.ball_pos, goal_pos, c.lin_speed, c.yaw_rate, p.yaw_deadband,
        APPROACH_MODES[p.approach], p.gain, p.clearance,
    ], outputs=[target.target_lin_vel_world, target.target_yaw_rate, target.heading_error])
