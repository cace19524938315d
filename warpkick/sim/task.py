"""The striker task on top of the core: `chase` and `kick` differ only in their config and weights.

The task owns its state (`sim.state.TaskState`) and these phases of a control step, each a few
launches (no host copies, graph-capturable); the env calls them in order (`StrikerEnv._step`):

- `read_state`: robot, camera and ball from the physics view, in named frames
- `ball_events`: goals, out-of-field ball re-placement, the periodic ball push, touches
- `score`: gait clock, ball visibility, then every reward design's commands and reward terms
- `record_episodes`: terminations (a fall below `terminate_height`, a bad world reported by the core,
  the time limit: a time-out, bootstrapped by the learner) and episode statistics
- `start_episodes(mask)`: placements, commands, perception phase, history and statistics of the
  worlds the core is resetting (the middle of `SimCore.reset_worlds`)
- `observe`: perception (noisy ball / goal) and every observation group for the next action; prev <- now

A ball that leaves the field is not a termination: it is re-placed near its start (continual kicks).
"""

from __future__ import annotations

import numpy as np
import warp as wp

from warpkick import stages
from warpkick.config import StageConfig
from warpkick.kernels import ball, commands, episode, observations, perception, rewards, state
from warpkick.kernels import reset as reset_kernels
from warpkick.sim import params
from warpkick.sim.core import SimCore
from warpkick.sim.state import ScorerState, TaskState, allocate


class StrikerTask:
    def __init__(self, core: SimCore, cfg: StageConfig, history: bool = True):
        self.core = core
        self.cfg = cfg
        self.history = history
        """Whether `observe` orders the student history (`observations.observe`)."""
        self.goal_pos = wp.vec2(cfg.scene.goal_x, 0.0)
        self.ball_params, self.command_ranges = params.ball_params(cfg), params.command_ranges(cfg)
        self.episode_params, self.perception_params = params.episode_params(cfg), params.perception_params(cfg)
        self.start_params = params.start_params(cfg)
        self.state = allocate(TaskState, core.nworld, core.device)
        self.scorer = RewardScorer(self, cfg)
        self.other_scorers: list[RewardScorer] = []

    def fix_placements(self, ball_xy, robot_pose=None) -> None:
        """Every following reset puts world w's ball at ball_xy[w] and, if given, the robot at
        robot_pose[w] = (x, y, yaw); otherwise the robot is drawn around the ball as in training."""
        p = self.state.placement
        p.fixed_ball.assign(wp.array(ball_xy, dtype=wp.vec2, device=self.core.device))
        if robot_pose is not None:
            p.fixed_robot.assign(wp.array(robot_pose, dtype=wp.vec3, device=self.core.device))
        p.placement_mode.fill_(ball.PLACE_FIXED if robot_pose is not None else ball.PLACE_FIXED_BALL)

    def set_reward_weights(self, weights: dict[str, float]) -> None:
        """Change reward weights (per second) in place; a captured graph sees the new values."""
        merged = {**self.cfg.task.reward_weights, **weights}
        self.scorer.set_step_weights(stages.step_weights(self.cfg, merged))
        self.cfg.task.reward_weights = merged

    def add_scorer(self, cfg: StageConfig) -> RewardScorer:
        """Also score every step with the reward design of `cfg` (before the first step: a captured
        graph would not see a later one)."""
        scorer = RewardScorer(self, cfg)
        self.other_scorers.append(scorer)
        return scorer

    # --- the phases of a step ----------------------------------------------------------------------

    def read_state(self) -> None:
        s = self.state
        state.extract(self.core.m, self.core.view, s.robot, s.ball, s.camera)

    def ball_events(self) -> None:
        core, s = self.core, self.state
        ball.events(core.m, core.view, self.ball_params, core.seed, core.state.clock, core.state.contacts, s.robot,
                    s.ball)

    def score(self) -> None:
        s = self.state
        rewards.gait(self.cfg.sim.control_dt, s.commands)
        perception.visibility(self.perception_params, s.ball, s.camera, s.perception)
        self.scorer.score()
        for other in self.other_scorers:
            other.score()

    def record_episodes(self) -> None:
        c, s = self.core.state, self.state
        episode.record(self.episode_params, c.clock, c.health, c.contacts, s.robot, s.ball, self.scorer.scores.terms,
                       self.scorer.step_weight, s.episode)

    def start_episodes(self, mask: wp.array) -> None:
        """Place ball and robot, write their state and start a new episode in the masked worlds."""
        core, s = self.core, self.state
        clock = core.state.clock
        ball.place(mask, self.ball_params, core.seed, clock, s.placement, s.ball)
        reset_kernels.write_start_state(core.m, core.view, mask, self.start_params, core.seed, clock, s.placement,
                                        s.ball.ball_origin)
        commands.sample(mask, self.command_ranges, core.seed, clock, s.commands)
        perception.reset_detections(mask, self.perception_params, core.seed, clock, s.perception)
        observations.clear(mask, s.observations)
        episode.clear(mask, s.episode, s.ball)

    def observe(self) -> None:
        """State of the new and continuing episodes -> perception -> observation groups; then prev <- now."""
        core, s, c = self.core, self.state, self.core.state
        self.read_state()
        perception.sense(self.perception_params, core.seed, c.clock, self.goal_pos, s.robot, s.ball, s.camera,
                         s.perception)
        observations.observe(core.m, self.goal_pos, s.robot, s.commands, c.actuation, c.world, c.pushes, s.ball,
                             s.perception, s.observations, self.history)
        episode.remember(s.robot, c.actuation, s.ball)

    def finished_episode_means(self) -> dict[str, float]:
        """Mean per-episode statistics of the episodes finished since the last call (host read)."""
        e = self.state.episode
        count = int(e.finished_count.numpy()[0])
        sums = e.finished_sums.numpy().copy()
        e.finished_sums.zero_()
        e.finished_count.zero_()
        if count == 0:
            return {}
        names = [f"reward/{n}" for n in rewards.TERM_NAMES] + [f"episode/{n}" for n in episode.EPISODE_EXTRAS]
        out = {name: float(v) / count for name, v in zip(names, sums)}
        out["episode/count"] = count
        return out


class RewardScorer:
    """One reward design (the reward side of a stage config: weights, clip, ball-velocity bound and
    window, command target) scoring the task's current state into its own arrays. The task owns the
    one of its config; `warpkick.eval.landscape` adds others to score other designs on the same
    rollouts (the design does not change what is simulated)."""

    def __init__(self, task: StrikerTask, cfg: StageConfig):
        self.task = task
        self.cfg = cfg
        n = task.core.nworld
        self.params = params.reward_params(cfg)
        self.params.goal_pos = task.goal_pos  # the scene's goal, whatever the design's config says
        self.approach = params.approach_params(cfg)
        self.step_weight_np = stages.step_weights(cfg)
        scored = allocate(ScorerState, n, task.core.device)
        self.target, self.scores = scored.target, scored.scores
        self.step_weight = wp.array(self.step_weight_np, dtype=float, device=task.core.device)
        groups = {**vars(task.state), **vars(task.core.state), "target": self.target}
        self.inputs = rewards.RewardInputs()
        for name in rewards.RewardInputs.vars:  # the groups the terms read, by name
            setattr(self.inputs, name, groups[name])

    def set_step_weights(self, step_weight: np.ndarray) -> None:
        self.step_weight_np = step_weight
        self.step_weight.assign(step_weight)

    def score(self) -> None:
        """The chase commands and every reward term of the current state (after the task's gait and
        visibility updates)."""
        s = self.task.state
        commands.chase(self.approach, self.task.goal_pos, s.robot, s.ball, s.commands, self.target)
        rewards.score(self.inputs, self.params, self.step_weight, self.cfg.task.only_positive_rewards, self.scores)
