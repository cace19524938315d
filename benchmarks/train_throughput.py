"""End-to-end PPO throughput on the GPU (rollout + update) against the raw mujoco-warp ceiling.

    python benchmarks/train_throughput.py --nworld 4096 8192 --probe .gpu/probe/mjwarp_ceiling_probe.py

Each size runs the `chase` runner's own iteration (24 env steps per world with policy inference, GAE,
then the PPO update with the stage's epochs and minibatches) a few times after two warm-up iterations,
and reports env steps per second of wall-clock time and the update's share of an iteration.
"""

from __future__ import annotations

import argparse
import json
import time

import torch

from benchmarks.env_throughput import raw_ceiling
from warpkick import quiet_warp
from warpkick.stages import default_config
from warpkick.learn.runner import Runner


def bench(nworld: int, iterations: int, dt: float, substeps: int) -> dict:
    cfg = default_config("chase", "cuda")
    cfg.sim.nworld = nworld
    cfg.sim.dt = dt
    cfg.sim.substeps = substeps
    cfg.control.delay_substeps = (0, min(4, substeps - 1))
    runner = Runner(cfg, run_dir="/tmp/warpkick-train-throughput")
    runner.env.reset()
    rollout_s = update_s = 0.0
    for i in range(iterations + 2):
        torch.cuda.synchronize()
        t0 = time.perf_counter()
        runner.rollout()
        torch.cuda.synchronize()
        t1 = time.perf_counter()
        runner.algorithm.update()
        torch.cuda.synchronize()
        t2 = time.perf_counter()
        if i >= 2:
            rollout_s += t1 - t0
            update_s += t2 - t1
    steps = iterations * cfg.runner.steps_per_env * nworld
    row = {"nworld": nworld, "dt": dt, "substeps": substeps, "iterations": iterations,
           "train_env_steps_per_s": steps / (rollout_s + update_s), "rollout_env_steps_per_s": steps / rollout_s,
           "update_fraction": update_s / (rollout_s + update_s), "update_s_per_iteration": update_s / iterations}
    del runner
    torch.cuda.empty_cache()
    return row


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--nworld", type=int, nargs="+", default=[4096, 8192])
    ap.add_argument("--iterations", type=int, default=5)
    ap.add_argument("--dt", type=float, default=0.002)
    ap.add_argument("--substeps", type=int, default=10)
    ap.add_argument("--probe", default=".gpu/probe/mjwarp_ceiling_probe.py")
    ap.add_argument("--raw-from", default="", help="reuse the raw ceiling of an env_throughput.py --out JSON "
                    "from the same host and call instead of running the probe again")
    ap.add_argument("--out", default="")
    args = ap.parse_args()
    quiet_warp()
    gpu = torch.cuda.get_device_name(0)
    if args.raw_from:
        with open(args.raw_from) as f:
            ceiling = {r["nworld"]: r["raw_env_steps_per_s"] for r in json.load(f)["rows"]
                       if r["dt"] == args.dt and r["substeps"] == args.substeps}
    else:
        ceiling = raw_ceiling(args.probe, args.nworld, args.dt, args.substeps) if args.probe else {}
    rows = []
    for n in args.nworld:
        row = bench(n, args.iterations, args.dt, args.substeps)
        row["raw_env_steps_per_s"] = ceiling.get(n, float("nan"))
        row["train_vs_raw"] = row["train_env_steps_per_s"] / row["raw_env_steps_per_s"]
        rows.append(row)
        print(json.dumps(row), flush=True)
    if args.out:
        with open(args.out, "w") as f:
            json.dump({"gpu": gpu, "rows": rows}, f, indent=1)
    print(f"\n{gpu}, dt {args.dt} x {args.substeps} substeps, {args.iterations} timed iterations\n")
    print("| worlds | raw mujoco-warp (env steps/s) | PPO end to end | train / raw | update share |")
    print("|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['nworld']} | {r['raw_env_steps_per_s']:,.0f} | {r['train_env_steps_per_s']:,.0f} | "
              f"{100 * r['train_vs_raw']:.0f} % | {100 * r['update_fraction']:.0f} % |")


if __name__ == "__main__":
    main()
