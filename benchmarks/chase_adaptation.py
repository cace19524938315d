"""Stage 4 (a chase or kick student): the training curves of its N-P3O, PPO-1.0 and PPO-1.5 adaptations
(and N-P3O at other limits) side by side, a plot, and `summary.json`.

    python -m benchmarks.chase_adaptation --out benchmarks/results/chase-adaptation \\
        --run N-P3O runs/pipeline-cpu/chase-adapt-np3o/leg-001/metrics.jsonl \\
        --run PPO-1.0 .../chase-adapt-ppo-1.0/leg-001/metrics.jsonl --run PPO-1.5 ...

A run is a training run's `metrics.jsonl` (a resumed run's holds its whole history); its curves are
means over windows of `--window` env steps: the reward per step, N-P3O's cost per step against the
limit h (the cost of the PPO runs is folded into their reward at the fixed coefficient; it is logged
the same way), the constraint's estimate of it, mu (the mean cost advantage), kappa, the learning rate,
reach within 10 s, goals and falls per episode and the action std. The summary holds, per run, its env
steps, wall time and the means of the last window.
"""

from __future__ import annotations

import dataclasses
import json
import shlex
import sys
import textwrap
from pathlib import Path

import tyro

from benchmarks.curves import RunsArgs, read_metrics, window_means, write_curves

PANELS = {
    "reward / step": "train/mean_step_reward",
    "cost / step": "cost/per_step",
    "cost estimate (1 - gamma) J_C": "cost/estimate",
    "mu (mean cost advantage)": "cost/advantage_mean",
    "kappa": "cost/kappa",
    "learning rate": "policy/learning_rate",
    "reach within 10 s / episode": "episode/reached_ball_10s",
    "goals / episode": "episode/goals",
    "falls / episode": "episode/fell",
    "action std": "policy/action_std",
}
"""Panel title -> the logged metric."""


@dataclasses.dataclass
class Args(RunsArgs):
    window: float = 0.25e6
    """Env steps per curve point."""
    title: str = "The chase student adapted by N-P3O, PPO-1.0 and PPO-1.5 (C MuJoCo, 512 worlds, dt 5 ms x 4)"


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    args = tyro.cli(Args, args=argv, description=__doc__)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    runs = {name: read_metrics(path) for name, path in args.run}
    limit_of = {name: next((r["cost/limit"] for r in rows if "cost/limit" in r), None) for name, rows in runs.items()}
    summary = {"command": "python -m benchmarks.chase_adaptation " + shlex.join(argv), "window_env_steps": args.window,
               "runs": [{"name": name, "env_steps": rows[-1]["env_steps"], "iterations": rows[-1]["iteration"],
                         "wall_time_s": rows[-1]["wall_time_s"], "cost_limit": limit_of[name],
                         "last_window": window_means(rows, PANELS, rows[-1]["env_steps"], args.window)}
                        for name, rows in runs.items()]}
    (out / "summary.json").write_text(json.dumps(summary, indent=1) + "\n")
    limits = sorted({h for h in limit_of.values() if h is not None})
    named = [(h, "h" if len(limits) == 1 else
              textwrap.fill(f"h {h:.4f} ({', '.join(n for n, v in limit_of.items() if v == h)})", 48))
             for h in limits]
    write_curves(out, runs, PANELS, args.window, args.title,
                 lines={"cost / step": named, "cost estimate (1 - gamma) J_C": named})
    for run in summary["runs"]:
        w = run["last_window"]
        print(f"{run['name']:>8} {run['env_steps'] / 1e6:.2f} M env steps: reward/step {w['reward / step']:.3f}, "
              f"cost/step {w.get('cost / step', float('nan')):.4f}, reach {w.get('reach within 10 s / episode', float('nan')):.3f}")
    print(f"wrote {out / 'summary.json'}, curves.json, curves.png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
