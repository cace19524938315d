"""N-P3O's pieces against hand-computed minibatches: the penalty, its gradient, the normalized violation,
cost returns with time-outs, the warm-up (PPO with a fixed coefficient: test_ppo_fixed.py)."""

from __future__ import annotations

import pytest
import torch
from torch import nn

from warpkick.common.cost import cost_settings, objective_and_cost, survival_per_step
from warpkick.common.modules import ActorCritic
from warpkick.config import NP3OConfig, PPOConfig, WarmStartConfig
from warpkick.kernels import rewards
from warpkick.learn.algorithms import EnvStep
from warpkick.learn.algorithms.np3o import (
    NP3O,
    constraint_penalty,
    cost_surrogate,
    kappa_at,
    new_cost_critic,
    normalized_costs,
)
from warpkick.learn.algorithms.ppo import PPO
from warpkick.learn.storage import RolloutStorage, gae
from warpkick.stages import default_config

CLIP = 0.2
# four samples of one cost channel: normalized cost advantages and the new/old probability ratios
ADVANTAGES = torch.tensor([[1.0], [-1.0], [2.0], [-1.0]])
RATIOS = torch.tensor([1.1, 0.7, 1.5, 1.5])
# max(r A, clip(r) A) per sample: 1.1 (in the clip range), -0.7 (r A > clip(r) A = -0.8), 3.0 (3.0 > 2.4),
# -1.2 (the clipped -1.2 > -1.5: constant in r)
SURROGATE = (1.1 - 0.7 + 3.0 - 1.2) / 4
# d surrogate / d log_prob_i = r_i A_i / 4 where the unclipped term is taken, 0 where the clipped one is
SURROGATE_GRAD = torch.tensor([1.1, -0.7, 3.0, 0.0]) / 4


def penalty_and_grad(violation: float, kappa: float) -> tuple[float, torch.Tensor]:
    log_prob = torch.log(RATIOS).requires_grad_()
    surrogate = cost_surrogate(ADVANTAGES, log_prob, torch.zeros(4), CLIP)
    assert surrogate.item() == pytest.approx(SURROGATE)
    penalty = constraint_penalty(surrogate, torch.tensor([violation]), kappa)
    penalty.backward()
    return penalty.item(), log_prob.grad


def test_the_penalty_is_zero_while_the_constraint_surrogate_holds():
    penalty, grad = penalty_and_grad(violation=-1.0, kappa=2.0)  # 0.55 - 1 < 0
    assert penalty == 0.0
    torch.testing.assert_close(grad, torch.zeros(4))


def test_a_violated_constraint_pushes_along_the_pessimistic_cost_surrogate():
    penalty, grad = penalty_and_grad(violation=0.25, kappa=2.0)
    assert penalty == pytest.approx(2.0 * (SURROGATE + 0.25))
    torch.testing.assert_close(grad, 2.0 * SURROGATE_GRAD)


def test_channels_are_penalized_each_on_its_own():
    surrogate = torch.tensor([0.5, 0.5, 0.5])
    violation = torch.tensor([-1.0, 0.25, 1.0])  # the first one holds
    assert constraint_penalty(surrogate, violation, 0.5).item() == pytest.approx(0.5 * (0.75 + 1.5))


def test_the_normalized_violation_has_the_sign_of_the_discounted_cost_over_the_limit():
    gamma = 0.9
    adv = torch.tensor([[[0.5], [1.5]], [[-1.0], [3.0]]])  # (T=2, N=2, K=1): mu = 1, sigma = sqrt(8.5/3)
    returns = torch.tensor([[[2.0], [4.0]], [[6.0], [8.0]]])  # J = 5: (1 - gamma) J = 0.5
    mu, sigma = 1.0, (8.5 / 3.0) ** 0.5
    for limit in (0.2, 3.0):
        normalized, violation = normalized_costs(adv, returns, torch.tensor([limit]), gamma)
        torch.testing.assert_close(normalized, (adv - mu) / sigma)
        assert violation.item() == pytest.approx((0.5 - limit + mu) / sigma, rel=1e-5)
    assert normalized_costs(adv, returns, torch.tensor([0.2]), gamma)[1].item() > 0  # 0.5 + 1 > 0.2: violated
    assert normalized_costs(adv, returns, torch.tensor([3.0]), gamma)[1].item() < 0  # 0.5 + 1 < 3: satisfied
    # whatever the cost's scale: costs and limit x 100 leave the normalized violation as it is
    scaled = normalized_costs(100 * adv, 100 * returns, torch.tensor([20.0]), gamma)[1]
    torch.testing.assert_close(scaled, normalized_costs(adv, returns, torch.tensor([0.2]), gamma)[1])


def test_the_warm_up_rises_linearly_to_kappa():
    cfg = NP3OConfig(kappa=1.0, kappa_initial=0.2, kappa_warmup_iterations=4)
    assert [kappa_at(i, cfg) for i in (0, 2, 4, 10)] == pytest.approx([0.2, 0.6, 1.0, 1.0])
    assert kappa_at(0, NP3OConfig(kappa=0.7, kappa_warmup_iterations=0)) == 0.7


def test_the_objective_takes_survival_and_the_cost_is_the_regularization_penalties():
    task, regularization = torch.tensor([0.3, 0.0]), torch.tensor([0.02 - 0.05, 0.02])  # survival 0.02 included
    objective, cost = objective_and_cost(task, regularization, 0.02)
    torch.testing.assert_close(objective, task + 0.02)
    torch.testing.assert_close(cost, torch.tensor([0.05, 0.0]))  # a step with no penalty costs nothing


def test_survival_is_out_of_the_cost_and_its_weights():
    cfg = default_config("adapt", "cpu", smoke=True)
    assert survival_per_step(cfg) == pytest.approx(1.0 * cfg.sim.control_dt)  # the table's weight, per step
    weights = cost_settings(cfg)["cost_step_weights"]
    assert "survival" not in weights and weights and all(w <= 0 for w in weights.values())
    cfg.task.reward_weights = {"survival": 2.0}
    assert survival_per_step(cfg) == pytest.approx(2.0 * cfg.sim.control_dt)


class ConstantCritic(nn.Module):
    """A cost critic that says `value` everywhere (a known bootstrap: V_C = value / (1 - gamma), the critic
    predicting the per-step cost)."""

    def __init__(self, value: float):
        super().__init__()
        self.bias = nn.Parameter(torch.tensor([value]))

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.bias.expand(obs.shape[0], 1)


def make_np3o(steps: int, envs: int, cfg: NP3OConfig, ppo: PPOConfig, cost_value: float = 0.5):
    """N-P3O on a small actor-critic whose cost critic says V_C = `cost_value` everywhere."""
    torch.manual_seed(0)
    policy = ActorCritic(4, 4, 2, (8,), (8,), 0.5)
    storage = RolloutStorage(steps, envs, NP3O.fields(("teacher", "teacher"), {"teacher": (4,)}, 2),
                             torch.device("cpu"))
    return NP3O(policy, ConstantCritic((1.0 - ppo.gamma) * cost_value), cfg, ppo, storage)


def test_cost_returns_bootstrap_time_outs_through_the_cost_critic_and_stop_at_falls():
    gamma, lam, v_c = 0.9, 0.8, 0.5
    algo = make_np3o(3, 2, NP3OConfig(cost_limit=0.1), PPOConfig(gamma=gamma, lam=lam), v_c)
    costs = torch.tensor([[0.1, 0.2], [0.3, 0.4], [0.5, 0.6]])
    dones = torch.tensor([[False, False], [True, True], [False, False]])
    time_outs = torch.tensor([[False, False], [True, False], [False, False]])  # env 1 fell at t=1
    obs = torch.randn(3, 2, 4)
    for t in range(3):
        algo.act({"teacher": obs[t]})
        algo.process_env_step(EnvStep({}, torch.zeros(2), dones[t], time_outs[t], torch.zeros(2), -costs[t]))
    stored = costs + gamma * v_c * time_outs.float()
    torch.testing.assert_close(algo.storage["costs"][..., 0], stored)
    algo.compute_returns({"teacher": torch.randn(2, 4)})
    # by hand: a time-out ends the episode with c + gamma V_C(s), a fall with c alone; after both the
    # rollout's last step bootstraps with V_C of the last observation
    expected_returns, expected_adv = gae(stored, torch.full((3, 2), v_c), dones.float(), torch.full((2,), v_c),
                                         gamma, lam)
    torch.testing.assert_close(algo.storage["cost_returns"][..., 0], expected_returns)
    assert expected_returns[1, 0].item() == pytest.approx(0.3 + gamma * v_c)  # the time-out step
    assert expected_returns[1, 1].item() == pytest.approx(0.4)  # the fall
    normalized, violation = normalized_costs(expected_adv[..., None], expected_returns[..., None],
                                             torch.tensor([0.1]), gamma)
    torch.testing.assert_close(algo.storage["cost_advantages"], normalized)
    torch.testing.assert_close(algo._violation, violation)


def test_a_satisfied_constraint_leaves_the_policy_step_of_ppo():
    """With the constraint far from active the penalty is zero, and the policy moves exactly as PPO's."""
    ppo_cfg = PPOConfig(num_learning_epochs=2, num_mini_batches=2, schedule="fixed")
    algo = make_np3o(4, 8, NP3OConfig(cost_limit=1e6), ppo_cfg)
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
            # N-P3O's objective, the task reward, is PPO's reward; its cost, 0.01 a step, is far below the limit
            learner.process_env_step(EnvStep({}, rewards[t], no, no, rewards[t], torch.full((8,), -0.01)))
        learner.compute_returns({"teacher": obs[4]})
        torch.manual_seed(3)
        stats = learner.update()
    assert stats.finite
    for (name, a), b in zip(algo.policy.state_dict().items(), ppo.policy.state_dict().values()):
        torch.testing.assert_close(a, b, msg=name)


def toy_learners(limit: float | None, steps: int, envs: int) -> NP3O | PPO:
    """N-P3O with the constraint at `limit`, its penalty at full strength from the first update, or
    (None) unconstrained PPO; the same actor in each."""
    ppo_cfg = PPOConfig(schedule="fixed", gamma=0.9, lam=0.9)
    torch.manual_seed(0)
    policy = ActorCritic(4, 4, 2, (16,), (16,), 0.5)
    if limit is None:
        return PPO(policy, ppo_cfg, RolloutStorage(steps, envs, PPO.fields("teacher", (4,), 2), torch.device("cpu")))
    storage = RolloutStorage(steps, envs, NP3O.fields(("teacher", "teacher"), {"teacher": (4,)}, 2), torch.device("cpu"))
    cfg = NP3OConfig(cost_limit=limit, kappa=1.0, kappa_initial=1.0, kappa_warmup_iterations=0)
    return NP3O(policy, new_cost_critic(4, (16,)), cfg, ppo_cfg, storage)


def first_action_drop(learner: NP3O | PPO, updates: int, steps: int, envs: int) -> float:
    """How far `updates` updates lower the mean of action 0, whose every step costs 1 + a_0; the task
    reward is zero."""
    probe = torch.randn(256, 4, generator=torch.Generator().manual_seed(5))
    before = learner.policy.actor(probe)[:, 0].mean().item()
    observations, no, zero = torch.Generator().manual_seed(7), torch.zeros(envs, dtype=torch.bool), torch.zeros(envs)
    torch.manual_seed(11)
    for _ in range(updates):
        for _ in range(steps):
            actions = learner.act({"teacher": torch.randn(envs, 4, generator=observations)})
            learner.process_env_step(EnvStep({}, zero, no, no, zero, -(1.0 + actions[:, 0])))
        learner.compute_returns({"teacher": torch.randn(envs, 4, generator=observations)})
        assert learner.update().finite
    return before - learner.policy.actor(probe)[:, 0].mean().item()


def test_an_active_constraint_lowers_the_costly_action_and_ppo_does_not():
    """The cost ~1 a step is far over h = 0.1: five N-P3O updates move the costly action's mean down by
    several times what PPO's updates move it (PPO sees zero reward; only its critic's noise moves it)."""
    steps, envs = 16, 64
    constrained = first_action_drop(toy_learners(0.1, steps, envs), 5, steps, envs)
    unconstrained = first_action_drop(toy_learners(None, steps, envs), 5, steps, envs)
    print(f"action 0's mean fell by {constrained:.3f} under N-P3O, by {unconstrained:.3f} under PPO")
    assert constrained > 0.2 and constrained > unconstrained + 0.2


def test_the_critic_warm_up_fits_the_critics_alone_until_the_cost_estimate_meets_the_cost():
    """A new cost critic bootstraps each rollout's cost return with zero, so the estimate (1 - gamma) J_C
    starts below half the true per-step cost of 0.05 (lambda-returns over a 16-step rollout, a discounted
    horizon of 10); six critic-only updates at the critics' rate (1e-3; at the student's 1e-4, 0.041)
    bring it to the cost, the actor untouched."""
    steps, envs, cost = 16, 32, 0.05
    torch.manual_seed(0)
    storage = RolloutStorage(steps, envs, NP3O.fields(("teacher", "teacher"), {"teacher": (4,)}, 2), torch.device("cpu"))
    algo = NP3O(ActorCritic(4, 4, 2, (16,), (16,), 0.5), new_cost_critic(4, (16,)),
                NP3OConfig(cost_limit=1.0), PPOConfig(gamma=0.9, learning_rate=1e-4, critic_learning_rate=1e-3),
                storage, warm_start=WarmStartConfig(critic_warmup_iterations=6))
    actor = {k: v.clone() for k, v in algo.policy.actor.state_dict().items()}
    critics = [p.clone() for p in (*algo.policy.critic.parameters(), *algo.cost_critic.parameters())]
    observations, no, task = torch.Generator().manual_seed(1), torch.zeros(envs, dtype=torch.bool), torch.full((envs,), 0.1)

    def iteration():
        for _ in range(steps):
            algo.act({"teacher": torch.randn(envs, 4, generator=observations)})
            algo.process_env_step(EnvStep({}, task, no, no, task, torch.full((envs,), -cost)))
        algo.compute_returns({"teacher": torch.randn(envs, 4, generator=observations)})
        return algo.update()

    warmup = [iteration() for _ in range(6)]
    assert all(s.critic_warmup and s.kappa == 0.0 and s.kl == 0.0 and s.cost_per_step == pytest.approx(cost)
               for s in warmup)
    print("cost estimate over the warm-up:", [round(s.cost_estimate, 4) for s in warmup])
    assert warmup[0].cost_estimate < 0.5 * cost and warmup[-1].cost_estimate == pytest.approx(cost, rel=0.05)
    for name, weights in algo.policy.actor.state_dict().items():
        torch.testing.assert_close(weights, actor[name], rtol=0, atol=0)
    assert all(not torch.equal(p, q) for p, q in zip(critics, (*algo.policy.critic.parameters(),
                                                               *algo.cost_critic.parameters())))
    assert algo.updates == 0 and algo.learning_rate == pytest.approx(1e-4)  # the student's rate, kept for it
    after = iteration()  # then the student learns, and kappa's warm-up starts
    assert not after.critic_warmup and after.kappa == NP3OConfig().kappa_initial and algo.updates == 1
    assert not torch.equal(algo.policy.actor[0].weight, actor["0.weight"])


def term_limited_learner(term_limits: dict[str, float], steps: int, envs: int) -> NP3O:
    ppo_cfg = PPOConfig(schedule="fixed", gamma=0.9, lam=0.9)
    torch.manual_seed(0)
    cfg = NP3OConfig(cost_limit=0.1, term_limits=term_limits, kappa=1.0, kappa_initial=1.0, kappa_warmup_iterations=0)
    channels = 1 + len(term_limits)
    storage = RolloutStorage(steps, envs, NP3O.fields(("teacher", "teacher"), {"teacher": (4,)}, 2, channels),
                             torch.device("cpu"))
    return NP3O(ActorCritic(4, 4, 2, (16,), (16,), 0.5), new_cost_critic(4, (16,), channels), cfg, ppo_cfg, storage)


def test_a_term_limit_is_a_cost_channel_of_its_own_that_lowers_its_term_where_it_binds():
    """No regularization cost (channel 0 holds at h = 0.1) and a term, power near the ball, of 10 (1 + a_0) W a
    step: limited to 1 W it lowers action 0 within five updates; without the limit nothing pushes it. The
    channel is logged in the term's units."""
    steps, envs = 16, 64
    column = rewards.TERM_NAMES.index("power_near_ball")
    probe = torch.randn(256, 4, generator=torch.Generator().manual_seed(5))
    drops = []
    for limits in ({"power_near_ball": 1.0}, {}):
        learner = term_limited_learner(limits, steps, envs)
        assert learner.cost_critic[-1].out_features == 1 + len(limits)
        before = learner.policy.actor(probe)[:, 0].mean().item()
        observations, no, zero = torch.Generator().manual_seed(7), torch.zeros(envs, dtype=torch.bool), torch.zeros(envs)
        torch.manual_seed(11)
        history = []
        for _ in range(5):
            for _ in range(steps):
                actions = learner.act({"teacher": torch.randn(envs, 4, generator=observations)})
                terms = torch.zeros(envs, rewards.NUM_TERMS)
                terms[:, column] = 10.0 * (1.0 + actions[:, 0])
                learner.process_env_step(EnvStep({}, zero, no, no, zero, zero, terms))
            learner.compute_returns({"teacher": torch.randn(envs, 4, generator=observations)})
            history.append(learner.update())
            assert history[-1].finite
        drops.append(before - learner.policy.actor(probe)[:, 0].mean().item())
        if limits:
            first, last = history[0], history[-1]
            (term,) = first.term_costs
            assert term.name == "power_near_ball" and term.limit == 1.0 and term.active
            assert 8.0 < term.per_step < 12.0 and first.cost_per_step == 0.0 and not first.active
            assert last.term_costs[0].per_step < term.per_step - 2.0  # ~10 (1 + a_0) W, a_0 pushed down
            logged = first.logged()
            assert logged["cost/power_near_ball/per_step"] == term.per_step and logged["cost/power_near_ball/active"] == 1.0
            assert "power_near_ball" in first.summary()
    print(f"action 0's mean fell by {drops[0]:.3f} with the term's limit, by {drops[1]:.3f} without")
    assert drops[0] > 0.2 and drops[0] > drops[1] + 0.2 and history[-1].term_costs == ()


def test_a_ratio_limit_holds_a_terms_mean_over_the_steps_another_marks():
    """Power near the ball of 10 (1 + a_0) W on the steps near it (a_1 > 0.5, about a third of them), 0 elsewhere:
    `power_near_ball/near_ball` limited to 3 W is their ratio, logged as sum A / sum B of the rollout, held by a
    channel whose own limit is 0 (A - 3 B <= 0); it lowers the power there (a_0) within five updates, where
    without a limit nothing pushes it."""
    steps, envs = 16, 64
    power, near = rewards.TERM_NAMES.index("power_near_ball"), rewards.TERM_NAMES.index("near_ball")
    probe = torch.randn(256, 4, generator=torch.Generator().manual_seed(5))
    drops, ratios = [], []
    for limits in ({"power_near_ball/near_ball": 3.0}, {}):
        learner = term_limited_learner(limits, steps, envs)
        before = learner.policy.actor(probe)[:, 0].mean().item()
        observations, no, zero = torch.Generator().manual_seed(7), torch.zeros(envs, dtype=torch.bool), torch.zeros(envs)
        torch.manual_seed(11)
        measured = []
        for _ in range(5):
            sums = torch.zeros(2)
            for _ in range(steps):
                actions = learner.act({"teacher": torch.randn(envs, 4, generator=observations)})
                terms = torch.zeros(envs, rewards.NUM_TERMS)
                terms[:, near] = (actions[:, 1] > 0.5).float()
                terms[:, power] = terms[:, near] * 10.0 * (1.0 + actions[:, 0])
                sums += terms[:, [power, near]].sum(0)
                learner.process_env_step(EnvStep({}, zero, no, no, zero, zero, terms))
            learner.compute_returns({"teacher": torch.randn(envs, 4, generator=observations)})
            update = learner.update()
            measured.append((sums[0] / sums[1]).item())
            if limits:
                (term,) = update.term_costs
                assert term.name == "power_near_ball/near_ball" and term.limit == 3.0
                assert term.per_step == pytest.approx(measured[-1], rel=1e-5)  # in W over the steps near the ball
        if limits:
            assert learner.limits.tolist() == pytest.approx([0.1, 0.0])
            assert "cost/power_near_ball/near_ball/per_step" in update.logged()
        drops.append(before - learner.policy.actor(probe)[:, 0].mean().item())
        ratios.append((measured[0], measured[-1]))
    print(f"power over the steps near the ball {ratios}; action 0's mean fell by {drops}")
    (limited_first, limited_last), (free_first, free_last) = ratios
    assert limited_last < limited_first - 1.5 and free_last > free_first
    assert drops[0] > 0.15 and drops[1] < 0.1


def test_a_term_limit_on_no_reward_term_or_not_positive_is_refused():
    with pytest.raises(ValueError, match=r"np3o.term_limits names \['power_near'\], not reward-table terms"):
        term_limited_learner({"power_near": 1.0}, 4, 4)
    with pytest.raises(ValueError, match=r"np3o.term_limits names \['near'\], not reward-table terms"):
        term_limited_learner({"power_near_ball/near": 1.0}, 4, 4)
    with pytest.raises(ValueError, match="np3o.term_limits must be per-step values > 0"):
        term_limited_learner({"power_near_ball": 0.0}, 4, 4)


def test_under_bf16_the_students_histories_are_stored_in_bf16_and_the_update_is_the_same():
    """The adapt update under bf16 autocast keeps the student's histories in bf16 (its first layer rounds them
    to bf16 anyway): the same weights after two updates as with fp32 histories, in half their memory."""
    from warpkick import stages
    from warpkick.learn.precision import update_precision

    stage = stages.stage("adapt")
    actor, critic = NP3O.observation_groups(stage)
    dims, envs = {actor: (50, 12), critic: (10,)}, 16
    learners = []
    for precision in ("bf16", "fp32"):
        cfg = default_config("adapt", "cpu")
        cfg.runner.update_precision, cfg.runner.steps_per_env = precision, 8
        cfg.np3o.cost_limit, cfg.warm_start.critic_warmup_iterations = 0.05, 0
        cfg.student.hidden, cfg.ppo.critic_hidden, cfg.np3o.cost_critic_hidden = (16,), (16,), (16,)
        cfg.ppo.num_mini_batches, cfg.ppo.num_learning_epochs = 2, 2
        torch.manual_seed(0)
        learners.append(NP3O.build(cfg, stage, dims, 4, envs, torch.device("cpu")))
    assert learners[0].storage[actor].dtype == torch.bfloat16 and learners[1].storage[actor].dtype == torch.float32
    assert learners[0].storage[critic].dtype == torch.float32
    start = learners[0].policy.student.embed[0].weight.detach().clone()
    for learner in learners:
        g, no, zero = torch.Generator().manual_seed(3), torch.zeros(envs, dtype=torch.bool), torch.zeros(envs)
        torch.manual_seed(4)
        for _ in range(2):
            for _ in range(8):
                learner.act({actor: torch.randn(envs, 50, 12, generator=g), critic: torch.randn(envs, 10, generator=g)})
                learner.process_env_step(EnvStep({}, torch.randn(envs, generator=g), no, no, zero, zero))
            learner.compute_returns({actor: torch.randn(envs, 50, 12, generator=g), critic: torch.randn(envs, 10, generator=g)})
            with update_precision("bf16", torch.device("cpu")):
                assert learner.update().finite
    for (name, p), q in zip(learners[0].policy.named_parameters(), learners[1].policy.parameters()):
        torch.testing.assert_close(p, q, rtol=0, atol=1e-6, msg=name)
    assert not torch.equal(learners[0].policy.student.embed[0].weight, start)  # the student learned
