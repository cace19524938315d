"""An rsl_rl checkpoint as a warpkick one.

What it converts: the actor MLP and its log-std (the policy `warpkick.eval`, `play` and export read),
the actor's observation normalizer (warpkick's teacher normalizes actor and critic with one: the
actor's statistics are taken, the variance remapped so that warpkick's `(x - mean) / sqrt(var + eps^2)`
equals rsl_rl's `(x - mean) / (sqrt(var) + eps)` exactly) and the critic MLP (fed the actor's
normalization here, so its values are approximate until a resumed run refits it). The optimizer state
is a fresh one: a run that resumes the converted checkpoint restarts Adam's moments.
"""

from __future__ import annotations

from pathlib import Path

import torch

from warpkick import stages
from warpkick.config import StageConfig
from warpkick.kernels.rewards import TERM_NAMES
from warpkick.learn import algorithms
from warpkick.learn.checkpoint import CheckpointError, current_commit, save_checkpoint
from warpkick.sim.env import StrikerEnv


def _layers(state: dict, prefix: str) -> dict[str, torch.Tensor]:
    """rsl_rl's `mlp.<i>.*` of a model as warpkick's `<prefix>.<i>.*` (the same Sequential indices)."""
    return {f"{prefix}.{k.removeprefix('mlp.')}": v for k, v in state.items() if k.startswith("mlp.")}


def to_warpkick(rsl_path: str | Path, cfg: StageConfig, out: str | Path, *, env_steps: int, wall_time_s: float,
                device: str = "cpu") -> Path:
    """Write the warpkick checkpoint of the rsl_rl checkpoint `rsl_path`, trained under `cfg`, to `out`."""
    saved = torch.load(rsl_path, map_location="cpu", weights_only=False)
    if not isinstance(saved, dict) or "actor_state_dict" not in saved:
        raise CheckpointError(f"{rsl_path} is not an rsl_rl checkpoint (no actor_state_dict)")
    stage = stages.stage(cfg.stage)
    networks = algorithms.networks_for(cfg, stage, StrikerEnv.observation_shapes, StrikerEnv.num_actions)
    learner = algorithms.build(cfg, stage, StrikerEnv.observation_shapes, StrikerEnv.num_actions, 1,
                               torch.device(device))
    actor, critic = saved["actor_state_dict"], saved["critic_state_dict"]
    policy = {"log_std": actor["distribution.log_std_param"], **_layers(actor, "actor"), **_layers(critic, "critic")}
    ours = learner.policy.state_dict()
    if set(policy) != set(ours) or any(policy[k].shape != ours[k].shape for k in ours):
        raise CheckpointError(f"{rsl_path}'s networks do not match stage {cfg.stage!r}'s with these ppo settings "
                              f"(layers {sorted(policy)} against {sorted(ours)}): train and convert with the same "
                              "options")
    learner.policy.load_state_dict(policy)
    if "obs_normalizer._mean" in actor:
        eps = learner.normalizer.eps
        std = actor["obs_normalizer._std"].squeeze(0)
        learner.normalizer.load_state_dict({"mean": actor["obs_normalizer._mean"].squeeze(0),
                                            "var": (std + eps) ** 2 - eps ** 2,
                                            "count": actor["obs_normalizer.count"]})
    payload = {"stage": cfg.stage, "config": cfg.to_dict(), "iteration": int(saved.get("iter", 0)),
               "env_steps": int(env_steps), "wall_time_s": float(wall_time_s), "commit": current_commit(),
               "device": device, "ranks": 1, "networks": networks,
               "reward_weights": dict(zip(TERM_NAMES, (stages.step_weights(cfg) / cfg.sim.control_dt).tolist())),
               "parent": None, "trained_by": f"rsl_rl {Path(rsl_path).name}", **learner.state_dict()}
    save_checkpoint(out, payload)
    return Path(out)
