"""`StrikerEnv`: the core + the striker task behind a step(actions) -> (obs, reward, done, time_out) API.

Everything the learners read is a zero-copy torch view of a Warp array, created once: the tensors
returned by `step` are the same objects every call and are overwritten in place, so copy what must be
kept. On CUDA, torch runs on Warp's stream (no cross-stream synchronization needed) and the whole step
(PD substeps, physics, task kernels and resets) is one CUDA graph replay.
"""

from __future__ import annotations

import torch
import warp as wp

from warpkick.config import StageConfig, validate
from warpkick.kernels import observations
from warpkick.kernels.types import NUM_JOINTS
from warpkick.sim.core import GraphedCall, SimCore, torch_view
from warpkick.sim.task import StrikerTask


class StrikerEnv:
    num_actions = NUM_JOINTS
    num_obs = observations.TEACHER_DIM
    num_critic_obs = observations.TEACHER_DIM
    num_student_obs = observations.STUDENT_DIM

    def __init__(self, cfg: StageConfig):
        validate(cfg)
        wp.init()
        self.cfg = cfg
        self.core = SimCore(cfg)
        self.task = StrikerTask(self.core, cfg)
        self.device = self.core.device
        self.nworld = self.core.nworld
        self.torch_device = torch.device(self.device)
        if wp.get_device(self.device).is_cuda:
            torch.cuda.set_stream(wp.stream_to_torch(wp.get_stream(self.device)))
        t = self.task
        self.actions = torch_view(self.core.action)
        self.obs = torch_view(t.teacher_obs)
        self.student_obs = torch_view(t.student_obs)
        self.reward = torch_view(t.reward)
        self.task_reward = torch_view(t.task_reward)
        self.regularization_reward = torch_view(t.regularization_reward)
        self.done = torch_view(t.done)
        self.time_out = torch_view(t.time_out)
        d = self.core.data
        # the simulator state; write into these between steps if you must, never rebind the arrays
        self.state = {"qpos": torch_view(d.qpos), "qvel": torch_view(d.qvel), "ctrl": torch_view(d.ctrl)}
        self._step = GraphedCall(self._step_body, self.device, cfg.sim.graph, watched=self._graph_arrays)

    def _graph_arrays(self) -> dict[str, wp.array]:
        d, t = self.core.data, self.task
        return {"qpos": d.qpos, "qvel": d.qvel, "ctrl": d.ctrl, "action": self.core.action,
                "teacher_obs": t.teacher_obs, "reward": t.reward, "done": t.done, "step_weight": t.step_weight}

    def _step_body(self) -> None:
        self.core.control_step()
        self.task.post_physics()

    def reset(self) -> torch.Tensor:
        """Start a new episode in every world; returns the teacher observation."""
        core = self.core
        with wp.ScopedDevice(self.device):
            core.reset_mask.fill_(True)
            core.begin_reset(core.reset_mask)
            self.task.reset(core.reset_mask)
            core.end_reset()
            self.task.observe()
        return self.obs

    def step(self, actions: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """Apply `actions` (nworld, 23) for one 50 Hz control step; finished worlds are reset in place."""
        if actions.shape != self.actions.shape:
            raise ValueError(f"actions must have shape {tuple(self.actions.shape)}, got {tuple(actions.shape)}")
        self.actions.copy_(actions)
        with wp.ScopedDevice(self.device):
            self._step()
        return self.obs, self.reward, self.done, self.time_out

    def student_history(self) -> torch.Tensor:
        """(nworld, 50, student dim) frames, oldest first (a copy)."""
        t = self.task
        out = wp.empty_like(t.history)
        wp.launch(observations.ordered_history, dim=t.history.shape[:2], inputs=[t.history, t.history_head],
                  outputs=[out], device=self.device)
        return torch_view(out)

    def episode_statistics(self) -> dict[str, float]:
        """Means over the episodes finished since the last call, and health counters (reads the device)."""
        stats = self.task.finished_episode_means()
        bad, _ = self.core.read_health()
        stats["health/bad_world_steps"] = bad
        return stats
