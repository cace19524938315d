"""`StrikerEnv`: the core + the striker task behind a step(actions) -> (obs, reward, done, time_out) API.

The env owns the order of a step (`_step`); a reset is always `SimCore.reset_worlds` with the task's
new episodes written in its middle (`_reset_worlds`: the finished worlds in a step, all in `reset`).
Everything the learners read is a zero-copy torch view of a Warp array, created once: the tensors returned by
`step` and the observation groups in `observations` (`teacher`, `student`, `history`: the last
`HISTORY_LENGTH` student frames, oldest first) are the same objects every call and are overwritten
in place, so copy what must be kept. `history` is built only where a network of the stage reads it
(a student's env) or `history=True` asks for it: ordering 50 frames of 84 every step is ~5 % of a
teacher's env step, which no teacher network reads; without it the group is not in `observations`. The typed per-world state (`state.core`, `state.task`, every field
documented in its group) is there to read. On CUDA, torch runs on Warp's stream (no cross-stream
synchronization needed) and the whole step (PD substeps, physics, task kernels, resets and
observations) is one CUDA graph replay.
"""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np
import torch
import warp as wp

from warpkick import stages
from warpkick.config import StageConfig
from warpkick.kernels import observations
from warpkick.kernels.types import NUM_JOINTS
from warpkick.sim.core import GraphedCall, ModelIndex, SimCore, torch_view
from warpkick.sim.state import CoreState, TaskState
from warpkick.sim.task import RewardScorer, StrikerTask


@dataclasses.dataclass
class WorldState:
    """Every per-world array of the env, by owner (read it; write only between steps, into the arrays)."""

    core: CoreState
    task: TaskState


class StrikerEnv:
    num_actions = NUM_JOINTS
    observation_shapes = observations.GROUP_SHAPES
    """Each observation group's shape per world (known before an env is built)."""

    def __init__(self, cfg: StageConfig, history: bool | None = None):
        stages.validate(cfg)
        wp.init()
        self.cfg = cfg
        self.builds_history = stages.stage(cfg.stage).reads("history") if history is None else history
        self.core = SimCore(cfg)
        self.task = StrikerTask(self.core, cfg, self.builds_history)
        self.device = self.core.device
        self.nworld = self.core.nworld
        self.torch_device = torch.device(self.device)
        if wp.get_device(self.device).is_cuda:
            torch.cuda.set_stream(wp.stream_to_torch(wp.get_stream(self.device)))
        self.state = WorldState(self.core.state, self.task.state)
        scores, ep = self.task.scorer.scores, self.task.state.episode
        self.actions = torch_view(self.core.state.actuation.action)
        self.observations = {name: torch_view(getattr(self.task.state.observations, name))
                             for name in observations.GROUPS if name != "history" or self.builds_history}
        self.reward = torch_view(scores.reward)
        self.task_reward = torch_view(scores.task_reward)
        self.regularization_reward = torch_view(scores.regularization_reward)
        self.reward_terms = torch_view(scores.terms)
        self.done = torch_view(ep.done)
        self.time_out = torch_view(ep.time_out)
        view = self.core.view
        # the simulator state; write into these between steps if you must, never rebind the arrays
        self.physics = {"qpos": torch_view(view.qpos), "qvel": torch_view(view.qvel)}
        self._graphed_step = GraphedCall(self._step, self.device, cfg.sim.graph, watched=self._graph_arrays)

    # --- what a step is ----------------------------------------------------------------------------

    def _step(self) -> None:
        """One control step, in this order (every launch graph-capturable)."""
        task = self.task
        self.core.control_step()  # pushes, targets, substeps x (PD + physics), contacts, health, clock
        task.read_state()  # robot, camera, ball from Data
        task.ball_events()  # goals, out-of-field re-placement, ball push, touches
        task.score()  # gait clock, visibility, commands and rewards of every reward design
        task.record_episodes()  # terminations, episode statistics
        self._reset_worlds(task.state.episode.done)  # the finished worlds start new episodes
        task.observe()  # perception and the observation groups of the next action

    def _reset_worlds(self, mask: wp.array) -> None:
        self.core.reset_worlds(mask, self.task.start_episodes)

    def _graph_arrays(self) -> dict[str, wp.array]:
        view, obs = self.core.view, self.task.state.observations
        return {"qpos": view.qpos, "qvel": view.qvel, "action": self.core.state.actuation.action,
                "teacher_obs": obs.teacher, "history": obs.history, "reward": self.task.scorer.scores.reward,
                "done": self.task.state.episode.done, "step_weight": self.task.scorer.step_weight}

    # --- the API -----------------------------------------------------------------------------------

    def reset(self) -> torch.Tensor:
        """Start a new episode in every world; returns the teacher observation."""
        with wp.ScopedDevice(self.device):
            mask = self.core.state.clock.reset_mask
            mask.fill_(True)
            self._reset_worlds(mask)
            self.task.observe()
        return self.observations["teacher"]

    def step(self, actions: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """Apply `actions` (nworld, 23) for one 50 Hz control step; finished worlds are reset in place.
        Returns the teacher observation (the other groups: `observations`), reward, done and time-out."""
        if actions.shape != self.actions.shape:
            raise ValueError(f"actions must have shape {tuple(self.actions.shape)}, got {tuple(actions.shape)}")
        self.actions.copy_(actions)
        with wp.ScopedDevice(self.device):
            self._graphed_step()
        return self.observations["teacher"], self.reward, self.done, self.time_out

    def set_state(self, qpos: np.ndarray, qvel: np.ndarray, mask: np.ndarray | None = None) -> None:
        """Put the worlds in `mask` (all by default) into the given physics state, as a reset does
        (fresh actuation, episode clock at 0), and observe it; the task's episodes go on. For tests and tools."""
        with wp.ScopedDevice(self.device):
            self.core.reset(mask, qpos, qvel)
            self.task.observe()

    @property
    def skips_idle_worlds(self) -> bool:
        """Whether `idle_worlds` spares work (C MuJoCo); mujoco-warp steps every world anyway."""
        return self.core.physics.skips_idle

    def idle_worlds(self, worlds: np.ndarray) -> None:
        """The worlds where `worlds` (bool, nworld) is True are no longer read: the C MuJoCo backend stops
        stepping them (they keep their last state), mujoco-warp steps them anyway. An evaluation's finished trials."""
        self.core.physics.idle(worlds)

    def fix_placements(self, ball_xy: np.ndarray, robot_pose: np.ndarray | None = None) -> None:
        """Every following reset puts world w's ball at ball_xy[w] and, if given, the robot at
        robot_pose[w] = (x, y, yaw); otherwise the robot is drawn around the ball as in training."""
        self.task.fix_placements(ball_xy, robot_pose)

    def add_scorer(self, cfg: StageConfig) -> RewardScorer:
        """Also score every step with another reward design (before the first step)."""
        return self.task.add_scorer(cfg)

    def set_reward_weights(self, weights: dict[str, float]) -> None:
        """Change reward weights (per second) in place; a captured graph sees the new values."""
        self.task.set_reward_weights(weights)

    @property
    def scorer(self) -> RewardScorer:
        """The env's own reward design: its step weights, raw terms, targets."""
        return self.task.scorer

    def steps(self, seconds: float) -> int:
        """A duration in control steps."""
        return self.cfg.sim.steps(seconds)

    @property
    def index(self) -> ModelIndex:
        """Where joints, bodies and the ball live in the model (qpos / qvel addresses)."""
        return self.core.index

    @property
    def mjm(self) -> mujoco.MjModel:
        """The MuJoCo model of one world (nominal parameters)."""
        return self.core.mjm

    def read_health(self) -> tuple[int, int]:
        """(bad world-steps, contact-overflow steps) since the last read (reads the device)."""
        return self.core.read_health()

    def episode_statistics(self) -> dict[str, float]:
        """Means over the episodes finished since the last call, and health counters (reads the device)."""
        stats = self.task.finished_episode_means()
        bad, _ = self.core.read_health()
        stats["health/bad_world_steps"] = bad
        return stats
