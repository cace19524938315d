"""A warm start from another stage's checkpoint: the inherited std scaled per joint group and floored, the
starting rate, the critic warm-up (the policy held while the critic fits), the critics' own rate, and
what a resumed run keeps of them."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from warpkick import config, stages
from warpkick.common.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from warpkick.common.inherit import saved_config
from warpkick.common.modules import ActorCritic
from warpkick.common.policy import load_policy, start_std
from warpkick.config import PPOConfig, StageConfig, WarmStartConfig, field_problems
from warpkick.learn.__main__ import parse_config
from warpkick.learn.algorithms import EnvStep
from warpkick.learn.algorithms.ppo import PPO, adapt_learning_rate, warm_start_log_std
from warpkick.learn.storage import RolloutStorage
from warpkick.sim.t1 import JOINT_GROUPS, JOINT_NAMES

ACTIONS, OBS, STEPS, ENVS = len(JOINT_NAMES), 6, 8, 16


def ppo(cfg: PPOConfig | None = None, warm_start: WarmStartConfig | None = None, stage: str = "kick") -> PPO:
    torch.manual_seed(0)
    policy = ActorCritic(OBS, OBS, ACTIONS, (16,), (16,), 0.1)
    storage = RolloutStorage(STEPS, ENVS, PPO.fields("teacher", (OBS,), ACTIONS), torch.device("cpu"))
    return PPO(policy, cfg or PPOConfig(num_mini_batches=2, num_learning_epochs=2), storage, stage=stage,
               warm_start=warm_start)


def chase_checkpoint(algorithm: PPO, log_std: torch.Tensor, learning_rate: float = 7.6e-5) -> dict:
    """What a chase teacher's checkpoint gives a warm start: its networks, rate and stage."""
    state = algorithm.state_dict()
    state["policy"] = {**state["policy"], "log_std": log_std}
    return {**state, "learning_rate": learning_rate, "stage": "chase"}


def rollout_and_update(algorithm: PPO, seed: int):
    g = torch.Generator().manual_seed(seed)
    for _ in range(STEPS):
        algorithm.act({"teacher": torch.randn(ENVS, OBS, generator=g)})
        no = torch.zeros(ENVS, dtype=torch.bool)
        algorithm.process_env_step(EnvStep({}, torch.randn(ENVS, generator=g), no, no))
    algorithm.compute_returns({"teacher": torch.randn(ENVS, OBS, generator=g)})
    return algorithm.update()


def index(group: str) -> list[int]:
    return [JOINT_NAMES.index(n) for n in JOINT_GROUPS[group]]


def with_std(std: torch.Tensor, stage: str = "chase", teacher: str = "") -> dict:
    """A checkpoint as far as its std matters: its stage, log-std and (a student's) teacher."""
    return {"stage": stage, "policy": {"log_std": std.log()}, "config": {"dagger": {"teacher": teacher}},
            "networks": {}}


def test_the_inherited_std_is_scaled_per_joint_group_then_floored():
    std = torch.linspace(0.04, 0.13, ACTIONS)
    out = warm_start_log_std(with_std(std), WarmStartConfig(std_scale={"legs": 1.5, "head": 0.5}, std_min=0.05)).exp()
    legs, head, arms = index("legs"), index("head"), index("arms")
    torch.testing.assert_close(out[legs], torch.clamp(std[legs] * 1.5, min=0.05))
    torch.testing.assert_close(out[head], torch.clamp(std[head] * 0.5, min=0.05))
    torch.testing.assert_close(out[arms], torch.clamp(std[arms], min=0.05))
    torch.testing.assert_close(warm_start_log_std(with_std(std), WarmStartConfig()).exp(), std)
    with pytest.raises(ValueError, match="has 2 actions, not the T1's 23 joints"):
        warm_start_log_std(with_std(torch.ones(2)), WarmStartConfig(std_scale={"legs": 1.5}))


def test_a_warm_start_begins_at_the_std_of_the_students_teacher_or_of_a_named_checkpoint(tmp_path):
    teacher_std, student_std = torch.linspace(0.05, 0.12, ACTIONS), torch.full((ACTIONS,), 0.135)
    teacher = tmp_path / "teacher.pt"
    save_checkpoint(teacher, with_std(teacher_std))
    student = with_std(student_std, "distill", str(teacher))
    torch.testing.assert_close(start_std(student, "teacher"), teacher_std)
    torch.testing.assert_close(start_std(student, str(teacher)), teacher_std)
    torch.testing.assert_close(start_std(student, ""), student_std)
    # a checkpoint no teacher distilled (an adapted student, a teacher) keeps its own
    torch.testing.assert_close(start_std({**student, "stage": "adapt"}, "teacher"), student_std)
    scaled = warm_start_log_std(student, WarmStartConfig(std_of="teacher", std_scale={"legs": 2.0})).exp()
    torch.testing.assert_close(scaled[index("legs")], 2 * teacher_std[index("legs")])
    with pytest.raises(CheckpointError, match="is not here: give --warm-start.std-of"):
        start_std(with_std(student_std, "distill", str(tmp_path / "gone.pt")), "teacher")
    save_checkpoint(tmp_path / "two.pt", with_std(torch.ones(2)))
    with pytest.raises(CheckpointError, match="has 2 actions, the warm start's checkpoint 23"):
        start_std(student, str(tmp_path / "two.pt"))


def test_a_warm_start_from_another_stage_applies_the_std_and_rate_a_resume_or_the_same_stage_does_not():
    warm = WarmStartConfig(std_scale={"legs": 2.0}, learning_rate=3e-4, critic_warmup_iterations=2)
    inherited = torch.full((ACTIONS,), 0.05).log()
    algorithm = ppo(warm_start=warm)
    algorithm.load_state_dict(chase_checkpoint(algorithm, inherited), warm_start=True)
    std = algorithm.policy.action_std.detach()
    torch.testing.assert_close(std[index("legs")], torch.full((len(index("legs")),), 0.1))
    torch.testing.assert_close(std[index("arms")], torch.full((len(index("arms")),), 0.05))
    assert algorithm.learning_rate == pytest.approx(3e-4) and algorithm.critic_warmup.left == 2
    # a kick checkpoint warm-starting a kick run learned its std under the kick reward: kept, as its rate
    same = ppo(warm_start=warm)
    same.load_state_dict({**chase_checkpoint(same, inherited), "stage": "kick"}, warm_start=True)
    torch.testing.assert_close(same.policy.action_std.detach(), torch.full((ACTIONS,), 0.05))
    assert same.learning_rate == pytest.approx(7.6e-5) and same.critic_warmup.left == 0
    # a resumed run continues with its own std and the rest of its warm-up
    state = {**algorithm.state_dict(), "stage": "kick", "critic_warmup_left": 1}
    resumed = ppo(warm_start=warm)
    resumed.load_state_dict(state)
    torch.testing.assert_close(resumed.policy.action_std.detach(), std)
    assert resumed.critic_warmup.left == 1


def test_the_critic_warm_up_holds_the_policy_and_its_rate_then_ppo_learns():
    cfg = PPOConfig(num_mini_batches=2, num_learning_epochs=2, critic_learning_rate=1e-3)
    algorithm = ppo(cfg, WarmStartConfig(critic_warmup_iterations=2))
    algorithm.load_state_dict(chase_checkpoint(algorithm, torch.full((ACTIONS,), 0.05).log(), 1e-5), warm_start=True)
    actor = [p.clone() for p in (*algorithm.policy.actor.parameters(), algorithm.policy.log_std)]
    critic = [p.clone() for p in algorithm.policy.critic.parameters()]
    held = [rollout_and_update(algorithm, seed) for seed in range(2)]
    assert all(s.critic_warmup and s.kl == 0.0 and s.surrogate == 0.0 and s.logged()["train/critic_warmup"] == 1.0
               for s in held)
    assert all(torch.equal(p, q) for p, q in zip(actor, (*algorithm.policy.actor.parameters(), algorithm.policy.log_std)))
    assert not any(torch.equal(p, q) for p, q in zip(critic, algorithm.policy.critic.parameters()))
    assert algorithm.learning_rate == pytest.approx(1e-5)  # the KL rule did not move while nothing was learned
    after = rollout_and_update(algorithm, 2)
    assert not after.critic_warmup and after.kl > 0.0
    assert not torch.equal(actor[0], algorithm.policy.actor[0].weight)


def test_the_critic_learns_at_its_own_rate_while_the_kl_rule_moves_the_policys():
    shared = ppo(PPOConfig(num_mini_batches=2, num_learning_epochs=2))
    assert len(shared.optimizer.param_groups) == 1  # rsl_rl's optimizer: one rate
    own = ppo(PPOConfig(num_mini_batches=2, num_learning_epochs=2, critic_learning_rate=2e-3, learning_rate=1e-4))
    policy_group, critic_group = own.optimizer.param_groups
    assert {id(p) for p in critic_group["params"]} == {id(p) for p in own.policy.critic.parameters()}
    assert any(p is own.policy.log_std for p in policy_group["params"])
    rollout_and_update(own, 0)
    assert float(critic_group["lr"]) == pytest.approx(2e-3) and float(policy_group["lr"]) == own.learning_rate
    own.set_learning_rate(5e-5)
    assert float(own.optimizer.param_groups[1]["lr"]) == pytest.approx(2e-3)
    with pytest.raises(CheckpointError, match="resume with the checkpoint's ppo.critic_learning_rate"):
        shared.load_state_dict({**own.state_dict(), "stage": "kick"})


def test_the_kl_rules_bounds_are_the_configs():
    rule = adapt_learning_rate(torch.tensor(1e-5), torch.tensor(1.0), 0.01, (1e-6, 1e-3))
    assert rule.item() == pytest.approx(1e-5 / 1.5)
    assert adapt_learning_rate(torch.tensor(1e-5), torch.tensor(1.0), 0.01).item() == pytest.approx(1e-5)


def test_bad_warm_start_options_are_refused_with_what_is_wrong():
    cfg = stages.default_config("kick", "cpu")
    cfg.warm_start = WarmStartConfig(std_scale={"tail": 2.0, "legs": 0.0}, std_min=-1.0, std_of="no/such.pt")
    cfg.ppo.learning_rate_bounds = (1e-3, 1e-5)
    problems = "\n".join(field_problems(cfg))
    assert "unknown joint groups ['tail']" in problems and "factors must be > 0, got {'legs': 0.0}" in problems
    assert "warm_start.std_min" in problems and "learning_rate_bounds (0.001, 1e-05)" in problems
    assert "warm_start.std_of 'no/such.pt' is no file" in problems


def test_the_ab_summary_averages_windows_and_reports_each_arms_evaluations(tmp_path):
    from benchmarks.curves import windowed
    from benchmarks.kick_exploration import main as ab_main

    rows = [{"iteration": i, "env_steps": 100 * i, "wall_time_s": float(i), "episode/goals": float(i)} for i in range(1, 11)]
    x, y = windowed(rows, "episode/goals", 500)
    np.testing.assert_allclose(x, [500, 1000])
    np.testing.assert_allclose(y, [3.0, 8.0])  # iterations 1-5 and 6-10
    metrics = tmp_path / "arm.jsonl"
    metrics.write_text("\n".join(json.dumps(r) for r in rows) + "\n")
    evaluation = tmp_path / "eval.json"
    evaluation.write_text(json.dumps({"checkpoint_env_steps": 1000, "hardware": "cpu", "overall": {
        "trials": 50, "success_rate": 0.2, "kick_rate": 0.8, "kick_accuracy": 0.5, "fall_rate": 0.0, "reach_10s": 0.9}}))
    out = tmp_path / "out"
    assert ab_main(["--out", str(out), "--arm", "a", str(metrics), "--eval", "a", "quick", str(evaluation),
                    "--window", "500"]) == 0
    (arm,) = json.loads((out / "summary.json").read_text())["arms"]
    assert (arm["name"], arm["env_steps"], arm["success_rate"], arm["evaluated_at_env_steps"]) == ("a", 1000, 0.2, 1000)
    assert arm["evaluations"][0]["training_window"]["goals / episode"] == pytest.approx(5.5)
    assert (out / "curves.png").stat().st_size > 0
    with pytest.raises(SystemExit, match="arms \\['b'\\] that no --arm gives"):
        ab_main(["--out", str(out), "--arm", "a", str(metrics), "--eval", "b", "quick", str(evaluation)])


def test_the_kick_stage_warm_starts_as_the_ab_winner_and_its_arms_are_variants():
    kick, inherited, critic = (stages.variant_config("kick", v, "cpu") for v in ("default", "inherited", "critic"))
    assert kick.warm_start.std_scale["legs"] == 1.5 and kick.warm_start.scales_std and kick.ppo.desired_kl == 0.02
    assert (kick.warm_start.critic_warmup_iterations, kick.ppo.critic_learning_rate) == (20, 1e-3)
    assert stages.variant_config("kick", "explore", "cpu").to_dict() == kick.to_dict()
    # the settings before the A/B: the chase teacher's std, critic and KL rule as they come
    assert not inherited.warm_start.scales_std and inherited.ppo.desired_kl == 0.01
    assert (inherited.warm_start.critic_warmup_iterations, inherited.ppo.critic_learning_rate) == (0, 0.0)
    assert not critic.warm_start.scales_std and critic.warm_start.critic_warmup_iterations == 20
    # other stages keep every std (N-P3O refuses a scaled one)
    assert not stages.default_config("adapt", "cpu").warm_start.scales_std


def test_a_run_from_a_checkpoint_of_the_old_body_trains_on_the_full_one_and_a_resume_keeps_its_own():
    """`sim.self_collisions` is a run's own: a kick run warm-started from the shipped chase teacher (saved
    before the option existed: the listed pairs) trains with the full self-contacts; resuming that teacher
    keeps the listed ones unless the option is given."""
    chase = str(Path(__file__).resolve().parents[1] / "checkpoints" / "chase" / "checkpoint.pt")
    warm = parse_config(["--stage", "kick", "--init", chase, "--device", "cpu"])
    assert warm.sim.self_collisions == "full" and warm.sim.dt == 0.005  # its gait's physics, the robot's body
    assert parse_config(["--stage", "chase", "--resume", chase, "--device", "cpu"]).sim.self_collisions == "listed"
    resumed = parse_config(["--stage", "chase", "--resume", chase, "--device", "cpu", "--sim.self-collisions", "full"])
    assert resumed.sim.self_collisions == "full"


def test_a_saved_config_reads_its_renamed_fields_under_their_new_names():
    """`config.RENAMED`: a config saved before a field was renamed or moved keeps its value under the new
    name (where it has both, the new one's), in `StageConfig.from_dict` and in a checkpoint's `saved_config`."""
    old = {"stage": "adapt", "dagger": {"teacher_stage": "kick", "normalize_observations": False},
           "np3o": {"critic_learning_rate": 3e-4}, "ppo": {}}
    renamed = config.with_renamed_fields(old)
    assert renamed["dagger"] == {"task": "kick"} and renamed["student"] == {"normalize_frames": False}
    assert renamed["ppo"] == {"critic_learning_rate": 3e-4} and renamed["np3o"] == {}
    assert old["dagger"] == {"teacher_stage": "kick", "normalize_observations": False}  # the saved dict is kept
    both = config.with_renamed_fields({"dagger": {"teacher_stage": "kick", "task": "chase"}})
    assert both["dagger"] == {"task": "chase"}
    for cfg in (StageConfig.from_dict(old), saved_config({"config": old})):
        assert (cfg.dagger.task, cfg.student.normalize_frames, cfg.ppo.critic_learning_rate) == ("kick", False, 3e-4)


@pytest.mark.parametrize("path", sorted((Path(__file__).resolve().parents[1] / "checkpoints").glob("*/checkpoint.pt")),
                         ids=lambda p: p.parent.name)
def test_the_shipped_checkpoints_load_with_their_fields_renamed(path):
    ckpt = load_checkpoint(path)
    saved = ckpt["config"].get("dagger", {})
    for cfg in (saved_config(ckpt), StageConfig.from_dict(ckpt["config"])):
        assert cfg.dagger.task == saved.get("teacher_stage", saved.get("task", ""))
        assert cfg.student.normalize_frames == saved.get("normalize_observations", True)
        assert cfg.student.encoder == "conv"  # saved before `student.encoder`
    assert ckpt["networks"]["actor"].get("encoder", {"kind": "conv"})["kind"] == "conv"
    assert load_policy(path).metadata.stage == ckpt["stage"]


def test_the_training_benchmark_refuses_to_time_the_critic_only_updates_of_a_warm_start():
    from benchmarks.train_throughput import timed_update_problems
    kick = stages.default_config("kick", "cpu")
    assert "--warm-start.critic-warmup-iterations 0" in timed_update_problems(kick)[0]
    kick.warm_start.critic_warmup_iterations = 0
    assert timed_update_problems(kick) == []
