"""Chase commands (paper: Long-Distance Chasing): walk along the robot->ball vector, turn toward it.

    v_target = v^x * r_rb / |r_rb|           (world xy)
    w_target = w^z * sign(theta)             theta = signed angle from the heading to r_rb, in [-pi, pi]

`yaw_deadband` > 0 commands no turn while |theta| is below it (0 is the paper's plain sign).
"""

import warp as wp

from warpkick.kernels.geometry import wrap_to_pi, yaw_of
from warpkick.kernels.random import STREAM_COMMANDS, rng_key, uniform_range


@wp.kernel
def chase_commands(
    # In:
    base_pos: wp.array(dtype=wp.vec3),
    base_quat: wp.array(dtype=wp.quat),
    ball_pos: wp.array(dtype=wp.vec3),
    lin_speed: wp.array(dtype=float),
    yaw_rate: wp.array(dtype=float),
    yaw_deadband: float,
    # Out:
    target_lin_vel_world: wp.array(dtype=wp.vec2),
    target_yaw_rate: wp.array(dtype=float),
    heading_error: wp.array(dtype=float),
):
    """The targets the tracking rewards compare against, from the current robot and ball."""
    w = wp.tid()
    r = ball_pos[w] - base_pos[w]
    r_xy = wp.vec2(r[0], r[1])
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
    the ball position the policy sees (true for the teacher, perceived for the student); v^y is not
    used by the chase target and observed as 0."""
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
