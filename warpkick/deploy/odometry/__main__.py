"""Learned leg-inertial odometry: record rollouts, train, evaluate.

    python -m warpkick.deploy.odometry train --out runs/odometry        # record (or reuse) data, train, evaluate
    python -m warpkick.deploy.odometry train --kick-fraction 0.5 --out runs/odometry-kick   # chase and kick data
    python -m warpkick.deploy.odometry evaluate --odometry checkpoints/odometry/odometry.onnx --tasks kick
    python -m warpkick.deploy.odometry record --task kick --trajectories 50 --out runs/odometry-data/mine.npz

Rollouts of chase cycles come from the shipped chase teacher (or --checkpoint / --policy), those of kick
cycles from the shipped kick teacher (or --kick-checkpoint / --kick-policy), driven by the deploy runtime
in C MuJoCo (`data`); recorded data is cached per task in --data-dir and reused when the same recording
is asked again. `train` writes odometry.onnx, odometry.pt, metrics.json (the errors per task of
--eval-tasks, each on its own held-out trajectories), training.jsonl and error-<task>.png to --out.
"""

from __future__ import annotations

import dataclasses
import json
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Literal

import numpy as np
import torch
import tyro

from warpkick.common.checkpoint import CheckpointError, current_commit
from warpkick.common.exported import ExportedPolicy, ExportError, load_exported
from warpkick.deploy.odometry import data as odometry_data
from warpkick.deploy.odometry import train as odometry_train

Task = Literal["chase", "kick"]


@dataclasses.dataclass
class Rollouts:
    checkpoint: str = "checkpoints/chase/checkpoint.pt"
    """Training checkpoint of the policy that walks the chase rollouts (exported on the fly)."""
    policy: str = ""
    """An exported policy to use instead of --checkpoint."""
    kick_checkpoint: str = "checkpoints/kick/checkpoint.pt"
    """Training checkpoint of the policy that plays the kick rollouts (exported on the fly)."""
    kick_policy: str = ""
    """An exported policy to use instead of --kick-checkpoint."""
    cycles: int = 4
    """Chase or kick cycles per trajectory."""
    data_dir: str = "runs/odometry-data"


@dataclasses.dataclass
class Record(Rollouts):
    task: Task = "chase"
    trajectories: int = 50
    seed: int = 0
    out: str = ""
    """The .npz to write; default: <data-dir>/record-<task>-<trajectories>-<cycles>-<seed>.npz."""
    overwrite: bool = False


@dataclasses.dataclass
class Train(Rollouts):
    out: str = ""
    """Output folder; default: runs/odometry-<time>."""
    train_trajectories: int = 600
    """Training trajectories, all tasks together."""
    kick_fraction: float = 0.0
    """The share of them that play kick cycles (rounded); the rest chase."""
    eval_trajectories: int = 100
    """Held-out trajectories per task of --eval-tasks."""
    eval_tasks: tuple[Task, ...] = ("chase", "kick")
    train_seed: int = 1
    eval_seed: int = 2
    """Seeds of the two recordings (disjoint trajectories)."""
    train: odometry_train.TrainConfig = dataclasses.field(default_factory=odometry_train.TrainConfig)
    overwrite: bool = False


@dataclasses.dataclass
class Evaluate(Rollouts):
    odometry: str = "checkpoints/odometry/odometry.onnx"
    tasks: tuple[Task, ...] = ("chase", "kick")
    eval_trajectories: int = 100
    """Trajectories per task."""
    eval_seed: int = 2
    out: str = ""
    """Folder for metrics.json and error-<task>.png; default: eval-<time> beside the odometry."""


def rollout_policy(args: Rollouts, task: str, workdir: Path) -> ExportedPolicy:
    exported, checkpoint = (args.kick_policy, args.kick_checkpoint) if task == "kick" else (args.policy, args.checkpoint)
    if exported:
        return load_exported(exported)
    from warpkick.common.policy import export, load_policy  # a training checkpoint: the training side's code

    paths = export(load_policy(checkpoint, purpose=f"odometry {task} rollouts"), workdir / task)
    return load_exported(paths["onnx"])


def cached_recording(args: Rollouts, policy: ExportedPolicy, task: str, trajectories: int, seed: int,
                     name: str) -> dict:
    """Record, or load the same recording (same task, policy file hash, counts and seed) from --data-dir."""
    meta = policy.metadata
    path = (Path(args.data_dir) /
            f"{name}-{task}-{meta.source_sha256[:12]}-{trajectories}x{args.cycles}-seed{seed}.npz")
    if path.is_file():
        print(f"[odometry] reusing {path}", flush=True)
        return dict(np.load(path))
    print(f"[odometry] recording {trajectories} trajectories of {args.cycles} {task} cycles (seed {seed}) with the "
          f"{meta.stage!r} policy of {meta.source_checkpoint}", flush=True)
    data = odometry_data.record(policy, trajectories, args.cycles, seed, task)
    data["source_sha256"] = np.array(meta.source_sha256)
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(path, **data)
    return data


def refuse_existing(out: Path, names: tuple[str, ...], overwrite: bool) -> None:
    existing = [str(out / n) for n in names if (out / n).exists()]
    if existing and not overwrite:
        raise ExportError(f"{', '.join(existing)} exist; choose another --out or pass --overwrite")


def train_counts(args: Train) -> dict[str, int]:
    """Training trajectories per task."""
    if not 0.0 <= args.kick_fraction <= 1.0:
        raise ValueError(f"--kick-fraction must be in [0, 1], got {args.kick_fraction}")
    kick = int(round(args.kick_fraction * args.train_trajectories))
    return {t: n for t, n in (("chase", args.train_trajectories - kick), ("kick", kick)) if n > 0}


def evaluate_per_task(odometry: Path | str, eval_data: dict[str, dict], out: Path, cycles: int) -> dict[str, dict]:
    """Each task's held-out errors (metrics.json's per_task) and its error-<task>.png."""
    per_task = {}
    for task, data in eval_data.items():
        odometry_train.finite_or_raise(data, f"{task} evaluation data")
        result = odometry_train.evaluate(odometry, data)
        odometry_train.plot(result, out / f"error-{task}.png", f"learned odometry {odometry}, held-out "
                                                               f"trajectories of {cycles} {task} cycles (C MuJoCo)")
        per_task[task] = {**odometry_train.public(result), "eval_data": odometry_train.describe(data),
                          "kicks": int(np.sum(data["kicks"]))}
        f = result["final_position_error_m"]
        print(f"[odometry] {task}: position error after {cycles} cycles: {f['mean']:.3f} +- {f['std']:.3f} m",
              flush=True)
    return per_task


def run_train(args: Train) -> int:
    out = Path(args.out or f"runs/odometry-{time.strftime('%Y%m%d-%H%M%S')}")
    refuse_existing(out, ("odometry.onnx", "odometry.pt", "metrics.json"), args.overwrite)
    counts = train_counts(args)
    t0 = time.time()
    with tempfile.TemporaryDirectory() as tmp:
        policies = {t: rollout_policy(args, t, Path(tmp)) for t in dict.fromkeys([*counts, *args.eval_tasks])}
        train_parts = [cached_recording(args, policies[t], t, n, args.train_seed, "train") for t, n in counts.items()]
        eval_data = {t: cached_recording(args, policies[t], t, args.eval_trajectories, args.eval_seed, "eval")
                     for t in args.eval_tasks}
    for part in train_parts:
        odometry_train.finite_or_raise(part, f"{part['task']} training data")
    train_data = odometry_data.concatenate(train_parts)
    print(f"[odometry] training on {odometry_train.describe(train_data)}", flush=True)
    t_train = time.time()
    net, history = odometry_train.train(train_data, args.train)
    train_s = time.time() - t_train
    metadata = {"commit": current_commit(),
                "rollout_policies": {t: {"checkpoint": policies[t].metadata.source_checkpoint,
                                         "sha256": policies[t].metadata.source_sha256} for t in counts},
                "train_config": dataclasses.asdict(args.train)}
    paths = odometry_train.save_outputs(net, history, out, metadata)
    per_task = evaluate_per_task(paths["onnx"], eval_data, out, args.cycles)
    recordings = [*train_parts, *eval_data.values()]
    metrics = {"per_task": per_task, "train_data": odometry_train.describe(train_data),
               "train_data_per_task": {str(p["task"]): odometry_train.describe(p) for p in train_parts},
               "train_kicks": int(np.sum(train_data["kicks"])), "train_wall_time_s": train_s,
               "recording_wall_time_s": float(sum(float(d["wall_time_s"]) for d in recordings)),
               "total_wall_time_s": time.time() - t0, "hardware": f"cpu ({os.cpu_count()} cores)",
               "command": "python -m warpkick.deploy.odometry " + " ".join(sys.argv[1:]), **metadata}
    (out / "metrics.json").write_text(json.dumps(metrics, indent=1))
    (out / "README.md").write_text(card(metrics, args))
    print(f"[odometry] paper: {odometry_train.PAPER_ERROR_M[0]} +- {odometry_train.PAPER_ERROR_M[1]} m; wrote {out}",
          flush=True)
    return 0


TASK_DATA = {
    "chase": "chase cycles by the `chase` teacher: a ball placed 0.5-4 m from the robot, chased to within 0.5 m, "
             "then the next",
    "kick": "kick cycles by the `kick` teacher: a ball placed 0.5-2 m from the robot inside the grid's region "
            "(the first as the grid protocol places it), kicked; the next once it stops, scores or leaves the field",
}


def card(m: dict, args: Train) -> str:
    paper = odometry_train.PAPER_ERROR_M
    sources = "\n".join(f"  - {m['train_data_per_task'][t]}: {args.cycles} {TASK_DATA[t]} "
                        f"({p['checkpoint']})" for t, p in m["rollout_policies"].items())
    columns = list(m["per_task"])
    rows = [("trunk position error at the end of the cycles", lambda r: f"**{r['final_position_error_m']['mean']:.3f}"
             f" +- {r['final_position_error_m']['std']:.3f} m**"),
            ("median / 90th percentile of it", lambda r: f"{r['final_position_error_m']['median']:.3f} / "
                                                         f"{r['final_position_error_m']['p90']:.3f} m"),
            ("heading error at the end", lambda r: f"{r['final_yaw_error_rad']['mean']:.4f} +- "
                                                   f"{r['final_yaw_error_rad']['std']:.4f} rad"),
            ("position error averaged over each trajectory", lambda r: f"{r['mean_position_error_m']:.3f} m"),
            ("final error / distance walked", lambda r: f"{100 * r['error_per_distance']:.2f} %"),
            ("held-out trajectories", lambda r: f"{r['eval_data']}; {r['duration_s']['mean']:.1f} s, "
                                                f"{r['distance_m']['mean']:.1f} m each on average, {r['kicks']} kicks")]
    table = "\n".join([f"| metric | {' | '.join(f'held-out {t}' for t in columns)} |",
                       "|---|" + "---|" * len(columns),
                       *[f"| {name} | {' | '.join(cell(m['per_task'][t]) for t in columns)} |" for name, cell in rows]])
    plots = "\n".join(f"![error over time, {t}](error-{t}.png)" for t in columns)
    return f"""# Learned leg-inertial odometry

A temporal-convolution network on the last 50 frames (1 s) of gravity, gyro, joint positions and
velocities that predicts the trunk's SE(2) pose change per control period (and over its window);
the deploy runtime composes it every tick from a known start pose into the goal estimate a student
observes (`warpkick/deploy/odometry/`). Files: `odometry.onnx` and `odometry.pt` (TorchScript), each
with its metadata; `metrics.json`; `training.jsonl` (losses); `error-<task>.png`.

- training data: {m['train_data']} ({m['train_kicks']} kicks), rollouts through the deploy runtime in C
  MuJoCo (dt 0.005 s x 4, an actuation delay of 0-3 substeps drawn per trajectory, nominal dynamics):
{sources}
- evaluation data: per task, {args.eval_trajectories} trajectories recorded the same way with another seed
- commit `{m['commit']}`, {m['hardware']}: recording {m['recording_wall_time_s'] / 60:.1f} min,
  training {m['train_wall_time_s'] / 60:.1f} min, all {m['total_wall_time_s'] / 60:.1f} min
  (recordings are cached in --data-dir and reused)
- reproduce: `{m['command']}`

## Result

{table}

Paper (four kick cycles, real robot): {paper[0]} +- {paper[1]} m.

{plots}

The error is measured as the runtime produces it: the exported ONNX network run through
`GoalTracker` one tick at a time from the true start pose. Simulation only: the data has no IMU
noise or bias and no foot slip beyond MuJoCo's, and two policies' gaits; on the robot expect more.

## Training config

```json
{json.dumps(m['train_config'], indent=1)}
```
"""


def run_evaluate(args: Evaluate) -> int:
    out = Path(args.out or Path(args.odometry).resolve().parent / f"eval-{time.strftime('%Y%m%d-%H%M%S')}")
    with tempfile.TemporaryDirectory() as tmp:
        data = {t: cached_recording(args, rollout_policy(args, t, Path(tmp)), t, args.eval_trajectories,
                                    args.eval_seed, "eval") for t in args.tasks}
    out.mkdir(parents=True, exist_ok=True)
    per_task = evaluate_per_task(args.odometry, data, out, args.cycles)
    (out / "metrics.json").write_text(json.dumps({"per_task": per_task, "odometry": args.odometry}, indent=1))
    print(f"[odometry] wrote {out}")
    return 0


def run_record(args: Record) -> int:
    out = Path(args.out or Path(args.data_dir) / f"record-{args.task}-{args.trajectories}-{args.cycles}-{args.seed}.npz")
    refuse_existing(out.parent, (out.name,), args.overwrite)
    with tempfile.TemporaryDirectory() as tmp:
        policy = rollout_policy(args, args.task, Path(tmp))
        data = odometry_data.record(policy, args.trajectories, args.cycles, args.seed, args.task)
    out.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(out, **data)
    print(f"[odometry] wrote {out}: {odometry_train.describe(data)}, {int(np.sum(data['kicks']))} kicks")
    return 0


def main(argv: list[str] | None = None) -> int:
    torch.set_num_threads(1)  # rollouts and the exported network run on one core, as on the robot
    args = tyro.extras.subcommand_cli_from_dict({"train": Train, "evaluate": Evaluate, "record": Record}, args=argv,
                                                description=__doc__)
    try:
        return {Train: run_train, Evaluate: run_evaluate, Record: run_record}[type(args)](args)
    except (CheckpointError, ExportError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
