"""N-P3O (Lee et al. 2023): PPO on the task objective with the regularization cost constrained to a
per-step limit h instead of weighted; the `adapt` stage's algorithm. Per minibatch:

    loss = L_clip(A)                                                        PPO's clipped surrogate
         + kappa * sum_k ReLU( mean max(r Â_k, clip(r) Â_k) + v_k )         pessimistic cost surrogate
         + c_V L_V + c_C L_VC - c_H H                                       value losses, entropy
    v_k  = ((1 - gamma) J_k - h_k + mu_k) / sigma_k

with Â the cost advantages normalized over the rollout (mean mu, std sigma), J the mean cost return and
kappa warmed up linearly. The objective is the task reward plus the survival bonus, the cost (channel 0,
limit h) the other regularization terms; `np3o.term_limits` adds a channel per term (or ratio of terms) it
names. The actor is the distilled student, the value and cost critics read the privileged state and are
fitted alone first (`warm_start.critic_warmup_iterations`); the cost critic predicts a per-step cost,
(1 - gamma) V_C. It shares PPO's minibatch loop, surrogate and KL rate (`ppo.py`). The
derivation, the differences from the rsl_rl-based port it follows and why survival is in the objective:
docs/adaptation.md.
"""

from __future__ import annotations

import dataclasses
import json
import shlex
from collections.abc import Mapping
from pathlib import Path

import torch
import torch.nn.functional as F
from torch import nn

from warpkick import stages
from warpkick.common import distributed
from warpkick.common.checkpoint import student_networks
from warpkick.common.cost import comparable, cost_settings, objective_and_cost, survival_per_step
from warpkick.common.modules import EmpiricalNormalization, StudentActorCritic, build_student, mlp
from warpkick.common.policy import start_std
from warpkick.config import NP3OConfig, PPOConfig, StageConfig, WarmStartConfig
from warpkick.kernels import rewards
from warpkick.learn.algorithms.interface import EnvStep
from warpkick.learn.algorithms.ppo import (
    CriticWarmup,
    KLRate,
    KLRateLearning,
    Learners,
    minibatch_epochs,
    network,
    policy_summary,
    policy_surrogate,
    value_loss,
)
from warpkick.learn.graphs import GraphedSteps
from warpkick.learn.storage import RolloutStorage, set_zero_frames
from warpkick.stages import Stage

def cost_channels(cfg: NP3OConfig) -> tuple[str, ...]:
    """The cost channels N-P3O constrains: the regularization cost ('regularization', limit h), then each
    term of `term_limits` (its raw value, limit its own)."""
    return ("regularization", *cfg.term_limits)


def term_limit_terms(name: str) -> tuple[str, str | None]:
    """A `np3o.term_limits` name's terms: 'A' (A per step) -> (A, None); 'A/B' (A's mean over the steps, each
    weighted by B: sum A / sum B) -> (A, B)."""
    term, _, over = name.partition("/")
    return term, over or None


def term_limit_problems(cfg: NP3OConfig) -> list[str]:
    """Terms of `np3o.term_limits` that are not reward-table terms, or limits that are not > 0."""
    named = {term for name in cfg.term_limits for term in term_limit_terms(name) if term is not None}
    unknown = sorted(named - set(rewards.TERM_NAMES))
    problems = [(f"np3o.term_limits names {unknown}, not reward-table terms (give NAME or NAME/OVER); the table "
                 f"has: {', '.join(rewards.TERM_NAMES)}")] if unknown else []
    bad = {name: limit for name, limit in cfg.term_limits.items() if not limit > 0}
    if bad:
        problems.append(f"np3o.term_limits must be per-step values > 0, got {bad}")
    return problems


class TermChannels:
    """The `np3o.term_limits` channels' costs from the env's raw reward terms. 'A' limit L: cost A, held at
    or under L per step. 'A/B' limit L: cost A - L B, held at or under 0, which is sum A / sum B <= L (the
    mean of A over the steps B marks, e.g. the power over the steps near the ball, however many those are).
    Each is scaled by h / L: a channel at its limit costs h (a plain one) or 0 (a ratio), and moves at h's
    scale, where the critic and the value clip work."""

    def __init__(self, cfg: NP3OConfig, device: torch.device):
        terms = [term_limit_terms(name) for name in cfg.term_limits]
        limits = torch.tensor(list(cfg.term_limits.values()), device=device, dtype=torch.float32)
        ratio = torch.tensor([over is not None for _, over in terms], device=device, dtype=torch.bool)
        self.numerators = torch.tensor([rewards.TERM_NAMES.index(a) for a, _ in terms], device=device, dtype=torch.long)
        self.denominators = torch.tensor([rewards.TERM_NAMES.index(b) if b else 0 for _, b in terms], device=device,
                                         dtype=torch.long)
        self.ratio, self.term_limits = ratio, limits
        self.scale = cfg.cost_limit / limits
        self.denominator_weight = torch.where(ratio, limits, 0.0)
        self.channel_limits = torch.where(ratio, 0.0, cfg.cost_limit)
        """The constraint's h of each channel: h for a plain term, 0 for a ratio."""
        self.denominator_sum = torch.zeros(len(terms), device=device)

    def costs(self, reward_terms: torch.Tensor) -> torch.Tensor:
        """(N, K') scaled costs of a step's raw terms (N, terms); adds the ratios' denominators to their sums."""
        denominators = reward_terms.index_select(1, self.denominators)
        self.denominator_sum += denominators.sum(0)
        numerators = reward_terms.index_select(1, self.numerators)
        return (numerators - self.denominator_weight * denominators) * self.scale

    def in_units(self, per_step_costs: torch.Tensor, steps: int) -> torch.Tensor:
        """Scaled per-step costs (..., K') in the terms' units: A per step, or for a ratio the mean of A over
        B (sum A / sum B) of the rollout's steps, its value where the cost is 0 the limit; NaN where no step of
        the rollout had B (no mean to give)."""
        raw = per_step_costs / self.scale
        denominator = self.denominator_sum / steps
        over = torch.where(denominator > 0, raw / denominator.clamp_min(1e-30) + self.term_limits, torch.nan)
        return torch.where(self.ratio, over, raw)

    def cleared(self) -> None:
        self.denominator_sum.zero_()


@dataclasses.dataclass(frozen=True)
class TermCost:
    """One `np3o.term_limits` channel's rollout, in its term's units (r per step)."""

    name: str
    per_step: float
    estimate: float
    """(1 - gamma) J of the channel, the value its constraint compares with the limit."""
    limit: float
    active: bool

    def logged(self) -> dict[str, float]:
        key = f"cost/{self.name}"
        return {f"{key}/per_step": self.per_step, f"{key}/estimate": self.estimate, f"{key}/limit": self.limit,
                f"{key}/active": float(self.active)}

    def summary(self) -> str:
        return f"{self.name} {self.per_step:.4g} est {self.estimate:.4g} h {self.limit:.4g} " \
               f"{'active' if self.active else 'inactive'}"


def _describe(settings: dict, keys: list[str]) -> str:
    return ", ".join(f"{k} {settings[k]}" for k in keys)


def _stds(std: torch.Tensor) -> str:
    low, high = std.min().item(), std.max().item()
    if high - low <= 1e-3 * high:
        return f"std {low:.4g}"
    return f"std {std.mean().item():.4g} (per joint {low:.4g}-{high:.4g})"


def _measured_record(cfg: StageConfig) -> tuple[Path, dict] | None:
    """The measured limit's record (path, content) for this run's task where it constrains its cost by it,
    else None."""
    n, path = cfg.np3o, stages.measured_record(cfg, "np3o.cost_limit")
    if path is None or not path.is_file():
        return None
    record = json.loads(path.read_text())
    return (path, record) if n.cost_limit_source == record["source"] else None


def refinement_problems(cfg: StageConfig) -> list[str]:
    """What no adaptation of a student can train with: no student to refine, or a teacher's warm start
    (the adapt stage samples at the std its cost limit was measured at, from ppo.learning_rate)."""
    problems = []
    if not (cfg.runner.init or cfg.runner.resume):
        problems.append(f"stage {cfg.stage!r} refines a distilled student: give --init CKPT (a distill checkpoint) "
                        "or --resume an adapt run")
    w = cfg.warm_start
    if w.scales_std or w.std_min or w.learning_rate:
        problems.append("warm_start.std_scale, std_min and learning_rate are PPO's: an adaptation starts a student "
                        "at the std warm_start.std_of names (its cost limit's), from ppo.learning_rate")
    return problems


def new_cost_critic(critic_dim: int, hidden: tuple[int, ...], channels: int = 1) -> nn.Sequential:
    """The cost critic, (B, critic_dim) -> (1 - gamma) V_C (B, K): a per-step cost per channel, whose level
    the constraint reads (J_C, mu) and which a new critic reaches in a few updates. Its output layer starts
    at zero: no cost, where a random layer's output would be read as 1 / (1 - gamma) steps of it."""
    critic = mlp(critic_dim, hidden, channels)
    nn.init.zeros_(critic[-1].weight)
    nn.init.zeros_(critic[-1].bias)
    return critic


def kappa_at(update: int, cfg: NP3OConfig) -> float:
    """The penalty coefficient of the `update`-th update (from 0): the linear warm-up, then `kappa`."""
    if cfg.kappa_warmup_iterations == 0:
        return cfg.kappa
    return cfg.kappa_initial + (cfg.kappa - cfg.kappa_initial) * min(1.0, update / cfg.kappa_warmup_iterations)


def normalized_costs(cost_advantages: torch.Tensor, cost_returns: torch.Tensor, limits: torch.Tensor,
                     gamma: float) -> tuple[torch.Tensor, torch.Tensor]:
    """The cost advantages normalized per channel over the rollout, (T, N, K), and each channel's
    violation in that scale, ((1 - gamma) J - h + mu) / sigma, (K,): J the mean cost return."""
    flat_adv, flat_ret = cost_advantages.flatten(0, 1), cost_returns.flatten(0, 1)
    mu, sigma = flat_adv.mean(0), flat_adv.std(0) + 1e-8
    violation = ((1.0 - gamma) * flat_ret.mean(0) - limits + mu) / sigma
    return (cost_advantages - mu) / sigma, violation


def cost_surrogate(cost_advantages: torch.Tensor, log_prob: torch.Tensor, old_log_prob: torch.Tensor,
                   clip: float) -> torch.Tensor:
    """Per channel (K,): the minibatch mean of max(r Â, clip(r) Â), the pessimistic side for a cost."""
    ratio = torch.exp(log_prob - old_log_prob)[:, None]
    return torch.max(cost_advantages * ratio, cost_advantages * ratio.clamp(1.0 - clip, 1.0 + clip)).mean(0)


def constraint_penalty(surrogate: torch.Tensor, violation: torch.Tensor, kappa: float | torch.Tensor) -> torch.Tensor:
    """kappa * sum_k ReLU(cost surrogate_k + violation_k): zero while every constraint's surrogate holds."""
    return kappa * F.relu(surrogate + violation).sum()


def ablation_note(cfg: StageConfig, checkpoint: Path, option: str) -> str:
    """Where a student adapted by a method of the ablation goes next (`option`: its row's, '--np3o')."""
    task = cfg.dagger.task or "kick"
    tables = "the paper's ablation tables" if task == "kick" else f"the {task} ablation"
    return (f"[{cfg.stage}] next: {tables}, python -m warpkick.eval.ablation --task {task} {option} "
            f"{checkpoint} --before {cfg.runner.init or '<the distilled student>'} (with the other methods' runs "
            f"and --teacher <the {task} teacher>)")


@dataclasses.dataclass
class UpdateStats:
    surrogate: float
    value: float
    cost_value: float
    penalty: float
    entropy: float
    kl: float
    learning_rate: float
    action_std: float
    kappa: float
    cost_per_step: float
    """The rollout's measured mean cost per step (channel 0)."""
    cost_estimate: float
    """(1 - gamma) J_C, the per-step cost the constraint compares with h: J_C the mean cost lambda-return,
    which bootstraps through the cost critic (channel 0)."""
    cost_critic: float
    """(1 - gamma) x the cost critic's mean prediction over the rollout (channel 0)."""
    cost_advantage_mean: float
    """mu, the mean cost advantage (return units; channel 0): about 0 for a critic that fits, and part of
    the violation."""
    active: bool
    """The constraint pushes: its normalized violation is > 0, so the penalty is not zero at r = 1."""
    limit: float
    """h (channel 0)."""
    critic_warmup: bool
    """This update trained the critics alone (`warm_start.critic_warmup_iterations`)."""
    finite: bool
    term_costs: tuple[TermCost, ...] = ()
    """The `np3o.term_limits` channels."""

    def logged(self) -> dict[str, float]:
        out = {"loss/surrogate": self.surrogate, "loss/value": self.value, "loss/cost_value": self.cost_value,
               "loss/cost_penalty": self.penalty, "loss/entropy": self.entropy, "policy/kl": self.kl,
               "policy/learning_rate": self.learning_rate, "policy/action_std": self.action_std,
               "cost/kappa": self.kappa, "cost/per_step": self.cost_per_step, "cost/estimate": self.cost_estimate,
               "cost/critic": self.cost_critic, "cost/advantage_mean": self.cost_advantage_mean,
               "train/critic_warmup": float(self.critic_warmup), "cost/limit": self.limit,
               "cost/violation": self.cost_estimate - self.limit, "cost/active": float(self.active)}
        for term in self.term_costs:
            out.update(term.logged())
        return out

    def summary(self) -> str:
        """The rate and std; the cost measured per step, the constraint's estimate of it, the limit and
        whether the constraint pushes, the mean cost advantage (part of the violation; about 0 once the
        cost critic fits); and whether the update trained the critics alone."""
        line = f"{policy_summary(self.action_std, self.learning_rate)} | cost {self.cost_per_step:.4f} est " \
               f"{self.cost_estimate:.4f}"
        line += f" h {self.limit:.4f} {'active' if self.active else 'inactive'}"
        line += f" mu {self.cost_advantage_mean:+.3f}"
        line += "".join(f" | {term.summary()}" for term in self.term_costs)
        return line + (" | critic warm-up" if self.critic_warmup else "")


class StudentRefinement(KLRateLearning):
    """What the adapt stage's learners share (N-P3O and PPO with fixed coefficients): the student's rate
    (the KL rule's), the observations of the actor's group (by its frozen normalizer) and the critics', and
    a rollout step: acting (`_act`) and storing the env's answer (the learner's `_store`), each a step of
    `rollout_graphs`."""

    actor_group: str
    critic_group: str
    normalizers: tuple[nn.Module, nn.Module]
    policy: nn.Module
    storage: RolloutStorage
    rollout_graphs: GraphedSteps
    _pending: dict[str, torch.Tensor] | None

    def _observe(self, observations: Mapping[str, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
        actor_obs = self.normalizers[0](observations[self.actor_group])
        if self.critic_group == self.actor_group:
            return actor_obs, actor_obs
        return actor_obs, self.normalizers[1](observations[self.critic_group])

    @property
    def _observed(self) -> tuple[str, ...]:
        """The observation groups it stores: the actor's and the critics' (one where they are the same)."""
        return tuple(dict.fromkeys((self.actor_group, self.critic_group)))

    @torch.no_grad()
    def act(self, observations: Mapping[str, torch.Tensor]) -> torch.Tensor:
        fixed = {group: observations[group] for group in self._observed}
        fixed["noise"] = self.rollout_graphs.draws("noise", tuple(self.storage["actions"].shape[1:]))
        self._pending = self.rollout_graphs.run(("act", self.storage.step), self._act, fixed=fixed)
        return self._pending["actions"]

    def _act(self, inputs: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """The observations as stored, the sampled actions, their log-probability and distribution, the value."""
        actor_obs, critic_obs = self._observe(inputs)
        dist = self.policy.distribution(actor_obs)
        actions = dist.loc + dist.scale * inputs["noise"]
        return {self.actor_group: actor_obs, self.critic_group: critic_obs, "actions": actions,
                "log_prob": dist.log_prob(actions).sum(-1), "mean": dist.mean, "std": dist.stddev,
                "values": self.policy.evaluate(critic_obs)}

    @torch.no_grad()
    def process_env_step(self, step: EnvStep) -> None:
        self.rollout_graphs.run(("store", self.storage.step), self._store, fixed={**self._pending, **step.tensors()})
        self.storage.step += 1
        self._pending = None

    def _acted(self, inputs: dict[str, torch.Tensor], *names: str) -> dict[str, torch.Tensor]:
        """What `_act` gave that the storage keeps as it was, and the other `names`."""
        return {name: inputs[name] for name in (*self._observed, "actions", "log_prob", "mean", "std", "values",
                                                *names)}


def student_and_critic(cfg: StageConfig, groups: tuple[str, str], dims: Mapping[str, tuple[int, ...]],
                       num_actions: int, device: torch.device) -> tuple[StudentActorCritic, nn.Module, nn.Module]:
    """An adapt learner's untrained networks on `device`: the student with a value critic on the privileged
    state (`StudentActorCritic`), the student's frame normalizer and the critic's (a warm start loads the
    student and its normalizer)."""
    (history_length, frame_dim), (critic_dim,) = dims[groups[0]], dims[groups[1]]
    student, frame_normalizer = build_student(cfg, frame_dim, history_length, num_actions)
    policy = StudentActorCritic(student, critic_dim, cfg.ppo.critic_hidden)
    critic_normalizer = EmpiricalNormalization(critic_dim) if cfg.ppo.normalize_observations else nn.Identity()
    return policy.to(device), frame_normalizer.to(device), critic_normalizer.to(device)


def refinement_storage(cfg: StageConfig, groups: tuple[str, str], fields: dict[str, tuple[int, ...]], num_envs: int,
                       device: torch.device) -> RolloutStorage:
    """An adapt learner's rollout storage, the student's histories as frames where `student.frame_store` or
    `student.world_batches` (then its minibatches are of whole worlds), else
    in bf16 where the update runs under bf16 autocast: its first layer would round them to bf16 there anyway
    (the same numbers in half the memory and half the minibatches' gather)."""
    if cfg.student.frame_store or cfg.student.world_batches:
        return RolloutStorage(cfg.runner.steps_per_env, num_envs, fields, device, histories=(groups[0],),
                              world_batches=cfg.student.world_batches)
    bf16 = cfg.runner.update_precision == "bf16" and groups[0] != groups[1]
    return RolloutStorage(cfg.runner.steps_per_env, num_envs, fields, device,
                          dtypes={groups[0]: torch.bfloat16} if bf16 else None)


class NP3O(StudentRefinement):
    def __init__(self, policy: nn.Module, cost_critic: nn.Module, cfg: NP3OConfig, ppo: PPOConfig,
                 storage: RolloutStorage, groups: tuple[str, str] = ("teacher", "teacher"),
                 normalizers: tuple[nn.Module, nn.Module] | None = None, survival_reward: float = 0.0,
                 warm_start: WarmStartConfig | None = None, graphs: GraphedSteps | None = None,
                 rollout_graphs: GraphedSteps | None = None):
        """`policy`: distribution(actor observation), evaluate(critic observation) -> (B,), action_std;
        `cost_critic`: critic observation -> (B, K); `groups`: the actor's and the critics' observation
        groups; `normalizers`: theirs, the actor's frozen, the critics' learning during rollouts (where
        the groups are the same, the actor's normalizes both); `survival_reward`: survival's per-step
        reward, moved from the env's regularization sum to the objective (`objective_and_cost`); `warm_start`:
        how many updates train the critics alone first; `graphs` and `rollout_graphs`: how the update's and
        the rollout's steps run."""
        if cfg.cost_limit is None:
            raise ValueError("N-P3O needs a cost limit (np3o.cost_limit)")
        self.policy, self.cost_critic = policy, cost_critic
        self.cfg, self.ppo, self.storage = cfg, ppo, storage
        self.survival_reward = survival_reward
        self.actor_group, self.critic_group = groups
        self.normalizers = (nn.Identity(), nn.Identity()) if normalizers is None else normalizers
        self.normalizers[0].eval()
        device = storage.device
        problems = term_limit_problems(cfg)
        if problems:
            raise ValueError("; ".join(problems))
        self.channels = cost_channels(cfg)
        channels = len(self.channels)
        self._terms = TermChannels(cfg, device)
        self.limits = torch.cat([torch.full((1,), cfg.cost_limit, device=device), self._terms.channel_limits])
        self.updates = 0
        """Policy updates so far (the kappa warm-up's position); the critic warm-up's are not counted."""
        self.warm_start = warm_start or WarmStartConfig()
        self.critic_warmup = CriticWarmup(self.warm_start.critic_warmup_iterations)
        self.rate = KLRate(ppo, device)
        self.graphs = graphs or GraphedSteps(device, enabled=False)
        self.rollout_graphs = rollout_graphs or GraphedSteps(device, enabled=False)
        self.learners = Learners((policy, cost_critic), (policy.critic, cost_critic), self.rate, ppo.critic_learning_rate,
                                 self.graphs.enabled)
        self._kappa = torch.zeros((), device=device)
        self.optimizer = self.learners.optimizer
        self._violation = torch.zeros(channels, device=device)
        self._cost_advantage_mean = torch.zeros(channels, device=device)
        self._cost_sum = torch.zeros(channels, device=device)
        self._pending = None

    # --- built for a stage ---------------------------------------------------------------------------

    @staticmethod
    def observation_groups(stage: Stage) -> tuple[str, str]:
        """(the actor's group, the value and cost critics' group)."""
        if set(stage.observations) != {"actor", "critic"}:
            raise ValueError(f"N-P3O reads an actor and a critic observation group; stage {stage.name!r} gives "
                             f"{stage.observations}")
        return stage.observations["actor"], stage.observations["critic"]

    @staticmethod
    def fields(groups: tuple[str, str], shapes: Mapping[str, tuple[int, ...]], num_actions: int,
               channels: int = 1) -> dict[str, tuple[int, ...]]:
        """What the storage keeps per step: the normalized observations under their groups' names, and a
        cost and cost value per channel."""
        return {**{g: tuple(shapes[g]) for g in dict.fromkeys(groups)}, "actions": (num_actions,), "log_prob": (),
                "mean": (num_actions,), "std": (num_actions,), "values": (), "rewards": (), "dones": (),
                "costs": (channels,), "cost_values": (channels,)}

    @classmethod
    def networks_for(cls, cfg: StageConfig, stage: Stage, dims: Mapping[str, tuple[int, ...]],
                     num_actions: int) -> dict:
        """The student's networks (as `distill` records them, so that its checkpoints warm-start this one),
        the value and the cost critic, and the critics' normalizer."""
        actor, critic = cls.observation_groups(stage)
        if len(dims[actor]) != 2:
            raise ValueError(f"stage {stage.name!r}: N-P3O adapts a student, whose actor reads a history of frames; "
                             f"its actor group {actor!r} is {tuple(dims[actor])}")
        out = {**student_networks(cfg, actor, dims[actor], num_actions),
               "critic": network(critic, dims[critic], cfg.ppo.critic_hidden, 1),
               "cost_critic": network(critic, dims[critic], cfg.np3o.cost_critic_hidden, len(cost_channels(cfg.np3o)))}
        if cfg.ppo.normalize_observations:
            out["critic_normalizer"] = {"input": critic, "input_shape": list(dims[critic])}
        return out

    @staticmethod
    def config_problems(cfg: StageConfig) -> list[str]:
        """What N-P3O cannot train with: no student to refine, a missing or non-positive limit, a bad
        schedule, or the measured limit under other settings than it was measured with (its per-step
        cost would not compare)."""
        n, problems = cfg.np3o, refinement_problems(cfg)
        if not cfg.ppo.gamma < 1:
            problems.append(f"N-P3O's per-step cost needs ppo.gamma < 1 (the limit is h / (1 - gamma) over the "
                            f"discounted horizon), got {cfg.ppo.gamma}")
        if n.cost_limit is None or not n.cost_limit > 0:
            path = stages.measured_record(cfg, "np3o.cost_limit")
            where = f" (no {path.relative_to(path.parents[2])} yet)" if path is not None and not path.is_file() else ""
            problems.append(f"np3o.cost_limit must be a per-step cost > 0, got {n.cost_limit}{where}: measure the adapt "
                            f"stage's for the {cfg.dagger.task or 'kick'} task with `python -m warpkick.eval."
                            f"cost_limit --task {cfg.dagger.task or 'kick'} --action-std-of <student>`, or give "
                            "--np3o.cost-limit")
        problems += term_limit_problems(n)
        if not 0 <= n.kappa_initial <= n.kappa or n.kappa_warmup_iterations < 0:
            problems.append(f"np3o needs 0 <= kappa_initial <= kappa and kappa_warmup_iterations >= 0, got "
                            f"{n.kappa_initial}, {n.kappa}, {n.kappa_warmup_iterations}")
        measured_record = _measured_record(cfg)
        if measured_record is not None:
            path, record = measured_record
            measured, here = comparable(record["settings"]), cost_settings(cfg)
            differ = [k for k in here if here[k] != measured[k]]
            if differ:
                problems.append(f"np3o.cost_limit {n.cost_limit:.4g} was measured with {_describe(measured, differ)}, "
                                f"this run has {_describe(here, differ)} ({path.name}): run with those "
                                "settings, measure under these (`python -m warpkick.eval.cost_limit`), or give "
                                "--np3o.cost-limit and --np3o.cost-limit-source")
        return problems

    @staticmethod
    def warm_start_problems(cfg: StageConfig, ckpt: dict) -> list[str]:
        """What a warm start cannot be adapted with: a distilled student whose actions are sampled at
        another std than the measured limit's gait was (exploration noise alone changes the per-step
        cost). A warm start from the stage itself keeps the std it learned under the limit."""
        measured_record = _measured_record(cfg)
        if measured_record is None or ckpt["stage"] == cfg.stage:
            return []
        path, record = measured_record
        std = start_std(ckpt, cfg.warm_start.std_of)
        measured = torch.tensor(record["settings"]["action_std"], dtype=std.dtype)
        if measured.shape == std.shape and torch.allclose(std, measured, rtol=1e-3, atol=0.0):
            return []
        return [f"np3o.cost_limit {cfg.np3o.cost_limit:.4g} was measured with the gait's actions sampled at "
                f"{_stds(measured)} (that of {record['settings']['action_std_of'] or 'no policy'}; "
                f"{path.name}), but {cfg.runner.init} starts sampling its actions at {_stds(std)} (warm_start.std_of "
                f"{cfg.warm_start.std_of!r}): measure the limit at that std (`python -m warpkick.eval.cost_limit "
                f"--action-std-of {cfg.runner.init} --std-of {shlex.quote(cfg.warm_start.std_of)}`), or give "
                "--np3o.cost-limit and --np3o.cost-limit-source"]

    fresh_on_warm_start = ("critic", "cost_critic", "critic_normalizer")
    """Networks a warm start may lack (a distilled student has no critics): they start untrained."""

    @classmethod
    def build(cls, cfg: StageConfig, stage: Stage, dims: Mapping[str, tuple[int, ...]], num_actions: int,
              num_envs: int, device: torch.device) -> NP3O:
        """The student (with its frame normalizer), the critics on the privileged state and their
        normalizer, untrained: a warm start loads the student."""
        groups = cls.observation_groups(stage)
        cls.networks_for(cfg, stage, dims, num_actions)  # refuses an actor that is not a student
        policy, frame_normalizer, critic_normalizer = student_and_critic(cfg, groups, dims, num_actions, device)
        channels = len(cost_channels(cfg.np3o))
        cost_critic = new_cost_critic(dims[groups[1]][0], cfg.np3o.cost_critic_hidden, channels).to(device)
        storage = refinement_storage(cfg, groups, cls.fields(groups, dims, num_actions, channels), num_envs, device)
        return cls(policy, cost_critic, cfg.np3o, cfg.ppo, storage, groups, (frame_normalizer, critic_normalizer),
                   survival_per_step(cfg), cfg.warm_start, GraphedSteps(device, cfg.runner.update_graphs),
                   GraphedSteps(device, cfg.runner.rollout_graphs))

    # --- the algorithm interface ---------------------------------------------------------------------

    def _cost_values(self, critic_obs: torch.Tensor) -> torch.Tensor:
        """V_C (B, K), from the cost critic's (1 - gamma) V_C (`new_cost_critic`)."""
        return self.cost_critic(critic_obs).float() / (1.0 - self.ppo.gamma)

    def _act(self, inputs: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        acted = super()._act(inputs)
        return {**acted, "cost_values": self._cost_values(acted[self.critic_group])}

    def _store(self, inputs: dict[str, torch.Tensor]) -> None:
        objective, cost = objective_and_cost(inputs["task_reward"], inputs["regularization_reward"],
                                             self.survival_reward)
        time_out, values, cost_values = inputs["time_out"].float(), inputs["values"], inputs["cost_values"]
        costs = cost[:, None]
        if len(self.channels) > 1:
            costs = torch.cat([costs, self._terms.costs(inputs["reward_terms"])], dim=1)
        self._cost_sum += costs.sum(0)
        set_zero_frames(self.storage, self.normalizers[0], inputs[self.actor_group])
        self.storage.write(**self._acted(inputs, "cost_values"), rewards=objective + self.ppo.gamma * values * time_out,
                           costs=costs + self.ppo.gamma * cost_values * time_out[:, None],
                           dones=inputs["done"].float())

    @torch.no_grad()
    def compute_returns(self, observations: Mapping[str, torch.Tensor]) -> None:
        self.normalizers[1].eval()  # the bootstrap observation does not update the statistics
        _, critic_obs = self._observe(observations)
        self.normalizers[1].train()
        storage, gamma, lam = self.storage, self.ppo.gamma, self.ppo.lam
        storage.compute_returns(self.policy.evaluate(critic_obs), gamma, lam, self.ppo.normalize_advantage)
        storage.compute_returns(self._cost_values(critic_obs), gamma, lam, False, rewards="costs",
                                values="cost_values", out="cost_")
        self._cost_advantage_mean = distributed.mean(storage["cost_advantages"].flatten(0, 1).mean(0))  # mu
        cost_advantages, violation = normalized_costs(storage["cost_advantages"], storage["cost_returns"], self.limits,
                                                      gamma)
        storage.put("cost_advantages", cost_advantages)
        self._violation.copy_(distributed.mean(violation))  # one constraint for every rank, as for the KL

    def rollout_reward(self) -> torch.Tensor:
        return self.storage["rewards"].mean()

    def _policy_loss(self, batch: dict[str, torch.Tensor], kappa: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """A minibatch's policy loss (clipped surrogate + constraint penalty - entropy) and its logged
        parts (surrogate, penalty, entropy, KL); the KL rule sets the learning rate."""
        ppo = self.ppo
        surrogate, entropy, kl, log_prob = policy_surrogate(self.policy, batch[self.actor_group], batch, ppo, self.rate)
        penalty = constraint_penalty(
            cost_surrogate(batch["cost_advantages"], log_prob, batch["log_prob"], ppo.clip_param),
            self._violation, kappa)
        loss = surrogate + penalty - ppo.entropy_coef * entropy
        return loss, torch.stack([surrogate, penalty, entropy, kl]).detach()

    def update(self) -> UpdateStats:
        """One N-P3O update; during the critic warm-up one of the critics alone, with unclipped value
        losses (the clip holds a fitted critic near its old values, and new ones are far from the
        returns). The logged rate is the student's."""
        cfg, ppo = self.cfg, self.ppo
        warmup = self.critic_warmup.active
        kappa = kappa_at(self.updates, cfg) if not warmup else 0.0
        self._kappa.fill_(kappa)  # read by the captured steps where it is
        clipped = ppo.use_clipped_value_loss and not warmup

        def loss_of(batch: dict[str, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
            critic_obs = batch[self.critic_group]
            v_loss = value_loss(self.policy.evaluate(critic_obs), batch["values"], batch["returns"], ppo.clip_param,
                                clipped)
            unit = 1.0 - ppo.gamma  # the cost critic's: its loss is in per-step costs, its clip PPO's on V_C
            c_loss = value_loss(self.cost_critic(critic_obs).float(), unit * batch["cost_values"], unit * batch["cost_returns"],
                                unit * ppo.clip_param, clipped)
            loss = ppo.value_loss_coef * v_loss + cfg.cost_value_loss_coef * c_loss
            policy_parts = torch.zeros(4, device=v_loss.device)
            if not warmup:
                policy_loss, policy_parts = self._policy_loss(batch, self._kappa)
                loss = loss + policy_loss
            surrogate, penalty, entropy, kl = policy_parts
            return loss, torch.stack([surrogate, v_loss.detach(), c_loss.detach(), penalty, entropy, kl])

        names = (*self._observed, "actions", "log_prob", "mean", "std", "values", "returns", "advantages", "cost_values",
                 "cost_returns", "cost_advantages")
        means, finite = minibatch_epochs(self.storage, names, ppo, self.optimizer, (self.policy, self.cost_critic),
                                         loss_of, 6, self.graphs, ("np3o", warmup))
        storage = self.storage
        per_step = torch.stack([self._cost_sum / (storage.num_steps * storage.num_envs),
                                (1.0 - ppo.gamma) * storage["cost_returns"].flatten(0, 1).mean(0),
                                (1.0 - ppo.gamma) * storage["cost_values"].flatten(0, 1).mean(0)])  # (3, K)
        steps = storage.num_steps * storage.num_envs
        terms = torch.cat([self._terms.in_units(per_step[:2, 1:], steps),
                           (self._violation[1:] > 0).float()[None]]).flatten()
        per_step = per_step[:, 0]
        self._cost_sum.zero_()
        self._terms.cleared()
        storage.clear()
        if not warmup:
            self.updates += 1
        self.critic_warmup.updated()
        logged = distributed.mean(torch.cat([means, self.rate.tensor.reshape(1),
                                             self.policy.action_std.detach().mean().reshape(1), per_step,
                                             self._cost_advantage_mean[:1], (self._violation[:1] > 0).float(),
                                             finite.reshape(1).float(), terms]))
        values = logged.tolist()  # the update's one host read
        s, v, c, p, e, k, lr, std, cost, estimate, critic, mu, active, ok = values[:14]
        n = len(self.cfg.term_limits)
        term_costs = tuple(TermCost(name, values[14 + i], values[14 + n + i], limit, values[14 + 2 * n + i] == 1.0)
                           for i, (name, limit) in enumerate(self.cfg.term_limits.items()))
        return UpdateStats(s, v, c, p, e, k, lr, std, kappa, cost, estimate, critic, mu, active == 1.0,
                           self.cfg.cost_limit, warmup, finite=ok == 1.0, term_costs=term_costs)

    def closing_note(self, cfg: StageConfig, checkpoint: Path) -> str:
        """Where an adapted student goes next: the paper's ablation tables, beside the student it started from."""
        return ablation_note(cfg, checkpoint, "--np3o")

    def state_dict(self) -> dict:
        return {"policy": self.policy.state_dict(), "cost_critic": self.cost_critic.state_dict(),
                "normalizer": self.normalizers[0].state_dict(), "critic_normalizer": self.normalizers[1].state_dict(),
                "optimizer": self.optimizer.state_dict(), "learning_rate": self.learning_rate,
                "np3o_updates": self.updates, "np3o_critic_warmup_left": self.critic_warmup.left}

    def load_state_dict(self, state: dict, warm_start: bool = False) -> None:
        """A checkpoint's networks; with `warm_start` False (a resumed run) also the optimizer and the
        kappa warm-up's position. A warm start from `distill` takes its student and frame normalizer, at
        the configured learning rate and the std `warm_start.std_of` names (the critics are new: the
        critic warm-up trains them first); one from `adapt` everything but the optimizer (with its
        critics, the rest of their warm-up, none once done; a checkpoint from before the warm-up has
        trained critics), and keeps the learning rate it reached (as PPO's)."""
        self.normalizers[0].load_state_dict(state["normalizer"])
        if "cost_critic" not in state:  # a distilled student: the critics are new
            self.policy.student.load_state_dict(state["policy"])
            with torch.no_grad():
                self.policy.student.log_std.copy_(start_std(state, self.warm_start.std_of).log())
            return
        self.policy.load_state_dict(state["policy"])
        self.cost_critic.load_state_dict(state["cost_critic"])
        self.normalizers[1].load_state_dict(state["critic_normalizer"])
        self.critic_warmup = CriticWarmup(state.get("np3o_critic_warmup_left", 0))
        if not warm_start:
            self.learners.load_state_dict(state["optimizer"])
            self.updates = state["np3o_updates"]
        self.set_learning_rate(state["learning_rate"])
