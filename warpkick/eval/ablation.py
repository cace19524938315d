"""The paper's two ablation tables in one command, beside the paper's numbers: N-P3O against PPO with a
fixed regularization coefficient (PPO-1.0 / PPO-1.5), and the student before and after adaptation beside
the kick teacher; `--task chase` gives the same rows for a chase student on the chase protocol.

    python -m warpkick.eval.ablation --np3o runs/adapt-np3o/checkpoint.pt \\
        --ppo-1-0 runs/adapt-ppo-1.0/checkpoint.pt --ppo-1-5 runs/adapt-ppo-1.5/checkpoint.pt \\
        --before runs/distill/checkpoint.pt --teacher runs/kick/checkpoint.pt --out runs/ablation

Every policy plays the same trials (checked), the students from noisy perception and the teacher from
the true state, as in the paper, so the rows compare. A row may name an evaluation instead of a checkpoint
(`python -m warpkick.eval`'s metrics.json, or its folder): its results are read, not simulated, once its
recorded trials and policy are the ones the row needs (`check_evaluation`). `--np3o-sweep NAME=PATH` adds
N-P3O rows adapted at other limits. Writes ablation.md and ablation.json into `--out`.
What each table holds: docs/evaluation.md.
"""

from __future__ import annotations

import dataclasses
import json
import math
import sys
from pathlib import Path
from typing import Literal

import numpy as np
import tyro

from warpkick import config, quiet_warp, stages
from warpkick.common.checkpoint import CheckpointError, load_checkpoint
from warpkick.common.run_folder import RunFolderError, check_writable
from warpkick.eval.metrics import PAPER_TABLES
from warpkick.eval.protocol import EvalConfig, eval_flags


@dataclasses.dataclass(frozen=True)
class Row:
    option: str
    """The AblationConfig field that names its checkpoint."""
    stage: str | None
    """The stage its checkpoint must come from; None: the task's teacher (`row_stage`)."""
    algorithm: str
    """The algorithm its checkpoint must have been trained with ('': not checked)."""
    cost_coefficient: float | None = None
    """For `ppo_fixed`: the ppo_fixed.cost_coefficient it must have been trained with."""
    tables: dict[str, str] = dataclasses.field(default_factory=dict)
    """Table -> the row's name there (the paper's)."""

    @property
    def flag(self) -> str:
        """The command-line option that names its policy (an `--np3o-sweep` row's: 'np3o_sweep:NAME')."""
        return f"--{self.option.partition(':')[0].replace('_', '-')}"


ROWS = (
    Row("np3o", "adapt", "np3o", tables={"constrained_rl": "N-P3O", "adaptation": "student after adaptation"}),
    Row("ppo_1_0", "adapt", "ppo_fixed", 1.0, {"constrained_rl": "PPO-1.0"}),
    Row("ppo_1_5", "adapt", "ppo_fixed", 1.5, {"constrained_rl": "PPO-1.5"}),
    Row("before", "distill", "", tables={"adaptation": "student before adaptation"}),
    Row("teacher", None, "", tables={"adaptation": "teacher (w/o sensor noise)"}),
)
ROW_NAMES = {"np3o": "N-P3O", "ppo_1_0": "PPO-1.0", "ppo_1_5": "PPO-1.5", "before": "DAgger student (before)",
             "teacher": "teacher (true state)"}
"""The rows' names outside the paper's tables (the chase table, the table by start bearing, the sources)."""
TASK_SIZES = {"kick": (50, 20.0), "chase": (1024, 10.0)}
"""Task -> (trials: per grid position / in all, episode [s]) when `--trials` / `--episode-s` are 0."""


def row_stage(row: Row, task: str) -> str:
    """The stage a row's checkpoint comes from on `task`: the task's teacher for the teacher row."""
    return row.stage or task


def row_name(row: Row) -> str:
    return ROW_NAMES.get(row.option) or row.tables["constrained_rl"]


TABLES = {"constrained_rl": "Constrained RL: N-P3O against PPO with a fixed regularization coefficient",
          "adaptation": "Student adaptation: before and after, and the teacher with perfect perception"}
COLUMNS = (("success_rate", "Succ."), ("kick_accuracy", "Kick acc."), ("max_ball_velocity", "Max ball vel. [m/s]"),
           ("max_angular_velocity", "Max ang. vel. [rad/s]"), ("energy_j_per_s", "Energy [J/s]"))
OWN_COLUMNS = (("fall_rate", "Falls"), ("cost_per_step", "Cost / step"))
"""Columns the paper's tables lack (ours alone), followed by the limit h the row held its cost to."""


@dataclasses.dataclass
class AblationConfig:
    np3o: str = ""
    """The student adapted with N-P3O (`--stage adapt`). Each row takes a checkpoint, or an evaluation of one
    (`python -m warpkick.eval`'s metrics.json or its folder), read instead of simulated."""
    ppo_1_0: str = ""
    """The student adapted by PPO with the regularization in the reward at 1.0 (`--algorithm ppo_fixed
    --ppo-fixed.cost-coefficient 1.0`)."""
    ppo_1_5: str = ""
    """... at 1.5 (`--ppo-fixed.cost-coefficient 1.5`)."""
    before: str = ""
    """The distilled student before adaptation (`--stage distill`)."""
    teacher: str = ""
    """The task's teacher (`--stage kick`, or `chase` with `--task chase`), evaluated without sensor noise."""
    np3o_sweep: tuple[str, ...] = ()
    """More N-P3O students, adapted at other cost limits, as NAME=PATH (a checkpoint or an evaluation), each
    the constrained-RL table's row 'N-P3O (h = NAME)': e.g. `--np3o-sweep '0.75 x=runs/np3o-0.75/eval'`."""
    task: Literal["kick", "chase"] = "kick"
    """The task the students practise: kick (the paper's grid tables) or chase (the chase protocol's table)."""
    trials: int = 0
    """Trials per ball position of the 9 x 9 grid (kick; paper: 50), or in all (chase); 0: 50 / 1024."""
    grid_step: float = 1.0
    episode_s: float = 0.0
    """Each trial's length [s]; 0: the task's (kick 20, chase 10)."""
    seed: int = 0
    device: str = "auto"
    out: str = "runs/ablation"
    overwrite: bool = False
    """Write into an `--out` that already holds files."""


def method(ckpt: dict) -> tuple[str, float | None]:
    """The algorithm a checkpoint was trained with and its fixed coefficient (None but for `ppo_fixed`);
    a run from before `ppo_fixed` had its own entry names it by its `np3o.cost_coefficient`."""
    saved = config.with_added_fields(ckpt["config"])
    algorithm = saved.get("algorithm") or stages.stage(ckpt["stage"]).algorithm
    return algorithm, (saved["ppo_fixed"]["cost_coefficient"] if algorithm == "ppo_fixed" else None)


def method_name(algorithm: str, coefficient: float | None) -> str:
    return f"PPO with coefficient {coefficient:g}" if algorithm == "ppo_fixed" else "N-P3O (constrained)"


def check_row(row: Row, path: str, task: str) -> None:
    """Refuse a checkpoint its row does not take (`check_trained`)."""
    ckpt = load_checkpoint(path)
    check_trained(row, f"{row.flag} {path}", ckpt["stage"], ckpt["config"], task)


def check_trained(row: Row, named: str, stage: str, saved: dict, task: str) -> None:
    """Refuse a policy of another stage, a student of another task's teacher, or an adapt policy trained by
    another method; `stage` and `saved` (its training config) as its checkpoint or an evaluation of it records
    them, `named`: the option and path that gave it."""
    if stage != row_stage(row, task):
        raise CheckpointError(f"{named} is a {stage!r} checkpoint; that row needs one from stage {row_stage(row, task)!r}")
    practised = config.with_renamed_fields(saved).get("dagger", {}).get("task")
    if row.stage is not None and practised != task:
        raise CheckpointError(f"{named} is a student of the {practised} teacher; this ablation is of the "
                              f"{task} task: give --task {practised}, or a student of the {task} teacher")
    trained = method({"stage": stage, "config": saved}) if row.algorithm else None
    if trained is not None and trained != (row.algorithm, row.cost_coefficient):
        raise CheckpointError(f"{named} was trained by {method_name(*trained)}; that row is "
                              f"{row.tables['constrained_rl']}")


def sized(cfg: AblationConfig) -> AblationConfig:
    """`cfg` with its task's trials and episode length where they are 0."""
    trials, episode_s = TASK_SIZES[cfg.task]
    return dataclasses.replace(cfg, trials=cfg.trials or trials, episode_s=cfg.episode_s or episode_s)


def eval_config(cfg: AblationConfig, row: Row, path: str) -> EvalConfig:
    """The protocol every row shares (the grid, or the chase protocol); the students see noisy perception,
    the teacher the true state."""
    return EvalConfig(checkpoint=path, protocol="grid" if cfg.task == "kick" else "chase", grid_step=cfg.grid_step,
                      trials=cfg.trials, episode_s=cfg.episode_s, seed=cfg.seed, device=cfg.device,
                      noisy_perception=stages.stage(row_stage(row, cfg.task)).noisy_perception)


RECORDED = ("checkpoint", "stage", "stage_config", "config", "device", "overall", "by_start_bearing")
"""What the tables read of an evaluation's metrics.json."""
SHARED = ("protocol", "grid_x", "grid_y", "grid_step", "trials", "episode_s", "seed", "noisy_perception", "perception",
          "randomize", "kick_speed", "touch_window", "near_distance", "mjcf", "self_collisions")
"""The evaluation's settings (`EvalConfig`) that make its trials and score them: an evaluation read as a row
must have this ablation's (`eval_config`); the grid's only on the grid."""
GRID_ONLY = ("grid_x", "grid_y", "grid_step")
SIZES = {"grid_step", "trials", "episode_s", "seed"}
"""The shared settings this command takes as options."""
ADDED_LATER = ("perception", "mjcf", "self_collisions")
"""Settings an older evaluation does not record: it ran as their defaults do (the perception the student
trained with, warpkick's model, the checkpoint's self-collisions)."""


def given_rows(cfg: AblationConfig) -> tuple[tuple[Row, ...], dict[str, str]]:
    """Every row in table order (the `--np3o-sweep` ones after N-P3O) and the path given for each (option ->
    checkpoint or evaluation)."""
    given = {row.option: getattr(cfg, row.option) for row in ROWS if getattr(cfg, row.option)}
    sweep = []
    for item in cfg.np3o_sweep:
        name, _, path = item.partition("=")
        if not name.strip() or not path:
            raise ValueError(f"--np3o-sweep takes NAME=PATH, e.g. '0.75 x=runs/np3o-0.75/checkpoint.pt', got {item!r}")
        row = Row(f"np3o_sweep:{name}", "adapt", "np3o", tables={"constrained_rl": f"N-P3O (h = {name})"})
        if row.option in given:
            raise ValueError(f"--np3o-sweep names {name!r} twice: give each limit's row its own NAME")
        sweep.append(row)
        given[row.option] = path
    return (ROWS[0], *sweep, *ROWS[1:]), given


def is_evaluation(path: str) -> bool:
    """Whether a row's path names an evaluation (a .json file, or a folder holding one) rather than a checkpoint."""
    return Path(path).suffix == ".json" or Path(path).is_dir()


def load_evaluation(path: str) -> dict:
    """The results a `python -m warpkick.eval` evaluation wrote: its metrics.json, or the folder holding it."""
    file = Path(path) / "metrics.json" if Path(path).is_dir() else Path(path)
    what = "give an evaluation's metrics.json (python -m warpkick.eval), its folder, or a checkpoint"
    try:
        result = json.loads(file.read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise ValueError(f"cannot read the evaluation {file} ({type(e).__name__}: {e}): {what}") from e
    lacking = [k for k in RECORDED if k not in result] if isinstance(result, dict) else list(RECORDED)
    if lacking:
        raise ValueError(f"{file} is not an evaluation's metrics.json (it records no {', '.join(lacking)}): {what}")
    return result


def check_evaluation(row: Row, path: str, cfg: AblationConfig) -> dict:
    """An evaluation's results, once it evaluated a policy the row takes (`check_trained`) on this ablation's
    trials as the row plays them (`SHARED`: the students from noisy perception, the teacher from the true state)."""
    result = load_evaluation(path)
    named = f"{row.flag} {path} (an evaluation of {result['checkpoint']})"
    check_trained(row, named, result["stage"], result["stage_config"], cfg.task)
    wanted = json.loads(json.dumps(dataclasses.asdict(eval_config(cfg, row, result["checkpoint"]))))
    again = f"evaluate it again: python -m warpkick.eval --checkpoint {result['checkpoint']} {eval_flags(wanted)}"
    recorded = {**{k: wanted[k] for k in ADDED_LATER}, **result["config"]}
    keys = [k for k in SHARED if wanted["protocol"] == "grid" or k not in GRID_ONLY]
    if lacking := [k for k in keys if k not in recorded]:
        raise ValueError(f"{named} records no {', '.join(lacking)} (an older evaluation): {again}")
    if differ := [k for k in keys if recorded[k] != wanted[k]]:
        raise ValueError(
            f"{named} was evaluated with {', '.join(f'{k}={recorded[k]!r}' for k in differ)} where this ablation's "
            f"rows have {', '.join(f'{k}={wanted[k]!r}' for k in differ)}"
            + (" (the students play from noisy perception, the teacher from the true state)"
               if "noisy_perception" in differ else "")
            + f": {again}" + (", or give this ablation the evaluations' --grid-step / --trials / --episode-s / --seed"
                              if set(differ) <= SIZES else ""))
    return result


def check_inputs(cfg: AblationConfig) -> tuple[tuple[Row, ...], dict[str, str], dict[str, dict]]:
    """The rows in table order, the path given for each (option -> checkpoint or evaluation) and the results of
    those given as evaluations, after every refusal that needs no simulation."""
    rows, given = given_rows(cfg)
    if not given:
        raise ValueError("give at least one checkpoint or evaluation: --np3o, --ppo-1-0, --ppo-1-5, --before, --teacher")
    if cfg.trials < 0 or not (math.isfinite(cfg.grid_step) and cfg.grid_step > 0) or not (
            math.isfinite(cfg.episode_s) and cfg.episode_s >= 0):
        raise ValueError(f"--trials must be >= 1 (0: the task's), --grid-step > 0 and --episode-s > 0 (0: the task's), "
                         f"got {cfg.trials}, {cfg.grid_step} and {cfg.episode_s}")
    recorded = {}
    for row in rows:
        if row.option in given and is_evaluation(given[row.option]):
            recorded[row.option] = check_evaluation(row, given[row.option], cfg)
        elif row.option in given:
            check_row(row, given[row.option], cfg.task)
    out = Path(cfg.out)
    if out.is_dir() and any(out.iterdir()) and not cfg.overwrite:
        raise RunFolderError(f"{out} already holds files; give another --out, or --overwrite to replace them")
    check_writable(out, "give another --out")
    return rows, given, recorded


def cell(key: str, value: float | None) -> str:
    if value is None or not math.isfinite(value):
        return "-"
    if key in ("success_rate", "fall_rate", "reach_10s"):
        return f"{100 * value:.1f} %"
    if key == "cost_per_step":
        return f"{value:.4f}"
    return f"{value:.3f}" if key == "kick_accuracy" else f"{value:.2f}"


def cost_limit(result: dict) -> float | None:
    """The cost limit h its policy's config records (`np3o.cost_limit`): N-P3O holds its cost to it, PPO not."""
    return result["stage_config"]["np3o"]["cost_limit"]


def tables_markdown(results: dict[str, dict], header: str, rows: tuple[Row, ...] = ROWS) -> str:
    """The two tables, every metric as `ours | paper` and then ours alone (`OWN_COLUMNS`, h), and the table by
    start bearing; `results`: option -> evaluation result."""
    parts = [header]
    for table, title in TABLES.items():
        lines = [f"## {title}", "", "| Method | " + " | ".join(f"{name} | paper" for _, name in COLUMNS) + " | "
                 + " | ".join(name for _, name in OWN_COLUMNS) + " | h |",
                 "|---" * (2 + 2 * len(COLUMNS) + len(OWN_COLUMNS)) + "|"]
        for row in rows:
            if table not in row.tables:
                continue
            name, paper = row.tables[table], PAPER_TABLES[table].get(row.tables[table], {})
            result = results.get(row.option)
            ours = result["overall"] if result else None
            cells = [f"{cell(k, ours.get(k)) if ours else 'not run'} | {cell(k, paper.get(k))}" for k, _ in COLUMNS]
            cells += [cell(k, ours.get(k)) if ours else "not run" for k, _ in OWN_COLUMNS]
            cells.append(cell("cost_per_step", cost_limit(result) if row.algorithm == "np3o" else None) if result
                         else "not run")
            lines.append(f"| {name} | " + " | ".join(cells) + " |")
        parts.append("\n".join(lines))
    ppo = [f"{row.tables['constrained_rl']} {cell('cost_per_step', cost_limit(results[row.option]))}"
           for row in rows if row.algorithm == "ppo_fixed" and row.option in results]
    parts.append("Kick accuracy: over the trials with a kick (the paper's metric). Max ball / angular velocity: mean "
                 "over trials of each trial's peak. Energy: mean mechanical joint power while the robot is within "
                 "0.5 m of the ball. Falls: the share of trials that ended in a fall. Cost / step: N-P3O's cost (the "
                 "regularization penalties) per control step under each policy's own config, beside the limit h an "
                 "N-P3O row held it to (its `np3o.cost_limit`)" + (
                     "; PPO holds it to none (its cost enters the reward at the fixed coefficient), the limit its config "
                     f"records: {', '.join(ppo)}" if ppo else "") + ". '-': the paper does not report it (or no trial "
                 "had it).")
    parts.append(bearing_markdown(results, rows))
    return "\n\n".join(parts) + "\n"


BEARINGS = (("in view", (0.0, 55.0)), ("beside", (55.0, 120.0)), ("behind", (120.0, 180.0)))
"""The start-bearing columns (the chase table, the kick's table by start bearing): `metrics.BEARING_BINS_DEG`'s
bins, named."""
BEARING_NOTE = ("Bearing: the ball's from the trunk's heading at the start (in view: < 55 deg, the head camera's half "
                "field of view; beside: 55-120; behind: > 120)")


def bearing_markdown(results: dict[str, dict], rows: tuple[Row, ...]) -> str:
    """Success and kick accuracy by the ball's bearing at the start, for every row that ran (the paper has no
    such table); every row started the same trials in each bin (`same_starts`)."""
    counts = {tuple(b["bearing_deg"]): b["trials"] for b in next(iter(results.values()))["by_start_bearing"]}
    bins = [(name, edges) for name, edges in BEARINGS if edges in counts]
    lines = ["## Success and kick accuracy by start bearing", "",
             "| Policy | " + " | ".join(f"{name}: succ. | kick acc." for name, _ in bins) + " |",
             "|---" * (1 + 2 * len(bins)) + "|"]
    for row in rows:
        if row.option in results:
            by = {tuple(b["bearing_deg"]): b for b in results[row.option]["by_start_bearing"]}
            lines.append(f"| {row_name(row)} | " + " | ".join(
                f"{cell('success_rate', by[e]['success_rate'])} | {cell('kick_accuracy', by[e]['kick_accuracy'])}"
                for _, e in bins) + " |")
    lines += ["", f"{BEARING_NOTE}. Trials in each bin, the same for every row: "
              + ", ".join(f"{name} {counts[e]}" for name, e in bins) + "."]
    return "\n".join(lines)


CHASE_COLUMNS = (("mean_reach_time_s", "Mean reach time [s]"), ("fall_rate", "Falls"),
                 ("energy_j_per_s", "Energy [J/s]"), ("max_angular_velocity", "Max ang. vel. [rad/s]"),
                 ("cost_per_step", "Cost / step"))


def chase_markdown(results: dict[str, dict], header: str, rows: tuple[Row, ...] = ROWS) -> str:
    """The chase table: reach within 10 s overall and by start bearing, and the motion's cost."""
    limits = sorted({cost_limit(r) for o, r in results.items() if o.startswith(("np3o", "ppo"))})
    lines = [header, "", "| Policy | Reach 10 s | " + " | ".join(f"{name} (trials)" for name, _ in BEARINGS) + " | "
             + " | ".join(name for _, name in CHASE_COLUMNS) + " |", "|---" * (2 + len(BEARINGS) + len(CHASE_COLUMNS)) + "|"]
    for row in rows:
        if row.option not in results:
            lines.append(f"| {row_name(row)} | not run |" + " |" * (len(BEARINGS) + len(CHASE_COLUMNS)))
            continue
        o = results[row.option]["overall"]
        bins = {tuple(b["bearing_deg"]): b for b in results[row.option]["by_start_bearing"]}
        by_bearing = [f"{cell('reach_10s', bins[edges]['reach_10s'])} ({bins[edges]['trials']})" if edges in bins else "-"
                      for _, edges in BEARINGS]
        rest = [cell(k, o[k]) for k, _ in CHASE_COLUMNS]
        lines.append(f"| {row_name(row)} | {cell('reach_10s', o['reach_10s'])} | " + " | ".join(by_bearing + rest) + " |")
    lines += ["", f"Reach: within 0.5 m of the ball inside 10 s. {BEARING_NOTE}. Max angular "
              "velocity: mean over trials of each trial's peak base angular speed. Energy: mean mechanical joint power "
              "within 0.5 m of the ball. Cost / step: N-P3O's cost (the regularization penalties) per control step under "
              "each policy's own config" + (f"; the adapted students' limit h = {', '.join(f'{h:.4f}' for h in limits)}"
                                            if limits else "") + "."]
    return "\n".join(lines) + "\n"


def same_trials(raws: dict[str, dict]) -> None:
    """Refuse results whose trials differ (ball positions, robot starts, where the ball starts seen from the
    robot): the rows would not compare."""
    (first, ref), *rest = raws.items()
    for option, raw in rest:
        a, b = ref["trials"], raw["trials"]
        same = np.array_equal(a.ball_xy, b.ball_xy) and np.array_equal(a.robot_pose, b.robot_pose) and all(
            np.allclose(ref["start"][k], raw["start"][k], atol=1e-4) for k in ref["start"])
        if not same:
            raise ValueError(f"the {option} checkpoint played other trials than the {first} one (its task config "
                             "places the robot or ball differently): the rows would not compare")


def same_starts(results: dict[str, dict]) -> None:
    """Refuse rows whose trials started elsewhere as far as their results tell (the trials and their mean start
    distance in each bin of the ball's bearing at the start): a row read from an evaluation has only those."""
    (first, ref), *rest = results.items()
    for option, result in rest:
        a, b = ref["by_start_bearing"], result["by_start_bearing"]
        same = [(x["bearing_deg"], x["trials"]) for x in a] == [(y["bearing_deg"], y["trials"]) for y in b] and all(
            abs(x["mean_start_distance_m"] - y["mean_start_distance_m"]) <= 1e-4 for x, y in zip(a, b))
        if not same:
            raise ValueError(f"the {option} row's trials started elsewhere than the {first} row's (trials and mean "
                             "start distance by the ball's bearing from the robot differ): the rows would not compare")


def run(cfg: AblationConfig) -> tuple[dict, str]:
    from warpkick.eval.__main__ import evaluate

    cfg = sized(cfg)
    rows, given, recorded = check_inputs(cfg)
    results, raws = {}, {}
    for row in rows:
        if row.option in recorded:
            results[row.option] = recorded[row.option]
        elif row.option in given:
            results[row.option], raw = evaluate(eval_config(cfg, row, given[row.option]), given[row.option])
            raws[row.option] = {"trials": raw["trials"], "start": raw["start"]}
        else:
            continue
        o = results[row.option]["overall"]
        print(f"[ablation] {row.option}: success {o['success_rate']:.3f}, kick accuracy {o['kick_accuracy']:.3f}, "
              f"reach<=10s {o['reach_10s']:.3f}, falls {o['fall_rate']:.3f}, energy {o['energy_j_per_s']:.1f} J/s "
              + (f"(read from {given[row.option]})" if row.option in recorded else
                 f"({o['trials']} trials, {results[row.option]['wall_time_s']:.0f} s)"), flush=True)
    if raws:
        same_trials(raws)
    same_starts(results)
    return results, markdown(cfg, rows, results)


def sources_markdown(rows: tuple[Row, ...], results: dict[str, dict]) -> str:
    """Each row's policy (its checkpoint, how far it trained) and the code and hardware that evaluated it."""
    lines = ["Policies:"]
    for row in rows:
        if row.option in results:
            r = results[row.option]
            steps = f", {r['checkpoint_env_steps'] / 1e6:.1f} M env steps" if r.get("checkpoint_env_steps") else ""
            lines.append(f"- {row_name(row)}: `{r['checkpoint']}` (sha256 {r['checkpoint_sha256'][:12]}{steps}), "
                         f"evaluated at {r['eval_commit']} on {r['hardware']}")
    return "\n".join(lines) + "\n"


def markdown(cfg: AblationConfig, rows: tuple[Row, ...], results: dict[str, dict]) -> str:
    """ablation.md: the task's tables of `results` (option -> evaluation result), then where each row's numbers
    come from."""
    trials = next(iter(results.values()))["overall"]["trials"]
    devices = ", ".join(sorted({r["device"] for r in results.values()}))
    if cfg.task == "chase":
        header = (f"# Chase ablation: {trials} chase trials per policy (the same for every row: seed "
                  f"{cfg.seed}, {cfg.episode_s:g} s), students from noisy perception, the teacher from the true state; "
                  f"device {devices}.")
        return chase_markdown(results, header, rows) + "\n" + sources_markdown(rows, results)
    header = (f"# Ablations: {trials} grid trials per policy (the same for every row: grid step "
              f"{cfg.grid_step:g} m, {cfg.trials} per position, seed {cfg.seed}, {cfg.episode_s:g} s), students "
              f"from noisy perception, the teacher from the true state; device {devices}.")
    return tables_markdown(results, header, rows) + "\n" + sources_markdown(rows, results)


def main(argv: list[str] | None = None) -> int:
    quiet_warp()
    cfg = sized(tyro.cli(AblationConfig, args=sys.argv[1:] if argv is None else argv, description=__doc__))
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
