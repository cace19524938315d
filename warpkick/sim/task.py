"""The striker task on top of the core: `chase` and `kick` differ only in their config and weights.

Per control step, after the core's physics (all launches, no host copies, graph-capturable):

1. task state from MJWarp Data; goal events; out-of-field ball re-placement; periodic ball push
2. chase commands, gait phase, ball visibility, every reward term (task and regularization sums)
3. terminations: a fall (trunk below `terminate_height`), a bad world (NaN / constraint overflow,
   reported by the core) or the time limit (a time-out, bootstrapped by the learner)
4. episode statistics of the worlds that finished, then a masked reset of exactly those worlds
5. perception (noisy ball / goal) and the teacher and student observations for the next action

A ball that leaves the field is not a termination: it is re-placed near its start (continual kicks).
"""

from __future__ import annotations

import math

import numpy as np
import warp as wp

from warpkick.config import StageConfig
from warpkick.kernels import ball, commands, episode, observations, perception, rewards, state
from warpkick.kernels import reset as reset_kernels
from warpkick.kernels.types import vecj
from warpkick.sim import t1
from warpkick.sim.core import SimCore

EPISODE_EXTRAS = episode.EPISODE_EXTRAS
REACH_DISTANCE = 0.5
REACH_TIME_S = 10.0


class StrikerTask:
    def __init__(self, core: SimCore, cfg: StageConfig):
        self.core = core
        self.cfg = cfg
        self.device = core.device
        n = core.nworld
        self.max_episode_steps = core.steps(cfg.task.episode_length_s)
        self.goal_pos = wp.vec2(cfg.scene.goal_x, 0.0)
        p = cfg.perception
        self.ball_period_steps = max(1, int(round(1.0 / (p.ball_rate_hz * cfg.sim.control_dt))))
        with wp.ScopedDevice(self.device):
            z3 = lambda: wp.zeros(n, dtype=wp.vec3)
            zf = lambda: wp.zeros(n, dtype=float)
            zi = lambda: wp.zeros(n, dtype=int)
            zj = lambda: wp.zeros(n, dtype=vecj)
            self.base_pos, self.base_lin_vel_world, self.base_ang_vel_world = z3(), z3(), z3()
            self.base_lin_vel_base, self.base_ang_vel_base, self.gravity_base = z3(), z3(), z3()
            self.base_quat = wp.zeros(n, dtype=wp.quat)
            self.base_lin_vel_world_prev, self.base_ang_vel_world_prev = z3(), z3()
            self.joint_pos, self.joint_vel, self.joint_vel_prev, self.action_prev = zj(), zj(), zj(), zj()
            self.feet_pos = wp.zeros((n, 2), dtype=wp.vec3)
            self.feet_vel = wp.zeros((n, 2), dtype=wp.vec3)
            self.feet_yaw = wp.zeros(n, dtype=wp.vec2)
            self.feet_roll = wp.zeros(n, dtype=wp.vec2)
            self.ball_pos, self.ball_vel, self.ball_pos_prev = z3(), z3(), z3()
            self.camera_pos, self.camera_lin_vel, self.camera_ang_vel = z3(), z3(), z3()
            self.camera_rot = wp.zeros(n, dtype=wp.mat33)
            self.ball_origin = wp.zeros(n, dtype=wp.vec2)
            self.robot_xy = wp.zeros(n, dtype=wp.vec2)
            self.robot_yaw = zf()
            self.placement_mode = wp.full(1, ball.PLACE_RANDOM, dtype=int)
            self.fixed_ball = wp.zeros(n, dtype=wp.vec2)
            self.fixed_robot = wp.zeros(n, dtype=wp.vec3)
            self.lin_speed, self.yaw_rate, self.gait_frequency, self.gait_phase = zf(), zf(), zf(), zf()
            self.gait_obs = wp.zeros(n, dtype=wp.vec2)
            self.command = z3()
            self.ball_in_fov = zf()
            self.ball_next_update = zi()
            self.ball_obs_base = wp.zeros(n, dtype=wp.vec2)
            self.goal_obs_base = wp.zeros(n, dtype=wp.vec2)
            self.scored, self.goals, self.replaced, self.ball_pushed = zi(), zi(), zi(), zi()
            self.steps_since_touch = wp.full(n, ball.NOT_TOUCHED, dtype=int)
            self.done = wp.zeros(n, dtype=bool)
            self.time_out = wp.zeros(n, dtype=bool)
            self.episode_sums = wp.zeros((n, rewards.NUM_TERMS + len(EPISODE_EXTRAS)), dtype=float)
            self.reach_step = zi()
            self.finished_sums = wp.zeros(rewards.NUM_TERMS + len(EPISODE_EXTRAS), dtype=float)
            self.finished_count = wp.zeros(1, dtype=int)
            self.teacher_obs = wp.zeros((n, observations.TEACHER_DIM), dtype=float)
            self.student_obs = wp.zeros((n, observations.STUDENT_DIM), dtype=float)
            self.history = wp.zeros((n, observations.HISTORY_LENGTH, observations.STUDENT_DIM), dtype=float)
            self.history_head = zi()
        self.scorer = RewardScorer(self, cfg)
        s = self.scorer
        self.target_lin_vel_world, self.target_yaw_rate, self.heading_error = (
            s.target_lin_vel_world, s.target_yaw_rate, s.heading_error)
        self.terms, self.task_reward, self.regularization_reward, self.reward = (
            s.terms, s.task_reward, s.regularization_reward, s.reward)
        self.step_weight, self.params = s.step_weight, s.params
        self.other_scorers: list[RewardScorer] = []

    @property
    def step_weight_np(self) -> np.ndarray:
        return self.scorer.step_weight_np

    def fix_placements(self, ball_xy, robot_pose=None) -> None:
        """Every following reset puts world w's ball at ball_xy[w] and, if given, the robot at
        robot_pose[w] = (x, y, yaw); otherwise the robot is drawn around the ball as in training."""
        self.fixed_ball.assign(wp.array(ball_xy, dtype=wp.vec2, device=self.device))
        if robot_pose is not None:
            self.fixed_robot.assign(wp.array(robot_pose, dtype=wp.vec3, device=self.device))
        self.placement_mode.fill_(ball.PLACE_FIXED if robot_pose is not None else ball.PLACE_FIXED_BALL)

    def set_reward_weights(self, weights: dict[str, float]) -> None:
        """Change reward weights (per second) in place; a captured graph sees the new values."""
        merged = {**self.cfg.task.reward_weights, **weights}
        self.scorer.set_step_weights(rewards.step_weights(self.cfg.stage, self.cfg.sim.control_dt, merged))
        self.cfg.task.reward_weights = merged

    # --- launches --------------------------------------------------------------------------------

    def _launch(self, kernel, inputs, outputs=(), dim=None):
        wp.launch(kernel, dim=self.core.nworld if dim is None else dim, inputs=inputs, outputs=list(outputs),
                  device=self.device)

    def extract_state(self) -> None:
        core, d, ix = self.core, self.core.data, self.core.index
        self._launch(state.extract_state, [
            core.joint_qposadr, core.joint_dofadr, ix.trunk_body, wp.vec2i(*ix.foot_bodies), ix.head_body,
            ix.camera_site, ix.ball_qposadr, ix.ball_dofadr,
            d.qpos, d.qvel, d.xpos, d.xquat, d.cvel, d.subtree_com, d.site_xpos, d.site_xmat,
        ], [
            self.base_pos, self.base_quat, self.base_lin_vel_world, self.base_ang_vel_world, self.base_lin_vel_base,
            self.base_ang_vel_base, self.gravity_base, self.joint_pos, self.joint_vel, self.feet_pos, self.feet_vel,
            self.feet_yaw, self.feet_roll, self.ball_pos, self.ball_vel, self.camera_pos, self.camera_rot,
            self.camera_lin_vel, self.camera_ang_vel,
        ])

    def ball_events(self) -> None:
        core, cfg, d, ix = self.core, self.cfg, self.core.data, self.core.index
        sc = cfg.scene
        self._launch(ball.detect_goals, [
            self.ball_pos_prev, self.ball_pos, sc.goal_x, 0.5 * sc.goal_width, sc.goal_height, sc.ball_radius,
        ], [self.scored, self.goals])
        self._launch(ball.replace_out_of_field, [
            ix.ball_qposadr, ix.ball_dofadr, sc.ball_radius, core.seed, core.counter, 0.5 * sc.field_length,
            0.5 * sc.field_width, wp.vec2(*cfg.task.replace_annulus), cfg.task.robot_annulus[0], self.ball_origin,
            self.base_pos,
        ], [d.qpos, d.qvel, self.ball_pos, self.ball_vel, self.replaced])
        self._launch(ball.ball_push, [
            ix.ball_dofadr, core.seed, core.counter, core.episode_step, core.steps(cfg.task.ball_push_interval_s),
            cfg.task.ball_push_speed,
        ], [d.qvel, self.ball_vel, self.ball_pushed])
        self._launch(ball.track_touches, [core.ball_robot_count, self.replaced], [self.steps_since_touch])

    def compute_rewards(self) -> None:
        cfg = self.cfg
        self._launch(rewards.advance_gait, [self.gait_frequency, cfg.sim.control_dt], [self.gait_phase, self.gait_obs])
        self._launch(perception.ball_visibility, [
            self.ball_pos, self.camera_pos, self.camera_rot, *self._fov_args(),
        ], [self.ball_in_fov])
        self.scorer.score()
        for other in self.other_scorers:
            other.score()

    def add_scorer(self, cfg: StageConfig) -> RewardScorer:
        """Also score every step with the reward design of `cfg` (before the first step: a captured
        graph would not see a later one)."""
        scorer = RewardScorer(self, cfg)
        self.other_scorers.append(scorer)
        return scorer

    def _fov_args(self):
        p = self.cfg.perception
        return (math.tan(math.radians(0.5 * p.hfov_deg)), math.tan(math.radians(0.5 * p.vfov_deg)), p.max_range)

    def terminate_and_record(self) -> None:
        core, cfg = self.core, self.cfg
        self._launch(episode.bookkeeping, [
            self.base_pos, self.ball_pos, core.episode_step, core.bad, self.terms, self.step_weight, self.scored,
            core.ball_robot_count, self.replaced, cfg.task.terminate_height, self.max_episode_steps,
            core.steps(REACH_TIME_S), REACH_DISTANCE, cfg.sim.control_dt,
        ], [self.done, self.time_out, self.episode_sums, self.reach_step, self.finished_sums, self.finished_count])

    def reset(self, mask: wp.array) -> None:
        """Place ball and robot, write their state and start a new episode in the masked worlds.
        Call between `core.begin_reset(mask)` and `core.end_reset()`."""
        core, cfg, ix = self.core, self.cfg, self.core.index
        r = cfg.randomization
        self._launch(ball.sample_placement, [
            core.seed, core.counter, mask, wp.vec2(*cfg.task.ball_region_x), wp.vec2(*cfg.task.ball_region_y),
            wp.vec2(*cfg.task.robot_annulus), self.placement_mode, self.fixed_ball, self.fixed_robot,
        ], [self.ball_origin, self.robot_xy, self.robot_yaw])
        self._launch(reset_kernels.write_reset_state, [
            core.joint_qposadr, core.joint_dofadr, ix.ball_qposadr, ix.ball_dofadr, core.default_joint_pos,
            self.params.joint_lower, self.params.joint_upper, float(core.standing_qpos[2]), cfg.scene.ball_radius,
            core.seed, core.counter, mask, self.robot_xy, self.robot_yaw, self.ball_origin,
            r.init_joint_pos_std if r.enabled else 0.0, r.init_base_lin_vel_std if r.enabled else 0.0,
        ], [core.data.qpos, core.data.qvel])
        self._launch(commands.sample_commands, [
            core.seed, core.counter, mask, wp.vec2(*cfg.task.lin_speed), wp.vec2(*cfg.task.yaw_rate),
            wp.vec2(*cfg.task.gait_frequency),
        ], [self.lin_speed, self.yaw_rate, self.gait_frequency, self.gait_phase, self.gait_obs, self.command])
        self._launch(perception.reset_perception, [core.seed, core.counter, mask, self.ball_period_steps],
                     [self.ball_next_update])
        self._launch(observations.clear_history, [mask], [self.history, self.history_head],
                     dim=(core.nworld, observations.HISTORY_LENGTH))
        self._launch(episode.clear_episode, [mask],
                     [self.episode_sums, self.reach_step, self.goals, self.steps_since_touch])

    def observe(self) -> None:
        """State of the new and continuing episodes -> perception -> observations; then prev <- now."""
        core, cfg = self.core, self.cfg
        self.extract_state()
        p = cfg.perception
        self._launch(perception.perceive, [
            core.seed, core.counter, core.episode_step, self.ball_pos, self.ball_vel, self.goal_pos, self.base_pos,
            self.base_quat, self.camera_pos, self.camera_rot, self.camera_lin_vel, self.camera_ang_vel, p.c_vel,
            p.c_min, *self._fov_args(), self.ball_period_steps, p.ball_period_jitter,
        ], [self.ball_next_update, self.ball_in_fov, self.ball_obs_base, self.goal_obs_base])
        self._launch(observations.teacher_observation, [
            self.command, self.gait_obs, self.gravity_base, self.base_ang_vel_base, self.joint_pos, self.joint_vel,
            core.action, core.default_joint_pos, core.trunk_mass_scale, core.trunk_com_offset, self.base_pos,
            self.base_quat, self.base_lin_vel_base, core.push_force, core.push_torque, self.ball_pos, self.ball_vel,
            self.goal_pos, core.ball_mass, core.ball_friction,
        ], [self.teacher_obs])
        self._launch(observations.student_observation, [
            self.command, self.gait_obs, self.gravity_base, self.base_ang_vel_base, self.joint_pos, self.joint_vel,
            core.action, core.default_joint_pos, self.ball_obs_base, self.goal_obs_base,
        ], [self.history, self.history_head, self.student_obs])
        self._launch(episode.remember_previous, [
            self.base_lin_vel_world, self.base_ang_vel_world, self.joint_vel, core.action, self.ball_pos,
        ], [self.base_lin_vel_world_prev, self.base_ang_vel_world_prev, self.joint_vel_prev, self.action_prev,
            self.ball_pos_prev])

    def post_physics(self) -> None:
        """Everything after the core's physics for one control step, including the masked reset."""
        self.extract_state()
        self.ball_events()
        self.compute_rewards()
        self.terminate_and_record()
        self.core.begin_reset(self.done)
        self.reset(self.done)
        self.core.end_reset()
        self.observe()

    def finished_episode_means(self) -> dict[str, float]:
        """Mean per-episode statistics of the episodes finished since the last call (host read)."""
        count = int(self.finished_count.numpy()[0])
        sums = self.finished_sums.numpy().copy()
        self.finished_sums.zero_()
        self.finished_count.zero_()
        if count == 0:
            return {}
        names = [f"reward/{n}" for n in rewards.TERM_NAMES] + [f"episode/{n}" for n in EPISODE_EXTRAS]
        out = {name: float(v) / count for name, v in zip(names, sums)}
        out["episode/count"] = count
        return out


def reward_params(cfg: StageConfig, control_steps) -> rewards.RewardParams:
    """The reward kernel's parameters from a stage config (`control_steps`: seconds -> control steps)."""
    p = rewards.RewardParams()
    p.control_dt = cfg.sim.control_dt
    p.tracking_sigma = cfg.task.tracking_sigma
    p.base_height_target = cfg.task.base_height_target
    p.swing_period = cfg.task.swing_period
    p.feet_distance_ref = cfg.task.feet_distance_ref
    p.max_ball_speed_reward = 6.0
    p.min_ball_speed_reward = -1.0e30 if cfg.task.ball_velocity_min is None else cfg.task.ball_velocity_min
    p.ball_credit_steps = control_steps(cfg.task.ball_velocity_window_s)
    p.default_joint_pos = vecj(*t1.DEFAULT_JOINT_POS.tolist())
    p.joint_lower = vecj(*t1.JOINT_RANGE[:, 0].tolist())
    p.joint_upper = vecj(*t1.JOINT_RANGE[:, 1].tolist())
    p.effort_limit = vecj(*t1.EFFORT_LIMIT.tolist())
    p.upper_body_mask = vecj(*[float(n in t1.UPPER_BODY_JOINTS) for n in t1.JOINT_NAMES])
    p.left_shoulder_pitch = t1.JOINT_NAMES.index(t1.SHOULDER_PITCH[0])
    p.right_shoulder_pitch = t1.JOINT_NAMES.index(t1.SHOULDER_PITCH[1])
    return p


class RewardScorer:
    """One reward design (the reward side of a stage config: weights, clip, ball-velocity bound and
    window, command target) scoring the task's current state into its own arrays. The task owns the
    one of its config; `warpkick.eval.landscape` adds others to score other designs on the same
    rollouts (the design does not change what is simulated)."""

    def __init__(self, task: StrikerTask, cfg: StageConfig):
        self.task = task
        self.cfg = cfg
        n = task.core.nworld
        self.params = reward_params(cfg, task.core.steps)
        self.step_weight_np = rewards.step_weights(cfg.stage, cfg.sim.control_dt, cfg.task.reward_weights)
        with wp.ScopedDevice(task.device):
            self.step_weight = wp.array(self.step_weight_np, dtype=float)
            self.target_lin_vel_world = wp.zeros(n, dtype=wp.vec2)
            self.target_yaw_rate = wp.zeros(n, dtype=float)
            self.heading_error = wp.zeros(n, dtype=float)
            self.terms = wp.zeros((n, rewards.NUM_TERMS), dtype=float)
            self.task_reward = wp.zeros(n, dtype=float)
            self.regularization_reward = wp.zeros(n, dtype=float)
            self.reward = wp.zeros(n, dtype=float)

    def set_step_weights(self, step_weight: np.ndarray) -> None:
        self.step_weight_np = step_weight
        self.step_weight.assign(step_weight)

    def score(self) -> None:
        """The chase commands and every reward term of the current state (after `compute_rewards`'
        gait and visibility updates)."""
        task, core, t = self.task, self.task.core, self.cfg.task
        task._launch(commands.chase_commands, [
            task.base_pos, task.base_quat, task.ball_pos, task.goal_pos, task.lin_speed, task.yaw_rate,
            t.yaw_deadband, commands.APPROACH_MODES[t.approach], t.approach_gain, t.approach_clearance,
        ], [self.target_lin_vel_world, self.target_yaw_rate, self.heading_error])
        task._launch(rewards.compute_rewards, [
            self.target_lin_vel_world, self.target_yaw_rate, task.base_pos, task.base_quat, task.base_lin_vel_world,
            task.base_lin_vel_world_prev, task.base_ang_vel_world, task.base_ang_vel_world_prev,
            task.base_lin_vel_base, task.base_ang_vel_base, task.gravity_base, task.joint_pos, task.joint_vel,
            task.joint_vel_prev, core.torque, core.action, task.action_prev, core.foot_contact_count, task.feet_pos,
            task.feet_vel, task.feet_yaw, task.feet_roll, core.collision_count, task.gait_phase, task.gait_frequency,
            task.ball_in_fov, task.ball_pos, task.ball_vel, task.steps_since_touch, task.goal_pos, self.params,
            self.step_weight, int(t.only_positive_rewards),
        ], [self.terms, self.task_reward, self.regularization_reward, self.reward])
