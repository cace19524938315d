"""The kick teacher's warm-start A/B (issue 30): the arms' training curves side by side, a plot, the
grid evaluations of every arm at the same env steps, and `summary.json`.

    python -m benchmarks.kick_exploration --out benchmarks/results/kick-exploration \\
        --arm inherited runs/pipeline-cpu/kick-teacher/leg-004/metrics.jsonl \\
        --arm explore runs/kick-exploration/explore/metrics.jsonl \\
        --eval inherited quick runs/.../leg-003-quick/metrics.json ...

An arm is a run's `metrics.jsonl` (a resumed run's holds its whole history); its curves are means over
windows of `--window` env steps. An evaluation (`python -m warpkick.eval ... --out DIR`, its
`metrics.json`) is named by its arm and a label (`quick`: the pipeline's cpu gate, 5 x 5 positions x 2
trials; `200`: 5 x 5 x 8). The summary lists, per arm and evaluation, the env steps of the evaluated
checkpoint and its success, kick rate, accuracy, falls and reach, with the training statistics of the
window ending there.
"""

from __future__ import annotations

import dataclasses
import json
import shlex
import sys
from pathlib import Path

import tyro

from benchmarks.curves import Repeated, read_metrics, window_means, write_curves

CURVES = {
    "goals / episode": "episode/goals",
    "ball touch steps / episode": "episode/ball_touch_steps",
    "ball-velocity reward / step": "reward/ball_velocity",
    "falls / episode": "episode/fell",
    "learning rate": "policy/learning_rate",
    "KL": "policy/kl",
    "action std, legs": "policy/action_std/legs",
    "action std, arms": "policy/action_std/arms",
    "value loss": "loss/value",
}
"""Panel title -> the logged metric (`warpkick.learn`'s metrics.jsonl)."""
TRAINING_WINDOW = 2e6
"""An evaluation's training statistics: the means over the env steps this long before it."""


@dataclasses.dataclass
class Args:
    out: str
    arm: Repeated[list[tuple[str, str]]]
    """NAME METRICS_JSONL, once per arm (the first is the baseline)."""
    eval: Repeated[list[tuple[str, str, str]]] = dataclasses.field(default_factory=list)
    """ARM LABEL EVAL_METRICS_JSON."""
    note: Repeated[list[tuple[str, str]]] = dataclasses.field(default_factory=list)
    """ARM TEXT: what the arm changes (its options)."""
    recorded: Repeated[list[str]] = dataclasses.field(default_factory=list)
    """JSON files of arms known from a record alone (their runs not kept): listed as they are."""
    window: float = 0.5e6
    """Env steps per curve point."""


def evaluation_row(label: str, metrics: dict) -> dict:
    o = metrics["overall"]
    return {"label": label, "env_steps": metrics["checkpoint_env_steps"], "trials": o["trials"],
            "success_rate": o["success_rate"], "kick_rate": o["kick_rate"], "kick_accuracy": o["kick_accuracy"],
            "fall_rate": o["fall_rate"], "reach_10s": o["reach_10s"], "hardware": metrics["hardware"],
            "command": metrics.get("command", "")}


def main(argv: list[str] | None = None) -> int:
    args = tyro.cli(Args, args=sys.argv[1:] if argv is None else argv, description=__doc__)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    arms = {name: read_metrics(path) for name, path in args.arm}
    unknown = sorted({arm for arm, _, _ in args.eval} - set(arms))
    if unknown:
        raise SystemExit(f"--eval names arms {unknown} that no --arm gives")
    notes = dict(args.note)
    summary = {"command": "python -m benchmarks.kick_exploration " + shlex.join(sys.argv[1:] if argv is None else argv),
               "window_env_steps": args.window, "arms": []}
    for name, rows in arms.items():
        evals = [evaluation_row(label, json.loads(Path(p).read_text())) for arm, label, p in args.eval if arm == name]
        for e in evals:
            e["training_window"] = window_means(rows, CURVES, e["env_steps"], TRAINING_WINDOW)
        first = min(evals, key=lambda e: (e["label"] != "quick", e["env_steps"])) if evals else None
        summary["arms"].append({
            "name": name, "what": notes.get(name, ""), "env_steps": rows[-1]["env_steps"],
            "wall_time_s": rows[-1]["wall_time_s"],
            **({k: first[k] for k in ("success_rate", "kick_rate", "kick_accuracy", "fall_rate", "reach_10s")}
               | {"evaluated_at_env_steps": first["env_steps"], "evaluation": first["label"]} if first else {}),
            "evaluations": evals})
    summary["arms"] += [json.loads(Path(p).read_text()) for p in args.recorded]
    (out / "summary.json").write_text(json.dumps(summary, indent=1) + "\n")
    write_curves(out, arms, CURVES, args.window, "Kick teacher from the chase teacher: warm-start arms (C MuJoCo, "
                 "512 worlds, dt 5 ms x 4)", name="arms")
    for arm in summary["arms"]:
        for e in arm.get("evaluations", []):
            print(f"{arm['name']:>10} {e['label']:>6} @ {e['env_steps'] / 1e6:.2f} M: success {e['success_rate']:.1%}, "
                  f"kicks {e['kick_rate']:.0%}, accuracy {e['kick_accuracy']:.2f}, falls {e['fall_rate']:.1%}, "
                  f"reach {e['reach_10s']:.1%} ({e['trials']} trials)")
    print(f"wrote {out / 'summary.json'}, curves.json, curves.png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
