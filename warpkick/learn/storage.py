"""Rollout storage on the learner's device, and generalized advantage estimation."""

from __future__ import annotations

from collections.abc import Iterator

import torch


def gae(rewards: torch.Tensor, values: torch.Tensor, dones: torch.Tensor, last_values: torch.Tensor,
        gamma: float, lam: float) -> tuple[torch.Tensor, torch.Tensor]:
    """Returns and advantages over a (T, N) rollout; `dones` cut the bootstrap after a step."""
    advantages = torch.zeros_like(rewards)
    running = torch.zeros_like(last_values)
    next_values = last_values
    for t in reversed(range(rewards.shape[0])):
        not_done = 1.0 - dones[t]
        delta = rewards[t] + gamma * not_done * next_values - values[t]
        running = delta + gamma * lam * not_done * running
        advantages[t] = running
        next_values = values[t]
    return advantages + values, advantages


class RolloutStorage:
    def __init__(self, num_steps: int, num_envs: int, obs_dim: int, critic_obs_dim: int, action_dim: int,
                 device: torch.device):
        def z(*shape):
            return torch.zeros(num_steps, num_envs, *shape, device=device)

        self.num_steps, self.num_envs = num_steps, num_envs
        self.obs, self.critic_obs = z(obs_dim), z(critic_obs_dim)
        self.actions, self.mean, self.std = z(action_dim), z(action_dim), z(action_dim)
        self.log_prob, self.values, self.rewards, self.dones = z(), z(), z(), z()
        self.returns, self.advantages = z(), z()
        self.step = 0

    def add(self, obs, critic_obs, actions, log_prob, mean, std, values, rewards, dones) -> None:
        if self.step >= self.num_steps:
            raise RuntimeError("rollout storage is full: call clear() after each update")
        t = self.step
        self.obs[t].copy_(obs)
        self.critic_obs[t].copy_(critic_obs)
        self.actions[t].copy_(actions)
        self.log_prob[t].copy_(log_prob)
        self.mean[t].copy_(mean)
        self.std[t].copy_(std)
        self.values[t].copy_(values)
        self.rewards[t].copy_(rewards)
        self.dones[t].copy_(dones)
        self.step += 1

    def clear(self) -> None:
        self.step = 0

    def compute_returns(self, last_values: torch.Tensor, gamma: float, lam: float, normalize: bool) -> None:
        self.returns, self.advantages = gae(self.rewards, self.values, self.dones, last_values, gamma, lam)
        if normalize:
            self.advantages = (self.advantages - self.advantages.mean()) / (self.advantages.std() + 1e-8)

    def minibatches(self, num_mini_batches: int, num_epochs: int) -> Iterator[dict[str, torch.Tensor]]:
        batch = self.num_steps * self.num_envs
        size = batch // num_mini_batches
        flat = {k: getattr(self, k).flatten(0, 1) for k in
                ("obs", "critic_obs", "actions", "log_prob", "mean", "std", "values", "returns", "advantages")}
        for _ in range(num_epochs):
            perm = torch.randperm(batch, device=self.obs.device)
            for i in range(num_mini_batches):
                idx = perm[i * size:(i + 1) * size]
                yield {k: v[idx] for k, v in flat.items()}
