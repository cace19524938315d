"""The adapt stage's objective / cost split of the env's rewards, which N-P3O trains on and the evaluation and
the cost-limit measurement report."""

from __future__ import annotations

import torch

from warpkick import stages
from warpkick.config import StageConfig
from warpkick.kernels import rewards

SURVIVAL = "survival"
"""The regularization group's one bonus (r = 1 every step): N-P3O counts it in the objective."""


def objective_and_cost(task_reward: torch.Tensor, regularization_reward: torch.Tensor,
                       survival_reward: float) -> tuple[torch.Tensor, torch.Tensor]:
    """What N-P3O maximizes (the task reward and the survival bonus) and what it constrains (the
    regularization penalties), from the env's weighted sums and survival's per-step reward."""
    return task_reward + survival_reward, survival_reward - regularization_reward


def _step_weights(cfg: StageConfig) -> dict[str, float]:
    weights = stages.step_weights(cfg)
    return {t.name: float(w) for t, w in zip(rewards.REWARD_TABLE, weights) if t.group == "regularization"}


def survival_per_step(cfg: StageConfig) -> float:
    """Survival's share of the env's per-step regularization reward: its step weight w dt (r = 1)."""
    return _step_weights(cfg)[SURVIVAL]


def cost_settings(cfg: StageConfig) -> dict:
    """What a per-step cost depends on beyond the policy: the control period, the robot's body (which of its
    parts collide) and the weights of the penalties that weigh (a term at 0 costs nothing)."""
    return comparable({"sim.dt": cfg.sim.dt, "sim.substeps": cfg.sim.substeps,
                       "sim.self_collisions": cfg.sim.self_collisions,
                       "cost_step_weights": {k: w for k, w in _step_weights(cfg).items() if k != SURVIVAL}})


def comparable(settings: dict) -> dict:
    """Cost settings (`cost_settings`, or a record's written before it left out zero weights) without the
    penalties weighted 0, so that a term added to the table at 0 leaves every measured limit valid."""
    weights = {k: w for k, w in settings["cost_step_weights"].items() if w != 0}
    return {**settings, "cost_step_weights": weights}
