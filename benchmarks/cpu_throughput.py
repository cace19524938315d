"""Throughput of the two physics backends on the CPU: physics alone, the whole env, PPO end to end.

    python -m benchmarks.cpu_throughput --nworld 256 1024 4096 --backends mujoco mujoco_warp --out cpu.json

For each backend and world count, after warm-up, with zero actions (robots stand, tip over, are reset:
a contact-heavy mix) at the teachers' control settings (dt 5 ms x 4 substeps, delay 0-3):
- physics: the backend's `step` (PD + substeps + contacts + the view) alone;
- env: the whole env step (physics, task kernels, resets, observations), and where its time goes;
- ppo: the `chase` runner's iteration (24 steps per world with policy inference, GAE, the PPO update
  with the stage's epochs and minibatches), and the update's share.
Every number is env steps (50 Hz control steps of one world) per second of wall-clock time. mujoco-warp
on Warp's CPU device is slow: `--max-mujoco-warp-worlds` caps the sizes it runs. Prints a Markdown table
with the core count and writes every number as JSON (--out).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time

import torch

from warpkick import quiet_warp
from warpkick.stages import default_config
from warpkick.learn.runner import Runner


def timed(call, repeats: int) -> float:
    call()  # warm-up (first launches, first resets)
    t = time.perf_counter()
    for _ in range(repeats):
        call()
    return (time.perf_counter() - t) / repeats


def config(backend: str, nworld: int):
    cfg = default_config("chase", "cpu")
    cfg.sim.nworld, cfg.sim.device, cfg.sim.backend = nworld, "cpu", backend
    cfg.sim.dt, cfg.sim.substeps, cfg.control.delay_substeps = 0.005, 4, (0, 3)
    return cfg


def bench(backend: str, nworld: int, steps: int, iterations: int) -> dict:
    runner = Runner(config(backend, nworld), run_dir=f"/tmp/warpkick-cpu-throughput-{backend}-{nworld}")
    env, core, task = runner.env, runner.env.core, runner.env.task
    env.reset()
    zeros = torch.zeros(nworld, env.num_actions)
    s = core.state
    row = {"backend": backend, "nworld": nworld, "threads": getattr(core.physics, "threads", 1)}
    row["physics_s"] = timed(lambda: core.physics.step(s.actuation, s.pushes, s.contacts), steps)
    row["env_s"] = timed(lambda: env.step(zeros), steps)
    phases = {"task_state": task.read_state, "task_scoring": lambda: (task.ball_events(), task.score(),
                                                                        task.record_episodes()),
              "observations": task.observe}
    for name, call in phases.items():
        row[f"{name}_s"] = timed(call, steps)
    rollout_s = update_s = 0.0
    runner.rollout()
    runner.algorithm.update()
    for _ in range(iterations):
        t0 = time.perf_counter()
        runner.rollout()
        t1 = time.perf_counter()
        runner.algorithm.update()
        rollout_s += t1 - t0
        update_s += time.perf_counter() - t1
    per_iteration = nworld * runner.cfg.runner.steps_per_env
    row["physics_env_steps_per_s"] = nworld / row["physics_s"]
    row["env_env_steps_per_s"] = nworld / row["env_s"]
    row["ppo_env_steps_per_s"] = iterations * per_iteration / (rollout_s + update_s)
    row["rollout_s_per_iteration"] = rollout_s / iterations
    row["update_s_per_iteration"] = update_s / iterations
    return row


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--nworld", type=int, nargs="+", default=[256, 1024, 4096])
    ap.add_argument("--backends", nargs="+", default=["mujoco", "mujoco_warp"])
    ap.add_argument("--steps", type=int, default=10, help="timed env steps per measurement")
    ap.add_argument("--iterations", type=int, default=2, help="timed PPO iterations after one warm-up")
    ap.add_argument("--max-mujoco-warp-worlds", type=int, default=1024)
    ap.add_argument("--out", default="")
    args = ap.parse_args()
    quiet_warp()
    cores = len(os.sched_getaffinity(0))
    rows = []
    for backend in args.backends:
        for n in args.nworld:
            if backend == "mujoco_warp" and n > args.max_mujoco_warp_worlds:
                continue
            rows.append(bench(backend, n, args.steps, args.iterations))
            print(json.dumps(rows[-1]), flush=True)
    host = {"cpu": platform.processor() or platform.machine(), "cores": cores, "torch_threads": torch.get_num_threads()}
    if args.out:
        with open(args.out, "w") as f:
            json.dump({"host": host, "rows": rows}, f, indent=1)
    print(f"\n{cores} cores, torch {host['torch_threads']} threads, dt 0.005 s x 4 substeps\n")
    print("| backend | worlds | physics | env | PPO end to end | of an env step: physics / task / observations "
          "| per PPO iteration: rollout / update |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        task = r["task_state_s"] + r["task_scoring_s"]
        print(f"| {r['backend']} | {r['nworld']} | {r['physics_env_steps_per_s']:,.0f} | {r['env_env_steps_per_s']:,.0f} "
              f"| {r['ppo_env_steps_per_s']:,.0f} | {100 * r['physics_s'] / r['env_s']:.0f} / {100 * task / r['env_s']:.0f}"
              f" / {100 * r['observations_s'] / r['env_s']:.0f} % | {r['rollout_s_per_iteration']:.2f} / "
              f"{r['update_s_per_iteration']:.2f} s |")


if __name__ == "__main__":
    main()
