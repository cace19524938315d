"""The evaluation: metrics from scripted trajectories with known answers, physics-level goals and
misses, reproducibility, the written files and the refusals."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch
import warp as wp
from kernel_utils import arr, launch, vec_arr

from warpkick.common.checkpoint import save_checkpoint
from warpkick.common.modules import build_policy
from warpkick.eval import metrics, report
from warpkick.eval.__main__ import main as eval_main
from warpkick.eval.protocol import EvalConfig, eval_flags, make_trials, protocol_stage_config
from warpkick.kernels import evaluation as col
from warpkick.sim.env import StrikerEnv
from warpkick.stages import default_config

DT = 0.02


def scripted(steps: list[dict], n: int) -> np.ndarray:
    """Feed per-step arrays (keys of accumulate_trials' inputs) to the kernel; returns the record."""
    record = wp.zeros((n, col.NUM_COLUMNS), dtype=float)
    launch(col.start_trials, n, [], [record])
    z3, zf, zi, zb = np.zeros((n, 3)), np.zeros(n), np.zeros(n, int), np.zeros(n, bool)
    for k, s in enumerate(steps, start=1):
        g = lambda name, default, s=s: s.get(name, default)
        launch(col.accumulate_trials, n, [
            vec_arr(g("ball_pos", z3)), vec_arr(g("ball_vel", z3)), vec_arr(g("base_pos", z3 + [0, 0, 0.6])),
            vec_arr(g("ang_vel", z3)), arr(g("power", zf)), arr(g("regularization", zf)), arr(g("touch", zi), int),
            arr(g("scored", zi), int),
            arr(g("replaced", zi), int), arr(g("done", zb), bool), arr(g("time_out", zb), bool), wp.vec2(7.0, 0.0), k,
            DT, 0.5, 10, 0.5], [record])
    return record.numpy()


def test_kick_accuracy_of_a_kick_at_45_degrees_and_a_straight_one():
    n = 2
    ball = np.array([[3.0, 0.0, 0.11], [3.0, 0.0, 0.11]])
    v45 = 2.0 * np.array([math.cos(math.pi / 4), math.sin(math.pi / 4), 0.0])
    steps = [{"ball_pos": ball, "touch": np.array([1, 1])},  # the foot meets the ball
             {"ball_pos": ball, "ball_vel": np.stack([v45, [2.0, 0.0, 0.0]])},
             {"ball_pos": ball + 0.04, "ball_vel": np.stack([[0.0, 2.0, 0.0], [0.0, 2.0, 0.0]])}]  # later: ignored
    t = metrics.per_trial(scripted(steps, n), DT)
    np.testing.assert_allclose(t["kick_cos"], [math.cos(math.pi / 4), 1.0], atol=1e-5)
    np.testing.assert_allclose(t["max_ball_speed"], [2.0, 2.0], atol=1e-5)
    # a fast ball nobody touched is no kick
    t2 = metrics.per_trial(scripted([{"ball_pos": ball, "ball_vel": np.stack([v45, v45])}], n), DT)
    assert not t2["kicked"].any() and np.isnan(t2["kick_cos"]).all()


def test_the_cost_per_step_is_the_penalties_of_the_trials_own_steps():
    n = 2
    steps = [{"regularization": np.array([0.01, 0.02])},
             {"regularization": np.array([-0.03, 0.02]), "done": np.array([False, True])},  # world 1 fell: a new episode
             {"regularization": np.array([0.05, 9.0])}]
    t = metrics.per_trial(scripted(steps, n), DT, survival_per_step=0.02)
    # cost = survival - regularization reward, per step of the trial: world 0 three steps, world 1 one
    np.testing.assert_allclose(t["cost_per_step"], [0.02 - 0.01, 0.0], atol=1e-6)
    assert metrics.summarize(t)["cost_per_step"] == pytest.approx(0.005, abs=1e-6)


def test_success_miss_and_fall_end_the_trial():
    n = 3
    steps = [{"scored": np.array([1, 0, 0]), "replaced": np.array([1, 1, 0])},  # goal / wide: the ball went out
             {"done": np.array([False, False, True])},  # world 2 falls
             {"ball_vel": np.full((n, 3), 5.0), "touch": np.ones(n, int)}]  # after the end: not counted
    t = metrics.per_trial(scripted(steps, n), DT)
    np.testing.assert_array_equal(t["success"], [True, False, False])
    np.testing.assert_array_equal(t["fell"], [False, False, True])
    assert np.all(t["max_ball_speed"] == 0) and not t["kicked"].any()
    s = metrics.summarize(t)
    assert s["success_rate"] == pytest.approx(1 / 3) and s["fall_rate"] == pytest.approx(1 / 3)


def test_energy_counts_only_steps_near_the_ball():
    n = 1
    near = np.array([[0.0, 0.0, 0.6]])
    far = np.array([[3.0, 0.0, 0.6]])
    ball = np.array([[0.3, 0.0, 0.11]])
    powers = [100.0, 200.0, 300.0, 1000.0]
    bases = [near, near, near, far]
    steps = [{"ball_pos": ball, "base_pos": b, "power": np.array([p]),
              "ang_vel": np.array([[0.0, 0.0, float(i)]])} for i, (p, b) in enumerate(zip(powers, bases))]
    t = metrics.per_trial(scripted(steps, n), DT)
    np.testing.assert_allclose(t["energy_j_per_s"], [200.0], rtol=1e-6)  # mean power while within 0.5 m
    np.testing.assert_allclose(t["reach_time_s"], [DT])
    np.testing.assert_allclose(t["max_ang_speed"], [3.0])


def env_with_ball(ball_xy, ball_vel, nworld):
    cfg = default_config("kick", "cpu", smoke=True)
    cfg.sim.nworld, cfg.sim.device = nworld, "cpu"
    cfg.randomization.enabled = False
    cfg.task.ball_push_interval_s = 0.0
    env = StrikerEnv(cfg)
    robot = np.tile([0.0, 0.0, 0.0], (nworld, 1))  # far from the ball
    env.fix_placements(np.asarray(ball_xy, np.float32), robot.astype(np.float32))
    env.reset()
    q = env.core.view.qvel.numpy()
    q[:, env.core.index.ball_dofadr: env.core.index.ball_dofadr + 3] = ball_vel
    env.core.view.qvel.assign(q)
    return env


def test_a_ball_rolled_into_the_goal_scores_and_one_past_the_post_does_not():
    # rolling at 4 m/s from 1 m in front of the line: in the goal, and 0.2 m outside the far post
    env = env_with_ball([[6.0, 0.3], [6.0, 1.6]], [[4.0, 0.0, 0.0], [4.0, 0.0, 0.0]], 2)
    record = col.start(2, "cpu")
    for step in range(1, 40):
        env.step(torch.zeros(2, 23))
        core, task = env.state.core, env.state.task
        col.accumulate(task.robot, task.ball, core.actuation, core.contacts, task.episode,
                       env.scorer.scores.regularization_reward, wp.vec2(7.0, 0.0), step, DT, 0.5, 10, 0.5, record)
    r = record.numpy()
    np.testing.assert_array_equal(r[:, col.SUCCESS], [1.0, 0.0])
    assert np.all(r[:, col.ACTIVE] == 0)  # both balls left the field: both trials are over
    assert np.all(r[:, col.MAX_BALL_SPEED] > 3.0)


def test_grid_protocol_layout_and_refusals():
    stage_cfg = default_config("kick", "cpu", smoke=True)
    trials = make_trials(EvalConfig(), stage_cfg)
    assert trials.positions.shape == (81, 2) and len(trials.position) == 81 * 50
    assert trials.positions[:, 0].min() == -1.5 and trials.positions[:, 0].max() == 6.5
    assert trials.positions[:, 1].min() == -4.0 and trials.positions[:, 1].max() == 4.0
    real = make_trials(EvalConfig(protocol="real"), stage_cfg)
    assert len(real.position) == 15 and np.allclose(real.robot_pose[:, 0], 0.5)
    np.testing.assert_allclose(real.positions[0], [2.5, 0.0])
    with pytest.raises(ValueError, match="leaves the 14.0 x 9.0 m field"):
        make_trials(EvalConfig(grid_x=(-1.5, 8.0)), stage_cfg)


def test_real_world_protocol_plays_on_the_kid_size_field():
    stage_cfg = default_config("kick", "cpu", smoke=True)
    ckpt = {"config": stage_cfg.to_dict()}
    real = protocol_stage_config(EvalConfig(protocol="real"), ckpt)
    assert (real.scene.field_length, real.scene.field_width, real.scene.goal_x) == (9.0, 6.0, 4.5)
    assert real.scene.goal_width == 2.6 and real.sim == stage_cfg.sim and real.control == stage_cfg.control
    # the training ball region is cut to the smaller field (the trials place the ball themselves)
    assert real.task.ball_region_x == (-1.5, 4.5) and real.task.ball_region_y == (-3.0, 3.0)
    assert dataclasses.replace(real.task, ball_region_x=stage_cfg.task.ball_region_x,
                               ball_region_y=stage_cfg.task.ball_region_y) == stage_cfg.task
    trials = make_trials(EvalConfig(protocol="real"), real)
    np.testing.assert_allclose(trials.robot_pose[:, :2], np.tile([-2.0, 0.0], (15, 1)))  # 6.5 m in front
    np.testing.assert_allclose(trials.positions, [[0.0, 0.0], [1.0, 1.8], [1.0, -1.8], [-1.5, 2.5], [-1.5, -2.5]])
    assert np.all(np.abs(trials.ball_xy) < [4.5, 3.0])  # every ball inside the Kid-Size field
    grid = protocol_stage_config(EvalConfig(protocol="grid"), ckpt)
    assert grid.scene == stage_cfg.scene  # the grid is the paper's simulation field


def test_a_goal_in_the_step_of_a_fall_counts():
    steps = [{"scored": np.array([1, 0]), "replaced": np.array([1, 0]), "done": np.array([True, True])}]
    t = metrics.per_trial(scripted(steps, 2), DT)
    np.testing.assert_array_equal(t["success"], [True, False])
    np.testing.assert_array_equal(t["fell"], [True, True])


def test_kick_accuracy_is_taken_once_the_ball_has_left_the_foot():
    ball = np.array([[3.0, 0.0, 0.11]])
    steps = [{"ball_pos": ball, "touch": np.array([1])},
             {"ball_pos": ball, "ball_vel": np.array([[0.0, 1.0, 0.0]]), "touch": np.array([1])},  # still pushed
             {"ball_pos": ball, "ball_vel": np.array([[3.0, 0.0, 0.0]])}]  # free: this is the kick
    t = metrics.per_trial(scripted(steps, 1), DT)
    np.testing.assert_allclose(t["kick_cos"], [1.0], atol=1e-5)
    s = metrics.summarize(t)
    assert s["kick_rate"] == 1.0 and s["kick_accuracy_all"] == pytest.approx(1.0, abs=1e-5)


def test_kick_accuracy_over_all_trials_counts_a_trial_without_a_kick_as_zero():
    t = {"success": np.array([True, False]), "kicked": np.array([True, False]), "kick_cos": np.array([0.9, np.nan]),
         "max_ball_speed": np.zeros(2), "max_ang_speed": np.zeros(2), "energy_j_per_s": np.full(2, np.nan),
         "fell": np.zeros(2, bool), "reach_time_s": np.full(2, np.nan), "cost_per_step": np.full(2, np.nan)}
    s = metrics.summarize(t)
    assert s["kick_accuracy"] == pytest.approx(0.9) and s["kick_rate"] == 0.5
    assert s["kick_accuracy_all"] == pytest.approx(0.45)


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    """An untrained kick teacher, saved like the runner saves one."""
    tmp = tmp_path_factory.mktemp("ckpt")
    cfg = default_config("kick", "cpu", smoke=True)
    cfg.sim.device = "cpu"
    cfg.ppo.actor_hidden = cfg.ppo.critic_hidden = (32,)
    torch.manual_seed(0)
    policy, normalizer = build_policy(cfg, 101, 23)
    payload = {"stage": "kick", "config": cfg.to_dict(), "iteration": 0, "env_steps": 0, "wall_time_s": 0.0,
               "commit": "test", "shapes": {"num_obs": 101, "num_critic_obs": 101, "num_actions": 23},
               "policy": policy.state_dict(), "normalizer": normalizer.state_dict(), "optimizer": {},
               "learning_rate": 1e-3}
    save_checkpoint(tmp / "kick.pt", payload)
    save_checkpoint(tmp / "distill.pt", {**payload, "stage": "distill"})
    return tmp


def test_start_bearing_is_measured_from_the_trunk_heading_and_binned():
    yaw = np.radians([0.0, 90.0, 90.0, 180.0, -90.0])
    quat = np.stack([np.cos(yaw / 2), 0 * yaw, 0 * yaw, np.sin(yaw / 2)], axis=1)
    base = np.array([[0, 0, 0.6], [1, 1, 0.6], [0, 0, 0.6], [0, 0, 0.6], [2, 0, 0.6]], float)
    ball = np.array([[3, 0, 0.1], [1, 3, 0.1], [-1, 0, 0.1], [1, 1, 0.1], [2, 4, 0.1]], float)
    start = metrics.start_geometry(base, quat, ball)
    np.testing.assert_allclose(start["start_ball_distance_m"], [3, 2, 1, math.sqrt(2), 4], atol=1e-9)
    np.testing.assert_allclose(start["start_ball_bearing_deg"], [0, 0, 90, 135, 180], atol=1e-9)
    t = {"success": np.zeros(5, bool), "kicked": np.zeros(5, bool), "kick_cos": np.full(5, np.nan),
         "max_ball_speed": np.zeros(5), "max_ang_speed": np.zeros(5), "energy_j_per_s": np.full(5, np.nan),
         "fell": np.array([0, 0, 1, 0, 1], bool), "reach_time_s": np.array([1.0, 2.0, np.nan, 12.0, 5.0]),
         "cost_per_step": np.full(5, 0.01), **start}
    rows = metrics.by_start_bearing(t)
    assert [(r["bearing_deg"], r["trials"]) for r in rows] == [([0.0, 55.0], 2), ([55.0, 120.0], 1), ([120.0, 180.0], 2)]
    assert [r["reach_10s"] for r in rows] == [1.0, 0.0, 0.5] and [r["fall_rate"] for r in rows] == [0.0, 1.0, 0.5]
    assert rows[0]["mean_start_distance_m"] == pytest.approx(2.5)


def test_small_grid_writes_metrics_heatmaps_and_summary_reproducibly(checkpoint, tmp_path):
    args = ["--checkpoint", str(checkpoint / "kick.pt"), "--grid-step", "4", "--trials", "2", "--episode-s", "1",
            "--device", "cpu"]
    assert eval_main(args + ["--out", str(tmp_path / "a"), "--compare", str(checkpoint / "kick.pt")]) == 0
    assert eval_main(args + ["--out", str(tmp_path / "b")]) == 0
    a = json.loads((tmp_path / "a" / "metrics.json").read_text())
    b = json.loads((tmp_path / "b" / "metrics.json").read_text())
    assert a["positions"] == b["positions"] and a["overall"] == b["overall"]  # same seed, same trials
    assert len(a["positions"]) == 9 and a["overall"]["trials"] == 18 and a["stage"] == "kick"
    assert a["config"]["seed"] == 0 and a["checkpoint_commit"] == "test" and "stage_config" in a
    assert a["device"] == "cpu" and a["hardware"] == "cpu"
    assert (tmp_path / "a" / "heatmaps.png").stat().st_size > 10_000
    summary = (tmp_path / "a" / "summary.md").read_text()
    assert summary.count("/kick.pt (kick)") == 2 and "paper: teacher (w/o sensor noise) | 81.1 %" in summary
    bins = a["by_start_bearing"]  # where the trials started, read after the reset placed them 0.5-2 m from the ball
    assert sum(b["trials"] for b in bins) == 18 and all(0.5 <= b["mean_start_distance_m"] <= 2.0 for b in bins)
    assert "By the ball's bearing from the trunk's heading" in summary


def test_refuses_wrong_stages_and_bad_grids(checkpoint, tmp_path, capsys):
    base = ["--grid-step", "4", "--trials", "1", "--episode-s", "0.2", "--device", "cpu", "--out", str(tmp_path)]
    assert eval_main(["--checkpoint", str(checkpoint / "distill.pt"), *base]) == 2
    assert "is a 'distill' student, which acts from noisy perception: pass --noisy-perception" in capsys.readouterr().err
    assert eval_main(["--checkpoint", str(checkpoint / "kick.pt"), "--noisy-perception", *base]) == 2
    assert "--noisy-perception needs a student checkpoint" in capsys.readouterr().err
    # a "student" with a teacher's observation size
    assert eval_main(["--checkpoint", str(checkpoint / "distill.pt"), "--noisy-perception", *base]) == 2
    assert "has num_obs = 101, but the evaluation needs 84" in capsys.readouterr().err
    assert eval_main(["--checkpoint", str(checkpoint / "kick.pt"), "--grid-y", "-5", "4", *base]) == 2
    assert "leaves the" in capsys.readouterr().err


def test_policy_labels_tell_checkpoints_of_the_same_run_name_apart():
    paths = ["runs/gpu/kick/checkpoint.pt", "checkpoints/kick/checkpoint.pt", "checkpoints/chase/checkpoint.pt"]
    assert report.policy_labels(paths) == ["gpu/kick/checkpoint.pt", "checkpoints/kick/checkpoint.pt",
                                           "checkpoints/chase/checkpoint.pt"]
    assert report.policy_labels(["a/kick.pt", "b/chase.pt"]) == ["a/kick.pt", "b/chase.pt"]
    assert report.policy_labels(["a/kick.pt", "a/kick.pt"]) == ["a/kick.pt", "a/kick.pt"]  # the same file twice


def test_summary_names_the_gpu_and_each_policy():
    def result(path, success):
        return {"checkpoint": path, "stage": "kick", "protocol": "real", "device": "cuda:0", "hardware": "NVIDIA H200",
                "config": {"seed": 3, "noisy_perception": False}, "overall": {"trials": 15, "success_rate": success}}

    summary = report.summary_markdown([result("runs/gpu/kick/checkpoint.pt", 0.4),
                                       result("checkpoints/kick/checkpoint.pt", 0.2)])
    # a result without a stage config (written before the robot was recorded) ran the listed self-contacts
    assert ("15 trials per policy, seed 3, noisy perception off, device cuda:0 (NVIDIA H200), robot warpkick's T1 "
            "with self-collisions listed.") in summary
    assert "| gpu/kick/checkpoint.pt (kick) | 40.0 % | - |" in summary
    assert "| checkpoints/kick/checkpoint.pt (kick) | 20.0 % | - |" in summary
    assert "paper:" not in summary  # the paper's rows belong to the grid protocol


def test_the_shipped_chase_teacher_evaluates_as_it_did_before_the_refactor(tmp_path):
    """Pinned from commit 88bd005 (before the typed state, the step owner and the algorithm seam), where
    the same command gave these numbers on mujoco-warp; the CPU evaluation was bit-identical after them,
    and after the physics view that both backends fill."""
    chase = Path(__file__).resolve().parents[1] / "checkpoints" / "chase" / "checkpoint.pt"
    assert eval_main(["--checkpoint", str(chase), "--protocol", "chase", "--trials", "8", "--episode-s", "2",
                      "--device", "cpu", "--backend", "mujoco_warp", "--seed", "0", "--out", str(tmp_path)]) == 0
    result = json.loads((tmp_path / "metrics.json").read_text())
    o = result["overall"]
    assert result["simulated_steps"] == 100 and (o["trials"], o["fall_rate"], o["reach_10s"]) == (8, 0.0, 0.125)
    assert o["mean_reach_time_s"] == pytest.approx(1.58, abs=1e-6)
    assert o["energy_j_per_s"] == pytest.approx(140.4604949951172, rel=1e-5)
    assert o["max_angular_velocity"] == pytest.approx(1.9965205192565918, rel=1e-5)
    assert o["max_ball_velocity"] == pytest.approx(0.006177331320941448, rel=1e-4)


def test_a_policy_runs_on_the_makers_mjcf_with_full_self_collisions(reference_dir, tmp_path):
    """`--mjcf` puts the maker's T1 on the field, `--self-collisions` sets its self-contacts; both are recorded
    and repeated by the evaluation's flags."""
    chase = Path(__file__).resolve().parents[1] / "checkpoints" / "chase" / "checkpoint.pt"
    maker = str(reference_dir / "T1_serial.xml")
    assert eval_main(["--checkpoint", str(chase), "--protocol", "chase", "--trials", "8", "--episode-s", "2",
                      "--device", "cpu", "--backend", "mujoco", "--mjcf", maker, "--self-collisions", "full",
                      "--out", str(tmp_path)]) == 0
    result = json.loads((tmp_path / "metrics.json").read_text())
    sim = result["stage_config"]["sim"]
    assert (sim["robot_mjcf"], sim["self_collisions"]) == (maker, "full")
    assert result["overall"]["trials"] == 8 and result["overall"]["fall_rate"] == 0.0
    assert f"robot `{maker}` with self-collisions full" in (tmp_path / "summary.md").read_text()
    assert eval_flags(result["config"]).endswith(f"--mjcf {maker} --self-collisions full")


def test_a_missing_mjcf_is_refused_before_anything_runs(checkpoint, tmp_path, capsys):
    assert eval_main(["--checkpoint", str(checkpoint / "kick.pt"), "--mjcf", str(tmp_path / "T1.xml"), "--device",
                      "cpu", "--out", str(tmp_path / "out")]) == 2
    assert "T1.xml is no file: give a T1 MJCF" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_a_students_perception_is_changed_at_evaluation_and_recorded(checkpoint, tmp_path, capsys):
    student = Path(__file__).resolve().parents[1] / "checkpoints" / "chase-student" / "checkpoint.pt"
    args = ["--checkpoint", str(student), "--noisy-perception", "--protocol", "chase", "--trials", "4",
            "--episode-s", "0.4", "--device", "cpu", "--backend", "mujoco"]
    assert eval_main([*args, "--perception.c-vel", "1e9", "--perception.ball-rate-hz", "50",
                      "--perception.ball-latency-steps", "2", "4", "--perception.goal-model", "odometry",
                      "--out", str(tmp_path / "a")]) == 0
    result = json.loads((tmp_path / "a" / "metrics.json").read_text())
    perception = result["stage_config"]["perception"]
    assert (perception["c_vel"], perception["ball_rate_hz"], perception["c_min"]) == (1e9, 50.0, 0.02)
    assert (perception["ball_latency_steps"], perception["goal_model"]) == ([2, 4], "odometry")
    assert ("(changed from training: ball_rate_hz 50, c_vel 1e+09, ball_latency_steps 2 4, goal_model odometry)"
            in (tmp_path / "a" / "summary.md").read_text())
    assert ("--perception.ball-rate-hz 50 --perception.c-vel 1e+09 --perception.ball-latency-steps 2 4 "
            "--perception.goal-model odometry") in eval_flags(result["config"])
    assert eval_main([*args, "--out", str(tmp_path / "b")]) == 0
    trained = json.loads((tmp_path / "b" / "metrics.json").read_text())["stage_config"]["perception"]
    assert (trained["c_vel"], trained["ball_rate_hz"]) == (10.0, 10.0)
    assert (trained["ball_latency_steps"], trained["goal_model"]) == ([0, 0], "paper")  # saved before they existed
    assert eval_main(["--checkpoint", str(checkpoint / "kick.pt"), "--perception.c-vel", "20", "--device", "cpu",
                      "--out", str(tmp_path / "c")]) == 2
    assert "--perception.c-vel changes what a student sees" in capsys.readouterr().err


def test_finished_trials_stop_being_stepped_on_c_mujoco_and_the_results_do_not_change(monkeypatch):
    """An evaluation tells the env which trials have ended (`idle_worlds`); C MuJoCo stops stepping those worlds,
    and every trial's record is what it is when all worlds step to the end."""
    from warpkick.eval.protocol import run_trials

    kick = Path(__file__).resolve().parents[1] / "checkpoints" / "kick" / "checkpoint.pt"
    cfg = EvalConfig(protocol="grid", grid_step=4.0, trials=1, episode_s=4.0, device="cpu", backend="mujoco", seed=0)
    idled = []
    idle = StrikerEnv.idle_worlds

    def counted(env, worlds):
        idled.append(int(worlds.sum()))
        idle(env, worlds)

    monkeypatch.setattr(StrikerEnv, "idle_worlds", counted)
    skipping = run_trials(str(kick), cfg)
    assert max(idled) > 0  # some trials ended and their worlds stopped
    monkeypatch.setattr(StrikerEnv, "idle_worlds", lambda env, worlds: None)
    stepping = run_trials(str(kick), cfg)
    np.testing.assert_array_equal(skipping["record"], stepping["record"])
    # mujoco-warp steps every world anyway: no host read of the records to tell it
    monkeypatch.setattr(StrikerEnv, "idle_worlds", counted)
    idled.clear()
    run_trials(str(kick), dataclasses.replace(cfg, backend="mujoco_warp", episode_s=0.4))
    assert idled == []
