"""The ablation tables from evaluations (`python -m warpkick.eval`'s metrics.json) instead of simulating every
row: the same tables as from checkpoints, the columns the issue asks for, and the refusals of evaluations that
did not play the ablation's trials or evaluated a policy another row needs."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pytest

from warpkick.eval import ablation
from warpkick.eval.protocol import EvalConfig
from warpkick.stages import default_config

BINS = ((0.0, 55.0, 30), (55.0, 120.0, 40), (120.0, 180.0, 11))


def evaluation(stage: str, success: float, algorithm: str = "", coefficient: float = 1.0, limit: float | None = 0.05,
               **settings) -> dict:
    """A metrics.json with what the tables read: a policy of `stage` (adapt: trained by `algorithm`) evaluated on
    the ablation's default trials (the 9 x 9 grid, 50 a position, 20 s, seed 0) but for `settings`."""
    cfg = default_config(stage, "cpu", smoke=True)
    cfg.algorithm, cfg.ppo_fixed.cost_coefficient, cfg.np3o.cost_limit = algorithm, coefficient, limit
    cfg.dagger.task = "" if stage == "kick" else "kick"  # what a student's run records of its teacher's task
    eval_cfg = EvalConfig(checkpoint=f"runs/{stage}/checkpoint.pt", noisy_perception=stage != "kick")
    metrics = {"trials": 81, "success_rate": success, "kick_accuracy": 0.9, "max_ball_velocity": 5.0,
               "max_angular_velocity": 4.0, "energy_j_per_s": 400.0, "fall_rate": 0.02, "reach_10s": 0.8,
               "cost_per_step": 0.03}
    return {"checkpoint": eval_cfg.checkpoint, "stage": stage, "protocol": "grid", "checkpoint_sha256": "ab" * 32,
            "checkpoint_env_steps": 49_152_000, "eval_commit": "4be4233", "device": "cuda:0", "hardware": "H100",
            "config": {**json.loads(json.dumps(dataclasses.asdict(eval_cfg))), **settings},
            "stage_config": cfg.to_dict(), "overall": metrics, "grid_shape": [9, 9],
            "by_start_bearing": [{**metrics, "bearing_deg": [lo, hi], "trials": n, "mean_start_distance_m": 1.25,
                                  "success_rate": success / (1 + i)} for i, (lo, hi, n) in enumerate(BINS)]}


def write(folder: Path, name: str, result: dict) -> str:
    (folder / name).mkdir(parents=True)
    (folder / name / "metrics.json").write_text(json.dumps(result))
    return str(folder / name)


@pytest.fixture()
def evals(tmp_path) -> dict[str, str]:
    """One evaluation per row (the N-P3O one at two limits), as `python -m warpkick.eval` writes them."""
    return {"--np3o": write(tmp_path, "np3o", evaluation("adapt", 0.64, limit=0.0462)),
            "--ppo-1-0": write(tmp_path, "ppo", evaluation("adapt", 0.6, "ppo_fixed", 1.0, limit=0.0499)) + "/metrics.json",
            "--before": write(tmp_path, "before", evaluation("distill", 0.5, limit=None)),
            "--teacher": write(tmp_path, "teacher", evaluation("kick", 0.92, limit=None)),
            "--np3o-sweep": "1.5 x=" + write(tmp_path, "np3o-1.5", evaluation("adapt", 0.5, limit=0.0925))}


def args(evals: dict[str, str], tmp_path: Path) -> list[str]:
    return [a for option, path in evals.items() for a in (option, path)] + ["--out", str(tmp_path / "ablation")]


def test_the_tables_from_evaluations_carry_falls_cost_against_h_and_the_start_bearing(evals, tmp_path):
    assert ablation.main(args(evals, tmp_path)) == 0
    md = (tmp_path / "ablation" / "ablation.md").read_text()
    rl, adapt, bearing = md.split("## ")[1:]
    assert "| Falls | Cost / step | h |" in rl and "| Falls | Cost / step | h |" in adapt
    assert "| N-P3O | 64.0 % | 79.5 % | 0.900 | - | 5.00 | 1.05 | 4.00 | 2.13 | 400.00 | 108.60 | 2.0 % | 0.0300 | 0.0462 |" in rl
    lines = {line.split(" | ")[0][2:]: line for line in rl.splitlines()[4:] if line.startswith("| ")}
    assert list(lines) == ["N-P3O", "N-P3O (h = 1.5 x)", "PPO-1.0", "PPO-1.5"]  # the sweep after N-P3O
    assert lines["N-P3O (h = 1.5 x)"].startswith("| N-P3O (h = 1.5 x) | 50.0 % | - |")
    assert lines["N-P3O (h = 1.5 x)"].endswith("| 2.0 % | 0.0300 | 0.0925 |")
    assert lines["PPO-1.0"].endswith("| 255.80 | 2.0 % | 0.0300 | - |")  # PPO holds its cost to no limit
    assert lines["PPO-1.5"].endswith("| 185.70 | not run | not run | not run |")
    assert "the limit its config records: PPO-1.0 0.0499" in adapt  # the notes follow the second table
    assert "| student before adaptation | 50.0 % | 52.3 % |" in adapt and "| 0.0300 | - |" in adapt
    assert "| teacher (w/o sensor noise) | 92.0 % | 81.1 % |" in adapt
    assert "| Policy | in view: succ. | kick acc. | beside: succ. | kick acc. | behind: succ. | kick acc. |" in bearing
    assert "| DAgger student (before) | 50.0 % | 0.900 | 25.0 % | 0.900 | 16.7 % | 0.900 |" in bearing
    assert "in view 30, beside 40, behind 11" in bearing and "- teacher (true state): `runs/kick/checkpoint.pt`" in md
    rows = json.loads((tmp_path / "ablation" / "ablation.json").read_text())["rows"]
    assert set(rows) == {"np3o", "np3o_sweep:1.5 x", "ppo_1_0", "before", "teacher"}
    assert rows["np3o"]["stage_config"]["np3o"]["cost_limit"] == 0.0462


def test_an_older_teachers_evaluation_without_perception_options_is_read(evals, tmp_path):
    """An evaluation from before `--perception.*` records none: it ran the perception the policy trained with,
    which a teacher does not read anyway."""
    teacher = evaluation("kick", 0.92, limit=None)
    del teacher["config"]["perception"]
    evals["--teacher"] = write(tmp_path, "old-teacher", teacher)
    assert ablation.main(args(evals, tmp_path)) == 0


@pytest.mark.parametrize("row, result, message", [
    ("--np3o", evaluation("adapt", 0.6, seed=1), ("was evaluated with seed=1 where this ablation's rows have seed=0: "
     "evaluate it again: python -m warpkick.eval --checkpoint runs/adapt/checkpoint.pt --protocol grid --episode-s 20 "
     "--trials 50 --grid-step 1 --seed 0 --noisy-perception, or give this ablation the evaluations' --grid-step")),
    ("--before", evaluation("distill", 0.5, grid_step=2.0, trials=10), ("grid_step=2.0, trials=10 where this "
     "ablation's rows have grid_step=1.0, trials=50")),
    ("--before", evaluation("distill", 0.5, noisy_perception=False), ("noisy_perception=False where this ablation's "
     "rows have noisy_perception=True (the students play from noisy perception, the teacher from the true state)")),
    ("--teacher", evaluation("kick", 0.9, noisy_perception=True), "noisy_perception=True where"),
    ("--teacher", evaluation("kick", 0.9, near_distance=1.0), ("near_distance=1.0 where this ablation's rows have "
     "near_distance=0.5: evaluate it again")),
    ("--np3o", evaluation("adapt", 0.6, "ppo_fixed", 1.5), "was trained by PPO with coefficient 1.5; that row is N-P3O"),
    ("--ppo-1-5", evaluation("adapt", 0.6, "ppo_fixed", 1.0), "trained by PPO with coefficient 1; that row is PPO-1.5"),
    ("--before", evaluation("adapt", 0.6), ("(an evaluation of runs/adapt/checkpoint.pt) is a 'adapt' checkpoint; that "
     "row needs one from stage 'distill'")),
    ("--np3o-sweep", evaluation("distill", 0.6), "is a 'distill' checkpoint; that row needs one from stage 'adapt'"),
])
def test_an_evaluation_that_did_not_play_the_rows_trials_or_policy_is_refused(evals, tmp_path, capsys, row, result,
                                                                             message):
    path = write(tmp_path, "odd", result)
    evals[row] = f"0.5 x={path}" if row == "--np3o-sweep" else path
    assert ablation.main(args(evals, tmp_path)) == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "ablation").exists()


def test_evaluations_whose_trials_started_elsewhere_or_that_record_too_little_are_refused(evals, tmp_path, capsys):
    moved = evaluation("distill", 0.5)
    moved["by_start_bearing"][0]["mean_start_distance_m"] = 1.5
    evals["--before"] = write(tmp_path, "moved", moved)
    assert ablation.main(args(evals, tmp_path)) == 2
    assert "the before row's trials started elsewhere than the np3o row's" in capsys.readouterr().err
    old = evaluation("distill", 0.5)
    del old["config"]["kick_speed"]
    evals["--before"] = write(tmp_path, "old", old)
    assert ablation.main(args(evals, tmp_path)) == 2
    assert "records no kick_speed (an older evaluation): evaluate it again" in capsys.readouterr().err
    (tmp_path / "summary.json").write_text(json.dumps({"overall": {}}))
    evals["--before"] = str(tmp_path / "summary.json")
    assert ablation.main(args(evals, tmp_path)) == 2
    assert "is not an evaluation's metrics.json (it records no checkpoint, stage, stage_config" in capsys.readouterr().err
    evals["--before"] = str(tmp_path)
    assert ablation.main(args(evals, tmp_path)) == 2
    assert f"cannot read the evaluation {tmp_path}/metrics.json (FileNotFoundError" in capsys.readouterr().err
    evals["--np3o-sweep"] = "runs/np3o.pt"
    assert ablation.main(args(evals, tmp_path)) == 2
    assert "--np3o-sweep takes NAME=PATH" in capsys.readouterr().err
