"""Run an exported policy through the deploy runtime.

    python -m warpkick.deploy sim --policy exports/chase/policy.onnx --protocol chase --trials 200
    python -m warpkick.deploy sim --policy exports/kick/policy.onnx --protocol grid --trials 200
    python -m warpkick.deploy sim --policy exports/student/policy.onnx --protocol real \\
        --odometry checkpoints/odometry/odometry.onnx
    python -m warpkick.deploy robot --policy exports/student/policy.onnx --odometry checkpoints/odometry/odometry.onnx \\
        --camera.fx ... --start-pose -0.5 0 0

`sim` runs a protocol in C MuJoCo on the CPU (metrics.json, summary.md); `robot` drives the T1
through booster-robotics-sdk-python.
"""

from __future__ import annotations

import sys
from pathlib import Path

import torch
import tyro

from warpkick.common.exported import ExportError, load_exported
from warpkick.deploy import robot as robot_cli
from warpkick.deploy import sim2sim


def sim(cfg: sim2sim.Sim2SimConfig) -> int:
    out = Path(cfg.out) if cfg.out else Path(cfg.policy).resolve().parent / f"sim2sim-{cfg.protocol}"
    if (out / "metrics.json").exists() and not cfg.overwrite:
        print(f"error: {out}/metrics.json exists; choose another --out or pass --overwrite", file=sys.stderr)
        return 2
    cfg.out = str(out)
    policy = load_exported(cfg.policy)
    odometry = None
    if cfg.odometry:
        from warpkick.deploy.odometry.model import load_odometry

        odometry = load_odometry(cfg.odometry)
    result = sim2sim.run(cfg, policy, odometry)
    sim2sim.write(result, out)
    print(sim2sim.summary_markdown(result))
    print(f"wrote {out}/metrics.json, summary.md")
    return 0


def main(argv: list[str] | None = None) -> int:
    torch.set_num_threads(1)
    command = tyro.extras.subcommand_cli_from_dict(
        {"sim": sim2sim.Sim2SimConfig, "robot": robot_cli.RobotConfig}, args=argv, description=__doc__)
    try:
        if isinstance(command, sim2sim.Sim2SimConfig):
            return sim(command)
        return robot_cli.run(command)
    except (ExportError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
