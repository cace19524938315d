"""Train a stage: `python -m warpkick.learn --stage chase` (then `--stage kick --runner.init CKPT`).

Every field of `warpkick.config.StageConfig` is an option (`--help` lists them with their docs), e.g.
`--sim.nworld 8192 --runner.max-minutes 20 --task.reward-weights ball_velocity 5.0`; `--init`,
`--resume`, `--max-minutes`, `--iterations`, `--nworld` and `--device` are short for `--runner.init`,
`--runner.resume`, `--runner.max-minutes`, `--runner.iterations`, `--sim.nworld` and `--sim.device`.
The device is CUDA when there is one, else the CPU with a small configuration that finishes in minutes.
"""

from __future__ import annotations

import argparse
import sys

import tyro

from warpkick import quiet_warp
from warpkick.config import STAGES, StageConfig, stage_config
from warpkick.learn.checkpoint import CheckpointError

LATER_STAGES = ("distill", "adapt")
# short forms of the runner options that every run uses
ALIASES = {"--init": "--runner.init", "--resume": "--runner.resume", "--max-minutes": "--runner.max-minutes",
           "--iterations": "--runner.iterations", "--nworld": "--sim.nworld", "--device": "--sim.device"}


def expand_aliases(argv: list[str]) -> list[str]:
    out = []
    for arg in argv:
        flag, eq, value = arg.partition("=")
        out.append(ALIASES.get(flag, flag) + eq + value)
    return out


def parse_config(argv: list[str]) -> StageConfig:
    argv = expand_aliases(argv)
    pre = argparse.ArgumentParser(add_help=False)
    pre.add_argument("--stage", default="chase")
    pre.add_argument("--sim.device", dest="device", default="auto")
    known, _ = pre.parse_known_args(argv)
    if known.stage in LATER_STAGES:
        raise SystemExit(f"stage {known.stage!r} is not implemented yet; available: {', '.join(STAGES)}")
    if known.stage not in STAGES:
        raise SystemExit(f"unknown stage {known.stage!r}; available: {', '.join(STAGES)}")
    from warpkick.sim.core import resolve_device

    defaults = stage_config(known.stage, resolve_device(known.device))
    return tyro.cli(StageConfig, default=defaults, args=argv, description=__doc__)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    quiet_warp()
    cfg = parse_config(argv)
    from warpkick.learn.runner import Runner

    print(f"[{cfg.stage}] building {cfg.sim.nworld} worlds (a first run compiles Warp kernels: about a minute)",
          flush=True)
    try:
        runner = Runner(cfg)
    except (CheckpointError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    runner.learn()
    return 0


if __name__ == "__main__":
    sys.exit(main())
