"""PPO's pieces against hand-computed values; runs, checkpoints, resume, warm start and refusals."""

from __future__ import annotations

import dataclasses
import json
import signal
from pathlib import Path

import numpy as np
import pytest
import torch
from torch.distributions import Normal, kl_divergence

from warpkick.common.checkpoint import (
    CheckpointError,
    load_checkpoint,
    save_checkpoint,
    with_inputs_where_they_are,
)
from warpkick.common.modules import ActorCritic, EmpiricalNormalization
from warpkick.config import CPU_MINUTES, CPU_WORLDS, PPOConfig
from warpkick.eval.__main__ import main as eval_main
from warpkick.eval.protocol import eval_flags
from warpkick.kernels.rewards import TERM_NAMES
from warpkick.learn.__main__ import main as cli_main
from warpkick.learn.__main__ import parse_config
from warpkick.learn.algorithms import EnvStep
from warpkick.learn.algorithms.np3o import NP3O
from warpkick.learn.algorithms.ppo import (
    PPO,
    adapt_learning_rate,
    gaussian_kl,
    surrogate_loss,
    value_loss,
    warm_start_log_std,
)
from warpkick.learn.runner import Runner, seconds_per_iteration
from warpkick.learn.storage import RolloutStorage, gae
from warpkick.stages import default_config
from warpkick.tools.card import CardError, evaluation_stems, running_mean, write_card

CHECKPOINTS = Path(__file__).resolve().parents[1] / "checkpoints"
SHIPPED_CHASE = CHECKPOINTS / "chase" / "checkpoint.pt"


def test_gae_on_a_known_sequence():
    rewards = torch.tensor([[1.0], [0.0], [2.0]])
    values = torch.tensor([[0.5], [0.4], [0.3]])
    dones = torch.tensor([[0.0], [1.0], [0.0]])
    returns, adv = gae(rewards, values, dones, torch.tensor([0.2]), gamma=0.9, lam=0.8)
    # t=2: 2 + 0.9*0.2 - 0.3; t=1 ends an episode: 0 - 0.4; t=0: (1 + 0.9*0.4 - 0.5) + 0.9*0.8*(-0.4)
    torch.testing.assert_close(adv.squeeze(1), torch.tensor([0.572, -0.4, 1.88]))
    torch.testing.assert_close(returns.squeeze(1), torch.tensor([1.072, 0.0, 2.18]))


def test_clipped_losses():
    adv = torch.tensor([1.0, -1.0])
    old = torch.zeros(2)
    new = torch.log(torch.tensor([1.5, 0.5]))
    # adv=+1, ratio 1.5 -> min(1.5, 1.2) = 1.2; adv=-1, ratio 0.5 -> min(-0.5, -0.8) = -0.8 (negated, averaged)
    assert surrogate_loss(adv, new, old, 0.2).item() == pytest.approx(-0.2)
    v = value_loss(torch.tensor([1.0]), torch.tensor([0.5]), torch.tensor([2.0]), 0.2, clipped=True)
    assert v.item() == pytest.approx(1.69)  # the clipped value 0.7 is further from the return
    assert value_loss(torch.tensor([1.0]), torch.tensor([0.5]), torch.tensor([2.0]), 0.2, clipped=False).item() == 1.0


def test_kl_and_the_adaptive_learning_rate():
    mu0, s0, mu1, s1 = torch.randn(5, 3), torch.rand(5, 3) + 0.1, torch.randn(5, 3), torch.rand(5, 3) + 0.1
    expected = kl_divergence(Normal(mu0, s0), Normal(mu1, s1)).sum(-1)
    torch.testing.assert_close(gaussian_kl(mu0, s0, mu1, s1), expected)

    def rule(lr, kl):
        return adapt_learning_rate(torch.tensor(lr, dtype=torch.float64), torch.tensor(kl), 0.01).item()

    assert rule(1e-3, 0.05) == pytest.approx(1e-3 / 1.5)
    assert rule(1e-3, 0.001) == pytest.approx(1.5e-3)
    assert rule(1e-3, 0.01) == 1e-3 and rule(1e-3, 0.0) == 1e-3
    assert rule(1.2e-5, 1.0) == 1e-5 and rule(9e-3, 0.0001) == 1e-2


def test_empirical_normalization_matches_batch_statistics():
    norm = EmpiricalNormalization(3).train()
    batches = [torch.randn(100, 3) * torch.tensor([1.0, 2.0, 5.0]) + 3.0 for _ in range(4)]
    for b in batches:
        norm(b)
    data = torch.cat(batches)
    torch.testing.assert_close(norm.mean, data.mean(0), rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(norm.var, data.var(0, unbiased=False), rtol=1e-4, atol=1e-4)
    norm.eval()
    before = norm.mean.clone()
    out = norm(torch.ones(2, 3))
    torch.testing.assert_close(norm.mean, before)  # frozen in eval
    torch.testing.assert_close(out, (torch.ones(2, 3) - before) / norm.std)


def storage(steps: int, envs: int) -> RolloutStorage:
    """PPO's storage of a 4-d `teacher` observation and 2 actions."""
    return RolloutStorage(steps, envs, PPO.fields("teacher", (4,), 2), torch.device("cpu"))


def env_step(reward, done, time_out) -> EnvStep:
    return EnvStep({}, reward, done, time_out)


def test_time_outs_are_bootstrapped_and_dones_cut():
    policy = ActorCritic(4, 4, 2, (8,), (8,), 0.5)
    ppo = PPO(policy, PPOConfig(gamma=0.9), storage(1, 3))
    obs = torch.randn(3, 4)
    ppo.act({"teacher": obs})
    values = policy.evaluate(obs).detach()
    ppo.process_env_step(env_step(torch.ones(3), torch.tensor([False, True, True]), torch.tensor([False, False, True])))
    torch.testing.assert_close(ppo.storage["rewards"][0], 1.0 + 0.9 * values * torch.tensor([0.0, 0.0, 1.0]))
    torch.testing.assert_close(ppo.storage["dones"][0], torch.tensor([0.0, 1.0, 1.0]))


def test_update_improves_the_surrogate_on_a_fixed_batch():
    torch.manual_seed(0)
    policy = ActorCritic(4, 4, 2, (32,), (32,), 0.5)
    ppo = PPO(policy, PPOConfig(num_mini_batches=2, num_learning_epochs=4, schedule="fixed", learning_rate=3e-3),
              storage(8, 16))
    never = torch.zeros(16, dtype=torch.bool)
    for _ in range(8):
        obs = torch.randn(16, 4)
        actions = ppo.act({"teacher": obs})
        ppo.process_env_step(env_step(-(actions ** 2).sum(-1), never, never))
    ppo.compute_returns({"teacher": torch.randn(16, 4)})
    obs = ppo.storage["teacher"].flatten(0, 1)
    before = -(policy.actor(obs) ** 2).sum(-1).mean()
    stats = ppo.update()
    after = -(policy.actor(obs) ** 2).sum(-1).mean()
    assert after > before and stats.kl > 0 and ppo.storage.step == 0


def filled_ppo(cfg: PPOConfig) -> PPO:
    torch.manual_seed(0)
    policy = ActorCritic(4, 4, 2, (32,), (32,), 0.5)
    ppo = PPO(policy, cfg, storage(8, 16))
    never = torch.zeros(16, dtype=torch.bool)
    for _ in range(8):
        ppo.act({"teacher": torch.randn(16, 4)})
        ppo.process_env_step(env_step(torch.randn(16), never, never))
    ppo.compute_returns({"teacher": torch.randn(16, 4)})
    return ppo


def test_the_kl_rule_runs_after_every_minibatch_and_the_optimizer_uses_its_rate():
    # a KL far below the target raises the rate x1.5 per minibatch, 2 minibatches x 4 epochs, except the
    # first: the policy has not moved yet, its KL is exactly 0, and the rule leaves a zero KL alone
    ppo = filled_ppo(PPOConfig(num_mini_batches=2, num_learning_epochs=4, schedule="adaptive",
                               learning_rate=1e-4, desired_kl=1e3))
    assert ppo.update().learning_rate == pytest.approx(1e-4 * 1.5 ** 7)
    frozen = filled_ppo(PPOConfig(num_mini_batches=2, num_learning_epochs=4, schedule="fixed"))
    frozen.set_learning_rate(0.0)
    before = [p.detach().clone() for p in frozen.policy.parameters()]
    frozen.update()
    assert all(torch.equal(a, b) for a, b in zip(before, frozen.policy.parameters()))


# --- runs, checkpoints ----------------------------------------------------------------------------

def tiny(stage, tmp_path, name, **runner):
    cfg = default_config(stage, "cpu", smoke=True)
    cfg.sim.nworld, cfg.sim.device = 4, "cpu"
    cfg.runner.steps_per_env, cfg.runner.iterations, cfg.runner.save_interval = 8, 2, 1
    cfg.runner.log_dir, cfg.runner.run_name = str(tmp_path), name
    cfg.ppo.actor_hidden = cfg.ppo.critic_hidden = (32, 32)
    for k, v in runner.items():
        setattr(cfg.runner, k, v)
    return cfg


@pytest.fixture(scope="module")
def chase_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("runs")
    path = Runner(tiny("chase", tmp, "chase")).learn()
    return tmp, path


def test_a_short_chase_run_writes_a_checkpoint_and_logs(chase_run):
    tmp, path = chase_run
    ckpt = load_checkpoint(path)
    assert ckpt["stage"] == "chase" and ckpt["iteration"] == 2 and ckpt["env_steps"] == 2 * 8 * 4
    assert all(t.device.type == "cpu" for t in ckpt["policy"].values())  # loads on any machine
    assert ckpt["config"]["sim"]["nworld"] == 4 and ckpt["commit"]
    # the reward weights it trained with, per second, in full (the config holds only overrides)
    assert ckpt["reward_weights"]["feet_swing"] == pytest.approx(3.0) and list(ckpt["reward_weights"]) == list(TERM_NAMES)
    rows = [json.loads(line) for line in (tmp / "chase" / "metrics.jsonl").read_text().splitlines()]
    assert [r["iteration"] for r in rows] == [1, 2] and rows[-1]["perf/env_steps_per_s"] > 0
    assert any(p.name.startswith("events.out.tfevents") for p in (tmp / "chase").iterdir())


def test_resume_continues_with_the_same_optimizer_and_normalizer(chase_run):
    tmp, path = chase_run
    ckpt = load_checkpoint(path)
    runner = Runner(tiny("chase", tmp, "resumed", resume=str(path), iterations=3))
    assert runner.iteration == 2
    opt = runner.algorithm.optimizer.state_dict()
    for k, state in ckpt["optimizer"]["state"].items():
        torch.testing.assert_close(opt["state"][k]["exp_avg"], state["exp_avg"])
    torch.testing.assert_close(runner.algorithm.normalizer.mean, ckpt["normalizer"]["mean"])
    assert runner.algorithm.learning_rate == ckpt["learning_rate"]
    resumed = runner.learn()
    assert load_checkpoint(resumed)["iteration"] == 3 and resumed.parent == tmp / "resumed"
    assert load_checkpoint(path)["iteration"] == 2  # a resumed run writes its own folder


class FakeClock:
    """Wall-clock time that passes only when a test says so."""

    def __init__(self):
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


def test_budget_is_not_spent_by_a_slow_first_iteration(tmp_path):
    clock = FakeClock()
    runner = Runner(tiny("chase", tmp_path, "budget", iterations=1000, save_interval=1000, max_minutes=20 / 60),
                    clock=clock)
    rollout = runner.rollout

    def timed_rollout():
        # 10 s for the first iteration (kernel compilation and graph capture on a cold GPU host), then 5 s each
        clock.now += 10.0 if runner.iteration == 0 else 5.0
        rollout()

    runner.rollout = timed_rollout
    path = runner.learn()
    # 10 s, 15 s, 20 s: projecting the first 10 s onto the next iteration would stop at 1; a third would end past 20 s
    assert load_checkpoint(path)["iteration"] == 3 and clock.now == 20.0


def test_sigterm_stops_the_run_and_saves_it(tmp_path):
    runner = Runner(tiny("chase", tmp_path, "term", iterations=5, save_interval=100))
    update = runner.algorithm.update

    def update_then_terminated():
        stats = update()
        if runner.iteration == 1:  # during the second iteration, as a scheduler's preemption would
            signal.raise_signal(signal.SIGTERM)
        return stats

    runner.algorithm.update = update_then_terminated
    before = signal.getsignal(signal.SIGTERM)
    path = runner.learn()
    assert load_checkpoint(path)["iteration"] == 1 and signal.getsignal(signal.SIGTERM) is before


def test_the_card_of_a_continued_run_names_its_origin_and_how_to_reproduce_it(chase_run, tmp_path):
    _, path = chase_run
    done = load_checkpoint(path)["iteration"]
    continued = Runner(tiny("chase", tmp_path, "continued", resume=str(path), iterations=done + 1)).learn()
    evaluation = tmp_path / "eval"
    assert eval_main(["--checkpoint", str(continued), "--protocol", "real", "--episode-s", "0.1", "--device", "cpu",
                      "--out", str(evaluation)]) == 0
    card = write_card(tmp_path / "continued", tmp_path / "card", eval_dirs=[evaluation], notes="two legs")
    text = card.read_text()
    assert f"{done + 1} iterations" in text and f"continued from `{path}`" in text and "two legs" in text
    assert "## Evaluation: real protocol (15 trials, cpu)" in text and "--protocol real --episode-s 0.1 --seed 0`" in text
    assert (tmp_path / "card" / "eval-real-metrics.json").exists() and "eval-real-summary.md" in text
    assert f"--runner.resume {path}" in text and "--sim.nworld 4" in text
    assert (tmp_path / "card" / "learning_curve.png").stat().st_size > 0
    assert load_checkpoint(tmp_path / "card" / "checkpoint.pt")["iteration"] == done + 1
    np.testing.assert_allclose(running_mean(np.array([1.0, 2.0, 3.0, 6.0]), 2), [1.0, 1.5, 2.5, 4.5])


def test_kick_warm_starts_from_chase_and_refuses_mismatches(chase_run, tmp_path):
    _, path = chase_run
    cfg = tiny("kick", tmp_path, "kick", init=str(path))
    runner = Runner(cfg)
    chase = load_checkpoint(path)
    for k, v in chase["policy"].items():  # every weight; the std as the stage's warm start scales it
        expected = warm_start_log_std(chase, cfg.warm_start) if k == "log_std" else v
        torch.testing.assert_close(runner.algorithm.policy.state_dict()[k], expected)
    assert cfg.warm_start.scales_std
    assert runner.iteration == 0 and runner.algorithm.learning_rate == chase["learning_rate"]
    kick_path = runner.learn()
    # resuming chase from a kick checkpoint: wrong stage
    with pytest.raises(CheckpointError, match="'kick' checkpoint"):
        Runner(tiny("chase", tmp_path, "x", resume=str(kick_path)))
    # a checkpoint with another observation layout
    bad = load_checkpoint(path)
    bad["networks"]["actor"]["input_shape"] = [99]
    bad_path = tmp_path / "bad.pt"
    save_checkpoint(bad_path, {k: v for k, v in bad.items() if k != "format"})
    with pytest.raises(CheckpointError, match="num_obs = 99"):
        Runner(tiny("kick", tmp_path, "y", init=str(bad_path)))
    (tmp_path / "junk.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match="not a readable"):
        Runner(tiny("kick", tmp_path, "z", init=str(tmp_path / "junk.pt")))
    with pytest.raises(CheckpointError, match="does not exist"):
        Runner(tiny("kick", tmp_path, "w", init=str(tmp_path / "missing.pt")))


def test_cli_options_and_short_forms():
    cfg = parse_config(["--stage", "kick", "--device", "cpu", "--smoke", "--init", str(SHIPPED_CHASE), "--max-minutes=20",
                        "--nworld", "64", "--task.reward-weights", "ball_velocity", "5.0"])
    assert cfg.stage == "kick" and cfg.runner.init == str(SHIPPED_CHASE) and cfg.runner.max_minutes == 20
    assert cfg.sim.nworld == 64 and cfg.sim.device == "cpu"  # the run's own, not the checkpoint's 4096 on auto
    # the warm start's physics and control are the gait's: the shipped chase teacher learned at 5 ms x 4
    assert (cfg.sim.dt, cfg.sim.substeps, cfg.control.delay_substeps) == (0.005, 4, (0, 3))
    assert parse_config(["--stage", "kick", "--device", "cpu", "--init", str(SHIPPED_CHASE), "--sim.dt", "0.004"]).sim.dt == 0.004
    assert cfg.task.reward_weights == {"ball_velocity": 5.0} and cfg.task.robot_annulus == (0.5, 2.0)
    assert parse_config(["--stage", "chase", "--device", "cpu", "--smoke"]).sim.nworld == 32  # the smoke configuration
    cpu = parse_config(["--stage", "chase", "--device", "cpu"])  # the CPU training configuration: bounded
    assert (cpu.sim.nworld, cpu.runner.max_minutes, cpu.runner.smoke) == (CPU_WORLDS, CPU_MINUTES, False)
    # named weights are NAME WEIGHT pairs whatever the default holds (the student's default weights the head)
    student = ["--stage", "distill", "--device", "cpu", "--teacher", str(CHECKPOINTS / "kick" / "checkpoint.pt")]
    assert parse_config(student).dagger.loss_weights == {"head": 0.25}
    assert parse_config([*student, "--dagger.loss-weights", "legs", "2", "head", "0.5"]).dagger.loss_weights == {
        "legs": 2.0, "head": 0.5}
    with pytest.raises(SystemExit):
        parse_config([*student, "--dagger.loss-weights", "legs"])


def test_cli_refuses_bad_input_with_a_message(tmp_path, capsys):
    assert cli_main(["--stage", "kick", "--sim.device", "cpu", "--smoke", "--init", str(tmp_path / "none.pt")]) == 2
    assert "does not exist" in capsys.readouterr().err
    assert cli_main(["--stage", "chase", "--sim.device", "cpu", "--smoke", "--sim.nworld", "0"]) == 2
    assert "sim.nworld must be >= 1" in capsys.readouterr().err
    assert cli_main(["--stage", "adapt", "--sim.device", "cpu", "--smoke"]) == 2
    assert "--stage adapt refines a distilled student: give --init CKPT" in capsys.readouterr().err
    with pytest.raises(SystemExit, match="unknown stage"):
        cli_main(["--stage", "dribble"])


@pytest.mark.parametrize("stage", ["chase", "kick", "distill", "adapt"])
def test_help_lists_the_options_of_every_stage_without_a_checkpoint(stage, capsys):
    with pytest.raises(SystemExit) as exited:
        cli_main(["--stage", stage, "--device", "cpu", "--help"])
    out = capsys.readouterr().out
    assert exited.value.code == 0 and f"(default: {stage})" in out
    assert all(option in out for option in ("--dagger.teacher", "--runner.init", "--np3o.cost-limit", "--sim.dt"))


def test_help_shows_a_given_checkpoints_values_as_defaults(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    save_checkpoint(Path("t.pt"), load_checkpoint(CHECKPOINTS / "chase" / "checkpoint.pt"))
    with pytest.raises(SystemExit) as exited:
        cli_main(["--stage", "distill", "--device", "cpu", "--teacher", "t.pt", "--help"])
    assert exited.value.code == 0 and "(default: t.pt)" in capsys.readouterr().out


@pytest.mark.slow
def test_the_readme_main_job_runs_to_completion(tmp_path, capsys):
    assert cli_main(["--stage", "chase", "--sim.device", "cpu", "--smoke", "--runner.log-dir", str(tmp_path)]) == 0
    assert list(tmp_path.glob("chase-*/checkpoint.pt"))
    last = capsys.readouterr().out.splitlines()[-2:]  # what it showed, and what to run next
    assert "this was a smoke run (10 iterations x 32 worlds x 24 steps" in last[0]
    assert "next: train without --smoke" in last[1]


def test_time_per_iteration_leaves_out_the_compiling_first_iteration():
    assert seconds_per_iteration(90.0, 90.0, 1) == 90.0  # nothing else known yet
    assert seconds_per_iteration(90.0 + 4 * 0.25, 90.0, 5) == pytest.approx(0.25)
    # a 3-minute budget after a 90 s first iteration: the next iteration is projected at 0.25 s, not 45 s
    assert 91.0 + seconds_per_iteration(91.0, 90.0, 5) < 180.0


def test_a_cards_second_evaluation_of_a_protocol_keeps_its_own_files():
    dirs = [Path("a/eval50"), Path("a/paper-perception"), Path("b/chase")]
    assert evaluation_stems(dirs, ["grid", "grid", "chase"]) == ["eval-grid", "eval-grid-paper-perception", "eval-chase"]
    with pytest.raises(CardError, match="different names"):
        evaluation_stems([Path("a/x"), Path("b/x"), Path("c/x")], ["grid", "grid", "grid"])


def test_a_card_reproduces_an_evaluation_with_the_options_its_protocol_reads():
    c = {"protocol": "grid", "episode_s": 20.0, "trials": 50, "grid_step": 1.0, "seed": 0}
    assert eval_flags(c) == "--protocol grid --episode-s 20 --trials 50 --grid-step 1 --seed 0"
    assert eval_flags({**c, "protocol": "chase", "episode_s": 10.0}) == "--protocol chase --episode-s 10 --trials 50 --seed 0"
    assert eval_flags({**c, "protocol": "real"}) == "--protocol real --episode-s 20 --seed 0"  # 3 trials, fixed positions
    assert eval_flags({**c, "noisy_perception": True}).endswith("--seed 0 --noisy-perception")  # a student's


def test_a_cards_reproduce_line_is_one_shell_command_whatever_its_values_hold():
    import shlex

    from warpkick.stages import default_config
    from warpkick.config import apply_overrides
    from warpkick.tools.card import cli_command

    cfg = default_config("chase", "cpu")
    cfg.np3o.cost_limit_source = "1.5 x 0.086, the chase gait's cost: python -m warpkick.eval.cost_limit --seeds 0 1"
    cfg.control.delay_substeps = (0, 3)
    cfg.task.only_positive_rewards, cfg.dagger.copy_teacher_std = False, False
    cfg.task.ball_velocity_min = None
    args = shlex.split(cli_command(cfg))
    assert args[args.index("--np3o.cost-limit-source") + 1] == cfg.np3o.cost_limit_source
    assert args[args.index("--control.delay-substeps") + 1:][:2] == ["0", "3"]
    # and the options give the config back (bools as tyro's flags)
    assert "--dagger.no-copy-teacher-std" in args
    assert apply_overrides(default_config("chase", "cpu"), args[3:]).to_dict() == cfg.to_dict()


# --- the algorithm seam, storage and checkpoints ---------------------------------------------------

def test_the_stage_resolves_its_algorithm_and_ppo_through_the_interface_makes_the_same_update():
    """The numbers are those of the PPO before the seam (commit 88bd005) on the same synthetic rollout."""
    from warpkick import stages
    from warpkick.learn import algorithms

    assert algorithms.algorithm_class(stages.stage("kick")) is PPO
    assert algorithms.algorithm_class(stages.stage("adapt")) is NP3O
    with pytest.raises(ValueError, match="trains with 'sac', which is not implemented yet"):
        algorithms.algorithm_class(dataclasses.replace(stages.stage("adapt"), algorithm="sac"))
    cfg = default_config("chase", "cpu", smoke=True)
    cfg.ppo = PPOConfig(actor_hidden=(32,), critic_hidden=(32,), init_noise_std=0.5, num_mini_batches=2,
                        num_learning_epochs=4, normalize_observations=False)
    cfg.runner.steps_per_env = 8
    torch.manual_seed(0)
    algorithm = algorithms.build(cfg, stages.stage("chase"), {"teacher": (4,)}, 2, 16, torch.device("cpu"))
    assert isinstance(algorithm, algorithms.Algorithm)
    for _ in range(8):
        algorithm.act({"teacher": torch.randn(16, 4)})
        algorithm.process_env_step(env_step(torch.randn(16), torch.rand(16) < 0.1, torch.rand(16) < 0.05))
    algorithm.compute_returns({"teacher": torch.randn(16, 4)})
    stats = algorithm.update()
    assert stats.finite and stats.logged() == pytest.approx({
        "loss/surrogate": -0.013088003732264042, "loss/value": 2.310710906982422, "loss/entropy": 1.4471726417541504,
        "policy/kl": 0.008440151810646057, "policy/learning_rate": 0.0014999998966231942,
        "policy/action_std": 0.49632418155670166, "train/critic_warmup": 0.0}, rel=1e-5)
    sums = {k: float(v.double().sum()) for k, v in algorithm.state_dict()["policy"].items()}
    assert sums == pytest.approx({
        "log_std": -1.4010521173477173, "actor.0.weight": -2.6058665034361184, "actor.0.bias": -1.3082720478996634,
        "actor.2.weight": -0.455970628419891, "actor.2.bias": -0.08042997121810913,
        "critic.0.weight": 1.6676092821289785, "critic.0.bias": 1.4259222820401192,
        "critic.2.weight": 0.30217645480297506, "critic.2.bias": 0.014946438372135162}, rel=1e-5)


def test_a_rollout_step_acts_on_draws_made_before_it():
    """Captured rollout steps draw nothing themselves (learn/graphs.py): PPO's sampling noise of a step,
    (action - mean) / std as stored, is the one standard-normal draw of torch's generator made for it, new
    each step, in a tensor that stays where it is (a captured step reads it there)."""
    from warpkick import stages
    from warpkick.learn import algorithms
    from warpkick.learn.graphs import GraphedSteps

    cfg = default_config("chase", "cpu", smoke=True)
    cfg.ppo = PPOConfig(actor_hidden=(32,), critic_hidden=(32,), normalize_observations=False)
    algorithm = algorithms.build(cfg, stages.stage("chase"), {"teacher": (4,)}, 2, 16, torch.device("cpu"))
    noise = []
    for seed in (5, 6):
        torch.manual_seed(seed)
        algorithm.act({"teacher": torch.zeros(16, 4)})
        algorithm.process_env_step(env_step(torch.zeros(16), torch.zeros(16, dtype=torch.bool),
                                            torch.zeros(16, dtype=torch.bool)))
        k = algorithm.storage.step - 1
        noise.append((algorithm.storage["actions"][k] - algorithm.storage["mean"][k]) / algorithm.storage["std"][k])
        torch.manual_seed(seed)
        torch.testing.assert_close(noise[-1], torch.randn(16, 2), rtol=1e-5, atol=1e-5)
    assert not torch.allclose(noise[0], noise[1])
    state = torch.get_rng_state()
    acted = algorithm._act({"obs": torch.zeros(16, 4), "noise": torch.ones(16, 2)})  # the step a graph captures
    assert torch.equal(torch.get_rng_state(), state)  # draws nothing itself
    torch.testing.assert_close(acted["actions"], acted["mean"] + acted["std"])
    draws = GraphedSteps(torch.device("cpu"))
    first = draws.draws("u", (4096,), law="uniform")
    values = first.clone()
    again = draws.draws("u", (4096,), law="uniform")
    assert again.data_ptr() == first.data_ptr() and not torch.equal(again, values)
    assert 0 <= float(again.min()) and float(again.max()) < 1 and abs(float(again.mean()) - 0.5) < 0.02


def test_storage_keeps_named_fields_and_refuses_a_partial_step():
    s = RolloutStorage(2, 3, {"history": (5, 4), "teacher_actions": (2,), "costs": ()}, torch.device("cpu"))
    assert s["history"].shape == (2, 3, 5, 4) and s["costs"].shape == (2, 3)
    with pytest.raises(ValueError, match="a step must give every field"):
        s.add(history=torch.ones(3, 5, 4), costs=torch.ones(3))
    for k in range(2):
        s.add(history=torch.full((3, 5, 4), float(k)), teacher_actions=torch.ones(3, 2), costs=torch.zeros(3))
    assert s["history"][1].unique().tolist() == [1.0]
    with pytest.raises(RuntimeError, match="storage is full"):
        s.add(history=torch.ones(3, 5, 4), teacher_actions=torch.ones(3, 2), costs=torch.ones(3))
    [batch] = list(s.minibatches(("history", "costs"), 1, 1))
    assert set(batch) == {"history", "costs"} and batch["history"].shape == (6, 5, 4)


def test_checkpoints_record_every_network_and_the_format_1_ones_still_load(chase_run, tmp_path):
    _, path = chase_run
    ckpt = load_checkpoint(path)
    assert ckpt["format"] == "warpkick-checkpoint/3" and "shapes" not in ckpt  # format 1's sizes: the networks'
    actor, critic = ckpt["networks"]["actor"], ckpt["networks"]["critic"]
    assert actor == {"input": "teacher", "input_shape": [101], "hidden": [32, 32], "output_shape": [23]}
    assert critic == {"input": "teacher", "input_shape": [101], "hidden": [32, 32], "output_shape": [1]}
    assert ckpt["networks"]["normalizer"] == {"input": "teacher", "input_shape": [101]}
    weights = ckpt["policy"]
    assert weights["actor.0.weight"].shape == (32, 101) and weights["actor.4.weight"].shape == (23, 32)
    assert weights["critic.4.weight"].shape == (1, 32) and ckpt["normalizer"]["mean"].shape == (101,)
    format2 = tmp_path / "format2.pt"  # format 2 kept format 1's sizes beside the networks
    torch.save({**ckpt, "format": "warpkick-checkpoint/2", "shapes": {"num_obs": 101, "num_critic_obs": 101,
                                                                      "num_actions": 23}}, format2)
    assert load_checkpoint(format2)["networks"] == ckpt["networks"] and "shapes" not in load_checkpoint(format2)
    for shipped in ("chase", "kick-paper"):
        old = load_checkpoint(CHECKPOINTS / shipped / "checkpoint.pt")
        assert old["format"] == "warpkick-checkpoint/1" and old["networks"]["actor"]["hidden"] == [512, 256, 128]
        assert old["policy"]["actor.6.weight"].shape == (23, 128) and old["networks"]["critic"]["output_shape"] == [1]
    # a warm start from networks of other sizes is refused, before the env is built
    with pytest.raises(CheckpointError, match=r"has the actor network .*'hidden': \[512, 256, 128\].* but warm-"):
        Runner(tiny("kick", tmp_path, "k", init=str(CHECKPOINTS / "chase" / "checkpoint.pt")))


def test_the_updates_torch_threads_follow_the_load_unless_given():
    from warpkick.learn.runner import pick_torch_threads

    assert pick_torch_threads(0, load=0.2, cores=2) == 2  # a free box: every core
    assert pick_torch_threads(0, load=1.9, cores=2) == 1  # another job on it: one thread
    assert pick_torch_threads(0, load=3.9, cores=16) == 16
    assert pick_torch_threads(3, load=1.9, cores=2) == 3  # a user's pin wins
    with pytest.raises(ValueError, match="runner.torch_threads must be >= 0"):
        pick_torch_threads(-1, load=0.0, cores=2)


def test_the_load_is_what_other_work_keeps_busy_while_the_run_waits():
    import os

    from warpkick.learn.runner import load_of_others

    tick = os.sysconf("SC_CLK_TCK")
    # user nice system idle iowait irq softirq steal: 1.5 cores busy over 2 s (iowait and idle not counted)
    stats = iter(["cpu 100 0 50 900 40 0 0 0\ncpu0 1", f"cpu {100 + 2 * tick} 0 {50 + tick} 1900 90 0 0 0\ncpu0 1"])
    waited = []
    assert load_of_others(2.0, read=lambda: next(stats), sleep=waited.append) == pytest.approx(1.5)
    assert waited == [2.0]


def test_a_checkpoint_of_a_moved_tree_names_its_inputs_where_they_are_now(tmp_path):
    """A run tree moved as a whole (a packed state unpacked elsewhere): a student's teacher, recorded by the
    path it had, is taken at its place in the moved tree; an input recorded elsewhere stays as it was."""
    then = Path("/tmp/trained-here-once")
    (tmp_path / "kick-teacher" / "leg-002").mkdir(parents=True)
    (tmp_path / "kick-teacher" / "leg-002" / "checkpoint.pt").write_bytes(b"")
    student = tmp_path / "kick-student" / "leg-001" / "checkpoint.pt"
    student.parent.mkdir(parents=True)
    config = {"runner": {"log_dir": str(then / "kick-student"), "init": "/elsewhere/x.pt", "resume": ""},
              "dagger": {"teacher": str(then / "kick-teacher" / "leg-002" / "checkpoint.pt")},
              "warm_start": {"std_of": "teacher"}}
    moved = with_inputs_where_they_are(config, student)
    assert moved["dagger"]["teacher"] == str(tmp_path / "kick-teacher" / "leg-002" / "checkpoint.pt")
    assert moved["runner"]["init"] == "/elsewhere/x.pt" and moved["warm_start"]["std_of"] == "teacher"
    assert config["dagger"]["teacher"].startswith(str(then))  # the saved config is left as it was
    relative = {**config, "runner": {**config["runner"], "log_dir": "runs"}}
    assert with_inputs_where_they_are(relative, student) == relative  # a relative log dir: nothing to match
