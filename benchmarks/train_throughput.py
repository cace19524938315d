"""End-to-end training throughput of a stage on the GPU (rollout + update) against its env alone.

    python -m benchmarks.train_throughput --stage adapt --args "--init STUDENT --np3o.cost-limit 0.05" \
        --variant "before=--runner.no-update-graphs" --variant graphs= --variant "bf16=--runner.update-precision bf16" \
        --variant "rollout-graphs=--runner.rollout-graphs"

Each variant (its options added to the stage's `--args`, as `python -m warpkick.learn` takes them) builds
the stage's runner and runs its own iterations (`steps_per_env` env steps of every world with the
algorithm acting, then its update) after warm-up ones (those in which CUDA graphs are captured: a rollout
step's in the third, `--runner.rollout-graphs`); the env alone is the same env stepped with zero actions,
in the same call. `--profile` adds, per variant, the torch profiler's table of one update
(the kernels by GPU time) to `--out`'s folder. The timed updates are the stage's own: a warm start's
critic-only updates (`warm_start.critic_warmup_iterations`, the kick and adapt stages' defaults) are
cheaper, and a configuration that would time them is refused.
"""

from __future__ import annotations

import argparse
import json
import shlex
import tempfile
import time
from pathlib import Path

import torch

from warpkick import quiet_warp
from warpkick.config import StageConfig
from warpkick.learn.__main__ import parse_config
from warpkick.learn.graphs import EAGER_STEPS
from warpkick.learn.precision import update_precision
from warpkick.learn.runner import Runner


def synchronize() -> None:
    if torch.cuda.is_available():
        torch.cuda.synchronize()


def env_alone(runner: Runner, steps: int) -> float:
    """Env steps/s of the runner's env stepped with zero actions (its graph replays and observation views)."""
    env = runner.env
    actions = torch.zeros(env.nworld, env.num_actions, device=runner.device)
    for _ in range(3):
        env.step(actions)
    synchronize()
    t = time.perf_counter()
    for _ in range(steps):
        env.step(actions)
    synchronize()
    return steps * env.nworld / (time.perf_counter() - t)


def profile_update(runner: Runner, path: Path) -> None:
    runner.rollout()
    activities = [torch.profiler.ProfilerActivity.CPU] + (
        [torch.profiler.ProfilerActivity.CUDA] if torch.cuda.is_available() else [])
    with torch.profiler.profile(activities=activities) as prof:
        with update_precision(runner.cfg.runner.update_precision, runner.device):
            runner.algorithm.update()
        synchronize()
    key = "self_cuda_time_total" if torch.cuda.is_available() else "self_cpu_time_total"
    path.write_text(prof.key_averages().table(sort_by=key, row_limit=25, max_name_column_width=60))


def timed_update_problems(cfg: StageConfig) -> list[str]:
    """Why the benchmark would not time the stage's update: its first updates train the critic alone."""
    n = cfg.warm_start.critic_warmup_iterations
    if n:
        return [(f"the first {n} updates of this configuration train the critic alone "
                 "(warm_start.critic_warmup_iterations), cheaper than the stage's own: add "
                 "--warm-start.critic-warmup-iterations 0 to --args")]
    return []


def bench(argv: list[str], iterations: int, profile: Path | None) -> tuple[dict, Runner]:
    with tempfile.TemporaryDirectory() as tmp:
        cfg = parse_config([*argv, "--runner.log-dir", tmp])
        problems = timed_update_problems(cfg)
        if problems:
            raise SystemExit("error: " + "; ".join(problems))
        runner = Runner(cfg)
    runner.env.reset()
    rollout_s = update_s = 0.0
    warmup = EAGER_STEPS + 1  # a rollout step's graph is captured at its third call
    for i in range(iterations + warmup):
        synchronize()
        t0 = time.perf_counter()
        runner.rollout()
        synchronize()
        t1 = time.perf_counter()
        with update_precision(cfg.runner.update_precision, runner.device):
            runner.algorithm.update()
        synchronize()
        t2 = time.perf_counter()
        if i >= warmup:
            rollout_s += t1 - t0
            update_s += t2 - t1
    steps = iterations * cfg.runner.steps_per_env * runner.env.nworld
    row = {"stage": cfg.stage, "nworld": runner.env.nworld, "dt": cfg.sim.dt, "substeps": cfg.sim.substeps,
           "iterations": iterations, "update_precision": cfg.runner.update_precision,
           "frame_store": cfg.student.frame_store, "rollout_graphs": cfg.runner.rollout_graphs,
           "train_env_steps_per_s": steps / (rollout_s + update_s),
           "rollout_env_steps_per_s": steps / rollout_s, "update_fraction": update_s / (rollout_s + update_s),
           "update_s_per_iteration": update_s / iterations,
           "peak_gpu_memory_gb": torch.cuda.max_memory_allocated() / 1e9 if torch.cuda.is_available() else 0.0}
    if profile:
        profile_update(runner, profile)
    return row, runner


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--stage", required=True, choices=("chase", "kick", "distill", "adapt"))
    ap.add_argument("--args", default="", help="options of the stage, as python -m warpkick.learn takes them")
    ap.add_argument("--variant", action="append", metavar="NAME=ARGS", default=[],
                    help="a named variant: options added to --args (repeatable; none: the stage as given)")
    ap.add_argument("--nworld", type=int, default=4096)
    ap.add_argument("--iterations", type=int, default=5)
    ap.add_argument("--env-steps", type=int, default=200, help="env steps of the env-alone measurement")
    ap.add_argument("--profile", action="store_true")
    ap.add_argument("--out", default="", help="a JSON file of the rows (profiles beside it)")
    args = ap.parse_args()
    quiet_warp()
    base = ["--stage", args.stage, *shlex.split(args.args), "--sim.nworld", str(args.nworld)]
    out = Path(args.out) if args.out else None
    rows, alone = [], None
    for name, _, extra in (v.partition("=") for v in args.variant or ["as-given="]):
        if torch.cuda.is_available():
            torch.cuda.reset_peak_memory_stats()
        profile = out.with_name(f"{out.stem}-{name}-profile.txt") if out and args.profile else None
        row, runner = bench([*base, *shlex.split(extra)], args.iterations, profile)
        if alone is None:
            alone = env_alone(runner, args.env_steps)
        row.update(variant=name, env_alone_env_steps_per_s=alone, train_vs_env=row["train_env_steps_per_s"] / alone)
        rows.append(row)
        print(json.dumps(row), flush=True)
        del runner
        if torch.cuda.is_available():
            torch.cuda.empty_cache()
    device = torch.cuda.get_device_name(0) if torch.cuda.is_available() else "cpu"
    if out:
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps({"device": device, "stage": args.stage, "args": args.args, "rows": rows}, indent=1))
    print(f"\n{device}, stage {args.stage}, {args.iterations} timed iterations\n")
    print("| variant | env steps/s end to end | env alone | ratio | update share | update s/iteration |")
    print("|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['variant']} | {r['train_env_steps_per_s']:,.0f} | {r['env_alone_env_steps_per_s']:,.0f} | "
              f"{r['train_vs_env']:.2f} | {100 * r['update_fraction']:.0f} % | {r['update_s_per_iteration']:.3f} |")


if __name__ == "__main__":
    main()
