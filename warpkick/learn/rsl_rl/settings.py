"""A stage's PPO settings as rsl_rl's train config."""

from __future__ import annotations

from warpkick import stages
from warpkick.config import StageConfig


def obs_groups(cfg: StageConfig) -> dict[str, list[str]]:
    """rsl_rl's observation sets from the stage's networks: its actor's and critic's groups."""
    stage = stages.stage(cfg.stage)
    if stage.algorithm != "ppo":
        raise ValueError(f"stage {cfg.stage!r} trains by {stage.algorithm}, not PPO: rsl_rl's OnPolicyRunner runs the "
                         "PPO stages (chase, kick)")
    return {"actor": [stage.observations["actor"]], "critic": [stage.observations["critic"]]}


def train_cfg(cfg: StageConfig, experiment: str = "warpkick") -> dict:
    """rsl_rl 5.5's train config with warpkick's PPO settings: MLPs of the same sizes (ELU), an
    empirical observation normalizer per network (warpkick shares one: the same statistics of the same
    group), a Gaussian with a state-independent std per joint from `ppo.init_noise_std`, the same
    losses, rates, KL rule, epochs, minibatches and rollout length."""
    p, r = cfg.ppo, cfg.runner
    if p.critic_learning_rate:
        raise ValueError("ppo.critic_learning_rate (the critics' own rate) has no rsl_rl counterpart: its PPO steps "
                         "actor and critic with one optimizer; give --ppo.critic-learning-rate 0")
    if p.learning_rate_bounds != (1e-5, 1e-2):
        raise ValueError(f"ppo.learning_rate_bounds {p.learning_rate_bounds}: rsl_rl's KL rule keeps the rate in "
                         "(1e-5, 1e-2)")
    distribution = {"class_name": "GaussianDistribution", "init_std": p.init_noise_std, "std_type": "log"}
    return {
        "num_steps_per_env": r.steps_per_env,
        "save_interval": r.save_interval,
        "obs_groups": obs_groups(cfg),
        "logger": "tensorboard",
        "experiment_name": experiment,
        "run_name": r.run_name,
        "multi_gpu": None,
        "check_for_nan": True,
        "actor": {"class_name": "MLPModel", "hidden_dims": list(p.actor_hidden), "activation": "elu",
                  "obs_normalization": p.normalize_observations, "distribution_cfg": distribution},
        "critic": {"class_name": "MLPModel", "hidden_dims": list(p.critic_hidden), "activation": "elu",
                   "obs_normalization": p.normalize_observations},
        "algorithm": {
            "class_name": "PPO", "num_learning_epochs": p.num_learning_epochs, "num_mini_batches": p.num_mini_batches,
            "clip_param": p.clip_param, "gamma": p.gamma, "lam": p.lam, "value_loss_coef": p.value_loss_coef,
            "entropy_coef": p.entropy_coef, "learning_rate": p.learning_rate, "max_grad_norm": p.max_grad_norm,
            "use_clipped_value_loss": p.use_clipped_value_loss, "schedule": p.schedule, "desired_kl": p.desired_kl,
            "normalize_advantage_per_mini_batch": False,
        },
    }
