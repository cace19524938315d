"""Training throughput on 1, 2, 4, 8 GPUs of one host: `torchrun` runs of the real CLI, same worlds per GPU.

    python -m benchmarks.train_scaling --gpus 1 2 4 8 --nworld 4096 --iterations 20 --out scaling.json

Each count N runs `torchrun --nproc-per-node N -m warpkick.learn --stage chase` for `--iterations`
iterations (`sim.nworld` worlds per rank, dt 0.005 s x 4 substeps as the teachers train) and reads
its metrics.jsonl: env steps per second of all ranks together (the first `--warmup` iterations, which
compile and capture graphs, left out), the update's share of an iteration, and the efficiency
against N x the one-GPU rate. `--device cpu` runs the same on the CPU with gloo (a check that the
benchmark runs, not a measurement).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def summarize(rows: list[dict], warmup: int) -> dict:
    """Steady env steps/s and update share of one run's metrics rows (all ranks: the runner logs totals)."""
    steady = rows[warmup:]
    if not steady:
        raise ValueError(f"{len(rows)} iterations logged, none after the {warmup} warm-up ones: raise --iterations")
    steps = steady[-1]["env_steps"] - rows[warmup - 1]["env_steps"] if warmup else steady[-1]["env_steps"]
    seconds = sum(r["perf/rollout_s"] + r["perf/update_s"] for r in steady)
    update = sum(r["perf/update_s"] for r in steady)
    return {"iterations": len(steady), "env_steps_per_s": steps / seconds, "update_fraction": update / seconds}


def efficiencies(results: list[dict]) -> list[dict]:
    """Each result with its rate against N x the one-GPU rate (when a one-GPU run is among them)."""
    single = next((r["env_steps_per_s"] for r in results if r["gpus"] == 1), None)
    return [{**r, "efficiency": r["env_steps_per_s"] / (r["gpus"] * single) if single else None} for r in results]


def run(gpus: int, args: argparse.Namespace, log_dir: Path) -> dict:
    name = f"gpus{gpus}"
    cmd = [sys.executable, "-m", "torch.distributed.run", f"--nproc-per-node={gpus}", "--standalone",
           "-m", "warpkick.learn", "--stage", "chase", "--device", args.device, "--nworld", str(args.nworld),
           "--iterations", str(args.iterations), "--sim.dt", "0.005", "--sim.substeps", "4",
           "--control.delay-substeps", "0", "3", "--runner.log-dir", str(log_dir), "--runner.run-name", name,
           "--runner.save-interval", str(args.iterations), "--runner.log-interval", str(max(1, args.iterations // 4))]
    print(f"[scaling] {gpus} GPU(s): {' '.join(cmd[2:])}", flush=True)
    subprocess.run(cmd, check=True, cwd=REPO, env={**os.environ, "PYTHONPATH": str(REPO)}, timeout=args.timeout_s)
    rows = [json.loads(line) for line in (log_dir / name / "metrics.jsonl").read_text().splitlines()]
    return {"gpus": gpus, "nworld_per_gpu": args.nworld, **summarize(rows, args.warmup)}


def markdown(results: list[dict]) -> str:
    lines = ["| GPUs | worlds | env steps/s | efficiency vs N x 1 GPU | update share |", "|---|---|---|---|---|"]
    for r in results:
        eff = f"{100 * r['efficiency']:.0f} %" if r["efficiency"] is not None else "-"
        lines.append(f"| {r['gpus']} | {r['gpus'] * r['nworld_per_gpu']} | {r['env_steps_per_s']:,.0f} | {eff} | "
                     f"{100 * r['update_fraction']:.0f} % |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--gpus", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--nworld", type=int, default=4096, help="worlds per GPU")
    ap.add_argument("--iterations", type=int, default=20)
    ap.add_argument("--warmup", type=int, default=3)
    ap.add_argument("--device", default="auto", help="auto (one GPU per rank) or cpu (gloo)")
    ap.add_argument("--timeout-s", type=float, default=540)
    ap.add_argument("--out", default="")
    args = ap.parse_args(argv)
    if args.iterations <= args.warmup:
        ap.error(f"--iterations ({args.iterations}) must exceed --warmup ({args.warmup})")
    with tempfile.TemporaryDirectory(prefix="warpkick-scaling-") as tmp:
        results = efficiencies([run(n, args, Path(tmp)) for n in args.gpus])
    import torch

    hardware = torch.cuda.get_device_name(0) if args.device != "cpu" and torch.cuda.is_available() else "cpu"
    print(f"[scaling] {hardware}\n" + markdown(results), end="")
    if args.out:
        Path(args.out).write_text(json.dumps({"hardware": hardware, "results": results, "args": vars(args)}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
