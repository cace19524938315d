"""The paper's pipeline as data: its training steps read from the stage registry, its gates, budgets and
the evaluations after them, and the presets that size it for a GPU, a CPU or a test.

Training steps (`training_steps`) follow the registry (`warpkick.stages`): the stage without a warm
start or teacher is the shipped root (`checkpoints/<stage>/`); every other stage trains from the step
of the stage it reads, its `init_from` or, for a taught stage, each of its teachers (the kick teacher's
student is the main line, the shipped root's a side branch); a stage with ablation methods
(`eval.ablation.ROWS`: N-P3O, PPO-1.0, PPO-1.5 for adapt) trains one step per method, and a constrained
stage (algorithm np3o) waits for its cost limit, measured at the std of the student it adapts. A stage
that refines a student (`practises`) also refines the side branch's students, each in its teacher's task
(`chase-adapt-np3o`, ...: no gate, the same budget for every method). A step trains in legs until its
gate holds or its budget of env steps is spent; a side branch's student that the project ships
(`checkpoints/chase-student/`) is taken as its step's result instead of being trained again. After them:
the ablation tables (the 9 x 9 grid, every policy on the same trials), the real-world protocol, and the
final student through the deploy runtime; on the side branch, the student's chase evaluation and deploy
run, its cost limit, its ablation (the chase protocol's trials) and its N-P3O student through the deploy
runtime.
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


@dataclasses.dataclass(frozen=True)
class TrainStep:
    name: str
    stage: str
    source: str
    """The step whose best checkpoint this one starts from (`--init`) or learns from (`--teacher`), or
    `shipped:<stage>` for the shipped root."""
    cost_coefficient: float | None = None
    """The method of an ablation row (`np3o.cost_coefficient`; None: N-P3O, or a stage without methods)."""
    gate: Gate | None = None
    side_branch: bool = False
    after: tuple[str, ...] = ()
    """Other steps it needs done first: the cost limit an N-P3O stage's constraint is set from."""
    task: str = ""
    """The teacher's stage whose task a student or its adaptation practises ('': a teacher's own)."""
    shipped: str = ""
    """A shipped checkpoint (`checkpoints/<shipped>/checkpoint.pt`) that, where present, is this step's
    result: the pipeline takes it instead of training (a side branch's trained student)."""

    @property
    def taught(self) -> bool:
        return bool(stages.stage(self.stage).teachers)

    @property
    def overrides(self) -> tuple[str, ...]:
        """This step's options beside the preset's."""
        return () if self.cost_coefficient is None else ("--np3o.cost-coefficient", f"{self.cost_coefficient:g}")


COST_LIMIT = "cost-limit"
"""The step that measures h for the constrained stage's students (`python -m warpkick.eval.cost_limit`):
the chase gait in the adapt env, sampled at the std of the student to adapt, which the stage checks;
a side branch's is `<task>-cost-limit`."""


def cost_limit_step(step: TrainStep) -> str | None:
    """The cost-limit step whose h constrains `step` (None: an unconstrained step)."""
    return next((name for name in step.after if name.endswith(COST_LIMIT)), None)


@dataclasses.dataclass(frozen=True)
class EvalStep:
    name: str
    kind: Literal["cost-limit", "ablation", "real", "chase", "deploy-real", "deploy-chase"]
    needs: tuple[str, ...]
    """The training steps whose best checkpoints it evaluates (the first is the policy of a deploy step)."""
    side_branch: bool = False
    task: str = "kick"
    """An ablation's task (`eval.ablation --task`)."""


GATES = {
    "kick": Gate("success_rate", 0.811, "grid", "the paper's kick teacher, 81.1 %"),
    "distill@kick": Gate("success_rate", 0.523, "grid", "the paper's student before adaptation, 52.3 %"),
    "distill@chase": Gate("reach_10s", 0.90, "chase", "the chase student's issue: reach within 10 s >= 90 %"),
    "adapt@np3o": Gate("success_rate", 0.795, "grid", "the paper's student after adaptation, 79.5 %"),
}
"""Default gates by stage (a taught stage by its teacher's stage, adapt by method); a step without one
trains its whole budget (PPO-1.0 / PPO-1.5: measured beside N-P3O, whatever they reach)."""


def _method_name(cost_coefficient: float | None) -> str:
    return "np3o" if cost_coefficient is None else f"ppo-{cost_coefficient:.1f}"


def training_steps() -> tuple[TrainStep, ...]:
    """Every training step, in the order its inputs allow (see the module docstring)."""
    root = next(name for name, s in stages.STAGES.items() if s.init_from is None and not s.teachers)
    step_of = {root: f"shipped:{root}"}  # stage -> the main line's step that trains it
    side_of: dict[str, list[TrainStep]] = {}  # stage -> its side branch's steps (students of other teachers)
    steps: list[TrainStep] = []
    for name, stage in stages.STAGES.items():
        if name == root:
            continue
        if stage.teachers:
            for teacher in reversed(stage.teachers):  # the last teacher (trained here) is the main line
                main = teacher != root or len(stage.teachers) == 1
                step = TrainStep(f"{teacher}-student", name, step_of[teacher], gate=GATES.get(f"{name}@{teacher}"),
                                 side_branch=not main, task=teacher, shipped="" if main else f"{teacher}-student")
                steps.append(step)
                if main:
                    step_of[name] = step.name
                else:
                    side_of.setdefault(name, []).append(step)
            continue
        methods = [r.cost_coefficient for r in ROWS if r.stage == name] or [None]
        constrained = stage.algorithm == "np3o"
        for coefficient in methods:
            method = _method_name(coefficient) if len(methods) > 1 else ""
            step = TrainStep(f"{name}-{method}" if method else f"{name}-teacher", name, step_of[stage.init_from],
                             coefficient, GATES.get(f"{name}@{method}" if method else name),
                             after=(COST_LIMIT,) if constrained else ())
            steps.append(step)
            if coefficient is None:
                step_of[name] = step.name
        for student in side_of.get(stage.init_from, []) if stage.practises else []:
            for coefficient in methods:
                method = _method_name(coefficient) if len(methods) > 1 else "teacher"
                steps.append(TrainStep(f"{student.task}-{name}-{method}", name, student.name, coefficient,
                                       side_branch=True, task=student.task,
                                       after=(f"{student.task}-{COST_LIMIT}",) if constrained else ()))
    return tuple(steps)


def eval_steps(train: tuple[TrainStep, ...]) -> tuple[EvalStep, ...]:
    """The evaluations after training: the ablation tables and the real-world protocol of the main line,
    the final student through the deploy runtime; the side branch's student's chase evaluation and deploy
    run, then its adaptations' cost limit, ablation and N-P3O student through the deploy runtime."""
    by_stage = {}
    for step in train:
        if not step.side_branch:
            by_stage.setdefault(step.stage, []).append(step.name)
    rows = [step for r in ROWS for step in by_stage.get(row_stage(r, "kick"), [])]
    final = next(s.name for s in train if s.stage == ROWS[0].stage and s.cost_coefficient is None)
    teacher = next(s.name for s in train if not s.taught and not stages.stage(s.stage).noisy_perception)
    constrained = next(s for s in train if COST_LIMIT in s.after)
    out = [EvalStep(COST_LIMIT, "cost-limit", (constrained.source,)),
           EvalStep("ablation", "ablation", tuple(dict.fromkeys(rows))),
           EvalStep("real-world", "real", (final, teacher)),
           EvalStep("deploy", "deploy-real", (final,))]
    for step in train:
        if step.side_branch and step.taught:
            out += [EvalStep(f"{step.name}-eval", "chase", (step.name,), side_branch=True, task=step.task),
                    EvalStep(f"{step.name}-deploy", "deploy-chase", (step.name,), side_branch=True, task=step.task)]
    adapted = [s for s in train if s.side_branch and not s.taught]
    for task in dict.fromkeys(s.task for s in adapted):
        methods = [s for s in adapted if s.task == task]
        student = methods[0].source
        out.append(EvalStep(f"{task}-{COST_LIMIT}", "cost-limit", (student,), side_branch=True, task=task))
        out.append(EvalStep(f"{task}-ablation", "ablation", (*(s.name for s in methods), student), side_branch=True,
                            task=task))
        final = next(s.name for s in methods if s.cost_coefficient is None)
        out.append(EvalStep(f"{final}-deploy", "deploy-chase", (final,), side_branch=True, task=task))
    return tuple(out)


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
