"""rsl_rl's `VecEnv` over `StrikerEnv`."""

from __future__ import annotations

import torch
from rsl_rl.env import VecEnv
from tensordict import TensorDict

from warpkick.config import StageConfig
from warpkick.sim.core import torch_view
from warpkick.sim.env import StrikerEnv


class StrikerVecEnv(VecEnv):
    """A stage's env as rsl_rl sees one. Observations are copies: rsl_rl keeps the TensorDict of a step
    while the env overwrites its own tensors in place in the next."""

    def __init__(self, cfg: StageConfig, history: bool | None = None):
        self.env = StrikerEnv(cfg, history)
        self.cfg = cfg
        self.num_envs = self.env.nworld
        self.num_actions = self.env.num_actions
        self.device = self.env.torch_device
        self.max_episode_length = self.env.steps(cfg.task.episode_length_s)
        # the env's own step counter: rsl_rl's `init_at_random_ep_len` writes into it
        self.episode_length_buf = torch_view(self.env.core.state.clock.episode_step)
        self.steps_taken = 0
        self.env.reset()

    @property
    def groups(self) -> tuple[str, ...]:
        return tuple(self.env.observations)

    def get_observations(self) -> TensorDict:
        obs = {name: value.reshape(self.num_envs, -1).clone() for name, value in self.env.observations.items()}
        return TensorDict(obs, batch_size=[self.num_envs], device=self.device)

    def step(self, actions: torch.Tensor) -> tuple[TensorDict, torch.Tensor, torch.Tensor, dict]:
        """One control step. Once per rollout (`runner.steps_per_env` steps) the extras' `log` holds the
        means of the episodes finished since the last one (warpkick's `episode/*`, `reward/*`): one host
        read per iteration, as warpkick's runner makes."""
        _, reward, done, time_out = self.env.step(actions)
        extras: dict = {"time_outs": time_out.clone()}
        self.steps_taken += 1
        if self.steps_taken % self.cfg.runner.steps_per_env == 0:
            extras["log"] = {f"/{name}": value for name, value in self.env.episode_statistics().items()}
        return self.get_observations(), reward.clone(), done.clone(), extras
