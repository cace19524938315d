"""The paper's two ablation tables in one command, beside the paper's numbers.

    python -m warpkick.eval.ablation --np3o runs/adapt-np3o/checkpoint.pt \\
        --ppo-1-0 runs/adapt-ppo-1.0/checkpoint.pt --ppo-1-5 runs/adapt-ppo-1.5/checkpoint.pt \\
        --before runs/distill/checkpoint.pt --teacher runs/kick/checkpoint.pt --out runs/ablation

- Constrained RL (paper: "Comparison between N-P3O and PPO with fixed regularization coefficients"):
  the student adapted with N-P3O (`--stage adapt`) against the same student adapted by PPO with the
  regularization folded into the reward at a fixed coefficient (`--stage adapt --np3o.cost-coefficient
  1.0` / `1.5`).
- Student adaptation (paper: "Evaluation of student policies before and after adaptation, and a
  teacher policy with perfect perception"): the N-P3O student, the distilled student it started from
  (`--stage distill`) and the kick teacher.

Every policy plays the same grid trials (`warpkick.eval.protocol`, one seed: the same ball positions and
robot starts, which the command checks): the students from noisy perception, the teacher from the true
state, as in the paper. Each table lists every metric (success, kick accuracy, max ball velocity, max
angular velocity, energy) with the paper's number beside ours where the paper reports one. A row whose
checkpoint is not given is listed as not run. Writes ablation.md and ablation.json (every row's overall
metrics, checkpoint, hash and the evaluation's settings) into `--out`, which must be new or empty unless
`--overwrite`.
"""

from __future__ import annotations

import dataclasses
import json
import math
import sys
from pathlib import Path

import numpy as np
import tyro

from warpkick import quiet_warp, stages
from warpkick.eval.metrics import PAPER_TABLES
from warpkick.eval.protocol import EvalConfig
from warpkick.learn.checkpoint import CheckpointError, load_checkpoint
from warpkick.learn.run_folder import RunFolderError, check_writable


@dataclasses.dataclass(frozen=True)
class Row:
    option: str
    """The AblationConfig field that names its checkpoint."""
    stage: str
    """The stage its checkpoint must come from."""
    cost_coefficient: float | None
    """For an adapt checkpoint: the np3o.cost_coefficient it must have been trained with (None: N-P3O)."""
    tables: dict[str, str]
    """Table -> the row's name there (the paper's)."""


ROWS = (
    Row("np3o", "adapt", None, {"constrained_rl": "N-P3O", "adaptation": "student after adaptation"}),
    Row("ppo_1_0", "adapt", 1.0, {"constrained_rl": "PPO-1.0"}),
    Row("ppo_1_5", "adapt", 1.5, {"constrained_rl": "PPO-1.5"}),
    Row("before", "distill", None, {"adaptation": "student before adaptation"}),
    Row("teacher", "kick", None, {"adaptation": "teacher (w/o sensor noise)"}),
)
TABLES = {"constrained_rl": "Constrained RL: N-P3O against PPO with a fixed regularization coefficient",
          "adaptation": "Student adaptation: before and after, and the teacher with perfect perception"}
COLUMNS = (("success_rate", "Succ."), ("kick_accuracy", "Kick acc."), ("max_ball_velocity", "Max ball vel. [m/s]"),
           ("max_angular_velocity", "Max ang. vel. [rad/s]"), ("energy_j_per_s", "Energy [J/s]"))


@dataclasses.dataclass
class AblationConfig:
    np3o: str = ""
    """The student adapted with N-P3O (`--stage adapt`)."""
    ppo_1_0: str = ""
    """The student adapted by PPO with the regularization in the reward at 1.0 (`--np3o.cost-coefficient 1.0`)."""
    ppo_1_5: str = ""
    """... at 1.5 (`--np3o.cost-coefficient 1.5`)."""
    before: str = ""
    """The distilled student before adaptation (`--stage distill`)."""
    teacher: str = ""
    """The kick teacher (`--stage kick`), evaluated without sensor noise."""
    trials: int = 50
    """Trials per ball position of the 9 x 9 grid (paper: 50)."""
    grid_step: float = 1.0
    episode_s: float = 20.0
    seed: int = 0
    device: str = "auto"
    out: str = "runs/ablation"
    overwrite: bool = False
    """Write into an `--out` that already holds files."""


def check_row(row: Row, path: str) -> None:
    """Refuse a checkpoint of another stage, or an adapt checkpoint trained with another coefficient."""
    ckpt = load_checkpoint(path)
    if ckpt["stage"] != row.stage:
        raise CheckpointError(f"--{row.option.replace('_', '-')} {path} is a {ckpt['stage']!r} checkpoint; that row "
                              f"needs one from stage {row.stage!r}")
    if row.stage == "adapt":
        coefficient = ckpt["config"].get("np3o", {}).get("cost_coefficient")
        if coefficient != row.cost_coefficient:
            trained = "N-P3O (constrained)" if coefficient is None else f"PPO with coefficient {coefficient:g}"
            wanted = "N-P3O (constrained)" if row.cost_coefficient is None else f"PPO-{row.cost_coefficient:g}"
            raise CheckpointError(f"--{row.option.replace('_', '-')} {path} was trained by {trained}; that row is "
                                  f"{wanted}")


def eval_config(cfg: AblationConfig, row: Row, path: str) -> EvalConfig:
    """The grid protocol every row shares; the students see noisy perception, the teacher the true state."""
    return EvalConfig(checkpoint=path, protocol="grid", grid_step=cfg.grid_step, trials=cfg.trials,
                      episode_s=cfg.episode_s, seed=cfg.seed, device=cfg.device,
                      noisy_perception=stages.stage(row.stage).noisy_perception)


def check_inputs(cfg: AblationConfig) -> dict[str, str]:
    """The rows to run (option -> checkpoint), after every refusal that needs no simulation."""
    given = {row.option: getattr(cfg, row.option) for row in ROWS if getattr(cfg, row.option)}
    if not given:
        raise ValueError("give at least one checkpoint: --np3o, --ppo-1-0, --ppo-1-5, --before, --teacher")
    if cfg.trials < 1 or not (math.isfinite(cfg.grid_step) and cfg.grid_step > 0):
        raise ValueError(f"--trials must be >= 1 and --grid-step > 0, got {cfg.trials} and {cfg.grid_step}")
    for row in ROWS:
        if row.option in given:
            check_row(row, given[row.option])
    out = Path(cfg.out)
    if out.is_dir() and any(out.iterdir()) and not cfg.overwrite:
        raise RunFolderError(f"{out} already holds files; give another --out, or --overwrite to replace them")
    check_writable(out, "give another --out")
    return given


def cell(key: str, value: float | None) -> str:
    if value is None or not math.isfinite(value):
        return "-"
    if key == "success_rate":
        return f"{100 * value:.1f} %"
    return f"{value:.3f}" if key == "kick_accuracy" else f"{value:.2f}"


def tables_markdown(results: dict[str, dict], header: str) -> str:
    """The two tables, every metric as `ours | paper`; `results`: option -> evaluation result."""
    parts = [header]
    for table, title in TABLES.items():
        lines = [f"## {title}", "", "| Method | " + " | ".join(f"{name} | paper" for _, name in COLUMNS) + " |",
                 "|---" * (1 + 2 * len(COLUMNS)) + "|"]
        for row in ROWS:
            if table not in row.tables:
                continue
            name, paper = row.tables[table], PAPER_TABLES[table][row.tables[table]]
            ours = results[row.option]["overall"] if row.option in results else None
            cells = [f"{cell(k, ours.get(k)) if ours else 'not run'} | {cell(k, paper.get(k))}" for k, _ in COLUMNS]
            lines.append(f"| {name} | " + " | ".join(cells) + " |")
        parts.append("\n".join(lines))
    parts.append("Kick accuracy: over the trials with a kick (the paper's metric). Max ball / angular velocity: mean "
                 "over trials of each trial's peak. Energy: mean mechanical joint power while the robot is within "
                 "0.5 m of the ball. '-': the paper does not report it (or no trial had it).")
    return "\n\n".join(parts) + "\n"


def same_trials(raws: dict[str, dict]) -> None:
    """Refuse results whose trials differ (ball positions, robot starts): the rows would not compare."""
    (first, ref), *rest = raws.items()
    for option, raw in rest:
        a, b = ref["trials"], raw["trials"]
        if not (np.array_equal(a.ball_xy, b.ball_xy) and np.array_equal(a.robot_pose, b.robot_pose)):
            raise ValueError(f"the {option} checkpoint played other trials than the {first} one (its task config "
                             "places the robot differently): the rows would not compare")


def run(cfg: AblationConfig) -> tuple[dict, str]:
    from warpkick.eval.__main__ import evaluate

    given = check_inputs(cfg)
    results, raws = {}, {}
    for row in ROWS:
        if row.option not in given:
            continue
        results[row.option], raw = evaluate(eval_config(cfg, row, given[row.option]), given[row.option])
        raws[row.option] = {"trials": raw["trials"]}
        o = results[row.option]["overall"]
        print(f"[ablation] {row.option}: success {o['success_rate']:.3f}, kick accuracy {o['kick_accuracy']:.3f}, "
              f"energy {o['energy_j_per_s']:.1f} J/s ({o['trials']} trials, {results[row.option]['wall_time_s']:.0f} s)",
              flush=True)
    same_trials(raws)
    head = next(iter(results.values()))
    header = (f"# Ablations: {head['overall']['trials']} grid trials per policy (the same for every row: grid step "
              f"{cfg.grid_step:g} m, {cfg.trials} per position, seed {cfg.seed}, {cfg.episode_s:g} s), students "
              f"from noisy perception, the teacher from the true state; device {head['device']}.")
    return results, tables_markdown(results, header)


def main(argv: list[str] | None = None) -> int:
    quiet_warp()
    cfg = tyro.cli(AblationConfig, args=sys.argv[1:] if argv is None else argv, description=__doc__)
    try:
        results, markdown = run(cfg)
    except ValueError as e:  # a bad checkpoint, folder or option (CheckpointError, RunFolderError)
        print(f"error: {e}", file=sys.stderr)
        return 2
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "ablation.json").write_text(json.dumps({"config": dataclasses.asdict(cfg), "rows": results}, indent=1,
                                                  default=float) + "\n")
    (out / "ablation.md").write_text(markdown)
    print(markdown)
    print(f"wrote {out}/ablation.md, ablation.json")
    return 0


if __name__ == "__main__":
    sys.exit(main())
