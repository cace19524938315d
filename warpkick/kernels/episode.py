"""Episode bookkeeping: terminations, per-episode sums and the statistics of finished episodes."""

from __future__ import annotations

import dataclasses

import warp as wp

from warpkick.kernels.rewards import NUM_TERMS
from warpkick.kernels.types import (
    NOT_TOUCHED,
    Actuation,
    Ball,
    Clock,
    Contacts,
    Health,
    Robot,
    env_wide,
    per_world,
    state_group,
    vecj,
)

# per-episode statistics kept after the weighted reward-term sums, in this order
EPISODE_EXTRAS = ("length_s", "fell", "timed_out", "reached_ball_10s", "goals", "ball_touch_steps",
                  "ball_replacements", "bad_world")
EPISODE_COLUMNS = NUM_TERMS + len(EPISODE_EXTRAS)
# the chase criterion: within REACH_DISTANCE [m] of the ball inside REACH_TIME_S [s]
REACH_DISTANCE = 0.5
REACH_TIME_S = 10.0


@state_group
class Episode:
    """Terminations and the running per-episode statistics (`bookkeeping`)."""

    done = per_world(bool, "the episode ended this step (the world has been reset for the next one)")
    time_out = per_world(bool, "it ended at the time limit (bootstrapped by the learner), not by a fall")
    episode_sums = per_world(float, "this episode's weighted reward-term sums, then EPISODE_EXTRAS", EPISODE_COLUMNS)
    reach_step = per_world(int, "the episode step the robot first came within REACH_DISTANCE of the ball (0: not)")
    finished_sums = env_wide(float, "episode_sums summed over the episodes ended since the host last read them",
                             EPISODE_COLUMNS)
    finished_count = env_wide(int, "episodes ended since the host last read them", 1)


@wp.kernel
def bookkeeping(
    # In:
    base_pos: wp.array(dtype=wp.vec3),
    ball_pos: wp.array(dtype=wp.vec3),
    episode_step: wp.array(dtype=int),
    bad: wp.array(dtype=int),
    terms: wp.array2d(dtype=float),
    step_weight: wp.array(dtype=float),
    scored: wp.array(dtype=int),
    ball_robot_count: wp.array(dtype=int),
    replaced: wp.array(dtype=int),
    terminate_height: float,
    max_episode_steps: int,
    reach_steps: int,
    reach_distance: float,
    control_dt: float,
    # Out:
    done: wp.array(dtype=bool),
    time_out: wp.array(dtype=bool),
    episode_sums: wp.array2d(dtype=float),
    reach_step: wp.array(dtype=int),
    finished_sums: wp.array(dtype=float),
    finished_count: wp.array(dtype=int),
):
    """Terminations, the running per-episode sums (weighted reward terms, then EPISODE_EXTRAS), and
    their accumulation over the episodes that end this step."""
    w = wp.tid()
    nterms = terms.shape[1]
    t = episode_step[w]
    for i in range(nterms):
        episode_sums[w, i] = episode_sums[w, i] + step_weight[i] * terms[w, i]
    d = ball_pos[w] - base_pos[w]
    if reach_step[w] == 0 and wp.length(wp.vec2(d[0], d[1])) < reach_distance:
        reach_step[w] = t
    fell = base_pos[w][2] < terminate_height
    is_bad = bad[w] != 0
    timed_out = t >= max_episode_steps and not fell and not is_bad
    ended = fell or is_bad or timed_out
    done[w] = ended
    time_out[w] = timed_out
    extras = nterms
    episode_sums[w, extras + 4] = episode_sums[w, extras + 4] + float(scored[w])
    if ball_robot_count[w] > 0:
        episode_sums[w, extras + 5] = episode_sums[w, extras + 5] + 1.0
    episode_sums[w, extras + 6] = episode_sums[w, extras + 6] + float(replaced[w])
    if not ended:
        return
    episode_sums[w, extras + 0] = float(t) * control_dt
    episode_sums[w, extras + 1] = wp.where(fell, 1.0, 0.0)
    episode_sums[w, extras + 2] = wp.where(timed_out, 1.0, 0.0)
    episode_sums[w, extras + 3] = wp.where(reach_step[w] > 0 and reach_step[w] <= reach_steps, 1.0, 0.0)
    episode_sums[w, extras + 7] = wp.where(is_bad, 1.0, 0.0)
    for i in range(episode_sums.shape[1]):
        wp.atomic_add(finished_sums, i, episode_sums[w, i])
    wp.atomic_add(finished_count, 0, 1)


@wp.kernel
def clear_episode(
    reset: wp.array(dtype=bool),
    episode_sums: wp.array2d(dtype=float),
    reach_step: wp.array(dtype=int),
    steps_since_touch: wp.array(dtype=int),
):
    w = wp.tid()
    if not reset[w]:
        return
    for i in range(episode_sums.shape[1]):
        episode_sums[w, i] = 0.0
    reach_step[w] = 0
    steps_since_touch[w] = NOT_TOUCHED


@wp.kernel
def remember_previous(
    base_lin_vel_world: wp.array(dtype=wp.vec3),
    base_ang_vel_world: wp.array(dtype=wp.vec3),
    joint_vel: wp.array(dtype=vecj),
    action: wp.array(dtype=vecj),
    ball_pos: wp.array(dtype=wp.vec3),
    base_lin_vel_world_prev: wp.array(dtype=wp.vec3),
    base_ang_vel_world_prev: wp.array(dtype=wp.vec3),
    joint_vel_prev: wp.array(dtype=vecj),
    action_prev: wp.array(dtype=vecj),
    ball_pos_prev: wp.array(dtype=wp.vec3),
):
    w = wp.tid()
    base_lin_vel_world_prev[w] = base_lin_vel_world[w]
    base_ang_vel_world_prev[w] = base_ang_vel_world[w]
    joint_vel_prev[w] = joint_vel[w]
    action_prev[w] = action[w]
    ball_pos_prev[w] = ball_pos[w]


# --- launchers --------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class EpisodeParams:
    """When an episode ends and how its statistics count time."""

    terminate_height: float
    """A fall: the trunk below this [m]."""
    episode_steps: int
    """The time limit in control steps (a time-out)."""
    reach_steps: int
    """`reached_ball_10s` counts reaching within `REACH_DISTANCE` inside this many steps (`REACH_TIME_S`)."""
    control_dt: float


def record(p: EpisodeParams, clock: Clock, health: Health, contacts: Contacts, robot: Robot, ball: Ball,
           terms: wp.array, step_weight: wp.array, episode: Episode) -> None:
    """This step's terminations and statistics (`terms`, `step_weight`: the env's reward design)."""
    wp.launch(bookkeeping, dim=robot.base_pos.shape[0], device=robot.base_pos.device, inputs=[
        robot.base_pos, ball.ball_pos, clock.episode_step, health.bad, terms, step_weight, ball.scored,
        contacts.ball_robot_count, ball.replaced, p.terminate_height, p.episode_steps, p.reach_steps, REACH_DISTANCE,
        p.control_dt,
    ], outputs=[episode.done, episode.time_out, episode.episode_sums, episode.reach_step, episode.finished_sums,
                episode.finished_count])


def clear(mask: wp.array, episode: Episode, ball: Ball) -> None:
    wp.launch(clear_episode, dim=mask.shape[0], device=mask.device, inputs=[mask],
              outputs=[episode.episode_sums, episode.reach_step, ball.steps_since_touch])


def remember(robot: Robot, a: Actuation, ball: Ball) -> None:
    """prev <- now, for the next step's accelerations, action rate and goal-line crossing."""
    wp.launch(remember_previous, dim=robot.base_pos.shape[0], device=robot.base_pos.device, inputs=[
        robot.base_lin_vel_world, robot.base_ang_vel_world, robot.joint_vel, a.action, ball.ball_pos,
    ], outputs=[robot.base_lin_vel_world_prev, robot.base_ang_vel_world_prev, robot.joint_vel_prev, robot.action_prev,
                ball.ball_pos_prev])
