"""PPO with a fixed regularization coefficient: the baseline N-P3O is compared with, the paper's PPO-1.0
and PPO-1.5 (`--stage adapt --algorithm ppo_fixed --ppo-fixed.cost-coefficient 1.5`).

It adapts the same student from the same warm start as N-P3O (`np3o.py`: the student on its history,
a value critic on the privileged state, the critic warm-up), with no cost critic and no constraint:
N-P3O's objective and cost fold into one reward, r = objective - beta * cost = task + survival + beta *
penalties (beta = 1: the task's own reward), clipped at zero where the task clips its own
(`task.only_positive_rewards`: the chase task, whose gait pays more in penalties than it earns on many
steps; unclipped, falling early would pay). The update is PPO's (`ppo.py`: its minibatch loop, clipped
surrogate, KL rule on the student's rate, the critic at its own); the log keeps the measured cost per
step beside N-P3O's.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from pathlib import Path

import torch
from torch import nn

from warpkick.common import distributed
from warpkick.common.cost import objective_and_cost, survival_per_step
from warpkick.common.policy import start_std
from warpkick.config import PPOConfig, PPOFixedConfig, StageConfig, WarmStartConfig
from warpkick.learn.algorithms.np3o import (
    NP3O,
    StudentRefinement,
    ablation_note,
    refinement_problems,
    refinement_storage,
    student_and_critic,
)
from warpkick.learn.algorithms.ppo import (
    CriticWarmup,
    KLRate,
    Learners,
    minibatch_epochs,
    policy_summary,
    policy_surrogate,
    value_loss,
)
from warpkick.learn.graphs import GraphedSteps
from warpkick.learn.storage import RolloutStorage, set_zero_frames
from warpkick.stages import Stage

ABLATION_OPTIONS = {1.0: "--ppo-1-0", 1.5: "--ppo-1-5"}
"""The ablation command's option for a run at each of the paper's coefficients."""


def folded_reward(objective: torch.Tensor, cost: torch.Tensor, coefficient: float, clip: bool) -> torch.Tensor:
    """objective - coefficient * cost, clipped at zero with `clip` (the task clips its own reward)."""
    reward = objective - coefficient * cost
    return reward.clamp(min=0.0) if clip else reward


@dataclasses.dataclass
class UpdateStats:
    surrogate: float
    value: float
    entropy: float
    kl: float
    learning_rate: float
    action_std: float
    cost_per_step: float
    """The rollout's measured mean regularization cost per step (N-P3O's cost, here in the reward)."""
    critic_warmup: bool
    """This update trained the critic alone (`warm_start.critic_warmup_iterations`)."""
    finite: bool

    def logged(self) -> dict[str, float]:
        return {"loss/surrogate": self.surrogate, "loss/value": self.value, "loss/entropy": self.entropy,
                "policy/kl": self.kl, "policy/learning_rate": self.learning_rate, "policy/action_std": self.action_std,
                "cost/per_step": self.cost_per_step, "train/critic_warmup": float(self.critic_warmup)}

    def summary(self) -> str:
        line = f"{policy_summary(self.action_std, self.learning_rate)} | cost {self.cost_per_step:.4f}"
        return line + (" | critic warm-up" if self.critic_warmup else "")


class PPOFixed(StudentRefinement):
    def __init__(self, policy: nn.Module, cfg: PPOFixedConfig, ppo: PPOConfig, storage: RolloutStorage,
                 groups: tuple[str, str] = ("teacher", "teacher"), normalizers: tuple[nn.Module, nn.Module] | None = None,
                 survival_reward: float = 0.0, warm_start: WarmStartConfig | None = None, clip_reward: bool = False,
                 graphs: GraphedSteps | None = None, rollout_graphs: GraphedSteps | None = None):
        """`policy`: distribution(actor observation), evaluate(critic observation) -> (B,), action_std;
        `groups`, `normalizers`, `survival_reward` and `warm_start` as N-P3O's; `clip_reward`: the folded
        reward is clipped at zero, as the task clips its own (`task.only_positive_rewards`); `graphs` and
        `rollout_graphs`: how the update's and the rollout's steps run."""
        self.policy, self.cfg, self.ppo, self.storage = policy, cfg, ppo, storage
        self.survival_reward, self.clip_reward = survival_reward, clip_reward
        self.actor_group, self.critic_group = groups
        self.normalizers = (nn.Identity(), nn.Identity()) if normalizers is None else normalizers
        self.normalizers[0].eval()
        self.warm_start = warm_start or WarmStartConfig()
        self.critic_warmup = CriticWarmup(self.warm_start.critic_warmup_iterations)
        self.rate = KLRate(ppo, storage.device)
        self.graphs = graphs or GraphedSteps(storage.device, enabled=False)
        self.rollout_graphs = rollout_graphs or GraphedSteps(storage.device, enabled=False)
        self.learners = Learners((policy,), (policy.critic,), self.rate, ppo.critic_learning_rate, self.graphs.enabled)
        self.optimizer = self.learners.optimizer
        self._cost_sum = torch.zeros((), device=storage.device)
        self._pending = None

    # --- built for a stage ---------------------------------------------------------------------------

    observation_groups = staticmethod(NP3O.observation_groups)

    @staticmethod
    def fields(groups: tuple[str, str], shapes: Mapping[str, tuple[int, ...]],
               num_actions: int) -> dict[str, tuple[int, ...]]:
        """What the storage keeps per step: the normalized observations under their groups' names."""
        return {**{g: tuple(shapes[g]) for g in dict.fromkeys(groups)}, "actions": (num_actions,), "log_prob": (),
                "mean": (num_actions,), "std": (num_actions,), "values": (), "rewards": (), "dones": ()}

    @classmethod
    def networks_for(cls, cfg: StageConfig, stage: Stage, dims: Mapping[str, tuple[int, ...]],
                     num_actions: int) -> dict:
        """N-P3O's networks without its cost critic: the student, the value critic and its normalizer."""
        return {k: v for k, v in NP3O.networks_for(cfg, stage, dims, num_actions).items() if k != "cost_critic"}

    @staticmethod
    def config_problems(cfg: StageConfig) -> list[str]:
        """What it cannot train with: no student to refine, a teacher's warm start, a negative coefficient."""
        problems = refinement_problems(cfg)
        if cfg.ppo_fixed.cost_coefficient < 0:
            problems.append(f"ppo_fixed.cost_coefficient must be >= 0, got {cfg.ppo_fixed.cost_coefficient}")
        if cfg.np3o.term_limits:
            problems.append(f"np3o.term_limits {dict(cfg.np3o.term_limits)} are N-P3O's constraints; PPO with a fixed "
                            "coefficient has none: drop them, or train --algorithm np3o")
        return problems

    fresh_on_warm_start = ("critic", "critic_normalizer")
    """Networks a warm start may lack (a distilled student has no critic): they start untrained."""

    @classmethod
    def build(cls, cfg: StageConfig, stage: Stage, dims: Mapping[str, tuple[int, ...]], num_actions: int,
              num_envs: int, device: torch.device) -> PPOFixed:
        """The student (with its frame normalizer), the critic on the privileged state and its normalizer,
        untrained: a warm start loads the student."""
        groups = cls.observation_groups(stage)
        cls.networks_for(cfg, stage, dims, num_actions)  # refuses an actor that is not a student
        policy, frame_normalizer, critic_normalizer = student_and_critic(cfg, groups, dims, num_actions, device)
        storage = refinement_storage(cfg, groups, cls.fields(groups, dims, num_actions), num_envs, device)
        return cls(policy, cfg.ppo_fixed, cfg.ppo, storage, groups, (frame_normalizer, critic_normalizer),
                   survival_per_step(cfg), cfg.warm_start, cfg.task.only_positive_rewards,
                   GraphedSteps(device, cfg.runner.update_graphs), GraphedSteps(device, cfg.runner.rollout_graphs))

    # --- the algorithm interface ---------------------------------------------------------------------

    def _store(self, inputs: dict[str, torch.Tensor]) -> None:
        objective, cost = objective_and_cost(inputs["task_reward"], inputs["regularization_reward"],
                                             self.survival_reward)
        reward = folded_reward(objective, cost, self.cfg.cost_coefficient, self.clip_reward)
        self._cost_sum += cost.sum()
        set_zero_frames(self.storage, self.normalizers[0], inputs[self.actor_group])
        bootstrap = self.ppo.gamma * inputs["values"] * inputs["time_out"].float()
        self.storage.write(**self._acted(inputs), rewards=reward + bootstrap, dones=inputs["done"].float())

    @torch.no_grad()
    def compute_returns(self, observations: Mapping[str, torch.Tensor]) -> None:
        self.normalizers[1].eval()  # the bootstrap observation does not update the statistics
        _, critic_obs = self._observe(observations)
        self.normalizers[1].train()
        self.storage.compute_returns(self.policy.evaluate(critic_obs), self.ppo.gamma, self.ppo.lam,
                                     self.ppo.normalize_advantage)

    def rollout_reward(self) -> torch.Tensor:
        return self.storage["rewards"].mean()

    def update(self) -> UpdateStats:
        """One PPO update; during the critic warm-up one of the critic alone, with the unclipped value loss
        (the clip holds a fitted critic near its old values, and a new one is far from the returns). The
        logged rate is the student's."""
        ppo = self.ppo
        warmup = self.critic_warmup.active

        def loss_of(batch: dict[str, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
            v_loss = value_loss(self.policy.evaluate(batch[self.critic_group]), batch["values"], batch["returns"],
                                ppo.clip_param, ppo.use_clipped_value_loss and not warmup)
            if warmup:
                none = torch.zeros((), device=v_loss.device)
                return ppo.value_loss_coef * v_loss, torch.stack([none, v_loss.detach(), none, none])
            surrogate, entropy, kl, _ = policy_surrogate(self.policy, batch[self.actor_group], batch, ppo, self.rate)
            loss = surrogate + ppo.value_loss_coef * v_loss - ppo.entropy_coef * entropy
            return loss, torch.stack([surrogate, v_loss, entropy, kl]).detach()

        names = (*self._observed, "actions", "log_prob", "mean", "std", "values", "returns", "advantages")
        means, finite = minibatch_epochs(self.storage, names, ppo, self.optimizer, (self.policy,), loss_of, 4,
                                         self.graphs, ("ppo_fixed", warmup))
        cost_per_step = self._cost_sum / (self.storage.num_steps * self.storage.num_envs)
        self._cost_sum.zero_()
        self.storage.clear()
        self.critic_warmup.updated()
        logged = distributed.mean(torch.cat([means, self.rate.tensor.reshape(1),
                                             self.policy.action_std.detach().mean().reshape(1),
                                             cost_per_step.reshape(1), finite.reshape(1).float()]))
        s, v, e, k, lr, std, cost, ok = logged.tolist()  # the update's one host read
        return UpdateStats(s, v, e, k, lr, std, cost, warmup, finite=ok == 1.0)

    def closing_note(self, cfg: StageConfig, checkpoint: Path) -> str:
        """Where the adapted student goes next: beside N-P3O's in the ablation, at one of the paper's
        coefficients."""
        option = ABLATION_OPTIONS.get(self.cfg.cost_coefficient)
        if option is None:
            return (f"[{cfg.stage}] ppo_fixed.cost_coefficient {self.cfg.cost_coefficient:g} is none of the paper's "
                    "ablations (N-P3O, PPO-1.0, PPO-1.5): evaluate it with python -m warpkick.eval --noisy-perception")
        return ablation_note(cfg, checkpoint, option)

    def state_dict(self) -> dict:
        return {"policy": self.policy.state_dict(), "normalizer": self.normalizers[0].state_dict(),
                "critic_normalizer": self.normalizers[1].state_dict(), "optimizer": self.optimizer.state_dict(),
                "learning_rate": self.learning_rate, "critic_warmup_left": self.critic_warmup.left}

    def load_state_dict(self, state: dict, warm_start: bool = False) -> None:
        """A checkpoint's networks; with `warm_start` False (a resumed run) also the optimizer. A warm start
        from `distill` takes its student and frame normalizer at the configured learning rate and the std
        `warm_start.std_of` names (the critic is new: the warm-up trains it first); one from `adapt` (either
        algorithm's) the student, the critic and the normalizers, and keeps the learning rate it reached."""
        self.normalizers[0].load_state_dict(state["normalizer"])
        if "critic_normalizer" not in state:  # a distilled student: the critic is new
            self.policy.student.load_state_dict(state["policy"])
            with torch.no_grad():
                self.policy.student.log_std.copy_(start_std(state, self.warm_start.std_of).log())
            return
        self.policy.load_state_dict(state["policy"])
        self.normalizers[1].load_state_dict(state["critic_normalizer"])
        self.critic_warmup = CriticWarmup(state.get("critic_warmup_left", 0))
        if not warm_start:
            self.learners.load_state_dict(state["optimizer"])
        self.set_learning_rate(state["learning_rate"])
