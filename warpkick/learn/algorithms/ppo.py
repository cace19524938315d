"""PPO (Schulman et al. 2017) as rsl_rl implements it, reading top to bottom: the teachers' algorithm.

act -> (env step) -> process_env_step, for `steps_per_env` steps; then compute_returns and update
(the interface of `warpkick.learn.algorithms`). The actor and the critic read one observation group
(the stage's, `teacher`), normalized by the empirical normalizer, which learns during rollouts.
Time-outs are bootstrapped (r += gamma * V(s) on a time-out, rsl_rl's approximation), advantages are
normalized, the surrogate and the value loss are clipped, the learning rate follows the KL between the
old and new policy, gradients are clipped by norm.

The learning rate lives on the device as a 0-d tensor that the fused Adam step reads (`KLRate`): the KL
rule runs after every minibatch (as in rsl_rl) without a host read, so an update does not wait for the
GPU 20 times. N-P3O (`np3o.py`) shares this module's minibatch loop (`minibatch_epochs`), clipped
surrogate (`policy_surrogate`) and rate. The logged losses, rate and action std are read once per update, with a flag that every
minibatch's loss and gradient norm were finite (a non-finite one has already reached the parameters:
the caller must not keep them). Under torchrun (`warpkick.common.distributed`) the gradients are the
ranks' mean before each step, the KL rule reads the ranks' mean KL, and the logged values are the
ranks' means (the finite flag is 1 only when every rank's was).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Hashable, Mapping
from pathlib import Path

import torch
from torch import nn

from warpkick.common import distributed
from warpkick.common.checkpoint import CheckpointError
from warpkick.common.modules import ActorCritic, build_policy
from warpkick.common.policy import start_std
from warpkick.config import PPOConfig, StageConfig, WarmStartConfig
from warpkick.learn.algorithms.interface import EnvStep, RateFloor
from warpkick.learn.graphs import GraphedSteps
from warpkick.learn.storage import RolloutStorage
from warpkick.sim.t1 import JOINT_GROUPS, JOINT_NAMES
from warpkick.stages import Stage


def gaussian_kl(mu_old: torch.Tensor, std_old: torch.Tensor, mu: torch.Tensor, std: torch.Tensor) -> torch.Tensor:
    """KL(old || new) of diagonal Gaussians, summed over action dimensions."""
    return torch.sum(torch.log(std / std_old) + (std_old.square() + (mu_old - mu).square()) / (2.0 * std.square())
                     - 0.5, dim=-1)


def adapt_learning_rate(lr: torch.Tensor, kl: torch.Tensor, desired_kl: float,
                        bounds: tuple[float, float] = PPOConfig.learning_rate_bounds) -> torch.Tensor:
    """rsl_rl's rule: /1.5 when KL > 2 x target, x1.5 when KL < target / 2, kept within `bounds`."""
    lowered = torch.clamp(lr / 1.5, min=bounds[0])
    raised = torch.clamp(lr * 1.5, max=bounds[1])
    return torch.where(kl > 2.0 * desired_kl, lowered, torch.where((kl > 0.0) & (kl < 0.5 * desired_kl), raised, lr))


class KLRate:
    """The policy's learning rate on the device (a 0-d tensor that a fused Adam step reads) and, with the
    adaptive schedule, rsl_rl's KL rule moving it after every minibatch without a host read."""

    def __init__(self, cfg: PPOConfig, device: torch.device):
        self.tensor = torch.tensor(cfg.learning_rate, device=device)
        self.adaptive, self.desired_kl, self.bounds = cfg.schedule == "adaptive", cfg.desired_kl, cfg.learning_rate_bounds

    def follow(self, kl: torch.Tensor) -> None:
        if self.adaptive:
            self.tensor.copy_(adapt_learning_rate(self.tensor, kl, self.desired_kl, self.bounds))

    @property
    def floor(self) -> RateFloor | None:
        if not self.adaptive:
            return None
        return RateFloor(self.bounds[0], "the KL rule", f"target KL {self.desired_kl:g}; the rule lowers the rate "
                         "while the KL exceeds twice the target: even the smallest steps move the policy about as far "
                         "as the target allows")


class Learners:
    """Adam over a learner's networks: the policy at the KL rule's rate and the critics at their own fixed
    rate (`ppo.critic_learning_rate` > 0, two parameter groups), or everything at the policy's rate in one
    group (0: rsl_rl's optimizer)."""

    def __init__(self, modules: tuple[nn.Module, ...], critics: tuple[nn.Module, ...], rate: KLRate,
                 critic_learning_rate: float, capturable: bool = False):
        """`capturable`: the steps are captured in CUDA graphs (`learn.graphs`)."""
        params = [p for module in modules for p in module.parameters()]
        self.modules = modules
        self.rate = rate
        self.critic_rate = None if critic_learning_rate == 0 else torch.tensor(critic_learning_rate,
                                                                              device=rate.tensor.device)
        if self.critic_rate is None:
            self.optimizer = torch.optim.Adam(params, lr=rate.tensor, fused=True, capturable=capturable)
            return
        critic_ids = {id(p) for critic in critics for p in critic.parameters()}
        groups = [{"params": [p for p in params if id(p) not in critic_ids], "lr": rate.tensor},
                  {"params": [p for p in params if id(p) in critic_ids], "lr": self.critic_rate}]
        self.optimizer = torch.optim.Adam(groups, lr=rate.tensor, fused=True, capturable=capturable)

    def reset_rates(self) -> None:
        """Point the groups at the rate tensors again (a loaded optimizer state brings the saved rates)."""
        rates = (self.rate.tensor,) if self.critic_rate is None else (self.rate.tensor, self.critic_rate)
        for group, rate in zip(self.optimizer.param_groups, rates):
            group["lr"] = rate

    def load_state_dict(self, state: dict, path: str = "the checkpoint") -> None:
        """The optimizer state of a resumed run; one of the other kind (a shared rate against the critics' own)
        is refused with what to do."""
        saved, here = len(state["param_groups"]), len(self.optimizer.param_groups)
        if saved != here:
            had = "its own critic rate" if saved == 2 else "one rate for policy and critic"
            raise CheckpointError(f"{path} was trained with {had} (ppo.critic_learning_rate), this run with the other: "
                                  "resume with the checkpoint's ppo.critic_learning_rate, or start a new run from it "
                                  "with --init")
        self.optimizer.load_state_dict(state)
        self.reset_rates()


def group_index(num_actions: int, device: torch.device) -> dict[str, torch.Tensor]:
    """Joint group -> the indices of its joints' actions (none for a policy that does not drive the T1's joints)."""
    if num_actions != len(JOINT_NAMES):
        return {}
    return {g: torch.tensor([JOINT_NAMES.index(n) for n in names], device=device) for g, names in JOINT_GROUPS.items()}


def warm_start_log_std(ckpt: dict, cfg: WarmStartConfig) -> torch.Tensor:
    """The log-std a warm start from `ckpt` samples with: the inherited one (or `std_of`'s), scaled per joint
    group, raised to the floor."""
    log_std = start_std(ckpt, cfg.std_of).log()
    scale = torch.ones_like(log_std)
    index_of = group_index(len(log_std), log_std.device)
    if cfg.scales_std and not index_of:
        raise ValueError(f"warm_start.std_scale names joint groups, and this policy has {len(log_std)} actions, not "
                         f"the T1's {len(JOINT_NAMES)} joints")
    for group, index in index_of.items():
        scale[index] = cfg.std_scale.get(group, 1.0)
    return torch.log(torch.clamp(log_std.exp() * scale, min=cfg.std_min))


class CriticWarmup:
    """The updates that train the critics alone at a warm start (`warm_start.critic_warmup_iterations`)."""

    def __init__(self, left: int = 0):
        self.left = left

    @property
    def active(self) -> bool:
        return self.left > 0

    def updated(self) -> None:
        self.left = max(0, self.left - 1)


def surrogate_loss(advantages, log_prob, old_log_prob, clip: float) -> torch.Tensor:
    ratio = torch.exp(log_prob - old_log_prob)
    return torch.max(-advantages * ratio, -advantages * torch.clamp(ratio, 1.0 - clip, 1.0 + clip)).mean()


def value_loss(values, old_values, returns, clip: float, clipped: bool) -> torch.Tensor:
    if not clipped:
        return (returns - values).square().mean()
    values_clipped = old_values + (values - old_values).clamp(-clip, clip)
    return torch.max((values - returns).square(), (values_clipped - returns).square()).mean()


def gradient_step(optimizer: torch.optim.Optimizer, loss: torch.Tensor, modules: tuple[nn.Module, ...],
                  max_grad_norm: float) -> torch.Tensor:
    """One optimizer step on `loss` (every learner's): gradients averaged over the ranks under torchrun,
    each module's clipped by norm on its own. Returns whether the loss and every gradient norm were finite
    (a device bool, read with the update's statistics)."""
    optimizer.zero_grad(set_to_none=True)
    loss.backward()
    distributed.average_gradients([p for module in modules for p in module.parameters()])
    finite = torch.isfinite(loss.detach())
    for module in modules:
        finite = finite & torch.isfinite(nn.utils.clip_grad_norm_(module.parameters(), max_grad_norm))
    optimizer.step()
    return finite


def policy_surrogate(policy: nn.Module, obs: torch.Tensor, batch: dict[str, torch.Tensor], cfg: PPOConfig,
                     rate: KLRate) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """A minibatch's clipped surrogate, entropy, KL from the rollout's policy (the ranks' mean, which the KL
    rule follows) and log-probabilities of the rollout's actions."""
    dist = policy.distribution(obs)
    log_prob = dist.log_prob(batch["actions"]).sum(-1)
    entropy = dist.entropy().sum(-1).mean()
    kl = distributed.mean(gaussian_kl(batch["mean"], batch["std"], dist.mean, dist.stddev).mean())
    rate.follow(kl.detach())
    return surrogate_loss(batch["advantages"], log_prob, batch["log_prob"], cfg.clip_param), entropy, kl, log_prob


def minibatch_epochs(storage: RolloutStorage, names: tuple[str, ...], cfg: PPOConfig, optimizer: torch.optim.Optimizer,
                     modules: tuple[nn.Module, ...],
                     loss_of: Callable[[dict[str, torch.Tensor]], tuple[torch.Tensor, torch.Tensor]],
                     parts: int, graphs: GraphedSteps | None = None, key: Hashable = "") -> tuple[torch.Tensor, torch.Tensor]:
    """PPO's update loop: `num_learning_epochs` passes over the rollout in `num_mini_batches` minibatches of
    `names`, a gradient step on each minibatch's `loss_of(batch)` -> (loss, its `parts` logged parts), each
    a replay of the `graphs` step of `key` where given. Returns the parts' means and whether every loss and
    gradient norm was finite (device tensors)."""
    graphs = graphs or GraphedSteps(storage.device, enabled=False)
    totals, finite = graphs.accumulators(key, parts)

    def step(inputs: dict[str, torch.Tensor]) -> None:
        loss, logged = loss_of(storage.gather(names, inputs))
        finite.logical_and_(gradient_step(optimizer, loss, modules, cfg.max_grad_norm))
        totals.add_(logged)

    n = 0
    for inputs in storage.index_batches(names, cfg.num_mini_batches, cfg.num_learning_epochs):
        graphs.run(key, step, inputs)
        n += 1
    return totals / n, finite.clone()


def policy_summary(action_std: float, learning_rate: float) -> str:
    return f"std {action_std:.2f} lr {learning_rate:.1e}"


@dataclasses.dataclass
class UpdateStats:
    surrogate: float
    value: float
    entropy: float
    kl: float
    learning_rate: float
    action_std: float
    group_std: dict[str, float]
    """The mean action std of each joint group (`sim.t1.JOINT_GROUPS`)."""
    critic_warmup: bool
    """This update trained the critic alone (`warm_start.critic_warmup_iterations`)."""
    finite: bool

    def logged(self) -> dict[str, float]:
        return {"loss/surrogate": self.surrogate, "loss/value": self.value, "loss/entropy": self.entropy,
                "policy/kl": self.kl, "policy/learning_rate": self.learning_rate, "policy/action_std": self.action_std,
                **{f"policy/action_std/{g}": v for g, v in self.group_std.items()},
                "train/critic_warmup": float(self.critic_warmup)}

    def summary(self) -> str:
        return policy_summary(self.action_std, self.learning_rate) + (" | critic warm-up" if self.critic_warmup else "")


def network(group: str, input_shape: tuple[int, ...], hidden: tuple[int, ...], outputs: int) -> dict:
    return {"input": group, "input_shape": list(input_shape), "hidden": list(hidden), "output_shape": [outputs]}


class KLRateLearning:
    """The learning-rate side of the algorithm interface for a learner whose policy learns at a `KLRate`
    (`self.rate`) through `Learners` (`self.learners`): PPO's, N-P3O's and PPO-fixed's."""

    rate: KLRate
    learners: Learners

    @property
    def learning_rate(self) -> float:
        return float(self.rate.tensor)

    @property
    def learning_rate_floor(self) -> RateFloor | None:
        return self.rate.floor

    def set_learning_rate(self, value: float) -> None:
        """Set the policy's rate (critics with a rate of their own, `ppo.critic_learning_rate`, keep it)."""
        self.rate.tensor.fill_(value)
        self.learners.reset_rates()


class PPO(KLRateLearning):
    def __init__(self, policy: ActorCritic, cfg: PPOConfig, storage: RolloutStorage,
                 normalizer: nn.Module | None = None, group: str = "teacher", stage: str = "",
                 warm_start: WarmStartConfig | None = None, graphs: GraphedSteps | None = None,
                 rollout_graphs: GraphedSteps | None = None):
        """`stage`: the stage it trains, and `warm_start` what a warm start from another stage's checkpoint
        does (`load_state_dict`); `graphs` and `rollout_graphs`: how the update's and the rollout's steps run."""
        self.policy = policy
        self.cfg = cfg
        self.storage = storage
        self.normalizer = nn.Identity() if normalizer is None else normalizer
        self.group = group
        self.stage, self.warm_start = stage, warm_start or WarmStartConfig()
        self.rate = KLRate(cfg, storage.device)
        self.graphs = graphs or GraphedSteps(storage.device, enabled=False)
        self.rollout_graphs = rollout_graphs or GraphedSteps(storage.device, enabled=False)
        self.learners = Learners((policy,), (policy.critic,), self.rate, cfg.critic_learning_rate,
                                 self.graphs.enabled)
        self.optimizer = self.learners.optimizer
        self.critic_warmup = CriticWarmup()
        self.group_index = group_index(len(policy.log_std), storage.device)
        self._pending: dict[str, torch.Tensor] | None = None

    # --- built for a stage ---------------------------------------------------------------------------

    @staticmethod
    def observation_group(stage: Stage) -> str:
        group = stage.observations.get("actor")
        if group is None or stage.observations.get("critic") != group:
            raise ValueError(f"PPO reads one observation group with its actor and critic; stage {stage.name!r} "
                             f"gives {stage.observations}")
        return group

    @staticmethod
    def fields(group: str, input_shape: tuple[int, ...], num_actions: int) -> dict[str, tuple[int, ...]]:
        """What the storage keeps per step (the normalized observation, under its group's name)."""
        return {group: input_shape, "actions": (num_actions,), "log_prob": (), "mean": (num_actions,),
                "std": (num_actions,), "values": (), "rewards": (), "dones": ()}

    @classmethod
    def networks_for(cls, cfg: StageConfig, stage: Stage, dims: Mapping[str, tuple[int, ...]],
                     num_actions: int) -> dict:
        group = cls.observation_group(stage)
        out = {"actor": network(group, dims[group], cfg.ppo.actor_hidden, num_actions),
               "critic": network(group, dims[group], cfg.ppo.critic_hidden, 1)}
        if cfg.ppo.normalize_observations:
            out["normalizer"] = {"input": group, "input_shape": list(dims[group])}
        return out

    fresh_on_warm_start: tuple[str, ...] = ()

    @classmethod
    def build(cls, cfg: StageConfig, stage: Stage, dims: Mapping[str, tuple[int, ...]], num_actions: int,
              num_envs: int, device: torch.device) -> PPO:
        group = cls.observation_group(stage)
        (dim,) = dims[group]
        policy, normalizer = build_policy(cfg, dim, num_actions)
        policy.to(device)
        normalizer.to(device)
        storage = RolloutStorage(cfg.runner.steps_per_env, num_envs, cls.fields(group, (dim,), num_actions), device)
        return cls(policy, cfg.ppo, storage, normalizer, group, cfg.stage, cfg.warm_start,
                   GraphedSteps(device, cfg.runner.update_graphs), GraphedSteps(device, cfg.runner.rollout_graphs))

    # --- the algorithm interface ---------------------------------------------------------------------

    @torch.no_grad()
    def act(self, observations: Mapping[str, torch.Tensor]) -> torch.Tensor:
        obs = observations[self.group]
        noise = self.rollout_graphs.draws("noise", tuple(self.storage["actions"].shape[1:]))
        self._pending = self.rollout_graphs.run(("act", self.storage.step), self._act,
                                                fixed={"obs": obs, "noise": noise})
        return self._pending["actions"]

    def _act(self, inputs: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        obs = self.normalizer(inputs["obs"])
        dist = self.policy.distribution(obs)
        actions = dist.loc + dist.scale * inputs["noise"]
        return {self.group: obs, "actions": actions, "log_prob": dist.log_prob(actions).sum(-1), "mean": dist.mean,
                "std": dist.stddev, "values": self.policy.evaluate(obs)}

    @torch.no_grad()
    def process_env_step(self, step: EnvStep) -> None:
        self.rollout_graphs.run(("store", self.storage.step), self._store, fixed={**self._pending, **step.tensors()})
        self.storage.step += 1
        self._pending = None

    def _store(self, inputs: dict[str, torch.Tensor]) -> None:
        acted = {name: inputs[name] for name in (self.group, "actions", "log_prob", "mean", "std", "values")}
        rewards = inputs["reward"] + self.cfg.gamma * inputs["values"] * inputs["time_out"].float()
        self.storage.write(**acted, rewards=rewards, dones=inputs["done"].float())

    @torch.no_grad()
    def compute_returns(self, observations: Mapping[str, torch.Tensor]) -> None:
        self.normalizer.eval()  # the bootstrap observation does not update the statistics
        last = self.normalizer(observations[self.group])
        self.normalizer.train()
        last_values = self.policy.evaluate(last)
        self.storage.compute_returns(last_values, self.cfg.gamma, self.cfg.lam, self.cfg.normalize_advantage)

    def rollout_reward(self) -> torch.Tensor:
        return self.storage["rewards"].mean()

    def update(self) -> UpdateStats:
        """One PPO update; during the critic warm-up one of the critic alone, with the unclipped value loss
        (the clip holds a fitted critic near its old values, and this one is far from the new returns)."""
        cfg = self.cfg
        warmup = self.critic_warmup.active

        def loss_of(batch: dict[str, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
            obs = batch[self.group]
            v_loss = value_loss(self.policy.evaluate(obs), batch["values"], batch["returns"], cfg.clip_param,
                                cfg.use_clipped_value_loss and not warmup)
            if warmup:
                none = torch.zeros((), device=v_loss.device)
                return cfg.value_loss_coef * v_loss, torch.stack([none, v_loss.detach(), none, none])
            surrogate, entropy, kl, _ = policy_surrogate(self.policy, obs, batch, cfg, self.rate)
            loss = surrogate + cfg.value_loss_coef * v_loss - cfg.entropy_coef * entropy
            return loss, torch.stack([surrogate, v_loss, entropy, kl]).detach()

        names = (self.group, "actions", "log_prob", "mean", "std", "values", "returns", "advantages")
        means, finite = minibatch_epochs(self.storage, names, cfg, self.optimizer, (self.policy,), loss_of, 4,
                                         self.graphs, ("ppo", warmup))
        self.storage.clear()
        self.critic_warmup.updated()
        std = self.policy.action_std.detach()
        group_std = [std[index].mean().reshape(1) for index in self.group_index.values()]
        logged = distributed.mean(torch.cat([means, self.rate.tensor.reshape(1), std.mean().reshape(1), *group_std,
                                             finite.reshape(1)]))
        s, v, e, k, lr, mean_std, *groups, ok = logged.tolist()  # the update's one host read
        return UpdateStats(s, v, e, k, lr, mean_std, dict(zip(self.group_index, groups)), warmup, finite=ok == 1.0)

    def closing_note(self, cfg: StageConfig, checkpoint: Path) -> str:
        """None of its own: a teacher's run ends with the runner's note on how far it trained."""
        return ""

    def state_dict(self) -> dict:
        return {"policy": self.policy.state_dict(), "normalizer": self.normalizer.state_dict(),
                "optimizer": self.optimizer.state_dict(), "learning_rate": self.learning_rate,
                "critic_warmup_left": self.critic_warmup.left}

    def load_state_dict(self, state: dict, warm_start: bool = False) -> None:
        """A checkpoint's networks, and with `warm_start` False its optimizer too (a resumed run, which goes
        on with the rest of its critic warm-up). A warm start continues from the rate the checkpoint's KL
        rule reached (the default 1e-3 would take a few large steps before the rule brings it down, enough
        to unlearn the gait that is being warm-started); from another stage's checkpoint it then does what
        `warm_start` says: its std scaled and floored, its rate, the critic warm-up."""
        self.policy.load_state_dict(state["policy"])
        self.normalizer.load_state_dict(state["normalizer"])
        rate = state["learning_rate"]
        if not warm_start:
            self.learners.load_state_dict(state["optimizer"])
            self.critic_warmup = CriticWarmup(state.get("critic_warmup_left", 0))
        elif state.get("stage") != self.stage:
            w = self.warm_start
            with torch.no_grad():
                self.policy.log_std.copy_(warm_start_log_std(state, w))
            rate = w.learning_rate or rate
            self.critic_warmup = CriticWarmup(w.critic_warmup_iterations)
        self.set_learning_rate(rate)
