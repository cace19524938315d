"""Stage 3 arms side by side (issue 38): the training curves of DAgger students, a plot, and each run's
last-window means.

    python -m benchmarks.kick_student --out benchmarks/results/kick-student/arms \\
        --run today arms/today-metrics.jsonl.gz --run robot arms/robot-metrics.jsonl.gz

A run is a training run's `metrics.jsonl` (or its gzip); its curves are means over windows of
`--window` env steps: the imitation loss, each joint group's action MSE against the teacher's labels on
the states the rollout met, falls and goals per episode, and beta (the teacher's share of the actions).
"""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import tyro

from benchmarks.curves import RunsArgs, read_metrics, window_means, write_curves

PANELS = {
    "imitation loss": "loss/imitation",
    "legs MSE": "dagger/action_mse/legs",
    "arms MSE": "dagger/action_mse/arms",
    "head MSE": "dagger/action_mse/head",
    "falls": "episode/fell",
    "goals per episode": "episode/goals",
    "beta": "dagger/beta",
}
"""Panel title -> the logged metric."""


@dataclasses.dataclass
class Args(RunsArgs):
    title: str = "Kick students by DAgger from the kick teacher (one H100, 4096 worlds)"


def main(argv: list[str] | None = None) -> int:
    args = tyro.cli(Args, args=sys.argv[1:] if argv is None else argv, description=__doc__)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    runs = {name: read_metrics(path) for name, path in args.run}
    write_curves(out, runs, PANELS, args.window, args.title)
    for name, rows in runs.items():
        last = window_means(rows, PANELS, rows[-1]["env_steps"], args.window)
        print(f"{name:>10} {rows[-1]['env_steps'] / 1e6:.1f} M env steps: "
              + ", ".join(f"{k} {v:.4g}" for k, v in last.items()))
    print(f"wrote {out / 'curves.json'}, curves.png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
