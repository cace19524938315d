"""Doing the pipeline's next work within a time budget: training legs, gates, evaluations, deploy.

Every piece of work is a command a user could type (`python -m warpkick.learn / eval / eval.ablation /
learn.policy export / deploy sim`), run in this process and recorded in the state with its options.
A training step's leg trains from its source's best checkpoint (the first) or resumes the step's last
leg (the others) for what is left of the run's budget (less the gate's reserve), or for the preset's
fixed iterations; then its gate evaluates it. Ctrl-C and SIGTERM stop the leg as they stop any run
(the checkpoint is saved) and then the pipeline; an evaluation they interrupt is done again next time.
"""

from __future__ import annotations

import contextlib
import json
import math
import signal
import time
from collections.abc import Callable
from pathlib import Path

from warpkick import stages
from warpkick.common.checkpoint import hardware_name, load_checkpoint
from warpkick.deploy.__main__ import main as deploy_main
from warpkick.eval.__main__ import main as eval_main
from warpkick.eval.ablation import ROWS, row_stage
from warpkick.eval.ablation import main as ablation_main
from warpkick.eval.cost_limit import main as cost_limit_main
from warpkick.learn.__main__ import parse_config
from warpkick.learn.policy import main as export_main
from warpkick.learn.runner import Runner
from warpkick.pipeline.state import GateResult, Leg, PipelineError, State, shipped_best, shipped_name
from warpkick.pipeline.steps import KICK_ODOMETRY, ODOMETRY, PRESETS, SHIPPED, Preset, Step, pipeline_steps, training_steps


class Interrupted(Exception):
    """Ctrl-C or SIGTERM outside a training leg: the state is saved and the run stops."""


def plan() -> dict[str, Step]:
    """The step table by name, in the order the steps run."""
    return {s.name: s for s in pipeline_steps()}


def step_names() -> list[str]:
    return list(plan())


def load(root: Path) -> State:
    """A pipeline's state, with a place for every step the code declares (those added since it started wait)."""
    state = State.load(root)
    state.extend(step_names())
    return state


def shipped(state: State, name: str) -> Path:
    """A shipped checkpoint, `<state.shipped>/<name>/checkpoint.pt`."""
    return state.shipped / name / "checkpoint.pt"


def best_path(state: State, name: str) -> Path:
    """A step's best checkpoint: in the state folder, or the shipped one a step the project ships took."""
    best = state.steps[name].best
    return shipped(state, shipped_name(best)) if shipped_name(best) else state.path(best)


def source_checkpoint(state: State, step: Step) -> Path:
    return shipped(state, step.shipped_source) if step.shipped_source else best_path(state, step.source)


def take_shipped(state: State, step: Step) -> bool:
    """A step that the project ships (`Step.shipped`) and that has not trained here is done with it."""
    s = state.steps[step.name]
    if not step.shipped or s.legs or not shipped(state, step.shipped).is_file():
        return False
    s.status, s.outcome, s.best = "done", f"shipped ({SHIPPED}/{step.shipped}/, not trained here)", shipped_best(step.shipped)
    state.save()
    return True


def needs_closure(names: tuple[str, ...] | list[str]) -> set[str]:
    """`names` and every step they need, directly or through others."""
    steps = plan()
    out, frontier = set(names), list(names)
    while frontier:
        for name in steps[frontier.pop()].inputs:
            if name not in out:
                out.add(name)
                frontier.append(name)
    return out


def next_step(state: State, only: tuple[str, ...]) -> Step | None:
    """The first step (in the table's order) that is not done and whose inputs are, among `only` and
    what they need (everything when `only` is empty)."""
    steps = plan()
    wanted = needs_closure(list(only or steps))
    for step in steps.values():
        if step.name in wanted and state.steps[step.name].status != "done" and all(
                state.steps[n].status == "done" for n in step.inputs):
            return step
    return None


def budget_of(state: State, step: Step) -> float:
    return float(state.options.get("budgets", {}).get(step.name, PRESETS[state.preset].budget(step.name)))


def variant_of(state: State, step: Step) -> str:
    """The design of its stage a step trains (`Stage.variants`; `default`: the stage as registered)."""
    return state.options.get("variants", {}).get(step.name, "default")


def gate_of(state: State, step: Step):
    if step.gate is None:
        return None
    threshold = state.options.get("gates", {}).get(step.name)
    return step.gate if threshold is None else type(step.gate)(step.gate.metric, float(threshold), step.gate.protocol,
                                                                   "set by --gate")


# --- training legs --------------------------------------------------------------------------------


def resumed_checkpoint(state: State, step: Step) -> Path | None:
    """The checkpoint a step's next leg resumes: its last leg's (None: the first leg starts from its source)."""
    legs = state.steps[step.name].legs
    return state.path(legs[-1].run) / "checkpoint.pt" if legs else None


def leg_argv(state: State, step: Step, preset: Preset, number: int) -> list[str]:
    """The options of a leg, before its iterations and budget: the first starts the step from its
    source, the others resume its last leg."""
    where = ["--runner.log-dir", str(state.path(step.name)), "--runner.run-name", f"leg-{number:03d}",
             "--runner.keep", "1", "--device", state.options.get("device", "auto")]
    resumed = resumed_checkpoint(state, step)
    if resumed:
        return ["--stage", step.stage, "--resume", str(resumed), *where]
    flag = "--teacher" if step.taught else "--init"
    limit = []
    if step.cost_limit:  # the constraint from h at this student's std
        record = json.loads(state.path(state.steps[step.cost_limit].outputs[0]).read_text())
        limit = ["--np3o.cost-limit", repr(record["limit"]), "--np3o.cost-limit-source", record["source"]]
    variant = stages.stage(step.stage).variant(variant_of(state, step))
    return [*preset.learn, *variant, "--stage", step.stage, flag, str(source_checkpoint(state, step)), *step.overrides,
            *limit, *where]


def forget_lost_legs(state: State, step: Step) -> None:
    """A leg the last run did not finish recording (killed): keep it if it saved a checkpoint."""
    legs = state.steps[step.name].legs
    if legs and legs[-1].stop == "started":
        checkpoint = state.path(legs[-1].run) / "checkpoint.pt"
        if checkpoint.is_file():
            ckpt = load_checkpoint(checkpoint)
            legs[-1].iteration, legs[-1].env_steps, legs[-1].stop = ckpt["iteration"], ckpt["env_steps"], "killed"
        else:
            legs.pop()
        state.save()


def train_leg(state: State, step: Step, minutes_left: float, clock: Callable[[], float]) -> str:
    """One leg of `step`; returns its runner's stop reason."""
    preset = PRESETS[state.preset]
    forget_lost_legs(state, step)
    s = state.steps[step.name]
    number = len(s.legs) + 1
    while state.path(f"{step.name}/leg-{number:03d}").exists():  # a folder a killed leg left without a checkpoint
        number += 1
    argv, resumed = leg_argv(state, step, preset, number), resumed_checkpoint(state, step)
    cfg = parse_config(argv)
    per_iteration = cfg.sim.nworld * cfg.runner.steps_per_env
    start = load_checkpoint(resumed)["iteration"] if resumed else 0
    target = max(start + 1, math.ceil(budget_of(state, step) / per_iteration))
    if preset.leg_iterations:
        argv += ["--iterations", str(min(target, start + preset.leg_iterations))]
    else:
        argv += ["--iterations", str(target), "--max-minutes", f"{max(minutes_left - preset.reserve_minutes, 0.1):.2f}"]
    cfg = parse_config(argv)
    leg = Leg(run=f"{step.name}/leg-{number:03d}", argv=argv, start_iteration=start)
    s.legs.append(leg)
    s.status = "running"
    state.save()
    t0 = clock()
    runner = Runner(cfg)
    runner.learn()
    leg.iteration, leg.env_steps, leg.stop = runner.iteration, runner.env_steps, runner.stop_reason
    leg.minutes, leg.device = (clock() - t0) / 60.0, hardware_name(str(runner.device))
    s.minutes += leg.minutes
    s.device = leg.device
    state.save()
    return runner.stop_reason


def evaluate(argv: list[str]) -> dict:
    """`python -m warpkick.eval ARGV`; its metrics.json (the first checkpoint's)."""
    if eval_main(argv) != 0:
        raise PipelineError(f"the evaluation failed: python -m warpkick.eval {' '.join(argv)}")
    out = Path(argv[argv.index("--out") + 1])
    return json.loads((out / "metrics.json").read_text())


def eval_size(protocol: str, size) -> list[str]:
    if protocol == "grid":
        return ["--protocol", "grid", "--grid-step", f"{size.grid_step:g}", "--trials", str(size.trials),
                "--episode-s", f"{size.episode_s:g}"]
    return ["--protocol", protocol, "--trials", str(size.trials), "--episode-s", f"{size.episode_s:g}"]


def gate_due(state: State, step: Step) -> bool:
    """The last leg ended (its iterations, the time budget, or the step's budget reached) unchecked."""
    legs = state.steps[step.name].legs
    return bool(legs) and not legs[-1].checked and (legs[-1].stop in ("iterations", "budget")
                                                    or legs[-1].env_steps >= budget_of(state, step))


def check_gate(state: State, step: Step, clock: Callable[[], float]) -> None:
    """After a leg: the gate on its checkpoint; the step is done when it holds or its budget is spent."""
    s, preset, gate = state.steps[step.name], PRESETS[state.preset], gate_of(state, step)
    t0 = clock()
    leg = s.legs[-1]
    checkpoint = state.path(leg.run) / "checkpoint.pt"
    spent = leg.env_steps >= budget_of(state, step)
    if gate is not None:
        out = state.path(f"{step.name}/gate-{len(s.legs):03d}")
        noisy = ["--noisy-perception"] if stages.stage(step.stage).noisy_perception else []
        size = preset.chase_eval if gate.protocol == "chase" else preset.gate_eval
        metrics = evaluate(["--checkpoint", str(checkpoint), *eval_size(gate.protocol, size), *noisy, "--seed", "0",
                            "--device", state.options.get("device", "auto"), "--out", str(out)])
        s.gates.append(GateResult(len(s.legs), gate.metric, float(metrics["overall"][gate.metric]), gate.at_least,
                                  state.relative(out)))
        best = max(s.gates, key=lambda g: g.value)
        s.best = state.relative(state.path(s.legs[best.leg - 1].run) / "checkpoint.pt")
        if s.gates[-1].passed:
            s.status, s.outcome = "done", "gate met"
        s.minutes += (clock() - t0) / 60.0
    else:
        s.best = state.relative(checkpoint)
    if s.status != "done" and spent:
        s.status, s.outcome = "done", "budget spent" + (" (gate not met)" if gate is not None else "")
    leg.checked = True
    state.save()


# --- evaluations after training -------------------------------------------------------------------


def best(state: State, name: str) -> str:
    return str(best_path(state, name))


def run_cost_limit(state: State, step: Step) -> list[str]:
    """h for the student of `step.policies[0]`, at its std (`python -m warpkick.eval.cost_limit`)."""

    size = PRESETS[state.preset].cost_limit
    out = state.path(step.outputs[0])
    out.parent.mkdir(parents=True, exist_ok=True)
    argv = ["--checkpoint", str(shipped(state, step.shipped_inputs[0])),  # the walking gait whose cost h multiplies
            "--worlds", str(size.worlds), "--seconds", f"{size.seconds:g}", "--seeds", *map(str, size.seeds),
            "--action-std-of", best(state, step.policies[0]), "--device", state.options.get("device", "auto"),
            "--out", str(out)]
    if cost_limit_main(argv) != 0:
        raise PipelineError(f"measuring the cost limit failed: python -m warpkick.eval.cost_limit {' '.join(argv)}")
    return list(step.outputs)


def fills(step: Step, row) -> bool:
    """Whether a training step of an ablation row's stage trained the row's method (its algorithm and
    coefficient, for a row that names one)."""
    algorithm = step.algorithm or stages.stage(step.stage).algorithm
    return not row.algorithm or (algorithm, step.cost_coefficient) == (row.algorithm, row.cost_coefficient)

def run_ablation(state: State, step: Step) -> list[str]:

    train = {s.name: s for s in training_steps()}
    argv = ["--task", step.task]
    for row in ROWS:
        stage = row_stage(row, step.task)
        name = next((n for n in step.policies if train[n].stage == stage and fills(train[n], row)), None)
        if name is None and row.stage is not None:
            raise PipelineError(f"the {step.name} step names no {row.option} policy among {step.policies}")
        argv += [f"--{row.option.replace('_', '-')}", best(state, name) if name else str(shipped(state, stage))]
    preset = PRESETS[state.preset]
    size = preset.chase_eval if step.task == "chase" else preset.final_eval
    out = state.path(step.name)
    grid = ["--grid-step", f"{size.grid_step:g}"] if step.task != "chase" else []
    argv += ["--trials", str(size.trials), *grid, "--episode-s", f"{size.episode_s:g}",
             "--device", state.options.get("device", "auto"), "--out", str(out), "--overwrite"]
    if ablation_main(argv) != 0:
        raise PipelineError(f"the ablation failed: python -m warpkick.eval.ablation {' '.join(argv)}")
    return list(step.outputs)


def run_compare(state: State, step: Step, protocol: str, compare: str) -> list[str]:
    """The step's policy beside `compare` on one protocol (students from noisy perception)."""
    preset = PRESETS[state.preset]
    size = preset.chase_eval if protocol == "chase" else preset.final_eval
    out = state.path(step.name)
    argv = ["--checkpoint", best(state, step.policies[0]), "--compare", compare,
            *(eval_size(protocol, size) if protocol != "real" else ["--protocol", "real", "--episode-s",
                                                                   f"{size.episode_s:g}"]),
            "--noisy-perception", "--seed", "0", "--device", state.options.get("device", "auto"), "--out", str(out)]
    evaluate(argv)
    return list(step.outputs)


def run_deploy(state: State, step: Step, protocols: tuple[str, ...]) -> list[str]:
    """The step's policy exported and run by the deploy runtime in C MuJoCo, with the perception
    transform and the learned odometry in the loop."""
    export = state.path(f"{step.name}/export")
    if export_main(["export", "--checkpoint", best(state, step.policies[0]), "--out", str(export), "--overwrite"]) != 0:
        raise PipelineError(f"exporting {best(state, step.policies[0])} failed")
    for protocol in protocols:
        out = state.path(f"{step.name}/sim2sim-{protocol}")
        preset = PRESETS[state.preset]
        odometry = state.shipped / next(n for n in step.shipped_inputs if n in (ODOMETRY, KICK_ODOMETRY)) / "odometry.onnx"
        argv = ["sim", "--policy", str(export / "policy.onnx"), "--protocol", protocol, "--odometry", str(odometry),
                "--trials", str(preset.deploy_trials), "--episode-s", f"{preset.deploy_episode_s:g}", "--out", str(out),
                "--overwrite"]
        if deploy_main(argv) != 0:
            raise PipelineError(f"the deploy run failed: python -m warpkick.deploy {' '.join(argv)}")
    return list(step.outputs)


def run_eval_step(state: State, step: Step, clock: Callable[[], float]) -> None:
    s = state.steps[step.name]
    s.status = "running"
    state.save()
    t0 = clock()
    if step.kind == "cost-limit":
        s.outputs = run_cost_limit(state, step)
    elif step.kind == "ablation":
        s.outputs = run_ablation(state, step)
    elif step.kind == "real":
        s.outputs = run_compare(state, step, "real", best(state, step.policies[1]))
    elif step.kind == "chase":  # beside the teacher it learned from
        s.outputs = run_compare(state, step, "chase", str(source_checkpoint(state, plan()[step.policies[0]])))
    elif step.kind == "deploy-real":
        s.outputs = run_deploy(state, step, ("real",))
    else:
        s.outputs = run_deploy(state, step, ("chase", "real"))
    s.minutes, s.status, s.outcome = (clock() - t0) / 60.0, "done", "evaluated"
    state.save()


# --- the run --------------------------------------------------------------------------------------


def run_gate_first(state: State, step: Step) -> bool:
    """A leg the last run trained but stopped before gating (an interrupted evaluation)."""
    forget_lost_legs(state, step)
    return gate_due(state, step)


@contextlib.contextmanager
def stop_on_signals():
    """SIGTERM outside a training leg raises `Interrupted` (a leg's runner has its own handler)."""
    def stop(signum, frame):
        raise Interrupted(signal.Signals(signum).name)

    previous = signal.signal(signal.SIGTERM, stop)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def run(root: Path, budget_minutes: float, only: tuple[str, ...] = (), clock: Callable[[], float] = time.time,
        say: Callable[[str], None] = print, shipped_dir: Path = Path(SHIPPED)) -> str:
    """Do the next work within `budget_minutes`, with the shipped checkpoints in `shipped_dir`; returns why it
    stopped: 'complete', 'budget', 'signal'."""
    state = load(root)
    state.shipped = Path(shipped_dir).resolve()
    unknown = sorted(set(only) - set(state.steps))
    if unknown:
        raise PipelineError(f"unknown steps {unknown}; the pipeline's steps: {', '.join(state.steps)}")
    deadline = clock() + budget_minutes * 60.0
    train = {s.name: s for s in training_steps()}
    with stop_on_signals():
        try:
            while True:
                step = next_step(state, only)
                if step is None:
                    say(f"[pipeline] {'the chosen steps are' if only else 'every step is'} done")
                    return "complete"
                minutes_left = (deadline - clock()) / 60.0
                if minutes_left <= PRESETS[state.preset].reserve_minutes and not PRESETS[state.preset].leg_iterations:
                    say(f"[pipeline] {minutes_left:.1f} min of the budget left: stopping before {step.name}")
                    return "budget"
                if minutes_left <= 0:
                    return "budget"
                if step.name in train and run_gate_first(state, train[step.name]):
                    say(f"[pipeline] {step.name}: the gate of leg {len(state.steps[step.name].legs)}")
                    check_gate(state, train[step.name], clock)
                elif step.name in train and take_shipped(state, train[step.name]):
                    say(f"[pipeline] {step.name}: {state.steps[step.name].outcome}")
                elif step.name in train:
                    say(f"[pipeline] {step.name}: leg {len(state.steps[step.name].legs) + 1}, {minutes_left:.1f} min left")
                    if train_leg(state, train[step.name], minutes_left, clock) == "signal":
                        say(f"[pipeline] stopped during {step.name}; continue with: python -m warpkick.pipeline run "
                            f"--state {root}")
                        return "signal"
                    check_gate(state, train[step.name], clock)
                else:
                    say(f"[pipeline] {step.name}")
                    run_eval_step(state, step, clock)
        except (KeyboardInterrupt, Interrupted) as e:
            state.save()
            say(f"[pipeline] stopped ({e or 'Ctrl-C'}); continue with: python -m warpkick.pipeline run --state {root}")
            return "signal"
