"""The interface between the runner and a learning algorithm: everything the runner reads of one.

Per iteration the runner calls, for `steps_per_env` env steps:

    actions = algorithm.act(env.observations)   sampled for exploration; keeps what the update needs
    algorithm.process_env_step(step)            the env's answer (`EnvStep`)

(the observations and the step's tensors are the env's views, the same tensors every step: a rollout
step captured as a CUDA graph, `runner.rollout_graphs`, reads them where they are),
then `compute_returns(env.observations)` (bootstrap, returns, advantages), `rollout_reward()` (the
rollout's mean step reward, for the log) and `update()`, whose `Stats` say whether everything stayed
finite (`finite`), what to log (`logged()`) and what the progress line shows of it (`summary()`). The
runner also reads the learning rate and, for an adaptive rule, its floor (`RateFloor`), and prints the
algorithm's `closing_note(cfg, checkpoint)`: where a trained checkpoint goes next. `state_dict()` and
`load_state_dict(state, warm_start)` are what a checkpoint holds of it. Nothing else of an algorithm
is the runner's business.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from pathlib import Path
from typing import Protocol, runtime_checkable

import torch

from warpkick.config import StageConfig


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
    reward_terms: torch.Tensor | None = None
    """Every reward term's raw value r_i, (N, terms) in `REWARD_TABLE` order: N-P3O's `np3o.term_limits`."""

    def tensors(self) -> dict[str, torch.Tensor]:
        """Its tensors but the observations, by field name (a captured rollout step reads them where they are)."""
        names = ("reward", "done", "time_out", "task_reward", "regularization_reward", "reward_terms")
        return {name: getattr(self, name) for name in names if getattr(self, name) is not None}


@dataclasses.dataclass(frozen=True)
class RateFloor:
    """The lowest learning rate an adaptive rule sets, and what the runner says when the rate sits there."""

    rate: float
    rule: str
    """The rule's name ('the KL rule')."""
    why: str
    """Why a rate at its floor matters."""


class Stats(Protocol):
    finite: bool
    """Every loss and gradient of the update was finite (else its parameters must not be kept)."""

    def logged(self) -> dict[str, float]: ...

    def summary(self) -> str:
        """The update's part of the progress line."""
        ...


@runtime_checkable
class Algorithm(Protocol):
    learning_rate: float
    """The rate of the policy's optimizer now."""
    learning_rate_floor: RateFloor | None
    """Where the rate's adaptive rule bottoms out; None for a fixed rate."""

    def act(self, observations: Mapping[str, torch.Tensor]) -> torch.Tensor: ...

    def process_env_step(self, step: EnvStep) -> None: ...

    def compute_returns(self, observations: Mapping[str, torch.Tensor]) -> None: ...

    def rollout_reward(self) -> torch.Tensor:
        """The mean per-step reward of the rollout it stored, as it learns from it (a device scalar)."""
        ...

    def update(self) -> Stats: ...

    def closing_note(self, cfg: StageConfig, checkpoint: Path) -> str:
        """What to do next with the `checkpoint` a run of `cfg` trained ('' where the runner's note says it)."""
        ...

    def state_dict(self) -> dict: ...

    def load_state_dict(self, state: dict, warm_start: bool = False) -> None: ...
