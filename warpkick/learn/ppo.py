"""PPO (Schulman et al. 2017) as rsl_rl implements it, reading top to bottom.

act -> (env step) -> process_env_step, for `steps_per_env` steps; then compute_returns and update.
Time-outs are bootstrapped (r += gamma * V(s) on a time-out, rsl_rl's approximation), advantages are
normalized, the surrogate and the value loss are clipped, the learning rate follows the KL between the
old and new policy, gradients are clipped by norm.

The learning rate lives on the device as a 0-d tensor that the fused Adam step reads: the KL rule runs
after every minibatch (as in rsl_rl) without a host read, so an update does not wait for the GPU 20
times. The logged losses, rate and action std are read once per update, with a flag that every
minibatch's loss and gradient norm were finite (a non-finite one has already reached the parameters:
the caller must not keep them).
"""

from __future__ import annotations

import dataclasses

import torch
from torch import nn

from warpkick.config import PPOConfig
from warpkick.learn.modules import ActorCritic
from warpkick.learn.storage import RolloutStorage


def gaussian_kl(mu_old: torch.Tensor, std_old: torch.Tensor, mu: torch.Tensor, std: torch.Tensor) -> torch.Tensor:
    """KL(old || new) of diagonal Gaussians, summed over action dimensions."""
    return torch.sum(torch.log(std / std_old) + (std_old.square() + (mu_old - mu).square()) / (2.0 * std.square())
                     - 0.5, dim=-1)


LR_MIN, LR_MAX = 1e-5, 1e-2


def adapt_learning_rate(lr: torch.Tensor, kl: torch.Tensor, desired_kl: float) -> torch.Tensor:
    """rsl_rl's rule: /1.5 when KL > 2 x target, x1.5 when KL < target / 2, kept in [LR_MIN, LR_MAX]."""
    lowered = torch.clamp(lr / 1.5, min=LR_MIN)
    raised = torch.clamp(lr * 1.5, max=LR_MAX)
    return torch.where(kl > 2.0 * desired_kl, lowered, torch.where((kl > 0.0) & (kl < 0.5 * desired_kl), raised, lr))


def surrogate_loss(advantages, log_prob, old_log_prob, clip: float) -> torch.Tensor:
    ratio = torch.exp(log_prob - old_log_prob)
    return torch.max(-advantages * ratio, -advantages * torch.clamp(ratio, 1.0 - clip, 1.0 + clip)).mean()


def value_loss(values, old_values, returns, clip: float, clipped: bool) -> torch.Tensor:
    if not clipped:
        return (returns - values).square().mean()
    values_clipped = old_values + (values - old_values).clamp(-clip, clip)
    return torch.max((values - returns).square(), (values_clipped - returns).square()).mean()


@dataclasses.dataclass
class UpdateStats:
    surrogate: float
    value: float
    entropy: float
    kl: float
    learning_rate: float
    action_std: float
    finite: bool


class PPO:
    def __init__(self, policy: ActorCritic, cfg: PPOConfig, storage: RolloutStorage):
        self.policy = policy
        self.cfg = cfg
        self.storage = storage
        self._lr = torch.tensor(cfg.learning_rate, device=storage.obs.device)
        self.optimizer = torch.optim.Adam(policy.parameters(), lr=self._lr, fused=True)
        self._pending: tuple | None = None

    @property
    def learning_rate(self) -> float:
        return float(self._lr)

    def set_learning_rate(self, value: float) -> None:
        """Set the rate, e.g. after loading an optimizer state (which brings the saved group's lr)."""
        self._lr.fill_(value)
        for group in self.optimizer.param_groups:
            group["lr"] = self._lr

    @torch.no_grad()
    def act(self, obs: torch.Tensor, critic_obs: torch.Tensor) -> torch.Tensor:
        dist = self.policy.distribution(obs)
        actions = dist.sample()
        values = self.policy.evaluate(critic_obs)
        self._pending = (obs, critic_obs, actions, dist.log_prob(actions).sum(-1), dist.mean, dist.stddev, values)
        return actions

    @torch.no_grad()
    def process_env_step(self, rewards: torch.Tensor, dones: torch.Tensor, time_outs: torch.Tensor) -> None:
        obs, critic_obs, actions, log_prob, mean, std, values = self._pending
        rewards = rewards + self.cfg.gamma * values * time_outs.float()
        self.storage.add(obs, critic_obs, actions, log_prob, mean, std, values, rewards, dones.float())
        self._pending = None

    @torch.no_grad()
    def compute_returns(self, last_critic_obs: torch.Tensor) -> None:
        last_values = self.policy.evaluate(last_critic_obs)
        self.storage.compute_returns(last_values, self.cfg.gamma, self.cfg.lam, self.cfg.normalize_advantage)

    def update(self) -> UpdateStats:
        cfg = self.cfg
        totals = torch.zeros(4, device=self.storage.obs.device)
        finite = torch.ones((), dtype=torch.bool, device=totals.device)
        n = 0
        for batch in self.storage.minibatches(cfg.num_mini_batches, cfg.num_learning_epochs):
            dist = self.policy.distribution(batch["obs"])
            log_prob = dist.log_prob(batch["actions"]).sum(-1)
            values = self.policy.evaluate(batch["critic_obs"])
            entropy = dist.entropy().sum(-1).mean()
            kl = gaussian_kl(batch["mean"], batch["std"], dist.mean, dist.stddev).mean()
            if cfg.schedule == "adaptive":
                self._lr.copy_(adapt_learning_rate(self._lr, kl.detach(), cfg.desired_kl))
            surrogate = surrogate_loss(batch["advantages"], log_prob, batch["log_prob"], cfg.clip_param)
            v_loss = value_loss(values, batch["values"], batch["returns"], cfg.clip_param, cfg.use_clipped_value_loss)
            loss = surrogate + cfg.value_loss_coef * v_loss - cfg.entropy_coef * entropy
            self.optimizer.zero_grad(set_to_none=True)
            loss.backward()
            grad_norm = nn.utils.clip_grad_norm_(self.policy.parameters(), cfg.max_grad_norm)
            finite &= torch.isfinite(loss.detach()) & torch.isfinite(grad_norm)
            self.optimizer.step()
            totals += torch.stack([surrogate.detach(), v_loss.detach(), entropy.detach(), kl.detach()])
            n += 1
        self.storage.clear()
        logged = torch.cat([totals / n, self._lr.reshape(1), self.policy.action_std.detach().mean().reshape(1),
                            finite.reshape(1)])
        s, v, e, k, lr, std, ok = logged.tolist()  # the update's one host read
        return UpdateStats(s, v, e, k, lr, std, finite=ok == 1.0)
