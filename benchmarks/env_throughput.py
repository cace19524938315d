"""Env throughput on the GPU: warpkick's core and full env against the raw mujoco-warp ceiling.

    python benchmarks/env_throughput.py --nworld 4096 8192 16384 --probe .gpu/probe/mjwarp_ceiling_probe.py

- core: one CUDA graph of pushes + PD/physics substeps + health check + fall detection + masked reset
  (placement, state write, per-episode randomization) - the environment core without the task kernels.
- env: the whole env step (core + task state, ball logic, commands, rewards, perception, observations).
- raw: the shared probe (PD kernel + 10 x mujoco_warp.step on the same T1 + ball, no resets), run in
  the same call so that the ratio comes from one host.
Zero actions: robots stand, tip over after about a second and are reset, a contact-heavy mix.
Writes a JSON with every number (--out) and prints a Markdown table.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time

import torch
import warp as wp

from warpkick import quiet_warp
from warpkick.stages import default_config
from warpkick.sim.core import GraphedCall
from warpkick.sim.env import StrikerEnv


def timed_replays(call, steps: int) -> float:
    for _ in range(3):  # eager, capture, first replay
        call()
    wp.synchronize()
    t = time.perf_counter()
    for _ in range(steps):
        call()
    wp.synchronize()
    return time.perf_counter() - t


def bench(nworld: int, steps: int, dt: float, substeps: int) -> dict:
    cfg = default_config("chase", "cuda")
    cfg.sim.nworld = nworld
    cfg.sim.dt = dt
    cfg.sim.substeps = substeps
    cfg.control.delay_substeps = (0, min(4, substeps - 1))
    env = StrikerEnv(cfg)
    env.reset()
    core, task = env.core, env.task

    def core_step():
        core.control_step()
        task.read_state()
        task.record_episodes()
        core.reset_worlds(task.state.episode.done, task.start_episodes)

    row = {"nworld": nworld, "dt": dt, "substeps": substeps}
    with wp.ScopedDevice(env.device):
        env.actions.zero_()
        seconds = timed_replays(GraphedCall(core_step, env.device, True), steps)
        row["core_env_steps_per_s"] = steps * nworld / seconds
        seconds = timed_replays(env._graphed_step, steps)
        row["env_env_steps_per_s"] = steps * nworld / seconds
    row["contacts_per_world"] = core.physics.contacts_per_world
    row["bad_world_steps"], _ = env.read_health()
    del env
    torch.cuda.empty_cache()
    return row


def raw_ceiling(probe: str, worlds: list[int], dt: float, substeps: int) -> dict:
    env = {"DT": str(dt), "DEC": str(substeps), **__import__("os").environ}
    out = subprocess.run([sys.executable, probe, *map(str, worlds)], capture_output=True, text=True, env=env,
                         check=True).stdout
    result = json.loads(out.strip().splitlines()[-1])
    return {row["nworld"]: row["control_steps_per_s"] for row in result["gpu"]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--nworld", type=int, nargs="+", default=[4096, 8192, 16384])
    ap.add_argument("--steps", type=int, default=50)
    ap.add_argument("--dt", type=float, default=0.002)
    ap.add_argument("--substeps", type=int, default=10)
    ap.add_argument("--probe", default=".gpu/probe/mjwarp_ceiling_probe.py")
    ap.add_argument("--out", default="")
    args = ap.parse_args()
    quiet_warp()
    gpu = torch.cuda.get_device_name(0)
    ceiling = raw_ceiling(args.probe, args.nworld, args.dt, args.substeps) if args.probe else {}
    rows = []
    for n in args.nworld:
        row = bench(n, args.steps, args.dt, args.substeps)
        row["raw_env_steps_per_s"] = ceiling.get(n, float("nan"))
        row["core_vs_raw"] = row["core_env_steps_per_s"] / row["raw_env_steps_per_s"]
        row["env_vs_raw"] = row["env_env_steps_per_s"] / row["raw_env_steps_per_s"]
        rows.append(row)
        print(json.dumps(row), flush=True)
    if args.out:
        with open(args.out, "w") as f:
            json.dump({"gpu": gpu, "rows": rows}, f, indent=1)
    print(f"\n{gpu}, dt {args.dt} x {args.substeps} substeps, {args.steps} timed graph replays\n")
    print("| worlds | raw mujoco-warp (env steps/s) | core | core / raw | full env | env / raw |")
    print("|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['nworld']} | {r['raw_env_steps_per_s']:,.0f} | {r['core_env_steps_per_s']:,.0f} | "
              f"{100 * r['core_vs_raw']:.0f} % | {r['env_env_steps_per_s']:,.0f} | {100 * r['env_vs_raw']:.0f} % |")


if __name__ == "__main__":
    main()
