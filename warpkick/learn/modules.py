"""Networks: the teacher actor-critic (MLPs on the privileged state) and the empirical normalizer."""

from __future__ import annotations

import itertools

import torch
from torch import nn
from torch.distributions import Normal

from warpkick.config import StageConfig
from warpkick.learn import distributed


def mlp(in_dim: int, hidden: tuple[int, ...], out_dim: int, activation: type[nn.Module] = nn.ELU) -> nn.Sequential:
    layers: list[nn.Module] = []
    dims = (in_dim, *hidden)
    for a, b in itertools.pairwise(dims):
        layers += [nn.Linear(a, b), activation()]
    layers.append(nn.Linear(dims[-1], out_dim))
    return nn.Sequential(*layers)


class EmpiricalNormalization(nn.Module):
    """Running mean / variance of observations (rsl_rl's), updated while training, frozen in eval()."""

    def __init__(self, dim: int, eps: float = 1e-2):
        super().__init__()
        self.eps = eps
        self.register_buffer("mean", torch.zeros(dim))
        self.register_buffer("var", torch.ones(dim))
        self.register_buffer("count", torch.zeros((), dtype=torch.long))

    @property
    def std(self) -> torch.Tensor:
        return torch.sqrt(self.var + self.eps * self.eps)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if self.training:
            self.update(x)
        return (x - self.mean) / self.std

    @torch.no_grad()
    def update(self, x: torch.Tensor) -> None:
        """Fold in a batch: this rank's, merged with the other ranks' under torchrun (`distributed`)."""
        n, batch_mean, batch_var = distributed.merged_moments(x)
        total = self.count + n
        rate = n / total
        delta = batch_mean - self.mean
        self.mean += rate * delta
        self.var += rate * (batch_var - self.var + delta * (batch_mean - self.mean))
        self.count.copy_(total)


class ActorCritic(nn.Module):
    """Gaussian policy with a state-independent learned std; separate critic MLP."""

    def __init__(self, num_obs: int, num_critic_obs: int, num_actions: int, actor_hidden: tuple[int, ...],
                 critic_hidden: tuple[int, ...], init_noise_std: float):
        super().__init__()
        self.actor = mlp(num_obs, actor_hidden, num_actions)
        self.critic = mlp(num_critic_obs, critic_hidden, 1)
        self.log_std = nn.Parameter(torch.full((num_actions,), float(torch.log(torch.tensor(init_noise_std)))))

    def distribution(self, obs: torch.Tensor) -> Normal:
        mean = self.actor(obs)
        # unchecked (as rsl_rl): a check reads the device each call, and a non-finite policy is caught once
        # per update by PPO instead of by an exception in the middle of it
        return Normal(mean, self.log_std.exp().expand_as(mean), validate_args=False)

    def act_inference(self, obs: torch.Tensor) -> torch.Tensor:
        return self.actor(obs)

    def evaluate(self, critic_obs: torch.Tensor) -> torch.Tensor:
        return self.critic(critic_obs).squeeze(-1)

    @property
    def action_std(self) -> torch.Tensor:
        return self.log_std.exp()


def build_policy(cfg: StageConfig, num_obs: int, num_actions: int) -> tuple[ActorCritic, nn.Module]:
    """A teacher's actor-critic (actor and critic on the same observation) and its observation normalizer."""
    policy = ActorCritic(num_obs, num_obs, num_actions, cfg.ppo.actor_hidden, cfg.ppo.critic_hidden,
                         cfg.ppo.init_noise_std)
    normalizer = EmpiricalNormalization(num_obs) if cfg.ppo.normalize_observations else nn.Identity()
    return policy, normalizer
