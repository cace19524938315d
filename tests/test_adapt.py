"""The adapt stage's pieces around N-P3O: the measured cost limit (reproduced by its command, read by the
stage config, refused under other settings), the credit-assignment figure's returns, and the ablation
command's tables and refusals."""

from __future__ import annotations

import json
import math
import shlex
from pathlib import Path

import numpy as np
import pytest
import torch

from warpkick import stages
from warpkick.common.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from warpkick.common.inherit import inherit as inherit_student
from warpkick.common.modules import Student
from warpkick.common.policy import action_std, example_input, load_policy
from warpkick.eval import ablation, credit
from warpkick.learn import algorithms
from warpkick.eval.cost_limit import main as cost_limit_main
from warpkick.eval.metrics import PAPER_TABLES
from warpkick.kernels import observations, rewards
from warpkick.learn.__main__ import main as cli_main
from warpkick.learn.algorithms.np3o import NP3O
from warpkick.stages import default_config

CHECKPOINTS = Path(__file__).resolve().parents[1] / "checkpoints"
CHASE, KICK_TEACHER = CHECKPOINTS / "chase" / "checkpoint.pt", CHECKPOINTS / "kick" / "checkpoint.pt"
CHASE_STUDENT = CHECKPOINTS / "chase-student" / "checkpoint.pt"


def kick_limit() -> dict:
    """The shipped record of the kick task's limit (the main line's student practises the kick task)."""
    return json.loads(stages.COST_LIMIT_RECORDS["kick"].read_text())


def run_cost_limit(args: list[str]) -> dict:
    assert cost_limit_main(args) == 0
    out = args[args.index("--out") + 1]
    with open(out) as f:
        return json.load(f)


def test_the_limit_command_reproduces_its_number_from_its_record(tmp_path):
    args = ["--worlds", "2", "--seconds", "0.4", "--seeds", "0", "1", "--device", "cpu", "--out", str(tmp_path / "a.json")]
    first = run_cost_limit(args)
    assert first["limit"] == pytest.approx(1.5 * first["gait_cost_per_step"])
    assert first["gait_cost_per_step"] > 0 and first["settings"]["seeds"] == [0, 1]
    assert first["gait_cost_per_step"] == pytest.approx(np.mean(first["spread"]["seeds"]))
    # the record's own command, with only --out changed, gives the same number
    again = shlex.split(first["command"])[3:]
    again[again.index("--out") + 1] = str(tmp_path / "b.json")
    second = run_cost_limit(again)
    assert second["limit"] == first["limit"] and second["source"].split(": python")[0] == first["source"].split(
        ": python")[0]
    # the gait's actions are noisy as a student's: at the std of a given policy (a student starts with
    # its teacher's), by default the gait's own; its mean actions cost less
    assert first["settings"]["action_std"] == pytest.approx(action_std(load_checkpoint(CHASE)).tolist())
    assert "survival" not in first["settings"]["cost_step_weights"]
    kick_std = run_cost_limit([*args[:-1], str(tmp_path / "c.json"), "--action-std-of", str(KICK_TEACHER)])
    assert kick_std["settings"]["action_std"] == pytest.approx(action_std(load_checkpoint(KICK_TEACHER)).tolist())
    assert kick_std["settings"]["action_std_of"] == str(KICK_TEACHER)
    mean_actions = run_cost_limit([*args[:-1], str(tmp_path / "d.json"), "--no-stochastic"])
    assert not any(mean_actions["settings"]["action_std"]) and mean_actions["gait_cost_per_step"] < first[
        "gait_cost_per_step"]


@pytest.mark.slow
def test_the_shipped_limit_reproduces_its_first_seed(tmp_path):
    """The record's command on its first seed measures under the record's settings and within the record's
    spread: a physics backend or version other than the one that wrote it steps other trajectories, so
    the number is a sample of the same cost, not the same digits."""
    record = kick_limit()
    args = shlex.split(record["command"])[3:]
    seeds = args.index("--seeds")
    args[seeds + 1:seeds + 1 + len(record["settings"]["seeds"])] = [str(record["settings"]["seeds"][0])]
    rerun = run_cost_limit(args + ["--out", str(tmp_path / "r.json")])
    assert {k: v for k, v in rerun["settings"].items() if k != "seeds"} == {
        k: v for k, v in record["settings"].items() if k != "seeds"}
    one_seed_error = record["spread"]["worlds_std"] / np.sqrt(record["settings"]["worlds"])  # a seed's mean of its worlds
    assert abs(rerun["gait_cost_per_step"] - record["gait_cost_per_step"]) <= 4 * one_seed_error
    assert rerun["limit"] == pytest.approx(record["factor"] * rerun["gait_cost_per_step"])


def test_the_adapt_config_carries_the_measured_limit_and_refuses_other_settings():
    record = kick_limit()
    assert stages.COST_LIMIT_RECORDS["kick"].name == "adapt_cost_limit.json"
    cfg = default_config("adapt", "cpu", smoke=True)
    assert cfg.np3o.cost_limit == record["limit"] and cfg.np3o.cost_limit_source == record["source"]
    assert record["limit"] == pytest.approx(record["factor"] * record["gait_cost_per_step"])
    cfg.sim.dt, cfg.sim.substeps = record["settings"]["sim.dt"], record["settings"]["sim.substeps"]
    (problem,) = NP3O.config_problems(cfg)
    assert "stage 'adapt' refines a distilled student: give --init CKPT" in problem
    cfg.runner.init = "student.pt"
    assert NP3O.config_problems(cfg) == []
    cfg.sim.dt, cfg.sim.substeps = 0.002, 10
    (problem,) = NP3O.config_problems(cfg)
    assert "was measured with sim.dt 0.005, sim.substeps 4" in problem and "this run has sim.dt 0.002" in problem
    cfg.task.reward_weights = {"action_rate": -2.0}
    cfg.sim.dt, cfg.sim.substeps = record["settings"]["sim.dt"], record["settings"]["sim.substeps"]
    assert "cost_step_weights" in NP3O.config_problems(cfg)[0]
    # a limit of one's own is taken as given
    cfg.np3o.cost_limit, cfg.np3o.cost_limit_source = 0.2, "mine"
    assert NP3O.config_problems(cfg) == []
    cfg.np3o.cost_limit = None
    assert "np3o.cost_limit must be a per-step cost > 0" in NP3O.config_problems(cfg)[0]


def test_a_student_sampling_at_another_std_than_the_limit_was_measured_at_is_refused():
    cfg, record = default_config("adapt", "cpu", smoke=True), kick_limit()["settings"]
    measured = torch.tensor(record["action_std"])
    cfg.runner.init = "student.pt"

    def checkpoint_of(std: torch.Tensor, stage: str = "distill", teacher: Path = KICK_TEACHER) -> dict:
        return {"stage": stage, "policy": {"log_std": std.log(), "student.log_std": std.log()},
                "config": {"dagger": {"teacher": str(teacher)}}}

    # the student starts at its teacher's std (the adapt stage's warm_start.std_of), whatever its own
    assert cfg.warm_start.std_of == "teacher"
    torch.testing.assert_close(measured, action_std(load_checkpoint(KICK_TEACHER)), rtol=1e-3, atol=0.0)
    assert NP3O.warm_start_problems(cfg, checkpoint_of(torch.full((23,), 0.135))) == []
    (problem,) = NP3O.warm_start_problems(cfg, checkpoint_of(measured, teacher=CHASE))
    assert "starts sampling its actions at std" in problem and "(warm_start.std_of 'teacher')" in problem
    cfg.warm_start.std_of = ""  # at its own std
    assert NP3O.warm_start_problems(cfg, checkpoint_of(measured)) == []
    (problem,) = NP3O.warm_start_problems(cfg, checkpoint_of(torch.full((23,), 0.135)))
    assert f"measured with the gait's actions sampled at std {measured.mean():.4g} (per joint" in problem
    assert f"that of {record['action_std_of']}" in problem
    assert "student.pt starts sampling its actions at std 0.135 (warm_start.std_of '')" in problem
    assert "--action-std-of student.pt --std-of ''" in problem
    # an adapted student keeps the std it learned; a limit of one's own or no limit checks nothing
    assert NP3O.warm_start_problems(cfg, checkpoint_of(1.1 * measured, "adapt")) == []
    cfg.np3o.cost_limit_source = "mine"
    assert NP3O.warm_start_problems(cfg, checkpoint_of(1.1 * measured)) == []
    cfg.np3o.cost_limit_source, cfg.algorithm = kick_limit()["source"], "ppo_fixed"
    algorithms.check_warm_start(cfg, stages.stage("adapt"), checkpoint_of(1.1 * measured))  # no constraint


def test_adapt_takes_the_students_task_and_reward_shaping_and_keeps_its_own_pushes():
    taught = default_config("distill", "cpu", smoke=True)  # a student of a teacher trained with the paper's kick design
    taught.dagger.task = "kick"
    taught.task.approach, taught.task.ball_velocity_min, taught.task.ball_velocity_window_s = "ball", None, 0.0
    taught.task.only_positive_rewards, taught.task.approach_gain = True, 1.0
    taught.task.reward_weights = {"ball_velocity": 5.0}
    taught.task.ball_push_speed, taught.task.robot_annulus = 0.1, (0.5, 4.0)
    adapt = default_config("adapt", "cpu", smoke=True)
    cfg = inherit_student(adapt, "student.pt", {"stage": "distill", "config": taught.to_dict()})
    assert (cfg.task.approach, cfg.task.ball_velocity_min, cfg.task.ball_velocity_window_s) == ("ball", None, 0.0)
    assert cfg.task.only_positive_rewards and cfg.task.approach_gain == 1.0
    assert cfg.task.reward_weights == {"ball_velocity": 5.0}
    assert cfg.task.ball_push_speed == adapt.task.ball_push_speed and cfg.task.robot_annulus == (0.5, 4.0)
    assert cfg.randomization == adapt.randomization


def test_a_chase_student_is_adapted_in_the_chase_task_under_the_chase_limit():
    chase_student = load_checkpoint(CHASE_STUDENT)
    adapt = default_config("adapt", "cpu", smoke=True)
    cfg = inherit_student(adapt, str(CHASE_STUDENT), chase_student)
    chase = default_config("chase", "cpu", smoke=True)
    assert cfg.dagger.task == "chase" and cfg.task.approach == chase.task.approach == "ball"
    assert cfg.task.robot_annulus == chase.task.robot_annulus and cfg.task.ball_push_speed == adapt.task.ball_push_speed
    assert (stages.step_weights(cfg) == rewards.step_weights(stages.stage("chase").reward_weights,
                                                             cfg.sim.control_dt)).all()
    # the kick task's limit is never carried over: the chase one's record, or none (then a clear refusal)
    record = stages.COST_LIMIT_RECORDS["chase"]
    if record.is_file():
        assert cfg.np3o.cost_limit == json.loads(record.read_text())["limit"]
    else:
        assert cfg.np3o.cost_limit is None
        cfg.runner.init = str(CHASE_STUDENT)
        (problem,) = NP3O.config_problems(cfg)
        assert "(no warpkick/records/adapt_cost_limit_chase.json yet)" in problem and "--task chase" in problem
    # a student whose teacher's stage is unknown is refused, not adapted in a guessed task
    unset = {**chase_student, "config": {**chase_student["config"], "dagger": {
        **chase_student["config"]["dagger"], "task": ""}}}
    with pytest.raises(CheckpointError, match="has dagger.task 'unset'.*with dagger.task 'chase' or 'kick'"):
        inherit_student(adapt, "unset.pt", unset)


def test_the_limit_of_a_chase_student_is_measured_in_its_task_and_written_to_that_tasks_record(tmp_path):
    args = ["--worlds", "2", "--seconds", "0.2", "--seeds", "0", "--device", "cpu", "--action-std-of", str(CHASE_STUDENT)]
    record = run_cost_limit([*args, "--out", str(tmp_path / "chase.json")])
    assert record["settings"]["task"] == "chase" and "adapt env of the chase task" in record["source"]
    # at the std its adapt run starts it at: its teacher's (the shipped student's own is a flat 0.135)
    assert record["settings"]["action_std"] == pytest.approx(action_std(load_checkpoint(CHASE)).tolist())
    assert record["settings"]["warm_start.std_of"] == "teacher" and "started at its teacher's" in record["source"]
    own = run_cost_limit([*args, "--std-of", "", "--out", str(tmp_path / "own.json")])
    assert own["settings"]["action_std"] == pytest.approx(action_std(load_checkpoint(CHASE_STUDENT)).tolist())
    assert record["settings"]["cost_step_weights"] != kick_limit()["settings"]["cost_step_weights"]
    assert cost_limit_main([*args, "--task", "kick", "--out", str(tmp_path / "x.json")]) == 2
    assert not (tmp_path / "x.json").exists()


def test_discounted_future_returns_stop_at_dones_and_normalize_to_the_unit_interval():
    r = np.array([[1.0], [0.0], [2.0], [1.0]])
    dones = np.array([[0.0], [1.0], [0.0], [0.0]])
    g = credit.discounted_future(r, dones, 0.5)
    np.testing.assert_allclose(g[:, 0], [1.0, 0.0, 2.5, 1.0])
    np.testing.assert_allclose(credit.normalized(g[:, 0]), [0.4, 0.0, 1.0, 0.4])
    assert not credit.normalized(np.ones(3)).any()


def test_kick_onsets_are_first_touches_after_a_gap():
    touching = np.zeros(40, dtype=bool)
    touching[[3, 4, 5, 8, 20, 21, 35]] = True
    np.testing.assert_array_equal(credit.kick_onsets(touching, 5), [3, 20, 35])


def test_the_figure_data_window_sees_the_future_beyond_it():
    result = {"rewards": [[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 1.0]], "dones": [0.0, 0.0, 0.0],
              "gamma": 0.5, "control_dt": 0.02, "series": list(credit.SERIES), "kick_steps": [0], "window_steps": 2}
    data = credit.figure_data(result)
    np.testing.assert_allclose(data["time_s"], [0.0, 0.02])
    np.testing.assert_allclose(data["returns"]["ball_velocity"], [0.0, 1.0])  # 0.25 -> 0, 0.5 -> 1


def fake_result(success: float, trials: int = 18) -> dict:
    overall = {"trials": trials, "success_rate": success, "kick_accuracy": 0.9, "max_ball_velocity": 1.2,
               "max_angular_velocity": 2.5, "energy_j_per_s": 150.0}
    return {"overall": overall, "stage_config": {"np3o": {"cost_limit": 0.05}},
            "by_start_bearing": [{"bearing_deg": [0.0, 55.0], "trials": trials, "success_rate": success, "kick_accuracy": 0.9}]}


def test_the_tables_put_every_metric_beside_the_papers_and_mark_rows_not_run():
    md = ablation.tables_markdown({"np3o": fake_result(0.5), "teacher": fake_result(0.75)}, "# header")
    rl, adapt, _ = md.split("## ")[1:]
    assert "| N-P3O | 50.0 % | 79.5 % | 0.900 | - | 1.20 | 1.05 | 2.50 | 2.13 | 150.00 | 108.60 | - | - | 0.0500 |" in rl
    assert "| PPO-1.0 | not run | 64.8 % |" in rl and "| PPO-1.5 | not run | 43.4 % |" in rl
    assert "| student after adaptation | 50.0 % | 79.5 % | 0.900 | 0.956 |" in adapt
    assert "| student before adaptation | not run | 52.3 % | not run | 0.807 |" in adapt
    assert "| teacher (w/o sensor noise) | 75.0 % | 81.1 % |" in adapt
    # every row of the paper's two tables is there
    for table, rows in PAPER_TABLES.items():
        for name in rows:
            assert f"| {name} |" in (rl if table == "constrained_rl" else adapt)


@pytest.fixture(scope="module")
def checkpoints(tmp_path_factory):
    """Checkpoint files of each row's stage (only what the refusals read: stage and config); `ppo15-old` as a
    run saved it before PPO with a fixed coefficient was its own algorithm (np3o.cost_coefficient)."""
    tmp = tmp_path_factory.mktemp("rows")
    for name, stage, algorithm in (("np3o", "adapt", ""), ("ppo15", "adapt", "ppo_fixed"), ("kick", "kick", ""),
                                   ("ppo15-old", "adapt", "")):
        cfg = default_config(stage, "cpu", smoke=True)
        cfg.algorithm, cfg.ppo_fixed.cost_coefficient = algorithm, 1.5
        saved = cfg.to_dict()
        if name == "ppo15-old":
            del saved["algorithm"], saved["ppo_fixed"]
            saved["np3o"]["cost_coefficient"] = 1.5
        save_checkpoint(tmp / f"{name}.pt", {"stage": stage, "config": saved, "networks": {},
                                             "policy": {"w": torch.zeros(1)}, "normalizer": {}})
    return tmp


def test_the_ablation_refuses_a_row_of_the_wrong_stage_or_method(checkpoints, tmp_path, capsys):
    out = ["--out", str(tmp_path / "out"), "--device", "cpu"]
    assert ablation.main(out) == 2
    assert "give at least one checkpoint" in capsys.readouterr().err
    assert ablation.main(["--ppo-1-0", str(checkpoints / "np3o.pt"), *out]) == 2
    assert "was trained by N-P3O (constrained); that row is PPO-1" in capsys.readouterr().err
    for ppo15 in ("ppo15.pt", "ppo15-old.pt"):
        assert ablation.main(["--np3o", str(checkpoints / ppo15), *out]) == 2
        assert "trained by PPO with coefficient 1.5; that row is N-P3O" in capsys.readouterr().err
    assert ablation.main(["--ppo-1-0", str(checkpoints / "ppo15-old.pt"), *out]) == 2
    assert "trained by PPO with coefficient 1.5; that row is PPO-1.0" in capsys.readouterr().err
    assert ablation.main(["--before", str(checkpoints / "kick.pt"), *out]) == 2
    assert "is a 'kick' checkpoint; that row needs one from stage 'distill'" in capsys.readouterr().err
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "ablation.md").write_text("mine")
    assert ablation.main(["--teacher", str(checkpoints / "kick.pt"), *out]) == 2
    assert "already holds files" in capsys.readouterr().err
    assert (tmp_path / "out" / "ablation.md").read_text() == "mine"


SMALL = ["--sim.device", "cpu", "--smoke", "--nworld", "4", "--runner.steps-per-env", "8", "--ppo.num-mini-batches", "2",
         "--ppo.num-learning-epochs", "1", "--warm-start.critic-warmup-iterations", "1"]
PPO_FIXED = ["--algorithm", "ppo_fixed", "--ppo-fixed.cost-coefficient"]


@pytest.fixture(scope="module")
def student(tmp_path_factory):
    """A distilled student of the shipped kick teacher (one DAgger iteration)."""
    runs = tmp_path_factory.mktemp("runs")
    assert cli_main(["--stage", "distill", "--teacher", str(KICK_TEACHER), "--iterations", "1", "--sim.device", "cpu", "--smoke",
                     "--nworld", "4", "--runner.steps-per-env", "8", "--runner.log-dir", str(runs),
                     "--runner.run-name", "distill"]) == 0
    return runs / "distill" / "checkpoint.pt"


@pytest.mark.parametrize("method", [pytest.param([], id="np3o"),
                                    pytest.param([*PPO_FIXED, "1.0"], id="ppo-1.0"),
                                    pytest.param([*PPO_FIXED, "1.5"], id="ppo-1.5", marks=pytest.mark.slow)])
def test_a_short_adapt_run_of_each_method_writes_and_resumes(student, method, tmp_path, capsys):
    common = [*SMALL, *method, "--runner.log-dir", str(tmp_path)]
    assert cli_main(["--stage", "adapt", "--init", str(student), "--iterations", "1", "--runner.run-name", "a",
                     *common]) == 0
    first = load_checkpoint(tmp_path / "a" / "checkpoint.pt")
    cfg = first["config"]
    taught = load_checkpoint(student)["config"]
    # the student's control, physics and network, the adapt stage's smaller perturbations
    assert (cfg["sim"]["dt"], cfg["sim"]["substeps"], cfg["student"]) == (taught["sim"]["dt"], taught["sim"]["substeps"],
                                                                          taught["student"])
    assert cfg["randomization"]["push_force_std"] < default_config("kick", "cpu", smoke=True).randomization.push_force_std
    assert cfg["algorithm"] == ("ppo_fixed" if method else "")
    assert not method or cfg["ppo_fixed"]["cost_coefficient"] == float(method[-1])
    assert set(first["networks"]) == {"actor", "normalizer", "critic", "critic_normalizer",
                                      *(() if method else ("cost_critic",))}
    row = json.loads((tmp_path / "a" / "metrics.jsonl").read_text().splitlines()[-1])
    assert row["cost/per_step"] == row["cost/per_step"] and ("cost/limit" in row) == ("cost/estimate" in row) == (
        not method)
    # the first iteration warmed the critics up: the student is the distilled one, weights and frame normalizer
    distilled = load_checkpoint(student)
    assert row["train/critic_warmup"] == 1.0
    assert first["np3o_critic_warmup_left" if not method else "critic_warmup_left"] == 0
    assert first.get("np3o_updates", 0) == 0
    for name, weights in distilled["policy"].items():
        torch.testing.assert_close(first["policy"][f"student.{name}"], weights, rtol=0, atol=0)
    torch.testing.assert_close(first["normalizer"]["mean"], distilled["normalizer"]["mean"])
    assert "python -m warpkick.eval.ablation --" in capsys.readouterr().out
    assert cli_main(["--stage", "adapt", "--resume", str(tmp_path / "a" / "checkpoint.pt"), "--iterations", "2",
                     "--runner.run-name", "b", *common]) == 0
    second = load_checkpoint(tmp_path / "b" / "checkpoint.pt")
    assert second["iteration"] == 2 and second.get("np3o_updates", 1) == 1
    assert {k: second["config"][k] for k in ("algorithm", "np3o", "ppo_fixed")} == {
        k: cfg[k] for k in ("algorithm", "np3o", "ppo_fixed")}
    assert not torch.equal(second["policy"]["student.mlp.0.weight"], distilled["policy"]["mlp.0.weight"])
    # the adapted student is a policy the evaluation and export read
    policy = load_policy(tmp_path / "b" / "checkpoint.pt")
    assert policy.metadata.stage == "adapt" and policy.metadata.input_shape == (50, policy.metadata.observation_dim)
    assert policy.module(example_input(policy.metadata, 2)).shape == (2, 23)


def test_a_run_with_world_batches_trains_the_student_over_whole_worlds(student, tmp_path, monkeypatch, capsys):
    calls = []
    forward_worlds = Student.forward_worlds
    monkeypatch.setattr(Student, "forward_worlds", lambda self, h: calls.append(h.frames.shape) or forward_worlds(self, h))
    args = ["--stage", "adapt", "--init", str(student), "--iterations", "1", *SMALL, "--student.world-batches",
            "--warm-start.critic-warmup-iterations", "0", "--runner.log-dir", str(tmp_path)]
    assert cli_main([*args, "--runner.run-name", "w"]) == 0
    ckpt = load_checkpoint(tmp_path / "w" / "checkpoint.pt")
    assert ckpt["config"]["student"]["world_batches"]
    assert not torch.equal(ckpt["policy"]["student.mlp.0.weight"], load_checkpoint(student)["policy"]["mlp.0.weight"])
    nworld, steps = ckpt["config"]["sim"]["nworld"], ckpt["config"]["runner"]["steps_per_env"]
    per_batch = nworld // ckpt["config"]["ppo"]["num_mini_batches"]
    columns = observations.HISTORY_LENGTH - 1 + steps
    assert calls and all(shape[:2] == (per_batch, columns) for shape in calls)
    assert cli_main([*args, "--runner.run-name", "m", "--ppo.num-mini-batches", "8"]) == 2  # 32 samples, 4 worlds
    assert "give a count that divides them" in capsys.readouterr().err
    assert cli_main([*args, "--runner.run-name", "g", "--student.encoder", "gru"]) == 2
    assert "GRU encoder has no such form" in capsys.readouterr().err


def test_a_run_with_term_limits_constrains_the_envs_own_terms_each_in_a_cost_channel(student, tmp_path):
    assert cli_main(["--stage", "adapt", "--init", str(student), "--iterations", "1", "--runner.run-name", "t", *SMALL,
                     "--np3o.term-limits", "power_near_ball", "60", "power_near_ball/near_ball", "400", "ang_speed",
                     "4", "--runner.log-dir", str(tmp_path)]) == 0
    ckpt = load_checkpoint(tmp_path / "t" / "checkpoint.pt")
    assert ckpt["networks"]["cost_critic"]["output_shape"] == [4]
    assert ckpt["config"]["np3o"]["term_limits"] == {"power_near_ball": 60.0, "power_near_ball/near_ball": 400.0,
                                                     "ang_speed": 4.0}
    row = json.loads((tmp_path / "t" / "metrics.jsonl").read_text().splitlines()[-1])
    assert (row["cost/power_near_ball/limit"], row["cost/ang_speed/limit"]) == (60.0, 4.0)
    assert row["cost/power_near_ball/per_step"] >= 0.0 and row["cost/ang_speed/per_step"] > 0.0  # the env's terms
    ratio = row["cost/power_near_ball/near_ball/per_step"]  # W over the steps near the ball, NaN if there were none
    assert math.isnan(ratio) or ratio >= row["cost/power_near_ball/per_step"]


def test_adapt_starts_a_student_at_its_teachers_std_unless_told_to_keep_its_own(student, tmp_path):
    flat = load_checkpoint(student)  # a student distilled before it copied its teacher's std
    flat["policy"]["log_std"] = torch.full_like(flat["policy"]["log_std"], 0.135).log()
    save_checkpoint(tmp_path / "flat.pt", flat)
    teacher_std = action_std(load_checkpoint(KICK_TEACHER))
    for std_of, expected in (("teacher", teacher_std), ("", torch.full_like(teacher_std, 0.135))):
        assert cli_main(["--stage", "adapt", "--init", str(tmp_path / "flat.pt"), "--iterations", "1",
                         *PPO_FIXED, "1.0", "--warm-start.std-of", std_of, *SMALL,
                         "--runner.log-dir", str(tmp_path), "--runner.run-name", f"from-{std_of or 'own'}"]) == 0
        adapted = load_checkpoint(tmp_path / f"from-{std_of or 'own'}" / "checkpoint.pt")  # the critic warm-up holds it
        torch.testing.assert_close(action_std(adapted), expected)


def test_adapt_refuses_a_missing_or_wrong_student(tmp_path, capsys):
    assert cli_main(["--stage", "adapt", *SMALL]) == 2
    assert "refines a distilled student: give --init CKPT" in capsys.readouterr().err
    assert cli_main(["--stage", "adapt", "--init", str(KICK_TEACHER), *SMALL, "--runner.log-dir", str(tmp_path)]) == 2
    assert "is a 'kick' checkpoint; --stage adapt refines a distilled student" in capsys.readouterr().err


def test_the_ablation_tables_of_a_student_before_and_after_and_its_teacher_on_the_same_trials(student, tmp_path):
    assert cli_main(["--stage", "adapt", "--init", str(student), "--iterations", "1", "--runner.run-name", "a", *SMALL,
                     "--runner.log-dir", str(tmp_path)]) == 0
    out = tmp_path / "ablation"
    args = ["--np3o", str(tmp_path / "a" / "checkpoint.pt"), "--before", str(student), "--teacher", str(KICK_TEACHER),
            "--grid-step", "4", "--trials", "1", "--episode-s", "0.4", "--device", "cpu", "--out", str(out)]
    assert ablation.main(args) == 0
    md = (out / "ablation.md").read_text()
    assert "9 grid trials per policy" in md and "| PPO-1.0 | not run | 64.8 % |" in md
    rows = json.loads((out / "ablation.json").read_text())["rows"]
    assert set(rows) == {"np3o", "before", "teacher"}
    assert rows["np3o"]["config"]["noisy_perception"] and not rows["teacher"]["config"]["noisy_perception"]
    assert ablation.main(args) == 2  # the folder now holds its tables


def chase_result(reach: float, bins: dict[tuple[float, float], tuple[float, int]], limit: float | None = None) -> dict:
    overall = {"trials": sum(n for _, n in bins.values()), "reach_10s": reach, "mean_reach_time_s": 3.25,
               "fall_rate": 0.01, "energy_j_per_s": 120.0, "max_angular_velocity": 1.5, "cost_per_step": 0.1234}
    return {"overall": overall, "by_start_bearing": [{"bearing_deg": list(b), "reach_10s": r, "trials": n}
                                                      for b, (r, n) in bins.items()],
            "stage_config": {"np3o": {"cost_limit": limit}}}


def test_the_chase_table_reads_reach_by_start_bearing_and_the_cost_beside_the_limit():
    bins = {(0.0, 55.0): (1.0, 30), (55.0, 120.0): (0.9, 40), (120.0, 180.0): (0.75, 30)}
    md = ablation.chase_markdown({"np3o": chase_result(0.88, bins, limit=0.1296),
                                  "before": chase_result(0.8, {(0.0, 55.0): (1.0, 10)})}, "# header")
    assert "| N-P3O | 88.0 % | 100.0 % (30) | 90.0 % (40) | 75.0 % (30) | 3.25 | 1.0 % | 120.00 | 1.50 | 0.1234 |" in md
    assert "| DAgger student (before) | 80.0 % | 100.0 % (10) | - | - |" in md  # no trial started beside or behind
    assert "| PPO-1.0 | not run |" in md and "| teacher (true state) | not run |" in md
    assert "limit h = 0.1296" in md


def test_a_chase_ablation_refuses_a_student_of_the_kick_teacher(checkpoints, tmp_path, capsys):
    out = ["--out", str(tmp_path / "out"), "--device", "cpu", "--task", "chase"]
    assert ablation.main(["--np3o", str(checkpoints / "np3o.pt"), *out]) == 2
    assert "is a student of the kick teacher; this ablation is of the chase task: give --task kick" in capsys.readouterr().err
    assert ablation.main(["--teacher", str(checkpoints / "kick.pt"), *out]) == 2
    assert "that row needs one from stage 'chase'" in capsys.readouterr().err


@pytest.mark.slow
def test_the_chase_ablation_plays_the_chase_student_its_adaptation_and_the_teacher_on_the_same_trials(tmp_path):
    assert cli_main(["--stage", "adapt", "--init", str(CHASE_STUDENT), "--iterations", "1", "--runner.run-name", "a",
                     *SMALL, "--runner.log-dir", str(tmp_path)]) == 0
    out = tmp_path / "ablation"
    assert ablation.main(["--task", "chase", "--np3o", str(tmp_path / "a" / "checkpoint.pt"), "--before",
                          str(CHASE_STUDENT), "--teacher", str(CHASE), "--trials", "6", "--episode-s", "0.4",
                          "--device", "cpu", "--out", str(out)]) == 0
    md = (out / "ablation.md").read_text()
    assert "6 chase trials per policy" in md and "| PPO-1.5 | not run |" in md
    limit = load_checkpoint(tmp_path / "a" / "checkpoint.pt")["config"]["np3o"]["cost_limit"]
    assert f"limit h = {limit:.4f}" in md
    rows = json.loads((out / "ablation.json").read_text())["rows"]
    assert {r["protocol"] for r in rows.values()} == {"chase"} and {r["overall"]["trials"] for r in rows.values()} == {6}
    starts = {o: [(b["bearing_deg"], b["trials"]) for b in r["by_start_bearing"]] for o, r in rows.items()}
    assert starts["np3o"] == starts["before"] == starts["teacher"]
    assert rows["np3o"]["config"]["noisy_perception"] and not rows["teacher"]["config"]["noisy_perception"]


def test_the_adaptation_curves_put_each_methods_cost_beside_its_limit(tmp_path):
    from benchmarks.chase_adaptation import main as curves_main

    def write(name, limit):
        rows = [{"iteration": i, "env_steps": 100 * i, "wall_time_s": float(i), "train/mean_step_reward": 0.1 * i,
                 "cost/per_step": 0.2, **({"cost/limit": limit} if limit else {})} for i in range(1, 11)]
        path = tmp_path / f"{name}.jsonl"
        path.write_text("\n".join(json.dumps(r) for r in rows) + "\n")
        return str(path)

    out = tmp_path / "out"
    assert curves_main(["--out", str(out), "--run", "N-P3O", write("np3o", 0.13), "--run", "PPO-1.0",
                        write("ppo", None), "--window", "500"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert [(r["name"], r["cost_limit"]) for r in summary["runs"]] == [("N-P3O", 0.13), ("PPO-1.0", None)]
    assert summary["runs"][0]["last_window"]["reward / step"] == pytest.approx(0.8)  # iterations 6-10
    assert (out / "curves.png").stat().st_size > 0
    # a sweep of limits: each run keeps its own
    assert curves_main(["--out", str(out), "--run", "a", write("a", 0.13), "--run", "b", write("b", 0.2)]) == 0
    assert [r["cost_limit"] for r in json.loads((out / "summary.json").read_text())["runs"]] == [0.13, 0.2]
