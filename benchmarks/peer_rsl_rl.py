"""Our PPO against rsl_rl's on the same env (issue 32): the two runs' curves per env step side by side,
a plot, and `summary.json` with what each learned and how fast it ran.

    python -m benchmarks.peer_rsl_rl --out benchmarks/results/peer-rsl-rl/chase \\
        --ours runs/peer/ours/metrics.jsonl --rsl-rl runs/peer/rsl_rl --title "chase from scratch"

`--ours` is a `python -m warpkick.learn` run's metrics.jsonl; `--rsl-rl` a `python -m warpkick.learn.rsl_rl`
run folder, whose TensorBoard events hold rsl_rl's losses, rate, std and timings and, through the
VecEnv's `log` extras, the env's own episode statistics under the same names as ours: both sides are
read as rows of our metric names, an iteration's env steps from the config (worlds x steps per env).
rsl_rl logs no KL and no reward per step; the KL row is ours alone.
"""

from __future__ import annotations

import dataclasses
import json
import shlex
import sys
from pathlib import Path

import numpy as np
import tyro

from benchmarks.curves import read_metrics, window_means, write_curves

PANELS = {
    "episode length [s]": "episode/length_s",
    "falls / episode": "episode/fell",
    "reach within 10 s / episode": "episode/reached_ball_10s",
    "goals / episode": "episode/goals",
    "learning rate": "policy/learning_rate",
    "action std": "policy/action_std",
    "value loss": "loss/value",
    "KL (ours)": "policy/kl",
    "env steps / s": "perf/env_steps_per_s",
}
RSL_RL_TAGS = {"Loss/learning_rate": "policy/learning_rate", "Policy/mean_std": "policy/action_std",
               "Loss/value": "loss/value", "Perf/total_fps": "perf/env_steps_per_s",
               "Perf/collection_time": "perf/rollout_s", "Perf/learning_time": "perf/update_s"}
"""rsl_rl's TensorBoard tag -> our metric name (the env's episode statistics are logged as '/<our name>')."""


@dataclasses.dataclass
class Args:
    out: str
    ours: str
    """Our run's metrics.jsonl."""
    rsl_rl: str
    """rsl_rl's run folder (its events.out.tfevents.*)."""
    worlds: int
    steps_per_env: int
    """The rsl_rl run's worlds and rollout length (its env steps per iteration)."""
    title: str = ""
    window: float = 0.5e6


def read_rsl_rl(run_dir: str | Path, steps_per_iteration: int) -> list[dict]:
    """rsl_rl's scalars as rows of our metric names, one per iteration."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = sorted(Path(run_dir).glob("events.out.tfevents.*"))
    if not events:
        raise ValueError(f"{run_dir} holds no TensorBoard events: give an rsl_rl run folder")
    rows: dict[int, dict] = {}
    for path in events:
        acc = EventAccumulator(str(path), size_guidance={"scalars": 0})
        acc.Reload()
        for tag in acc.Tags()["scalars"]:
            name = RSL_RL_TAGS.get(tag, tag.removeprefix("/") if tag.startswith("/") else None)
            for event in acc.Scalars(tag) if name else ():
                rows.setdefault(event.step, {"iteration": event.step + 1})[name] = event.value
    if not rows:
        raise ValueError(f"{run_dir}'s events hold no scalars")
    return [{**row, "env_steps": row["iteration"] * steps_per_iteration} for _, row in sorted(rows.items())]


def rates(rows: list[dict]) -> dict:
    """Median env steps/s and seconds per rollout and per update."""
    return {key: float(np.nanmedian([r.get(key, np.nan) for r in rows]))
            for key in ("perf/env_steps_per_s", "perf/rollout_s", "perf/update_s") if any(key in r for r in rows)}


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    args = tyro.cli(Args, args=argv, description=__doc__)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    runs = {"ours": read_metrics(args.ours), "rsl_rl": read_rsl_rl(args.rsl_rl, args.worlds * args.steps_per_env)}
    steps = min(rows[-1]["env_steps"] for rows in runs.values())
    summary = {"command": "python -m benchmarks.peer_rsl_rl " + shlex.join(argv), "equal_env_steps": steps,
               "runs": {name: {"env_steps": rows[-1]["env_steps"], "rates": rates(rows),
                               "last_window": window_means(rows, PANELS, steps, args.window)}
                        for name, rows in runs.items()}}
    (out / "summary.json").write_text(json.dumps(summary, indent=1) + "\n")
    write_curves(out, runs, PANELS, args.window, f"Our PPO and rsl_rl's on the same env: {args.title}")
    for name, run in summary["runs"].items():
        print(f"{name:>7}: {run['env_steps'] / 1e6:.2f} M env steps, {run['rates'].get('perf/env_steps_per_s', 0):.0f} "
              f"env steps/s; at {steps / 1e6:.2f} M: episode {run['last_window'].get('episode length [s]', float('nan')):.1f} s")
    print(f"wrote {out / 'summary.json'}, curves.json, curves.png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
