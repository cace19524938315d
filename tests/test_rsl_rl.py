"""warpkick's env under rsl_rl's runner: the VecEnv's observation groups, copies and time-outs against
the env, the PPO settings as rsl_rl's config, and a few iterations of rsl_rl's OnPolicyRunner whose
checkpoint warpkick's policy loader reads back as the same policy."""

from __future__ import annotations

import pytest
import torch

pytest.importorskip("rsl_rl", reason="rsl-rl-lib is the optional extra .[rsl_rl] (in .[dev])")

from warpkick.common.checkpoint import load_checkpoint  # noqa: E402
from warpkick.common.policy import action_std, load_policy  # noqa: E402
from warpkick.learn.rsl_rl.__main__ import main as rsl_main  # noqa: E402
from warpkick.learn.rsl_rl.settings import train_cfg  # noqa: E402
from warpkick.learn.rsl_rl.vec_env import StrikerVecEnv  # noqa: E402
from warpkick.sim.t1 import JOINT_GROUPS, JOINT_NAMES  # noqa: E402
from warpkick.stages import default_config  # noqa: E402


def small(stage: str = "chase", **task):
    cfg = default_config(stage, "cpu", smoke=True)
    cfg.sim.nworld, cfg.runner.steps_per_env = 4, 3
    for name, value in task.items():
        setattr(cfg.task, name, value)
    return cfg


def test_the_vec_env_hands_rsl_rl_copies_of_the_envs_groups_and_its_time_outs():
    env = StrikerVecEnv(small(episode_length_s=0.1))  # 5 control steps: every world times out
    obs = env.get_observations()
    assert set(obs.keys()) == {"teacher", "student"} and obs["teacher"].shape == (4, env.env.observations["teacher"].shape[1])
    assert env.max_episode_length == 5 and env.num_actions == 23
    seen = []
    for step in range(1, 7):
        first = obs["teacher"].clone()
        obs, reward, done, extras = env.step(torch.zeros(4, 23))
        assert torch.equal(obs["teacher"], env.env.observations["teacher"]) and torch.equal(reward, env.env.reward)
        assert obs["teacher"].data_ptr() != env.env.observations["teacher"].data_ptr()  # a copy rsl_rl may keep
        assert not torch.equal(first, obs["teacher"])
        assert torch.equal(extras["time_outs"], env.env.time_out)
        seen.append(("log" in extras, bool(extras["time_outs"].all())))
    # the episode means once per rollout (3 steps); the time limit is a time-out, not a termination
    assert [s[0] for s in seen] == [False, False, True, False, False, True]
    assert seen[4][1] or seen[5][1]
    student = small("distill")
    student.dagger.task = "chase"
    assert StrikerVecEnv(student).get_observations()["history"].shape == (4, 50 * 84)  # the history as its own group


def test_the_stages_ppo_settings_become_rsl_rls_config_and_what_has_no_counterpart_is_refused():
    cfg = small("chase")
    cfg.ppo.desired_kl, cfg.ppo.actor_hidden = 0.02, (64, 32)
    c = train_cfg(cfg)
    assert c["obs_groups"] == {"actor": ["teacher"], "critic": ["teacher"]} and c["num_steps_per_env"] == 3
    assert c["algorithm"]["desired_kl"] == 0.02 and c["actor"]["hidden_dims"] == [64, 32]
    assert c["actor"]["distribution_cfg"]["init_std"] == cfg.ppo.init_noise_std
    cfg.ppo.critic_learning_rate = 1e-3
    with pytest.raises(ValueError, match="no rsl_rl counterpart"):
        train_cfg(cfg)
    with pytest.raises(ValueError, match="trains by dagger, not PPO"):
        train_cfg(small("distill"))


def test_rsl_rls_runner_trains_a_stage_and_warpkick_reads_its_checkpoint_as_the_same_policy(tmp_path, capsys):
    args = ["--stage", "chase", "--device", "cpu", "--smoke", "--nworld", "4", "--runner.steps-per-env", "8",
            "--iterations", "2", "--runner.log-dir", str(tmp_path), "--runner.run-name", "r"]
    assert rsl_main(args) == 0
    run = tmp_path / "r"
    saved = torch.load(run / "model_1.pt", weights_only=False)
    assert saved["iter"] == 1
    # rsl_rl's actor as it trained, rebuilt from its own checkpoint, against warpkick's reading of the conversion
    from rsl_rl.models import MLPModel
    from tensordict import TensorDict

    cfg = small("chase")
    settings = train_cfg(cfg)
    obs = TensorDict({"teacher": 3.0 * torch.randn(16, 101)}, batch_size=[16])
    actor_cfg = {k: v for k, v in settings["actor"].items() if k != "class_name"}
    actor = MLPModel(obs, settings["obs_groups"], "actor", 23, **actor_cfg)
    actor.load_state_dict(saved["actor_state_dict"])
    actor.eval()
    assert int(saved["actor_state_dict"]["obs_normalizer.count"]) > 0  # the normalizer learned: its statistics count
    ours = load_policy(run / "checkpoint.pt", stages=("chase",), purpose="the test")
    with torch.no_grad():
        torch.testing.assert_close(ours.module(obs["teacher"]), actor(obs), atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(action_std(load_checkpoint(run / "checkpoint.pt")),
                               saved["actor_state_dict"]["distribution.log_std_param"].exp())
    from warpkick.eval.__main__ import main as eval_main

    assert eval_main(["--checkpoint", str(run / "checkpoint.pt"), "--protocol", "chase", "--trials", "2", "--episode-s",
                      "0.2", "--device", "cpu", "--out", str(tmp_path / "eval")]) == 0
    assert rsl_main(args) == 2 and "exists; give another --runner.run-name" in capsys.readouterr().err
    assert rsl_main([*args[:-1], "s", "--resume", str(run / "checkpoint.pt")]) == 2
    assert "leave out --resume" in capsys.readouterr().err


CHASE = "checkpoints/chase/checkpoint.pt"


def test_an_rsl_rl_run_warm_starts_from_a_warpkick_teacher_as_the_stage_does(tmp_path, capsys):
    from rsl_rl.runners import OnPolicyRunner
    from tensordict import TensorDict

    from warpkick.learn.__main__ import parse_config
    from warpkick.learn.rsl_rl.convert import warm_start

    kick = ["--stage", "kick", "--init", CHASE, "--device", "cpu", "--smoke", "--nworld", "4", "--runner.steps-per-env",
            "3", "--ppo.critic-learning-rate", "0", "--runner.log-dir", str(tmp_path)]
    assert rsl_main([*kick, "--runner.run-name", "a"]) == 2  # the kick stage's critic warm-up: not rsl_rl's
    assert "no critic warm-up" in capsys.readouterr().err
    cfg = parse_config([*kick, "--warm-start.critic-warmup-iterations", "0", "--warm-start.std-scale.legs", "2"])
    runner = OnPolicyRunner(StrikerVecEnv(cfg), train_cfg(cfg), log_dir=None, device="cpu")
    rate = warm_start(runner.alg, CHASE, cfg)
    teacher, saved = load_policy(CHASE, stages=("chase",), purpose="the test"), load_checkpoint(CHASE)
    assert rate == pytest.approx(saved["learning_rate"]) and runner.alg.optimizer.param_groups[0]["lr"] == rate
    obs = TensorDict({"teacher": 3.0 * torch.randn(16, 101)}, batch_size=[16])
    runner.alg.actor.eval()
    with torch.no_grad():  # the same mean actions, through rsl_rl's own normalizer
        torch.testing.assert_close(runner.alg.actor(obs), teacher.module(obs["teacher"]), atol=1e-5, rtol=1e-5)
    std = runner.alg.actor.state_dict()["distribution.log_std_param"].exp()
    legs = [i for i, name in enumerate(JOINT_NAMES) if name in JOINT_GROUPS["legs"]]
    torch.testing.assert_close(std[legs], 2 * action_std(saved)[legs])  # the stage's std scale, legs only
    others = [i for i in range(len(JOINT_NAMES)) if i not in legs]
    torch.testing.assert_close(std[others], action_std(saved)[others])


def test_the_parity_benchmark_reads_both_runs_as_the_same_metrics_per_env_step(tmp_path):
    import json

    from torch.utils.tensorboard import SummaryWriter

    from benchmarks.peer_rsl_rl import main as peer_main, read_rsl_rl

    writer = SummaryWriter(str(tmp_path / "rsl"))
    for it in range(4):  # as rsl_rl logs: its own tags, and the env's statistics through the VecEnv's extras
        writer.add_scalar("Loss/learning_rate", 1e-3 / (it + 1), it)
        writer.add_scalar("Perf/total_fps", 1000.0, it)
        writer.add_scalar("/episode/length_s", float(it), it)
        writer.add_scalar("Train/mean_reward", 5.0, it)  # no counterpart of ours: not read
    writer.close()
    rows = read_rsl_rl(tmp_path / "rsl", steps_per_iteration=100)
    assert [r["env_steps"] for r in rows] == [100, 200, 300, 400]
    assert rows[1]["policy/learning_rate"] == pytest.approx(5e-4) and rows[3]["episode/length_s"] == 3.0
    assert "Train/mean_reward" not in rows[0]
    ours = tmp_path / "ours.jsonl"
    ours.write_text("\n".join(json.dumps({"iteration": i, "env_steps": 150 * i, "episode/length_s": 2.0,
                                          "perf/env_steps_per_s": 900.0}) for i in range(1, 5)) + "\n")
    assert peer_main(["--out", str(tmp_path / "out"), "--ours", str(ours), "--rsl-rl", str(tmp_path / "rsl"),
                      "--worlds", "10", "--steps-per-env", "10", "--window", "100"]) == 0
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["equal_env_steps"] == 400  # the shorter run's end
    assert summary["runs"]["rsl_rl"]["last_window"]["episode length [s]"] == pytest.approx(3.0)  # iteration 4
    assert summary["runs"]["ours"]["rates"]["perf/env_steps_per_s"] == 900.0
    assert (tmp_path / "out" / "curves.png").stat().st_size > 0
