"""DAgger (Ross et al. 2011): the student's algorithm (stage `distill`), reading top to bottom.

Each step the student (on its history of noisy frames) and the frozen teacher (on the privileged state)
both act; a world applies the teacher's action with probability beta (annealed to 0) and the student's
otherwise, and the teacher's mean action, clipped as the env clips it, labels the state whoever acted.
The labelled steps go into an aggregation buffer of frames (`storage.HistoryBuffer`), and each update
regresses the student's mean onto minibatches of it (per-joint-group weighted MSE, or the Gaussian NLL).
Frames are stored raw and normalized in the update with the statistics the student will act with.
"""

from __future__ import annotations

import dataclasses
import shlex
from collections.abc import Mapping
from pathlib import Path

import torch
from torch import nn

from warpkick import stages
from warpkick.common import distributed
from warpkick.common.checkpoint import load_checkpoint, student_networks
from warpkick.common.modules import EmpiricalNormalization, Student, WorldHistories, build_student
from warpkick.common.policy import action_std
from warpkick.config import DAggerConfig, StageConfig
from warpkick.learn import teacher as teachers
from warpkick.learn.algorithms.interface import EnvStep
from warpkick.learn.algorithms.ppo import gradient_step, policy_summary
from warpkick.learn.graphs import GraphedSteps
from warpkick.learn.storage import HistoryBuffer, RolloutStorage
from warpkick.sim import t1
from warpkick.stages import Stage


def beta_at(cfg: DAggerConfig, update: int) -> float:
    """beta for the rollout before update number `update` (0-based): linear, then constant."""
    if update >= cfg.beta_anneal_iterations:
        return cfg.beta_end
    return cfg.beta_start + (cfg.beta_end - cfg.beta_start) * update / cfg.beta_anneal_iterations


def imitation_loss(kind: str, dist: torch.distributions.Normal, labels: torch.Tensor,
                   joint_weights: torch.Tensor) -> torch.Tensor:
    """The MSE of the mean (its joints weighted, the weights' mean 1: equal weights give the plain MSE), or
    the Gaussian negative log-likelihood of the labels (each joint's term weighted)."""
    if kind == "mse":
        return ((dist.mean - labels).square() * joint_weights).mean()
    return -(dist.log_prob(labels) * joint_weights).sum(-1).mean()


def joint_weights(weights: Mapping[str, float], device: torch.device) -> torch.Tensor:
    """Per joint: its group's `dagger.loss_weights` entry (1 where not named), scaled to mean 1."""
    group_of = {name: group for group, names in t1.JOINT_GROUPS.items() for name in names}
    w = torch.tensor([weights.get(group_of[name], 1.0) for name in t1.JOINT_NAMES], device=device)
    if not w.sum() > 0:
        raise ValueError(f"dagger.loss_weights {dict(weights)} gives every joint weight 0")
    return w / w.mean()


@dataclasses.dataclass
class UpdateStats:
    imitation: float
    learning_rate: float
    action_std: float
    beta: float
    teacher_fraction: float
    action_mse: dict[str, float]
    buffer_samples: int
    finite: bool

    def logged(self) -> dict[str, float]:
        return {"loss/imitation": self.imitation, "policy/learning_rate": self.learning_rate,
                "policy/action_std": self.action_std, "dagger/beta": self.beta,
                "dagger/teacher_fraction": self.teacher_fraction, "dagger/buffer_samples": self.buffer_samples,
                **{f"dagger/action_mse/{group}": v for group, v in self.action_mse.items()}}

    def summary(self) -> str:
        return f"{policy_summary(self.action_std, self.learning_rate)} | imitation {self.imitation:.4f} beta {self.beta:.2f}"


class DAgger:
    def __init__(self, student: Student, normalizer: nn.Module, teacher: nn.Module, teacher_identity: dict,
                 cfg: DAggerConfig, storage: RolloutStorage, buffer: HistoryBuffer,
                 groups: tuple[str, str] = ("history", "teacher"), action_clip: float | None = None,
                 graphs: GraphedSteps | None = None, rollout_graphs: GraphedSteps | None = None):
        """`action_clip`: the env's clip of the actions, applied to the labels (`dagger.clip_labels`); `graphs`
        and `rollout_graphs`: how the update's and the rollout's steps run."""
        self.student, self.normalizer, self.teacher = student, normalizer.eval(), teacher.eval()
        self.student_group, self.teacher_group = groups
        self.teacher.requires_grad_(False)
        self.teacher_identity = teacher_identity
        self.cfg = cfg
        self.storage, self.buffer = storage, buffer
        self.device = storage.device
        self.graphs = graphs or GraphedSteps(self.device, enabled=False)
        self.rollout_graphs = rollout_graphs or GraphedSteps(self.device, enabled=False)
        self.optimizer = torch.optim.Adam(student.parameters(), lr=cfg.learning_rate, fused=True,
                                          capturable=self.graphs.enabled)
        self.updates = 0
        self.anneal_updates = 0
        """Updates that advanced beta's anneal (all of them unless `beta_hold_error` holds some back)."""
        self.action_clip = action_clip if cfg.clip_labels else None
        self.joint_weights = joint_weights(cfg.loss_weights, self.device)
        self._started = torch.zeros(storage.num_envs, dtype=torch.bool, device=self.device)
        self._beta = torch.zeros((), device=self.device)
        """`beta` where the rollout steps read it."""
        self.group_index = {g: torch.tensor([t1.JOINT_NAMES.index(n) for n in names], device=self.device)
                            for g, names in t1.JOINT_GROUPS.items()}
        self._pending: dict[str, torch.Tensor] | None = None

    # --- built for a stage ---------------------------------------------------------------------------

    @staticmethod
    def groups(stage: Stage) -> tuple[str, str]:
        """The student's observation group (a history of frames) and the teacher's."""
        student, teacher = stage.observations.get("actor"), stage.observations.get("teacher")
        if student is None or teacher is None:
            raise ValueError(f"DAgger needs an `actor` (student) and a `teacher` observation group; stage "
                             f"{stage.name!r} gives {stage.observations}")
        return student, teacher

    @staticmethod
    def config_problems(cfg: StageConfig) -> list[str]:
        """What DAgger cannot train with: no teacher, a beta that is not a probability, a buffer that does not
        hold an iteration's samples, minibatches it cannot draw, a student whose layers do not fit."""
        d, problems = cfg.dagger, []
        if not d.teacher:
            problems.append("dagger.teacher is not set: give --teacher CKPT (a chase or kick teacher checkpoint)")
        if not (0.0 <= d.beta_end <= 1.0 and 0.0 <= d.beta_start <= 1.0):
            problems.append(f"dagger.beta_start and dagger.beta_end must be probabilities, got {d.beta_start} and "
                            f"{d.beta_end}")
        if d.beta_anneal_iterations < 0:
            problems.append(f"dagger.beta_anneal_iterations must be >= 0, got {d.beta_anneal_iterations}")
        rollout = cfg.sim.nworld * cfg.runner.steps_per_env
        if d.buffer_size < rollout:
            problems.append(f"dagger.buffer_size = {d.buffer_size} must hold at least one iteration's samples "
                            f"(nworld * steps_per_env = {rollout})")
        if not 1 <= d.mini_batch_size <= d.buffer_size or d.num_mini_batches < 1:
            problems.append(f"dagger.mini_batch_size must be in [1, buffer_size] and dagger.num_mini_batches >= 1, got "
                            f"{d.mini_batch_size} and {d.num_mini_batches}")
        if d.learning_rate <= 0 or d.max_grad_norm <= 0:
            problems.append("dagger.learning_rate and dagger.max_grad_norm must be > 0")
        s = cfg.student
        if s.encoder not in ("conv", "gru"):
            problems.append(f"student.encoder must be 'conv' (a Conv1d over time) or 'gru' (a recurrent one), got "
                            f"{s.encoder!r}")
        if not len(s.conv_channels) == len(s.conv_kernels) == len(s.conv_strides) >= 1:
            problems.append("student.conv_channels, conv_kernels and conv_strides must name the same layers (>= 1)")
        if s.gru_hidden < 1 or s.gru_layers < 1:
            problems.append(f"student.gru_hidden and student.gru_layers must be >= 1, got {s.gru_hidden} and "
                            f"{s.gru_layers}")
        if s.init_noise_std <= 0:
            problems.append(f"student.init_noise_std must be > 0, got {s.init_noise_std}")
        return problems

    @classmethod
    def networks_for(cls, cfg: StageConfig, stage: Stage, dims: Mapping[str, tuple[int, ...]],
                     num_actions: int) -> dict:
        group, _ = cls.groups(stage)
        return student_networks(cfg, group, dims[group], num_actions)

    @classmethod
    def build(cls, cfg: StageConfig, stage: Stage, dims: Mapping[str, tuple[int, ...]], num_actions: int,
              num_envs: int, device: torch.device) -> DAgger:
        group, teacher_group = cls.groups(stage)
        history_length, frame_dim = dims[group]
        student, normalizer = build_student(cfg, frame_dim, history_length, num_actions)
        teacher = teachers.load(cfg, stage)
        if cfg.dagger.copy_teacher_std:  # the std adapt's rollouts will sample at (a resumed run loads its own)
            with torch.no_grad():
                student.log_std.copy_(action_std(load_checkpoint(cfg.dagger.teacher)).log())
        buffer = HistoryBuffer(cfg.dagger.buffer_size, num_envs, history_length, frame_dim, {"labels": (num_actions,)},
                               device, window=cfg.runner.steps_per_env if cfg.student.world_batches else 0)
        storage = RolloutStorage(cfg.runner.steps_per_env, num_envs, {
            "student_actions": (num_actions,), "labels": (num_actions,), "teacher_acted": (), "rewards": ()}, device)
        return cls(student.to(device), normalizer.to(device), teacher.module.to(device), teachers.identity(teacher),
                   cfg.dagger, storage, buffer, (group, teacher_group), cfg.control.action_clip,
                   GraphedSteps(device, cfg.runner.update_graphs), GraphedSteps(device, cfg.runner.rollout_graphs))

    # --- the algorithm interface ---------------------------------------------------------------------

    @property
    def beta(self) -> float:
        return beta_at(self.cfg, self.anneal_updates)

    @property
    def learning_rate(self) -> float:
        return self.cfg.learning_rate

    learning_rate_floor = None
    """Adam's rate is fixed."""

    @torch.no_grad()
    def act(self, observations: Mapping[str, torch.Tensor]) -> torch.Tensor:
        history = observations[self.student_group]
        self._beta.fill_(self.beta)
        self._pending = self.rollout_graphs.run(("act", self.storage.step), self._act, fixed={
            "history": history, "teacher": observations[self.teacher_group],
            "uniform": self.rollout_graphs.draws("uniform", (history.shape[0],), law="uniform")})
        self.buffer.advance(history)
        return self._pending["actions"]

    def _act(self, inputs: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        history = inputs["history"]
        if isinstance(self.normalizer, EmpiricalNormalization):
            self.normalizer.update(history[:, -1])
        student = self.student(self.normalizer(history))
        labels = self.teacher(inputs["teacher"])
        if self.action_clip is not None:
            labels = labels.clamp(-self.action_clip, self.action_clip)
        teacher_acts = inputs["uniform"] < self._beta
        self.buffer.write(history, self._started, labels=labels)
        return {"student_actions": student, "labels": labels, "teacher_acted": teacher_acts,
                "actions": torch.where(teacher_acts[:, None], labels, student)}

    @torch.no_grad()
    def process_env_step(self, step: EnvStep) -> None:
        self.rollout_graphs.run(("store", self.storage.step), self._store, fixed={**self._pending, **step.tensors()})
        self.storage.step += 1
        self._pending = None

    def _store(self, inputs: dict[str, torch.Tensor]) -> None:
        self.storage.write(student_actions=inputs["student_actions"], labels=inputs["labels"],
                           teacher_acted=inputs["teacher_acted"].float(), rewards=inputs["reward"])
        self._started.copy_(inputs["done"])  # the next observation of these worlds is a new episode's first

    def compute_returns(self, observations: Mapping[str, torch.Tensor]) -> None:
        """Nothing to bootstrap: DAgger learns from the teacher's actions, not from returns."""

    def rollout_reward(self) -> torch.Tensor:
        return self.storage["rewards"].mean()

    def update(self) -> UpdateStats:
        cfg = self.cfg
        total, finite = self.graphs.accumulators("dagger", 1)

        def step(inputs: dict[str, torch.Tensor]) -> None:
            batch = self.buffer.gather(("labels",), inputs)
            history = batch["history"]
            history = history.map_frames(self.normalizer) if isinstance(history, WorldHistories) else self.normalizer(history)
            loss = imitation_loss(cfg.loss, self.student.distribution(history), batch["labels"], self.joint_weights)
            finite.logical_and_(gradient_step(self.optimizer, loss, (self.student,), cfg.max_grad_norm))
            total.add_(loss.detach())

        for inputs in self.buffer.index_batches(cfg.mini_batch_size, cfg.num_mini_batches):
            self.graphs.run("dagger", step, inputs)
        error = (self.storage["student_actions"] - self.storage["labels"]).square()
        mse = torch.stack([error[..., idx].mean() for idx in self.group_index.values()])
        logged = distributed.mean(torch.cat([(total / cfg.num_mini_batches).reshape(1),
                                             self.student.action_std.detach().mean().reshape(1),
                                             self.storage["teacher_acted"].mean().reshape(1), error.mean().reshape(1),
                                             mse, finite.reshape(1)]))
        imitation, std, teacher_fraction, student_error, *group_mse, ok = logged.tolist()  # the update's one host read
        stats = UpdateStats(imitation, self.learning_rate, std, self.beta, teacher_fraction,
                            dict(zip(self.group_index, group_mse)), self.buffer.size, finite=ok == 1.0)
        self.storage.clear()
        self.updates += 1
        if not cfg.beta_hold_error or student_error <= cfg.beta_hold_error:
            self.anneal_updates += 1
        return stats

    def closing_note(self, cfg: StageConfig, checkpoint: Path) -> str:
        """How to evaluate the student beside its teacher, on the same trials of its task's evaluation."""
        task = stages.stage(cfg.stage).scoring_stage(cfg.dagger.task)
        return (f"[{cfg.stage}] next: evaluate the student under noisy perception beside its teacher on the same "
                f"trials: python -m warpkick.eval --checkpoint {checkpoint} {shlex.join(task.evaluation)} "
                f"--noisy-perception --compare {cfg.dagger.teacher}")

    def state_dict(self) -> dict:
        return {"policy": self.student.state_dict(), "normalizer": self.normalizer.state_dict(),
                "optimizer": self.optimizer.state_dict(), "learning_rate": self.learning_rate,
                "dagger_updates": self.updates, "dagger_anneal_updates": self.anneal_updates,
                "teacher": self.teacher_identity}

    def load_state_dict(self, state: dict, warm_start: bool = False) -> None:
        """A checkpoint's student and normalizer, and with `warm_start` False (a resumed run) its optimizer
        and place in the beta schedule; the buffer starts empty (it is not saved: gigabytes on a GPU)."""
        self.student.load_state_dict(state["policy"])
        self.normalizer.load_state_dict(state["normalizer"])
        if not warm_start:
            self.optimizer.load_state_dict(state["optimizer"])
            self.updates = state["dagger_updates"]
            self.anneal_updates = state.get("dagger_anneal_updates", self.updates)
