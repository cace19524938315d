"""Sim-to-sim protocols through the runtime in C MuJoCo: the chase teacher walks to balls without
falling; the grid's trials are the evaluation's points; the recorder scores as the evaluation does; a
history-input (student) policy runs with the perception transform and the odometry's goal."""

from __future__ import annotations

import dataclasses
import json
from collections import Counter
from types import SimpleNamespace

import numpy as np
import pytest
import torch
from deploy_recording import CHASE

from warpkick.common.exported import ObservationField
from warpkick.common.policy import load_policy
from warpkick.common.real_world import KID_SIZE_FIELD
from warpkick.deploy import sim2sim, trials
from warpkick.deploy.odometry.model import FEATURE_DIM, WINDOW
from warpkick.kernels import observations


class TorchPolicy:
    """The checkpoint's policy with the exported files' interface (one sample in, one action out)."""

    def __init__(self, path=CHASE):
        self.policy = load_policy(path)
        self.metadata = self.policy.metadata
        self.path = path

    def __call__(self, x):
        with torch.no_grad():
            return self.policy.module(torch.from_numpy(x)[None])[0].numpy()


@pytest.fixture
def one_thread():
    """One torch thread, as the runtime runs (two threads on a busy 2-core machine are much slower)."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def test_chase_teacher_reaches_balls_through_the_runtime(tmp_path, one_thread):
    cfg = sim2sim.Sim2SimConfig(policy=str(CHASE), trials=4, episode_s=6.0, seed=3, out=str(tmp_path), save_logs=1)
    result = sim2sim.run(cfg, TorchPolicy(), progress=lambda *a, **k: None)
    s = result["summary"]
    assert s["trials"] == 4 and s["falls"] == 0 and s["safety_stops"] == 0 and s["late_ticks"] == 0
    assert s["reach_10s"] >= 0.75
    assert all(0 <= t["delay_substeps"] <= 3 for t in result["trials"])  # the trained delay range
    sim2sim.write(result, tmp_path)
    assert json.loads((tmp_path / "metrics.json").read_text())["summary"]["trials"] == 4
    assert "reach within 0.5 m in 10 s" in (tmp_path / "summary.md").read_text()
    log = np.load(tmp_path / "logs" / "trial-0000.npz")
    assert log["observation"].shape[1] == observations.TEACHER_DIM


KICK = CHASE.parents[1] / "kick" / "checkpoint.pt"


def test_real_world_protocol_positions():
    meta = load_policy(CHASE).metadata
    trials = sim2sim.real_trials(meta, (0, 0), seed=0)
    assert len(trials) == 15
    # on the Kid-Size field, its goal at x = 4.5: the robot 6.5 m in front of it
    assert all(t.robot_pose == (-2.0, 0.0, 0.0) for t in trials)
    assert trials[0].ball_xy == (0.0, 0.0) and trials[14].ball_xy == (-1.5, -2.5)


def test_grid_trials_are_the_evaluations_points_spread_evenly_by_the_seed():
    from warpkick.eval.protocol import EvalConfig, make_trials

    meta = load_policy(KICK).metadata
    points = [tuple(map(float, p)) for p in make_trials(EvalConfig(trials=1), meta.training_config()).positions]
    trials = sim2sim.grid_trials(200, meta, (0, 3), seed=0)
    counts = Counter(points[t.position] for t in trials)
    assert all(t.ball_xy == points[t.position] for t in trials)
    assert len(counts) == 81 and sorted(set(counts.values())) == [2, 3] and sum(counts.values()) == 200
    distances = [np.hypot(t.robot_pose[0] - t.ball_xy[0], t.robot_pose[1] - t.ball_xy[1]) for t in trials]
    assert 0.5 <= min(distances) and max(distances) <= 2.0  # the kick task's start, as the evaluation draws it
    assert sim2sim.grid_trials(200, meta, (0, 3), seed=0) == trials
    few = {seed: [t.ball_xy for t in sim2sim.grid_trials(20, meta, (0, 3), seed)] for seed in (0, 1)}
    assert len(set(few[0])) == 20 and set(few[0]) <= set(points) and few[0] != few[1]
    assert Counter(t.ball_xy for t in sim2sim.grid_trials(162, meta, (0, 3), seed=5)) == Counter(points * 2)
    with pytest.raises(ValueError, match="--trials"):
        sim2sim.grid_trials(0, meta, (0, 3), seed=0)


class ScriptedBackend:
    """The truth a `TrialRecorder` reads, set tick by tick."""

    def __init__(self, cfg):
        self.cfg = cfg
        self.set(base=(0.0, 0.0, 0.7), ball=(0.3, 0.0, 0.11))

    def set(self, base, ball, ball_vel=(0.0, 0.0, 0.0), contact=False, power=0.0):
        self.base, self.ball, self.vel = np.array(base), np.array(ball), np.array(ball_vel)
        self.ball_robot_contact, self.power_abs = contact, power

    def base_pos(self):
        return self.base

    def ball_pos(self):
        return self.ball

    def ball_vel(self):
        return self.vel


def test_the_recorder_scores_kicks_goals_and_energy_as_the_evaluation_does():
    cfg = load_policy(KICK).metadata.training_config()
    backend = ScriptedBackend(cfg)
    recorder = trials.TrialRecorder(backend, horizon=100)
    tick = SimpleNamespace(tick_index=1)

    def record(k, **state):
        backend.set(**state)
        tick.tick_index = k + 1
        return recorder(tick)

    goal_x, dt = cfg.scene.goal_x, cfg.sim.control_dt
    assert not record(0, base=(0.0, 0.0, 0.7), ball=(0.3, 0.0, 0.11))
    # the foot still pushes the ball: not yet a kick; then the ball, free of it, leaves toward the goal
    assert not record(1, base=(0.0, 0.0, 0.7), ball=(0.35, 0.0, 0.11), ball_vel=(0.0, 2.0, 0.0), contact=True,
                      power=300.0)
    assert not recorder.result["kicked"]
    assert not record(2, base=(0.0, 0.0, 0.7), ball=(0.4, 0.0, 0.11), ball_vel=(3.0, 0.0, 0.0), power=100.0)
    r = recorder.result
    assert r["kicked"] and r["kick_cos"] == pytest.approx(1.0) and r["max_ball_speed"] == pytest.approx(3.0)
    assert r["near_steps"] == 2 and r["energy_j"] == pytest.approx(400.0 * dt) and r["reach_step"] == 1
    assert not record(3, base=(0.0, 0.0, 0.7), ball=(goal_x, 0.0, 0.2), ball_vel=(3.0, 0.0, 0.0))
    # the ball crosses the goal line under the crossbar in the tick the robot falls: a goal and a fall
    assert record(4, base=(0.0, 0.0, 0.1), ball=(goal_x + 0.3, 0.2, 0.2), ball_vel=(3.0, 0.0, 0.0))
    assert r["success"] and r["fell"]
    summary = sim2sim.summarize([{**r, "position": 0, "late_ticks": 0, "missed_ticks": 0, "stop_reason": ""}],
                                "grid", dt)
    assert summary["energy_j_per_s"] == pytest.approx(200.0)  # mean power over the 2 ticks near the ball
    assert summary["per_position"] == [{"ball": [-1.5, -4.0], "trials": 1, "success": 1, "falls": 1}]


def test_a_grid_run_of_the_kick_teacher_writes_the_evaluations_metrics(tmp_path, one_thread):
    cfg = sim2sim.Sim2SimConfig(policy=str(KICK), protocol="grid", trials=2, episode_s=2.0, seed=1, out=str(tmp_path))
    result = sim2sim.run(cfg, TorchPolicy(KICK), progress=lambda *a, **k: None)
    sim2sim.write(result, tmp_path)
    written = json.loads((tmp_path / "metrics.json").read_text())
    s = written["summary"]
    assert written["protocol"] == "grid" and s["trials"] == 2 and s["falls"] == 0
    for key in ("success_rate", "kick_accuracy", "kick_rate", "fall_rate", "reach_10s", "max_ball_velocity",
                "energy_j_per_s"):
        assert key in s
    assert [p["trials"] for p in s["per_position"]] == [1, 1]
    assert [p["ball"] for p in s["per_position"]] == [t["ball"] for t in written["trials"]]
    assert "max ball velocity" in (tmp_path / "summary.md").read_text()


class StandStill:
    """A history-input policy that keeps the default pose, recording what it is given."""

    def __init__(self, metadata):
        self.metadata = metadata
        self.inputs = []

    def __call__(self, history):
        self.inputs.append(history)
        return np.zeros(23, np.float32)


class StraightOdometry:
    """An odometry that reports no motion."""

    def __call__(self, history):
        assert history.shape == (WINDOW, FEATURE_DIM)
        return np.zeros(6, np.float32)


def test_a_student_runs_with_perception_and_odometry_in_the_loop():
    teacher = load_policy(CHASE).metadata
    layout = tuple(ObservationField(n, d, float(s), note) for n, d, s, note in observations.STUDENT_LAYOUT)
    student = StandStill(dataclasses.replace(teacher, stage="distill", input_name="history",
                                             history_length=observations.HISTORY_LENGTH, observation_layout=layout))
    cfg = sim2sim.Sim2SimConfig(policy="student", protocol="real", episode_s=1.0, delay_substeps=(0, 0))
    with pytest.raises(ValueError, match="--odometry"):
        sim2sim.run(cfg, student)
    result = sim2sim.run(cfg, student, StraightOdometry(), progress=lambda *a, **k: None)
    assert result["summary"]["trials"] == 15 and result["summary"]["falls"] == 0
    assert result["field"] == KID_SIZE_FIELD
    frames = np.array([h[-1] for h in student.inputs])  # newest frame of every tick, 15 trials x 51 ticks
    slices = observations.layout_slices(observations.STUDENT_LAYOUT)
    ball, goal = frames[:, slices["noisy_ball_position"]], frames[:, slices["noisy_goal_position"]]
    seen = ball[np.any(ball != 0, axis=1)]
    # the ball in front of the robot, seen about every fifth tick; a standing robot's goal is 6.5 m ahead
    assert 0.1 < len(seen) / len(ball) < 0.35 and np.all(seen[:, 0] > 0.0)
    first_ticks = goal.reshape(15, -1, 2)[:, :10]  # before the unbalanced standing robot starts to lean
    np.testing.assert_allclose(first_ticks, np.broadcast_to([6.5, 0.0], first_ticks.shape), atol=0.05)
    first_trial = frames[:51, slices["noisy_ball_position"]]
    # ball at x = 2.5, robot at x = 0.5: 2 m ahead, seen through the training noise model
    np.testing.assert_allclose(first_trial[np.any(first_trial != 0, axis=1)].mean(0), [2.0, 0.0], atol=0.15)


def test_a_file_that_is_not_an_exported_policy_is_refused_in_one_line(tmp_path, one_thread, capsys):
    from warpkick.deploy.__main__ import main as deploy_main

    for name, content in (("garbage.onnx", b"not an onnx file"), ("checkpoint.onnx", CHASE.read_bytes())):
        (tmp_path / name).write_bytes(content)
        assert deploy_main(["sim", "--policy", str(tmp_path / name), "--out", str(tmp_path / "out")]) == 2
        err = capsys.readouterr().err.strip()
        assert err.startswith(f"error: {tmp_path / name} is not an exported network") and "\n" not in err


def test_the_runtime_drives_the_makers_mjcf(reference_dir, tmp_path, one_thread):
    maker = str(reference_dir / "T1_serial.xml")
    cfg = sim2sim.Sim2SimConfig(policy=str(CHASE), trials=2, episode_s=3.0, seed=3, mjcf=maker, self_collisions="full")
    result = sim2sim.run(cfg, TorchPolicy(), progress=lambda *a, **k: None)
    assert (result["robot_mjcf"], result["self_collisions"]) == (maker, "full")
    assert result["summary"]["falls"] == 0
    assert f"robot `{maker}` with self-collisions full" in sim2sim.summary_markdown(result)
