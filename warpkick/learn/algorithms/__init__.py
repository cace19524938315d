"""Learning algorithms behind one interface, the one the runner drives (rsl_rl's `algorithms/`).

Per iteration the runner calls, for `steps_per_env` env steps:

    actions = algorithm.act(env.observations)   sampled for exploration; keeps what the update needs
    algorithm.process_env_step(step)            the env's answer (`EnvStep`)

then `compute_returns(env.observations)` (bootstrap, returns, advantages) and `update()`, whose
stats say whether everything stayed finite (`finite`) and what to log (`logged()`). `state_dict()`
and `load_state_dict(state, warm_start)` are what a checkpoint holds of it (networks, normalizers,
optimizer, learning rate), and the class's `networks_for(...)` every network's input group and
shapes, which checkpoints record and loads check. A stage names its algorithm (`stages.Stage.algorithm`);
`ppo` trains the teachers, `dagger` the student (distill), `np3o` adapts it (the regularization
constrained, or folded into the reward at a fixed coefficient for the ablations). A class's
`fresh_on_warm_start` names the networks a warm start from an earlier stage may lack (they start untrained),
an optional `config_problems(cfg)` what it cannot train with (`check`: refused before the env is built),
an optional `warm_start_problems(cfg, ckpt)` what warm-start checkpoint it cannot start from (`check_warm_start`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Protocol, runtime_checkable

import torch

from warpkick.config import StageConfig
from warpkick.learn.algorithms.dagger import DAgger
from warpkick.learn.algorithms.np3o import NP3O
from warpkick.learn.algorithms.ppo import PPO
from warpkick.stages import Stage


@dataclasses.dataclass(frozen=True)
class EnvStep:
    """What an env step gives a learner: zero-copy views, the same tensors every step (overwritten)."""

    observations: Mapping[str, torch.Tensor]
    reward: torch.Tensor
    done: torch.Tensor
    time_out: torch.Tensor
    task_reward: torch.Tensor | None = None
    regularization_reward: torch.Tensor | None = None
    """The regularization terms' weighted sum (<= 0 for the default weights): N-P3O's cost is its negation."""


class Stats(Protocol):
    finite: bool
    """Every loss and gradient of the update was finite (else its parameters must not be kept)."""

    def logged(self) -> dict[str, float]: ...


@runtime_checkable
class Algorithm(Protocol):
    def act(self, observations: Mapping[str, torch.Tensor]) -> torch.Tensor: ...

    def process_env_step(self, step: EnvStep) -> None: ...

    def compute_returns(self, observations: Mapping[str, torch.Tensor]) -> None: ...

    def update(self) -> Stats: ...

    def state_dict(self) -> dict: ...

    def load_state_dict(self, state: dict, warm_start: bool = False) -> None: ...


ALGORITHMS: dict[str, type] = {"ppo": PPO, "dagger": DAgger, "np3o": NP3O}


def resolve(stage: Stage) -> type:
    """The algorithm class of a stage, or a ValueError that says it does not exist yet."""
    if stage.algorithm not in ALGORITHMS:
        raise ValueError(f"stage {stage.name!r} trains with {stage.algorithm!r}, which is not implemented yet; "
                         f"algorithms: {', '.join(ALGORITHMS)}")
    return ALGORITHMS[stage.algorithm]


def check(cfg: StageConfig, stage: Stage) -> None:
    """Refuse, in one ValueError, what the stage's algorithm cannot train with (before the env is built)."""
    problems = getattr(resolve(stage), "config_problems", lambda cfg: [])(cfg)
    if problems:
        raise ValueError("; ".join(problems))


def check_warm_start(cfg: StageConfig, stage: Stage, ckpt: dict) -> None:
    """Refuse, in one ValueError, a warm-start checkpoint the stage's algorithm cannot start from (its
    optional `warm_start_problems(cfg, ckpt)`; the checkpoint's stage and shapes are checked before)."""
    problems = getattr(resolve(stage), "warm_start_problems", lambda cfg, ckpt: [])(cfg, ckpt)
    if problems:
        raise ValueError("; ".join(problems))


def networks_for(cfg: StageConfig, stage: Stage, dims: Mapping[str, tuple[int, ...]], num_actions: int) -> dict:
    """Every network of a stage's algorithm: input group and shapes (what checkpoints record)."""
    return resolve(stage).networks_for(cfg, stage, dims, num_actions)


def build(cfg: StageConfig, stage: Stage, dims: Mapping[str, tuple[int, ...]], num_actions: int, num_envs: int,
          device: torch.device) -> Algorithm:
    """A stage's algorithm with fresh networks and its storage (`dims`: each observation group's shape)."""
    return resolve(stage).build(cfg, stage, dims, num_actions, num_envs, device)
