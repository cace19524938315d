"""Odometry data: kick cycles by the shipped kick teacher through the deploy runtime kick their balls,
recordings of both tasks train one odometry, and `train` reports each task's held-out error."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from deploy_recording import CHASE

from warpkick.common.exported import load_exported
from warpkick.common.grid import GRID_ROBOT_ANNULUS, GRID_X, GRID_Y
from warpkick.deploy.frames import cross3
from warpkick.deploy.odometry import data as odometry_data
from warpkick.deploy.odometry.__main__ import Rollouts, main, rollout_policy

KICK = CHASE.parents[1] / "kick" / "checkpoint.pt"


@pytest.fixture(scope="module")
def exported(tmp_path_factory) -> dict[str, str]:
    """The shipped chase and kick teachers, exported once for this module."""
    tmp = tmp_path_factory.mktemp("policies")
    rollouts = Rollouts(checkpoint=str(CHASE), kick_checkpoint=str(KICK))
    return {task: str(rollout_policy(rollouts, task, tmp).path) for task in odometry_data.TASKS}


def test_kick_cycles_kick_their_balls(exported):
    data = odometry_data.record(load_exported(exported["kick"]), 2, 2, seed=0, task="kick",
                                progress=lambda *a, **k: None)
    assert str(data["task"]) == "kick" and len(data["offsets"]) == 3
    assert data["offsets"][-1] == len(data["frames"]) == len(data["poses"])
    # a kick: the robot touched the ball, which then moved at >= 0.5 m/s (the evaluation's rule)
    assert data["kicks"].sum() >= 3, data["kicks"]
    first_poses = data["poses"][data["offsets"][:-1]]
    assert np.all((GRID_X[0] - 2 <= first_poses[:, 0]) & (first_poses[:, 0] <= GRID_X[1] + 2))


def test_kick_balls_lie_near_the_robot_inside_the_grid():
    cycles = odometry_data.KickCycles(backend=None)
    rng = np.random.default_rng(0)
    for robot in (np.array([0.0, 0.0]), np.array([6.4, 3.9]), np.array([-1.5, -4.0])):
        for _ in range(100):
            ball = cycles.ball_near(rng, robot)
            assert GRID_X[0] <= ball[0] <= GRID_X[1] and GRID_Y[0] <= ball[1] <= GRID_Y[1]
            assert GRID_ROBOT_ANNULUS[0] <= np.linalg.norm(ball - robot) <= GRID_ROBOT_ANNULUS[1] + 1e-9
    far = cycles.ball_near(rng, np.array([20.0, 0.0]))  # no point of the annulus in the grid: anywhere in it
    assert GRID_X[0] <= far[0] <= GRID_X[1] and GRID_Y[0] <= far[1] <= GRID_Y[1]
    (x, y, _), ball = cycles.first(rng)
    assert GRID_ROBOT_ANNULUS[0] <= math.hypot(x - ball[0], y - ball[1]) <= GRID_ROBOT_ANNULUS[1]


def fake_recording(lengths: list[int], control_dt: float = 0.02) -> dict:
    n = sum(lengths)
    return {"frames": np.arange(n, dtype=np.float32)[:, None], "poses": np.zeros((n, 3)),
            "offsets": np.concatenate([[0], np.cumsum(lengths)]), "kicks": np.arange(len(lengths)),
            "control_dt": np.array(control_dt), "wall_time_s": np.array(1.0)}


def test_recordings_concatenate_into_one_training_set():
    both = odometry_data.concatenate([fake_recording([3, 2]), fake_recording([4])])
    np.testing.assert_array_equal(both["offsets"], [0, 3, 5, 9])
    np.testing.assert_array_equal(both["frames"][5:, 0], [0, 1, 2, 3])  # the second recording's trajectory
    np.testing.assert_array_equal(both["kicks"], [0, 1, 0])
    assert float(both["wall_time_s"]) == 2.0
    with pytest.raises(ValueError, match="control periods"):
        odometry_data.concatenate([fake_recording([3]), fake_recording([3], control_dt=0.01)])


def test_train_on_chase_and_kick_reports_each_tasks_error(exported, tmp_path, capsys):
    argv = ["train", "--policy", exported["chase"], "--kick-policy", exported["kick"], "--train-trajectories", "2",
            "--kick-fraction", "0.5", "--eval-trajectories", "1", "--cycles", "1", "--train.steps", "2",
            "--train.ticks-per-window", "50", "--train.threads", "1", "--data-dir", str(tmp_path / "data"),
            "--out", str(tmp_path / "out")]
    assert main(argv) == 0
    metrics = json.loads((tmp_path / "out" / "metrics.json").read_text())
    assert set(metrics["per_task"]) == {"chase", "kick"}
    for task in ("chase", "kick"):
        assert metrics["per_task"][task]["final_position_error_m"]["mean"] >= 0.0
        assert (tmp_path / "out" / f"error-{task}.png").is_file()
    assert set(metrics["train_data_per_task"]) == set(metrics["rollout_policies"]) == {"chase", "kick"}
    assert metrics["per_task"]["chase"]["kicks"] == 0 and metrics["train_kicks"] >= 1
    assert "held-out kick" in (tmp_path / "out" / "README.md").read_text()
    assert sorted(p.name.split("-")[1] for p in (tmp_path / "data").iterdir()) == ["chase", "chase", "kick", "kick"]
    capsys.readouterr()
    assert main([*argv, "--overwrite"]) == 0  # the same recordings again: from the cache, per task
    assert capsys.readouterr().out.count("reusing") == 4
    assert main([*argv, "--kick-fraction", "1.5", "--overwrite"]) == 2
    assert "--kick-fraction must be in [0, 1]" in capsys.readouterr().err


def test_cross3_is_np_cross_bit_for_bit():
    rng = np.random.default_rng(0)
    for _ in range(200):
        a, b = rng.normal(size=(2, 3)).astype(np.float32) * 3
        np.testing.assert_array_equal(cross3(a, b), np.cross(a, b))
