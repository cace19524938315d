"""Ball logic (paper: Directional Kicking, Environment Design).

- `sample_placement`: at reset the ball is uniform in the ball region and the robot uniform (by area)
  in an annulus around it, with a uniform heading (or either is given, for the evaluations).
- `replace_out_of_field`: a ball wholly over a field line is put back, at rest, in an annulus around
  its episode start position, inside the field and clear of the robot; the episode goes on.
- `ball_push`: every `interval` control steps (and only then) the ball's velocity gets a U[-v, v]
  kick per horizontal axis.
- `detect_goals`: the ball scores when its centre crosses x = goal_x + r (the whole ball over the goal
  line) between the posts and under the crossbar.
- `track_touches`: control steps since the robot last touched the ball (`NOT_TOUCHED` after a reset
  or a re-placement), for the ball-velocity reward's credit window.
"""

from __future__ import annotations

import dataclasses

import warp as wp

from warpkick.kernels.geometry import PI
from warpkick.kernels.random import (
    STREAM_BALL_PUSH,
    STREAM_BALL_REPLACE,
    STREAM_PLACEMENT,
    rng_key,
    uniform_range,
)
from warpkick.kernels.types import NOT_TOUCHED, Ball, Clock, Contacts, PhysicsView, Placement, Robot, RobotModel

REPLACE_CANDIDATES = 16


@wp.func
def annulus_point(key: wp.uint32, index: int, center: wp.vec2, r_min: float, r_max: float) -> wp.vec2:
    """Uniform by area in the annulus r_min <= |p - center| <= r_max (draws index, index + 1)."""
    r = wp.sqrt(uniform_range(key, index, r_min * r_min, r_max * r_max))
    phi = uniform_range(key, index + 1, -PI, PI)
    return center + r * wp.vec2(wp.cos(phi), wp.sin(phi))


@wp.func
def place_ball_at_rest(qpos: wp.array2d(dtype=float), qvel: wp.array2d(dtype=float), w: int, qposadr: int,
                       dofadr: int, xy: wp.vec2, ball_radius: float):
    """The ball's free joint: on the floor at xy, unrotated, still."""
    qpos[w, qposadr + 0] = xy[0]
    qpos[w, qposadr + 1] = xy[1]
    qpos[w, qposadr + 2] = ball_radius
    qpos[w, qposadr + 3] = 1.0
    for k in range(3):
        qpos[w, qposadr + 4 + k] = 0.0
    for k in range(6):
        qvel[w, dofadr + k] = 0.0


@wp.func
def inside_field(p: wp.vec2, half_length: float, half_width: float) -> bool:
    return wp.abs(p[0]) <= half_length and wp.abs(p[1]) <= half_width


PLACE_RANDOM = 0
PLACE_FIXED_BALL = 1  # ball at fixed_ball[w], robot random around it (the evaluation grid)
PLACE_FIXED = 2  # ball at fixed_ball[w], robot at fixed_robot[w] = (x, y, yaw) (the real-world protocol)


@wp.kernel
def sample_placement(
    # In:
    seed: int,
    counter: wp.array(dtype=int),
    reset: wp.array(dtype=bool),
    ball_region_x: wp.vec2,
    ball_region_y: wp.vec2,
    robot_annulus: wp.vec2,
    placement_mode: wp.array(dtype=int),
    fixed_ball: wp.array(dtype=wp.vec2),
    fixed_robot: wp.array(dtype=wp.vec3),
    # Out:
    ball_origin: wp.array(dtype=wp.vec2),
    robot_xy: wp.array(dtype=wp.vec2),
    robot_yaw: wp.array(dtype=float),
):
    w = wp.tid()
    if not reset[w]:
        return
    key = rng_key(seed, STREAM_PLACEMENT, counter[0], w)
    ball = wp.vec2(uniform_range(key, 0, ball_region_x[0], ball_region_x[1]),
                   uniform_range(key, 1, ball_region_y[0], ball_region_y[1]))
    mode = placement_mode[0]
    if mode != PLACE_RANDOM:
        ball = fixed_ball[w]
    ball_origin[w] = ball
    robot_xy[w] = annulus_point(key, 2, ball, robot_annulus[0], robot_annulus[1])
    robot_yaw[w] = uniform_range(key, 4, -PI, PI)
    if mode == PLACE_FIXED:
        r = fixed_robot[w]
        robot_xy[w] = wp.vec2(r[0], r[1])
        robot_yaw[w] = r[2]


@wp.kernel
def replace_out_of_field(
    # Model:
    ball_qposadr: int,
    ball_dofadr: int,
    ball_radius: float,
    # In:
    seed: int,
    counter: wp.array(dtype=int),
    half_length: float,
    half_width: float,
    replace_annulus: wp.vec2,
    robot_clearance: float,
    ball_origin: wp.array(dtype=wp.vec2),
    base_pos: wp.array(dtype=wp.vec3),
    # In/Out:
    qpos: wp.array2d(dtype=float),
    qvel: wp.array2d(dtype=float),
    ball_pos: wp.array(dtype=wp.vec3),
    ball_vel: wp.array(dtype=wp.vec3),
    # Out:
    replaced: wp.array(dtype=int),
):
    w = wp.tid()
    p = ball_pos[w]
    replaced[w] = 0
    # out of play once the whole ball is over a line (so a goal is seen before the ball is re-placed)
    if inside_field(wp.vec2(p[0], p[1]), half_length + ball_radius, half_width + ball_radius):
        return
    key = rng_key(seed, STREAM_BALL_REPLACE, counter[0], w)
    origin = ball_origin[w]
    robot = wp.vec2(base_pos[w][0], base_pos[w][1])
    # fallback: the annulus' inner edge on the side of the field centre, inside the (convex) field
    to_center = -origin
    if wp.length(to_center) < 1.0e-3:
        to_center = wp.vec2(1.0, 0.0)
    target = origin + replace_annulus[0] * wp.normalize(to_center)
    found = int(0)
    for i in range(REPLACE_CANDIDATES):
        if found == 0:
            c = annulus_point(key, 2 * i, origin, replace_annulus[0], replace_annulus[1])
            if inside_field(c, half_length, half_width) and wp.length(c - robot) >= robot_clearance:
                target = c
                found = 1
    place_ball_at_rest(qpos, qvel, w, ball_qposadr, ball_dofadr, target, ball_radius)
    ball_pos[w] = wp.vec3(target[0], target[1], ball_radius)
    ball_vel[w] = wp.vec3(0.0)
    replaced[w] = 1


@wp.kernel
def ball_push(
    # Model:
    ball_dofadr: int,
    # In:
    seed: int,
    counter: wp.array(dtype=int),
    episode_step: wp.array(dtype=int),
    interval_steps: int,
    max_speed: float,
    # In/Out:
    qvel: wp.array2d(dtype=float),
    ball_vel: wp.array(dtype=wp.vec3),
):
    """Adds U[-v, v] per horizontal axis to the ball's velocity at steps k * interval, k >= 1."""
    w = wp.tid()
    t = episode_step[w]
    if interval_steps <= 0 or t <= 0 or t % interval_steps != 0:
        return
    key = rng_key(seed, STREAM_BALL_PUSH, counter[0], w)
    dv = wp.vec3(uniform_range(key, 0, -max_speed, max_speed), uniform_range(key, 1, -max_speed, max_speed), 0.0)
    qvel[w, ball_dofadr + 0] = qvel[w, ball_dofadr + 0] + dv[0]
    qvel[w, ball_dofadr + 1] = qvel[w, ball_dofadr + 1] + dv[1]
    ball_vel[w] = ball_vel[w] + dv


@wp.kernel
def detect_goals(
    # In:
    ball_pos_prev: wp.array(dtype=wp.vec3),
    ball_pos: wp.array(dtype=wp.vec3),
    goal_x: float,
    goal_half_width: float,
    goal_height: float,
    ball_radius: float,
    # Out:
    scored: wp.array(dtype=int),
):
    w = wp.tid()
    line = goal_x + ball_radius
    a = ball_pos_prev[w]
    b = ball_pos[w]
    hit = int(0)
    if a[0] < line and b[0] >= line:
        # where the centre crosses the line
        s = (line - a[0]) / wp.max(b[0] - a[0], 1.0e-9)
        c = a + s * (b - a)
        if wp.abs(c[1]) < goal_half_width and c[2] < goal_height:
            hit = 1
    scored[w] = hit


@wp.kernel
def track_touches(
    # In:
    ball_robot_count: wp.array(dtype=int),
    replaced: wp.array(dtype=int),
    # In/Out:
    steps_since_touch: wp.array(dtype=int),
):
    w = wp.tid()
    if ball_robot_count[w] > 0:
        steps_since_touch[w] = 0
    elif replaced[w] != 0:
        steps_since_touch[w] = NOT_TOUCHED
    else:
        steps_since_touch[w] = wp.min(steps_since_touch[w] + 1, NOT_TOUCHED)


# --- launchers --------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class BallParams:
    """The ball's rules in a task: where episodes place it and the robot, the field and goal it plays in,
    where it is re-placed and how it is pushed."""

    ball_region_x: tuple[float, float]
    ball_region_y: tuple[float, float]
    """Where an episode's ball is drawn (world x, y) [m]."""
    robot_annulus: tuple[float, float]
    """The robot starts this far from the ball [m]; the inner radius also keeps a re-placed ball clear of it."""
    replace_annulus: tuple[float, float]
    """A ball that left the field is re-placed this far from its episode start [m]."""
    push_interval_steps: int
    """The ball gets a random velocity every this many control steps (0: never)."""
    push_speed: float
    """Per-axis U[-v, v] of that velocity [m/s]."""
    field_half_length: float
    field_half_width: float
    goal_x: float
    goal_half_width: float
    goal_height: float
    ball_radius: float


def place(mask: wp.array, p: BallParams, seed: int, clock: Clock, placement: Placement, ball: Ball) -> None:
    """Where the masked worlds' new episodes put the ball and the robot."""
    wp.launch(sample_placement, dim=mask.shape[0], device=mask.device, inputs=[
        seed, clock.counter, mask, wp.vec2(*p.ball_region_x), wp.vec2(*p.ball_region_y), wp.vec2(*p.robot_annulus),
        placement.placement_mode, placement.fixed_ball, placement.fixed_robot,
    ], outputs=[ball.ball_origin, placement.robot_xy, placement.robot_yaw])


def events(m: RobotModel, view: PhysicsView, p: BallParams, seed: int, clock: Clock, contacts: Contacts, robot: Robot,
           ball: Ball) -> None:
    """This step's goal, out-of-field re-placement, ball push and touch count, in that order."""
    n, device = ball.ball_pos.shape[0], ball.ball_pos.device
    wp.launch(detect_goals, dim=n, device=device, inputs=[
        ball.ball_pos_prev, ball.ball_pos, p.goal_x, p.goal_half_width, p.goal_height, p.ball_radius,
    ], outputs=[ball.scored])
    wp.launch(replace_out_of_field, dim=n, device=device, inputs=[
        m.ball_qposadr, m.ball_dofadr, p.ball_radius, seed, clock.counter, p.field_half_length, p.field_half_width,
        wp.vec2(*p.replace_annulus), p.robot_annulus[0], ball.ball_origin, robot.base_pos,
    ], outputs=[view.qpos, view.qvel, ball.ball_pos, ball.ball_vel, ball.replaced])
    wp.launch(ball_push, dim=n, device=device, inputs=[
        m.ball_dofadr, seed, clock.counter, clock.episode_step, p.push_interval_steps, p.push_speed,
    ], outputs=[view.qvel, ball.ball_vel])
    wp.launch(track_touches, dim=n, device=device, inputs=[contacts.ball_robot_count, ball.replaced],
              outputs=[ball.steps_since_touch])
