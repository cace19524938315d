"""PPO with a fixed regularization coefficient, N-P3O's baseline: its folded reward, its clip, PPO's step,
how a run selects it, and old runs that named it by N-P3O's flag."""

from __future__ import annotations

import pytest
import torch

from warpkick import stages
from warpkick.common.modules import ActorCritic
from warpkick.config import PPOConfig, PPOFixedConfig, StageConfig
from warpkick.eval import ablation
from warpkick.learn import algorithms
from warpkick.learn.__main__ import parse_config
from warpkick.learn.algorithms import EnvStep
from warpkick.learn.algorithms.np3o import NP3O
from warpkick.learn.algorithms.ppo import PPO
from warpkick.learn.algorithms.ppo_fixed import PPOFixed
from warpkick.learn.storage import RolloutStorage
from warpkick.sim.env import StrikerEnv
from warpkick.stages import default_config

NO = torch.zeros(4, dtype=torch.bool)


def make(beta: float, clip: bool = False, steps: int = 1, envs: int = 4, ppo: PPOConfig | None = None) -> PPOFixed:
    torch.manual_seed(0)
    storage = RolloutStorage(steps, envs, PPOFixed.fields(("teacher", "teacher"), {"teacher": (4,)}, 2),
                             torch.device("cpu"))
    return PPOFixed(ActorCritic(4, 4, 2, (8,), (8,), 0.5), PPOFixedConfig(beta), ppo or PPOConfig(num_mini_batches=2),
                    storage, clip_reward=clip)


def test_a_fixed_coefficient_folds_the_cost_into_the_reward():
    task, regularization = torch.tensor([0.3, 0.1, 0.0, 0.2]), torch.tensor([-0.03, 0.01, 0.02, -0.1])
    for beta in (1.0, 1.5):
        algo = make(beta)
        algo.act({"teacher": torch.randn(4, 4)})
        algo.process_env_step(EnvStep({}, task + regularization, NO, NO, task, regularization))
        # r = task - beta * cost = task + beta * regularization: beta = 1 is the kick stage's reward
        # (without survival here; it would count once, in the objective, whatever beta)
        torch.testing.assert_close(algo.storage["rewards"][0], task + beta * regularization)
        algo.compute_returns({"teacher": torch.randn(4, 4)})
        stats = algo.update()
        assert stats.finite and stats.cost_per_step == pytest.approx(0.025)  # the mean of (0.03, -0.01, -0.02, 0.1)
        assert "cost/per_step" in stats.logged() and "cost/limit" not in stats.logged()


def test_a_folded_reward_is_clipped_at_zero_where_the_task_clips_its_own():
    task, regularization = torch.tensor([0.3, 0.1, 0.0, 0.2]), torch.tensor([-0.03, -0.2, 0.02, -0.5])
    for clip, expected in ((True, torch.tensor([0.27, 0.0, 0.02, 0.0])), (False, task + regularization)):
        algo = make(1.0, clip)
        algo.act({"teacher": torch.randn(4, 4)})
        algo.process_env_step(EnvStep({}, task + regularization, NO, NO, task, regularization))
        torch.testing.assert_close(algo.storage["rewards"][0], expected)
    # the chase task clips (a chase student's PPO-1.0 then learns the chase teacher's own reward), the kick task not
    chase = default_config("adapt", "cpu")
    chase.task.only_positive_rewards = True
    assert PPOFixed.build(chase, stages.stage("adapt"), StrikerEnv.observation_shapes, StrikerEnv.num_actions, 2,
                          torch.device("cpu")).clip_reward
    assert not default_config("adapt", "cpu").task.only_positive_rewards


def test_without_a_cost_it_takes_the_policy_step_of_ppo():
    """Its update is PPO's: fed a reward with no cost, it moves the policy exactly as PPO does."""
    ppo_cfg = PPOConfig(num_learning_epochs=2, num_mini_batches=2, schedule="fixed")
    algo = make(1.5, steps=4, envs=8, ppo=ppo_cfg)
    torch.manual_seed(1)
    obs, rewards = torch.randn(5, 8, 4), torch.randn(4, 8)
    ppo = PPO(ActorCritic(4, 4, 2, (8,), (8,), 0.5), ppo_cfg, RolloutStorage(4, 8, PPO.fields("teacher", (4,), 2),
                                                                             torch.device("cpu")))
    ppo.policy.load_state_dict(algo.policy.state_dict())
    no = torch.zeros(8, dtype=torch.bool)
    for learner in (algo, ppo):
        torch.manual_seed(2)
        for t in range(4):
            learner.act({"teacher": obs[t]})
            learner.process_env_step(EnvStep({}, rewards[t], no, no, rewards[t], torch.zeros(8)))
        learner.compute_returns({"teacher": obs[4]})
        torch.manual_seed(3)
        assert learner.update().finite
    for (name, a), b in zip(algo.policy.state_dict().items(), ppo.policy.state_dict().values()):
        torch.testing.assert_close(a, b, msg=name)


def test_a_run_selects_it_as_a_baseline_of_its_stage():
    cfg = default_config("adapt", "cpu", smoke=True)
    assert algorithms.algorithm_class(stages.stage("adapt"), cfg) is NP3O
    cfg.algorithm = "ppo_fixed"
    assert algorithms.algorithm_class(stages.stage("adapt"), cfg) is PPOFixed
    networks = algorithms.networks_for(cfg, stages.stage("adapt"), StrikerEnv.observation_shapes, 23)
    assert set(networks) == {"actor", "normalizer", "critic", "critic_normalizer"}  # no cost critic
    cfg.runner.init, cfg.ppo_fixed.cost_coefficient = "student.pt", -1.0
    assert PPOFixed.config_problems(cfg) == ["ppo_fixed.cost_coefficient must be >= 0, got -1.0"]
    cfg.ppo_fixed.cost_coefficient, cfg.np3o.term_limits = 1.0, {"power_near_ball": 60.0}
    assert PPOFixed.config_problems(cfg) == ["np3o.term_limits {'power_near_ball': 60.0} are N-P3O's constraints; PPO "
                                             "with a fixed coefficient has none: drop them, or train --algorithm np3o"]
    chase = default_config("chase", "cpu", smoke=True)
    chase.algorithm = "ppo_fixed"
    with pytest.raises(ValueError, match="stage 'chase' trains with ppo, not --algorithm ppo_fixed"):
        algorithms.check(chase, stages.stage("chase"))


def test_the_old_flag_says_its_new_spelling_and_an_old_run_reads_as_this_algorithm():
    with pytest.raises(ValueError, match="--np3o.cost-coefficient is now --algorithm ppo_fixed "
                                         "--ppo-fixed.cost-coefficient"):
        parse_config(["--stage", "adapt", "--np3o.cost-coefficient", "1.5"])
    old = default_config("adapt", "cpu", smoke=True).to_dict()
    del old["algorithm"], old["ppo_fixed"]
    for coefficient, expected in ((1.5, ("ppo_fixed", 1.5)), (None, ("np3o", None))):
        old["np3o"]["cost_coefficient"] = coefficient  # as a run saved it before ppo_fixed existed
        cfg = StageConfig.from_dict(old)
        assert (stages.stage("adapt").algorithm_of(cfg), cfg.ppo_fixed.cost_coefficient if coefficient else None) \
            == expected
        assert ablation.method({"stage": "adapt", "config": old}) == expected
