"""Write a checkpoint's card: `python -m warpkick.tools.card RUN_DIR --eval EVAL_DIR --out checkpoints/kick`.

Copies the checkpoint, draws the learning curve from the run's metrics.jsonl and writes README.md:
stage, config (the non-default fields and the full JSON), commit, GPU, wall time, env steps, the final
training statistics and the evaluation's overall metrics, and the command that reproduces the run.
A card already in --out (a shipped checkpoint) is replaced only with --overwrite, and an evaluation
is accepted only if it evaluated this very checkpoint; both are checked before anything is written.
A replaced card's video (`play.mp4`) goes with it: make the new checkpoint's with `python -m warpkick.play`.
"""

from __future__ import annotations

import argparse
import json
import shlex
import shutil
import sys
from pathlib import Path

import numpy as np

from warpkick import stages
from warpkick.common.checkpoint import file_digest, load_checkpoint
from warpkick.common.run_folder import check_writable
from warpkick.config import StageConfig
from warpkick.eval.protocol import eval_flags
from warpkick.learn.resume import config_changes

CURVES = (("train/mean_step_reward", "mean reward per step"), ("episode/length_s", "episode length [s]"),
          ("episode/reached_ball_10s", "reached ball in 10 s"), ("episode/fell", "fell"),
          ("episode/goals", "goals per episode"), ("loss/imitation", "imitation loss (a student's)"),
          ("perf/env_steps_per_s", "env steps/s"))


VIDEO = "play.mp4"
"""A card's video, made with `python -m warpkick.play --checkpoint <card>/checkpoint.pt --out <card>/play.mp4`."""


class CardError(ValueError):
    """A card that would overwrite another or show an evaluation of another checkpoint."""


def changed_fields(cfg: StageConfig) -> dict:
    """Fields that differ from the stage's CUDA defaults, as 'section.field': value."""
    defaults = stages.default_config(cfg.stage, "cuda").to_dict()
    return {k: new for k, (_, new) in config_changes(defaults, cfg.to_dict()).items()}


def running_mean(values: np.ndarray, window: int) -> np.ndarray:
    """Mean of the last `window` values at each point (fewer at the start): small runs log few episodes
    per iteration, and their raw curves are mostly noise."""
    sums = np.cumsum(np.insert(values, 0, 0.0))
    starts = np.maximum(np.arange(1, len(values) + 1) - window, 0)
    return (sums[1:] - sums[starts]) / (np.arange(1, len(values) + 1) - starts)


def plot_curves(rows: list[dict], path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    present = [(k, label) for k, label in CURVES if any(k in r for r in rows)]
    fig, axes = plt.subplots(1, len(present), figsize=(3.4 * len(present), 3.0), constrained_layout=True)
    for ax, (key, label) in zip(axes if len(present) > 1 else [axes], present):
        logged = [r for r in rows if key in r and np.isfinite(r[key])]
        xs = np.array([r["env_steps"] / 1e6 for r in logged])
        ys = np.array([r[key] for r in logged], dtype=float)
        ax.plot(xs, ys, lw=0.6, color="tab:blue", alpha=0.3)
        ax.plot(xs, running_mean(ys, max(1, len(ys) // 50)), lw=1.2, color="tab:blue")
        ax.set_xlabel("env steps [M]")
        ax.set_title(label, fontsize=9)
    fig.suptitle(title, fontsize=10)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def cli_command(cfg: StageConfig) -> str:
    """The command, quoted for a shell (a cost limit's source is a sentence)."""
    args = ["--stage", cfg.stage]
    for key, value in changed_fields(cfg).items():
        if key in ("runner.log_dir", "runner.run_name", "runner.overwrite", "sim.device"):
            continue
        section, _, field = key.rpartition(".")
        if isinstance(value, bool):  # tyro's flags: --section.field / --section.no-field
            args.append(f"--{section}.{'' if value else 'no-'}{field}".replace("_", "-"))
            continue
        args.append("--" + key.replace("_", "-"))
        if isinstance(value, (list, tuple)):
            args += map(str, value)
        elif isinstance(value, dict):
            args += [str(x) for k, v in value.items() for x in (k, v)]
        else:
            args.append(str(value))
    return "python -m warpkick.learn " + shlex.join(args)


def evaluation_stems(eval_dirs: list[Path], protocols: list[str]) -> list[str]:
    """The card's file stem of each evaluation: `eval-<protocol>`, and for each later one of a protocol
    already given (e.g. the same grid under other perception) `eval-<protocol>-<its folder's name>`."""
    stems, seen = [], set()
    for eval_dir, protocol in zip(eval_dirs, protocols):
        stem = f"eval-{protocol}" if protocol not in seen else f"eval-{protocol}-{eval_dir.name}"
        if stem in stems:
            raise CardError(f"two evaluations would be written as {stem}-*: give their folders different names")
        seen.add(protocol)
        stems.append(stem)
    return stems


def read_evaluation(eval_dir: Path, ckpt_path: Path, ckpt: dict) -> dict:
    """An evaluation's metrics.json, refused unless it evaluated `ckpt_path`: by the file's digest, or, for
    evaluations that predate the digest, by the checkpoint's commit, iteration and env steps."""
    if not (eval_dir / "metrics.json").is_file():
        raise CardError(f"{eval_dir} holds no metrics.json: give a folder that python -m warpkick.eval wrote")
    result = json.loads((eval_dir / "metrics.json").read_text())
    if "checkpoint_sha256" in result:
        same = result["checkpoint_sha256"] == file_digest(ckpt_path)
    else:
        same = (result["checkpoint_commit"], result["checkpoint_iteration"], result["checkpoint_env_steps"]) == (
            ckpt["commit"], ckpt["iteration"], ckpt["env_steps"])
    if not same:
        raise CardError(f"{eval_dir} is an evaluation of {result['checkpoint']} (iteration "
                        f"{result['checkpoint_iteration']}), not of {ckpt_path} (iteration {ckpt['iteration']}): "
                        f"evaluate it with python -m warpkick.eval --checkpoint {ckpt_path}")
    return result


def write_card(run_dir: Path, out: Path, eval_dirs: list[Path], notes: str = "", overwrite: bool = False) -> Path:
    ckpt_path = run_dir / "checkpoint.pt"
    if not ckpt_path.is_file() or not (run_dir / "metrics.jsonl").is_file():
        raise CardError(f"{run_dir} is not a run folder (it needs checkpoint.pt and metrics.jsonl): give runs/<run>")
    ckpt = load_checkpoint(ckpt_path)
    cfg = StageConfig.from_dict(ckpt["config"])
    results = [read_evaluation(eval_dir, ckpt_path, ckpt) for eval_dir in eval_dirs]
    shipped = (out / "README.md").exists() or ((out / "checkpoint.pt").exists()
                                               and ckpt_path.resolve() != (out / "checkpoint.pt").resolve())
    if shipped and not overwrite:
        raise CardError(f"{out} already holds a card and checkpoint; give another --out, or --overwrite to replace "
                        "them")
    check_writable(out, "give another --out")
    out.mkdir(parents=True, exist_ok=True)
    # the replaced card's files (its video shows the replaced checkpoint); eval-<protocol>/ folders are kept
    for old in [out / "README.md", out / "learning_curve.png", out / VIDEO, *out.glob("eval-*")]:
        if old.is_file():
            old.unlink()
    if ckpt_path.resolve() != (out / "checkpoint.pt").resolve():
        shutil.copy(ckpt_path, out / "checkpoint.pt")
    logged = [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines() if line.strip()]
    # rows logged after the checkpoint's save (a run killed between saves) are not the checkpoint's
    rows = [row for row in logged if row["iteration"] <= ckpt["iteration"]]
    plot_curves(rows, out / "learning_curve.png", f"{cfg.stage}: {ckpt['device']}")
    last = {k: v for k, v in rows[-1].items()
            if k.startswith(("episode/", "train/", "perf/", "policy/", "dagger/")) or k == "loss/imitation"}
    lines = [
        f"# `{cfg.stage}` checkpoint", "",
        (f"- stage: `{cfg.stage}`" + (f", warm-started from `{cfg.runner.init}`" if cfg.runner.init else "")
         + (f", continued from `{cfg.runner.resume}` (totals below include that run)" if cfg.runner.resume else "")),
        f"- commit: `{ckpt['commit']}`",
        f"- GPU: {ckpt['device']}",
        (f"- training wall time: {ckpt['wall_time_s'] / 60:.1f} min, {ckpt['iteration']} iterations, "
         f"{ckpt['env_steps'] / 1e6:.1f} M env steps ({cfg.sim.nworld} worlds x {cfg.runner.steps_per_env} steps, "
         f"dt {cfg.sim.dt} s x {cfg.sim.substeps} substeps)"),
        f"- reproduce: `{cli_command(cfg)}`", "",
        "![learning curve](learning_curve.png)", "",
        "## Training statistics at the last iteration", "",
        "| metric | value |", "|---|---|",
        *[f"| {k} | {v:.4g} |" for k, v in sorted(last.items()) if isinstance(v, (int, float))], "",
    ]
    stems = evaluation_stems(eval_dirs, [result["protocol"] for result in results])
    for eval_dir, result, stem in zip(eval_dirs, results, stems):
        o = result["overall"]
        c = result["config"]
        lines += [f"## Evaluation: {result['protocol']} protocol ({o['trials']} trials, {result['hardware']})", "",
                  f"`python -m warpkick.eval --checkpoint checkpoints/{out.name}/checkpoint.pt {eval_flags(c)}`", "",
                  "| metric | value |", "|---|---|", *[f"| {k} | {v:.4g} |" for k, v in o.items()], ""]
        for name in ("heatmaps.png", "summary.md"):
            if (eval_dir / name).exists():
                dest = out / f"{stem}-{name}"
                shutil.copy(eval_dir / name, dest)
                lines += [f"![{name}]({dest.name})" if name.endswith(".png") else f"Table: [{dest.name}]({dest.name})",
                          ""]
        shutil.copy(eval_dir / "metrics.json", out / f"{stem}-metrics.json")
    if notes:
        lines += ["## Notes", "", notes, ""]
    lines += ["## Config (changed from the stage defaults)", "", "```json",
              json.dumps(changed_fields(cfg), indent=1), "```", "",
              "The full config is inside the checkpoint (`torch.load(...)['config']`).", ""]
    card = out / "README.md"
    card.write_text("\n".join(lines))
    return card


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("run_dir", type=Path)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--eval", type=Path, nargs="*", default=[])
    ap.add_argument("--notes", default="")
    ap.add_argument("--overwrite", action="store_true", help="replace the card and checkpoint already in --out")
    args = ap.parse_args(argv)
    try:
        print(write_card(args.run_dir, args.out, args.eval, args.notes, args.overwrite))
    except ValueError as e:  # CardError, CheckpointError, RunFolderError: found before anything is written
        print(f"error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())

