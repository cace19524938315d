"""The paper's pipeline as data: its training steps read from the stage registry, its gates, budgets and
the evaluations after them, and the presets that size it for a GPU, a CPU or a test.

Training steps (`training_steps`) follow the registry (`warpkick.stages`): the stage without a warm
start or teacher is the shipped root (`checkpoints/<stage>/`); every other stage trains from the step
of the stage it reads, its `init_from` or, for a taught stage, each of its teachers (the kick teacher's
student is the main line, the shipped root's a side branch); a stage with ablation methods
(`eval.ablation.ROWS`: N-P3O and its baselines PPO-1.0 and PPO-1.5 for adapt) trains one step per
method, and N-P3O waits for its cost limit, measured at the std of the student it adapts. A stage
that refines a student (`practises`) also refines the side branch's students, each in its teacher's task
(`chase-adapt-np3o`, ...: no gate, the same budget for every method). A step trains in legs until its
gate holds or its budget of env steps is spent; a side branch's student that the project ships
(`checkpoints/chase-student/`) is taken as its step's result instead of being trained again. After them:
the ablation tables (the 9 x 9 grid, every policy on the same trials), the real-world protocol, and the
final student through the deploy runtime; on the side branch, the student's chase evaluation and deploy
run, its cost limit, its ablation (the chase protocol's trials) and its N-P3O student through the deploy
runtime. Every step is one `Step` of `pipeline_steps()`, the table `run`, `job`, `status` and `graph`
read: its inputs (steps and shipped checkpoints), outputs, gate, budget and shipped result.
"""

from __future__ import annotations

import dataclasses
from typing import Literal

from warpkick import stages
from warpkick.eval.ablation import ROWS, row_stage

SHIPPED = "checkpoints"
"""Where the shipped root's checkpoint lives: `checkpoints/<stage>/checkpoint.pt`."""


@dataclasses.dataclass(frozen=True)
class Gate:
    """A step is done when a quick evaluation of its checkpoint reaches `at_least` in `metric`."""

    metric: str
    """An overall metric of `warpkick.eval` (success_rate, reach_10s, ...)."""
    at_least: float
    protocol: Literal["grid", "chase"]
    source: str
    """Where the threshold comes from."""


Kind = Literal["train", "cost-limit", "ablation", "real", "chase", "deploy-real", "deploy-chase"]
"""What a step does: train (legs of `python -m warpkick.learn`), or an evaluation: measure a cost limit,
the ablation tables, a student beside its teacher on the real-world or chase protocol, a policy through
the deploy runtime (real, or chase and real)."""
OUTPUTS = {"cost-limit": ("limit.json",), "ablation": ("ablation.md",), "real": ("summary.md",),
           "chase": ("summary.md",), "deploy-real": ("sim2sim-real/summary.md",),
           "deploy-chase": ("sim2sim-chase/summary.md", "sim2sim-real/summary.md")}
"""An evaluation's outputs by kind, in its step's folder."""


@dataclasses.dataclass(frozen=True)
class Step:
    """One step of the pipeline: what it reads, what it writes, and when it is done."""

    name: str
    kind: Kind
    source: str = ""
    """A training step's source: the step whose best checkpoint it starts from (`--init`) or learns from
    (`--teacher`); '' where it starts from the shipped `shipped_source`."""
    shipped_source: str = ""
    """A training step's source where no step trains it: a shipped checkpoint (the root stage's)."""
    cost_limit: str = ""
    """The cost-limit step whose h constrains a training step ('': none)."""
    policies: tuple[str, ...] = ()
    """The training steps whose best checkpoints an evaluation reads (the first is a deploy step's policy)."""
    shipped_inputs: tuple[str, ...] = ()
    """Shipped checkpoints an evaluation reads (`<--shipped>/<name>/`): the gait a cost limit multiplies, a
    teacher that no step trains, the odometry of a deploy run."""
    stage: str = ""
    """A training step's stage."""
    algorithm: str = ""
    """A training step's algorithm: '' its stage's, or one of its baselines (`--algorithm`)."""
    cost_coefficient: float | None = None
    """`ppo_fixed`'s coefficient (the ablation's PPO-1.0 / PPO-1.5)."""
    gate: Gate | None = None
    """A training step is done when its gate holds or its budget of env steps is spent (no gate: the budget)."""
    shipped: str = ""
    """A shipped checkpoint (`<--shipped>/<shipped>/checkpoint.pt`) that, where present, is this step's
    result: the pipeline takes it instead of training (a side branch's trained student)."""
    side_branch: bool = False
    task: str = ""
    """The teacher's stage whose task a student, its adaptation or an ablation practises ('': a teacher's own)."""

    @property
    def trains(self) -> bool:
        return self.kind == "train"

    @property
    def inputs(self) -> tuple[str, ...]:
        """The steps it needs done, whose results it reads."""
        return tuple(n for n in (self.source, self.cost_limit) if n) if self.trains else self.policies

    @property
    def shipped_reads(self) -> tuple[str, ...]:
        """The shipped checkpoints it reads."""
        return tuple(n for n in (self.shipped_source, *self.shipped_inputs) if n)

    @property
    def taught(self) -> bool:
        return bool(stages.stage(self.stage).teachers)

    @property
    def outputs(self) -> tuple[str, ...]:
        """What it writes, relative to the state folder (a training step: its legs' run folders; its result
        is the best leg's checkpoint)."""
        if self.trains:
            return (f"{self.name}/leg-NNN/checkpoint.pt",)
        return tuple(f"{self.name}/{out}" for out in OUTPUTS[self.kind])

    @property
    def overrides(self) -> tuple[str, ...]:
        """A training step's options beside the preset's: its baseline algorithm."""
        if not self.algorithm:
            return ()
        return ("--algorithm", self.algorithm, "--ppo-fixed.cost-coefficient", f"{self.cost_coefficient:g}")


COST_LIMIT = "cost-limit"
"""The step that measures h for the constrained stage's students (`python -m warpkick.eval.cost_limit`):
the chase gait in the adapt env, sampled at the std of the student to adapt, which the stage checks;
a side branch's is `<task>-cost-limit`."""
ODOMETRY, KICK_ODOMETRY = "odometry", "odometry-kick"
"""The shipped odometry networks a deploy run uses (`<--shipped>/<name>/odometry.onnx`): a chase student's
trained on chase rollouts, a kick student's on chase and kick ones (the chase one errs metres over kicks)."""

GATES = {
    "kick": Gate("success_rate", 0.811, "grid", "the paper's kick teacher, 81.1 %"),
    "distill@kick": Gate("success_rate", 0.523, "grid", "the paper's student before adaptation, 52.3 %"),
    "distill@chase": Gate("reach_10s", 0.90, "chase", "the chase student's issue: reach within 10 s >= 90 %"),
    "adapt@np3o": Gate("success_rate", 0.795, "grid", "the paper's student after adaptation, 79.5 %"),
}
"""Default gates by stage (a taught stage by its teacher's stage, adapt by method); a step without one
trains its whole budget (PPO-1.0 / PPO-1.5: measured beside N-P3O, whatever they reach)."""


def _methods(stage: str) -> list[tuple[str, str, float | None]]:
    """A stage's methods (name, algorithm, coefficient): its ablation rows' (`eval.ablation.ROWS`), or
    its own algorithm alone (name '')."""
    own = stages.stage(stage).algorithm
    rows = [r for r in ROWS if r.stage == stage and r.algorithm]
    if not rows:
        return [("", "", None)]
    return [(r.algorithm if r.algorithm == own else f"ppo-{r.cost_coefficient:.1f}",
             "" if r.algorithm == own else r.algorithm, r.cost_coefficient) for r in rows]


def training_steps() -> tuple[Step, ...]:
    """Every training step, in the order its inputs allow (see the module docstring)."""
    root = next(name for name, s in stages.STAGES.items() if s.init_from is None and not s.teachers)
    step_of: dict[str, str] = {}  # stage -> the main line's step that trains it (the root: none, shipped)
    side_of: dict[str, list[Step]] = {}  # stage -> its side branch's steps (students of other teachers)
    steps: list[Step] = []

    def source(stage: str) -> dict[str, str]:
        return {"source": step_of[stage]} if stage in step_of else {"shipped_source": stage}

    for name, stage in stages.STAGES.items():
        if name == root:
            continue
        if stage.teachers:
            for teacher in reversed(stage.teachers):  # the last teacher (trained here) is the main line
                main = teacher != root or len(stage.teachers) == 1
                step = Step(f"{teacher}-student", "train", **source(teacher), stage=name,
                            gate=GATES.get(f"{name}@{teacher}"), side_branch=not main, task=teacher,
                            shipped="" if main else f"{teacher}-student")
                steps.append(step)
                if main:
                    step_of[name] = step.name
                else:
                    side_of.setdefault(name, []).append(step)
            continue
        methods = _methods(name)
        constrained = stage.algorithm == "np3o"
        for method, algorithm, coefficient in methods:
            step = Step(f"{name}-{method}" if method else f"{name}-teacher", "train", **source(stage.init_from),
                        cost_limit=COST_LIMIT if constrained and not algorithm else "", stage=name,
                        algorithm=algorithm, cost_coefficient=coefficient,
                        gate=GATES.get(f"{name}@{method}" if method else name))
            steps.append(step)
            if not algorithm:
                step_of[name] = step.name
        for student in side_of.get(stage.init_from, []) if stage.practises else []:
            for method, algorithm, coefficient in methods:
                steps.append(Step(f"{student.task}-{name}-{method or 'teacher'}", "train", source=student.name,
                                  cost_limit=f"{student.task}-{COST_LIMIT}" if constrained and not algorithm else "",
                                  stage=name, algorithm=algorithm, cost_coefficient=coefficient, side_branch=True,
                                  task=student.task))
    return tuple(steps)


def eval_steps(train: tuple[Step, ...]) -> tuple[Step, ...]:
    """The evaluations after training: the ablation tables and the real-world protocol of the main line,
    the final student through the deploy runtime; the side branch's student's chase evaluation and deploy
    run, then its adaptations' cost limit, ablation and N-P3O student through the deploy runtime."""
    root = next(s.shipped_source for s in train if s.shipped_source)  # the shipped gait
    trained = {s.stage for s in train if not s.side_branch}
    by_stage = {}
    for step in train:
        if not step.side_branch:
            by_stage.setdefault(step.stage, []).append(step.name)
    rows = [step for r in ROWS for step in by_stage.get(row_stage(r, "kick"), [])]
    final = next(s.name for s in train if s.stage == ROWS[0].stage and not s.algorithm)
    teacher = next(s.name for s in train if not s.taught and not stages.stage(s.stage).noisy_perception)
    constrained = next(s for s in train if s.cost_limit == COST_LIMIT)
    out = [Step(COST_LIMIT, "cost-limit", policies=(constrained.source,), shipped_inputs=(root,)),
           Step("ablation", "ablation", policies=tuple(dict.fromkeys(rows)), task="kick",
                shipped_inputs=tuple(row_stage(r, "kick") for r in ROWS if row_stage(r, "kick") not in trained)),
           Step("real-world", "real", policies=(final, teacher)),
           Step("deploy", "deploy-real", policies=(final,), shipped_inputs=(KICK_ODOMETRY,))]
    for step in train:
        if step.side_branch and step.taught:
            out += [Step(f"{step.name}-eval", "chase", policies=(step.name,), shipped_inputs=step.shipped_reads,
                         side_branch=True, task=step.task),
                    Step(f"{step.name}-deploy", "deploy-chase", policies=(step.name,), shipped_inputs=(ODOMETRY,),
                         side_branch=True, task=step.task)]
    adapted = [s for s in train if s.side_branch and not s.taught]
    for task in dict.fromkeys(s.task for s in adapted):
        methods = [s for s in adapted if s.task == task]
        student = methods[0].source
        out.append(Step(f"{task}-{COST_LIMIT}", "cost-limit", policies=(student,), shipped_inputs=(root,),
                        side_branch=True, task=task))
        out.append(Step(f"{task}-ablation", "ablation", policies=(*(s.name for s in methods), student),
                        shipped_inputs=(task,), side_branch=True, task=task))
        final = next(s.name for s in methods if not s.algorithm)
        out.append(Step(f"{final}-deploy", "deploy-chase", policies=(final,), shipped_inputs=(ODOMETRY,),
                        side_branch=True, task=task))
    return tuple(out)


def pipeline_steps() -> tuple[Step, ...]:
    """The pipeline's steps, the table every command reads: its training steps, then its evaluations (`run`
    does the first one whose inputs are done)."""
    train = training_steps()
    return train + eval_steps(train)


@dataclasses.dataclass(frozen=True)
class EvalSize:
    grid_step: float
    trials: int
    """Per grid position (grid), or in all (chase)."""
    episode_s: float


@dataclasses.dataclass(frozen=True)
class LimitSize:
    worlds: int
    seconds: float
    seeds: tuple[int, ...]


@dataclasses.dataclass(frozen=True)
class Preset:
    name: str
    summary: str
    learn: tuple[str, ...]
    """Options of every training leg (`python -m warpkick.learn`), before the step's own."""
    budgets: dict[str, float]
    """Step -> its budget of env steps (a step not named: `default_budget`)."""
    default_budget: float
    gate_eval: EvalSize
    final_eval: EvalSize
    chase_eval: EvalSize
    cost_limit: LimitSize
    deploy_trials: int
    """Chase trials of a deploy step (the real-world protocol's are always 5 x 3)."""
    deploy_episode_s: float = 0.0
    """A deploy trial's length [s]; 0: the protocol's (chase 10 s, real 20 s)."""
    leg_iterations: int = 0
    """0: a leg trains until the run's time budget (or the step's); > 0: exactly this many iterations (tests)."""
    reserve_minutes: float = 1.0
    """Time kept back from a leg for its gate's evaluation."""

    def budget(self, step: str) -> float:
        """A training step's budget of env steps."""
        return self.budgets.get(step, self.default_budget)


TEACHER_CONTROL = ("--sim.dt", "0.005", "--sim.substeps", "4", "--control.delay-substeps", "0", "3")
"""The shipped chase teacher's physics and control (students and adapted students inherit theirs)."""

PRESETS = {
    "gpu": Preset("gpu", "one GPU: 4096 worlds, the paper's 9 x 9 x 50 grid for the tables", TEACHER_CONTROL,
                  {"kick-teacher": 300e6, "kick-student": 150e6, "chase-student": 60e6,
                   **{f"chase-adapt-{m}": 50e6 for m in ("np3o", "ppo-1.0", "ppo-1.5")}}, 150e6,
                  gate_eval=EvalSize(1.0, 10, 20.0), final_eval=EvalSize(1.0, 50, 20.0),
                  chase_eval=EvalSize(1.0, 1024, 10.0), cost_limit=LimitSize(1024, 20.0, (0, 1, 2)),
                  deploy_trials=200, reserve_minutes=0.7),
    "cpu": Preset("cpu", "a CPU (C MuJoCo): 512 worlds; smaller evaluations, for hours in the background",
                  ("--nworld", "512", *TEACHER_CONTROL),
                  {"kick-teacher": 300e6, "kick-student": 60e6, "chase-student": 30e6,
                   **{f"chase-adapt-{m}": 4e6 for m in ("np3o", "ppo-1.0", "ppo-1.5")}}, 60e6,
                  gate_eval=EvalSize(2.0, 2, 20.0), final_eval=EvalSize(1.0, 5, 20.0),
                  chase_eval=EvalSize(1.0, 1024, 10.0), cost_limit=LimitSize(64, 20.0, (0, 1, 2)),
                  deploy_trials=200, reserve_minutes=2.0),
    "tiny": Preset("tiny", "the whole pipeline in minutes on a CPU: smoke-sized legs of one iteration, tiny "
                   "evaluations (a test of the machinery, not of learning)",
                   ("--smoke", "--nworld", "4", "--runner.steps-per-env", "8", "--ppo.num-mini-batches", "2",
                    "--dagger.buffer-size", "64", "--dagger.mini-batch-size", "16", "--dagger.num-mini-batches", "2",
                    *TEACHER_CONTROL), {}, 64.0,
                   gate_eval=EvalSize(8.0, 1, 0.4), final_eval=EvalSize(8.0, 1, 0.4), chase_eval=EvalSize(1.0, 2, 0.4),
                   cost_limit=LimitSize(2, 0.4, (0,)), deploy_trials=1, deploy_episode_s=0.4, leg_iterations=1, reserve_minutes=0.0),
}


def graph(preset: Preset) -> str:
    """The step table as text (`python -m warpkick.pipeline graph`): per step, in the table's order, what it
    reads and writes, its gate and budget, the options it adds and the shipped result that satisfies it."""
    header = (f"The pipeline's steps (preset {preset.name}): `run` does the first one whose inputs are done; "
              f"<shipped> is --shipped (default {SHIPPED}/), outputs are in the state folder")
    lines = [header, ""]
    for step in pipeline_steps():
        what = f"train {step.stage}{f' by {step.algorithm}' if step.algorithm else ''}" if step.trains else step.kind
        lines.append(f"{step.name}: {what}{' (side branch)' if step.side_branch else ''}")
        shipped = [f"<shipped>/{name}/" for name in step.shipped_reads]
        lines.append(f"  inputs: {', '.join([*step.inputs, *shipped]) or '-'}")
        lines.append(f"  outputs: {', '.join(step.outputs)}")
        if step.trains:
            gate = step.gate
            lines.append("  gate: " + (f"{gate.metric} >= {gate.at_least:g} on the {gate.protocol} protocol "
                                       f"({gate.source})" if gate else "none: it trains its whole budget"))
            lines.append(f"  budget: {preset.budget(step.name):,.0f} env steps")
        if step.overrides:
            lines.append(f"  options: {' '.join(step.overrides)}")
        if step.shipped:
            lines.append(f"  shipped result: <shipped>/{step.shipped}/checkpoint.pt, where present, is its result "
                         "(not trained here)")
    return "\n".join(lines) + "\n"
