"""The training stages, one registration each: `chase` -> `kick` -> `distill` -> `adapt`.

A `Stage` is everything that makes a stage itself: what it trains, its algorithm (a name of
`warpkick.learn.algorithms.ALGORITHMS`), what each of its networks reads (observation groups of
`kernels/observations.py`; the actor's group makes its policy a teacher's MLP or a student's history
network), its reward weights (per second, by term name of `kernels/rewards.REWARD_TABLE`), its config
defaults (overrides of `config.StageConfig`'s fields), the stage whose checkpoints warm-start it, the
stages that may teach it and what a run takes from the checkpoint it starts from (`Inheritance`),
named variants of its design and the evaluation that measures its task. Adding a stage is adding an
entry to `STAGES`: every other module asks this table, and an unknown stage, term, group or field is
an error here, never a fallback. `default_config(name, device, smoke)` is a stage's config: the
`StageConfig` defaults, the stage's overrides and the device's sizing (`config.sized`).

A stage with `teachers` learns from a teacher's checkpoint (`--teacher`): `distill` from a `chase` or a
`kick` teacher. It practises its teacher's task: its run takes the teacher's task and control from that
checkpoint (its `Inheritance`), and its `reward_weights` are None, meaning its teacher's stage's (which
its config records in `dagger.task`). A chase student thus runs the chase task and logs chase
rewards, a kick student the kick ones; a teacher of another stage is refused. `adapt` refines a student of
either teacher the same way (`practises`): a chase student in the chase task, a kick student in the kick
task, each with the stage's smaller pushes, its constraint and its cost limit measured for that task.
`kick` warm-starts from a teacher's gait (`--init`, required) and takes that gait's physics and control
(dt, substeps, actuation delay), under which alone it walks.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Mapping
from pathlib import Path
from typing import Literal

import numpy as np

from warpkick import config
from warpkick.config import COST_LIMIT_RECORD, RECORDS, ROBOT_PERCEPTION, StageConfig
from warpkick.kernels import observations, rewards

RUN_SIM_FIELDS = ("sim.nworld", "sim.device", "sim.backend", "sim.threads", "sim.graph", "sim.self_collisions",
                  "sim.robot_mjcf")
"""The sim fields that stay a run's own whatever it inherits: how many worlds, where, how it is launched,
and the robot's body (its self-contacts, its model file): a run trains on the body the robot has, also
from a checkpoint trained on another."""


@dataclasses.dataclass(frozen=True)
class Inheritance:
    """What a run of a stage takes from the checkpoint it starts from, as its defaults (options given on
    the command line still override them): a policy's weights mean something only with the robot, task
    and control it was trained with."""

    option: Literal["teacher", "init"]
    """`--teacher` (the policy it learns from; recorded in `dagger.teacher` and `dagger.task`) or
    `--init` (the policy it refines; recorded in `runner.init`)."""
    needs: str
    """What the stage does with that checkpoint, for the messages ('learns from a teacher')."""
    takes: tuple[str, ...]
    """Config sections ('task') and fields ('dagger.task') taken from the checkpoint's config."""
    keeps: tuple[str, ...] = RUN_SIM_FIELDS
    """Fields of those sections that stay the stage's own."""
    requires: Mapping[str, tuple[object, ...]] = dataclasses.field(default_factory=dict)
    """Values the checkpoint's config must have one of ('dagger.task': ('chase', 'kick'))."""


@dataclasses.dataclass(frozen=True)
class Measured:
    """A default read from a measured record when a config is built (`record[key]`), the record chosen by
    the value of the config's field `by` (its task's stage: `records[cfg.dagger.task]`); while
    there is no record for it the field keeps the config's own default. A run that inherits the field
    `by` from its checkpoint reads the record of the inherited value (`common.inherit`)."""

    records: Mapping[str, Path]
    key: str
    by: str = "dagger.task"

    def record(self, cfg: StageConfig) -> Path | None:
        section, _, field = self.by.partition(".")
        return self.records.get(getattr(getattr(cfg, section), field))


@dataclasses.dataclass(frozen=True)
class Stage:
    name: str
    summary: str
    algorithm: str
    """A name of `warpkick.learn.algorithms.ALGORITHMS`."""
    observations: Mapping[str, str]
    """Network -> the observation group it reads (`observations.GROUPS`); `actor` is the policy."""
    reward_weights: Mapping[str, float] | None
    """Term name -> weight per second (a term not named weighs 0); None: its teacher's stage's, or the
    practised stage's (`practises`)."""
    defaults: Mapping[str, object] = dataclasses.field(default_factory=dict)
    """'section.field' -> this stage's default, over `StageConfig`'s (a `Measured` one is read from its record)."""
    init_from: str | None = None
    """The stage whose checkpoint warm-starts this one (`--init`)."""
    teachers: tuple[str, ...] = ()
    """The stages whose checkpoints may teach this one (`--teacher`); it then runs their task."""
    inherits: Inheritance | None = None
    """What a run takes from the checkpoint it starts from (None: only the warm start's weights)."""
    variants: Mapping[str, tuple[str, ...]] = dataclasses.field(default_factory=dict)
    """Named alternatives of its design as command-line overrides (`default` is the stage as registered):
    the reward landscape (`python -m warpkick.eval.landscape`) scores them, the sweep trains them."""
    evaluation: tuple[str, ...] = ()
    """The `python -m warpkick.eval` options that measure its task (empty: its teacher's stage's)."""
    practises: tuple[str, ...] = ()
    """For a stage without weights of its own that learns from no teacher: the stages whose task a run
    may practise, the one its config's `dagger.task` names (adapt: its student's teacher's)."""
    baselines: tuple[str, ...] = ()
    """Other algorithms a run of it may train with (`--algorithm`), the ones its ablation compares
    `algorithm` with (adapt: `ppo_fixed`, PPO with the regularization at a fixed coefficient)."""

    def __post_init__(self):
        if self.reward_weights is None and not (self.teachers or self.practises):
            raise ValueError(f"stage {self.name!r} scores with its teacher's reward weights but names no teachers")
        unknown = sorted(set(self.reward_weights or {}) - set(rewards.TERM_NAMES))
        if unknown:
            raise ValueError(f"stage {self.name!r}: unknown reward terms {unknown}; the table has "
                             f"{', '.join(rewards.TERM_NAMES)}")
        unknown = sorted(set(self.observations.values()) - set(observations.GROUPS))
        if unknown:
            raise ValueError(f"stage {self.name!r}: unknown observation groups {unknown}; the env writes "
                             f"{', '.join(observations.GROUPS)}")
        if "actor" not in self.observations:
            raise ValueError(f"stage {self.name!r} names no `actor` observation group: its policy would read nothing")
        config.with_fields(StageConfig(), {k: v for k, v in self.defaults.items() if not isinstance(v, Measured)})

    @property
    def noisy_perception(self) -> bool:
        """Whether its policy sees the perceived ball and goal (a student) rather than the true ones."""
        return self.observations["actor"] != "teacher"

    @property
    def warm_starts(self) -> tuple[str, ...]:
        """Stages whose checkpoints may initialise this one: its `init_from` and itself."""
        return (self.name,) if self.init_from is None else (self.init_from, self.name)

    @property
    def variant_names(self) -> tuple[str, ...]:
        return ("default", *self.variants)

    def variant(self, name: str) -> tuple[str, ...]:
        """A named variant's overrides (`default`: none); an unknown name is an error."""
        if name not in self.variant_names:
            raise ValueError(f"unknown {self.name} variant {name!r}; known: {', '.join(self.variant_names)}")
        return self.variants.get(name, ())

    def algorithm_of(self, cfg: StageConfig) -> str:
        """The algorithm a run of `cfg` trains with: its `algorithm`, '' for the stage's own; one that is
        neither the stage's nor a baseline is an error."""
        name = cfg.algorithm or self.algorithm
        if name not in (self.algorithm, *self.baselines):
            raise ValueError(f"stage {self.name!r} trains with {' or '.join((self.algorithm, *self.baselines))}, not "
                             f"--algorithm {name}")
        return name

    def reads(self, group: str) -> bool:
        """Whether a network of this stage (or its teacher's policy) reads the observation group `group`."""
        return group in self.observations.values()

    def scoring_stage(self, task: str = "") -> Stage:
        """The stage whose reward weights and evaluation it uses: itself, or the stage whose task it
        practises, a taught stage's teacher's (`teachers`) or a refined student's teacher's (`practises`)."""
        if self.reward_weights is not None:
            return self
        allowed = self.teachers or self.practises
        if task not in allowed:
            raise ValueError(f"stage {self.name!r} scores with its teacher's reward weights, and its teacher is a "
                             f"{' or '.join(map(repr, allowed))} checkpoint, not {task or 'unset'!r}")
        return stage(task).scoring_stage()


CHASE_WEIGHTS = {
    # task
    "chase_lin_vel": 2.0, "chase_ang_vel": 2.0, "feet_swing": 3.0, "arm_swing": 1.0, "head_tracking_ball": 1.0,
    # regularization
    "survival": 1.0, "base_height": -20.0, "orientation": -5.0, "torque": -2e-4, "torque_tiredness": -1e-2,
    "power": -2e-4, "lin_vel_z": -2.0, "ang_vel_xy": -0.2, "joint_velocity": -1e-4, "joint_acceleration": -1e-7,
    "base_acceleration": -1e-4, "action_rate": -1.0, "upper_body_symmetry": -0.5, "joint_pos_limits": -1.0,
    "collision": -1.0, "feet_slip": -0.1, "feet_yaw": -1.0, "feet_roll": -0.1, "feet_distance": -1.0,
}
"""The paper's chase weights (Summary of Reward Functions)."""

# The kick stage keeps the chase gait and tracking weights where the paper's table drops them
# (`PAPER_KICK_WEIGHTS`): under the paper's, the stand its kick design teaches (checkpoints/kick-paper)
# is worth more than walking to the ball, and the tracking terms are too weak to lead round it to the
# kick side (the reward landscape: `python -m warpkick.eval.landscape`, tests/test_landscape.py).
KICK_WEIGHTS = {**CHASE_WEIGHTS, "ball_velocity": 4.0, "feet_yaw": 0.0}
PAPER_KICK_WEIGHTS = {"chase_lin_vel": 0.5, "chase_ang_vel": 0.5, "feet_swing": 0.0, "arm_swing": 0.0}
"""The paper's kick weights where the kick stage's differ (its `paper` variants use them)."""
PAPER_KICK_OVERRIDES = ("--task.reward-weights", *(str(x) for item in PAPER_KICK_WEIGHTS.items() for x in item))

KICK_TASK = {
    "task.robot_annulus": (0.5, 2.0), "task.ball_push_interval_s": 4.0, "task.only_positive_rewards": False,
    "task.approach": "behind_ball", "task.ball_velocity_min": -1.0, "task.ball_velocity_window_s": 2.0,
}
"""The kick task over the chase one (each field's docstring says why); adapt refines the kick student in it."""

ADAPT_TASK_FIELDS = ("task.ball_push_speed",)
"""The task fields that stay the adapt stage's when it takes its student's task: its (smaller) ball pushes.
The layout of its episodes is the student's task's: the kick task's for a kick student, the chase task's
(whose ball is not pushed) for a chase student."""
COST_LIMIT_RECORDS = {"kick": COST_LIMIT_RECORD, "chase": RECORDS / "adapt_cost_limit_chase.json"}
"""The adapt stage's measured cost limit per practised task (`python -m warpkick.eval.cost_limit --task ...`)."""

KICK_WARM_START = {
    # the inherited chase critic is fitted to the kick reward alone for 20 updates, then learns at its own
    # rate: at the policy's KL-ruled one, near its floor after the chase stage, it would hardly move
    "warm_start.critic_warmup_iterations": 20, "ppo.critic_learning_rate": 1e-3,
    # the legs explore at 1.5 x the chase gait's std (a kick is a swing far outside it) and the KL target
    # is doubled, so that the rule lets the rate off its floor (docs/kick.md)
    "warm_start.std_scale": {"legs": 1.5, "waist": 1.0, "arms": 1.0, "head": 1.0}, "ppo.desired_kl": 0.02,
}
"""The kick stage's warm start, the winner of the A/B in benchmarks/results/kick-exploration/ (`explore`)."""
INHERITED = ("--warm-start.critic-warmup-iterations", "0", "--ppo.critic-learning-rate", "0",
             "--warm-start.std-scale.legs", "1", "--ppo.desired-kl", "0.01")
WARM_START_ARMS = {
    "inherited": INHERITED,
    "critic": ("--warm-start.std-scale.legs", "1", "--ppo.desired-kl", "0.01"),
    "explore": (),
}
"""The A/B's arms as variants: `inherited` the chase teacher's std, critic and KL rule as they come (the
stage's default before the A/B), `critic` its critic warm-up and rate alone, `explore` the default."""

TEACHER = {"actor": "teacher", "critic": "teacher"}
GRID = ("--protocol", "grid", "--trials", "50")

STUDENT_DEFAULTS = {
    # the perception the deploy stack delivers, not the paper's noise law: its student scores higher under
    # its own perception and through the deploy runtime (benchmarks/results/kick-student/)
    **{f"perception.{field}": value for field, value in ROBOT_PERCEPTION.items()},
    # a slower hand-over from the teacher and a buffer of 40 iterations, the head's error (a ball the student
    # may not see) weighted down (the same A/B)
    "dagger.beta_anneal_iterations": 150, "dagger.buffer_size": 3932160, "dagger.loss_weights": {"head": 0.25},
}
"""The distill stage's student settings: the winner of the kick-student A/B (issue 38)."""

TEACHER_PRECISION, STUDENT_PRECISION = "tf32", "bf16"
"""The GPU update's arithmetic (`runner.update_precision`) that trained fastest for the teachers' MLPs and
the students' history network, with the same results (benchmarks/RESULTS.md); a CPU's is fp32."""

STAGES: dict[str, Stage] = {s.name: s for s in (
    Stage("chase", "teacher: walk fast to the ball from 0.5-4 m away", "ppo", TEACHER, CHASE_WEIGHTS,
          {"runner.update_precision": TEACHER_PRECISION}, evaluation=("--protocol", "chase", "--episode-s", "10", "--trials", "256")),
    Stage("kick", "teacher, from chase: directional kicks, continual kick cycles", "ppo", TEACHER, KICK_WEIGHTS,
          {**KICK_TASK, **KICK_WARM_START, "runner.iterations": 3000, "runner.update_precision": TEACHER_PRECISION},
          init_from="chase", evaluation=GRID,
          # the gait it starts from walks only under the physics and control it learned: the chase
          # teacher's dt, substeps and actuation delay
          inherits=Inheritance("init", "warm-starts from a teacher's gait", ("control", "sim")), variants={
              "paper": ("--task.only-positive-rewards", "--task.approach", "ball", "--task.ball-velocity-min", "None",
                        "--task.ball-velocity-window-s", "0", *PAPER_KICK_OVERRIDES),
              "paper-weights": PAPER_KICK_OVERRIDES,
              "clipped": ("--task.only-positive-rewards",),
              "ball-target": ("--task.approach", "ball"),
              "unbounded": ("--task.ball-velocity-min", "None"),
              "no-window": ("--task.ball-velocity-window-s", "0"),
              "gamma-995": ("--ppo.gamma", "0.995"),
              **WARM_START_ARMS,
          }),
    Stage("distill", "student (noisy perception, 50-frame history): imitate a chase or kick teacher", "dagger",
          {"actor": "history", "teacher": "teacher"}, None,
          {"runner.iterations": 1000, "runner.update_precision": STUDENT_PRECISION, **STUDENT_DEFAULTS},
          teachers=("chase", "kick"),
          # the student practises the teacher's task with its domain randomization, control and physics, so
          # that the teacher's labels are actions for the robot it learned to drive
          inherits=Inheritance("teacher", "learns from a teacher", ("scene", "control", "randomization", "task", "sim"))),
    Stage("adapt", "student, from distill: refine under noise in its teacher's task; smooth, efficient motion "
          "(constrained)", "np3o", {"actor": "history", "critic": "teacher"}, None, {
              # the main line's student (a kick student) until --init names one: its task is then the student's
              **KICK_TASK, "dagger.task": "kick", "runner.update_precision": STUDENT_PRECISION,
              # "smaller perturbations to the robot and ball" (paper, Student Adaptation): half the kick
              # stage's pushes and ball pushes (it gives no values)
              "randomization.push_force_std": 5.0, "randomization.push_torque_std": 1.0, "task.ball_push_speed": 0.05,
              # a fine-tune: Adam's first steps at the teachers' rate would move the distilled student far
              # before the KL rule can lower the rate (docs/adaptation.md)
              "ppo.learning_rate": 1e-4,
              # the critics are new: fitted alone first, then at their own rate beside the student's
              "warm_start.critic_warmup_iterations": 50, "ppo.critic_learning_rate": 1e-3,
              # the student explores at its teacher's std, as one distilled with dagger.copy_teacher_std does
              # (one distilled before it would spend the cost limit on exploration noise: docs/adaptation.md)
              "warm_start.std_of": "teacher",
              "np3o.cost_limit": Measured(COST_LIMIT_RECORDS, "limit"),
              "np3o.cost_limit_source": Measured(COST_LIMIT_RECORDS, "source"),
          }, init_from="distill", practises=("chase", "kick"), baselines=("ppo_fixed",),
          # the student's weights mean something only with the robot, perception and network it was
          # distilled with, and it imitated a policy for its teacher's reward (task, commands, shaping, weight
          # overrides): refining it under another would first unteach it. How the ball is disturbed and the
          # domain randomization stay the stage's, as the paper adapts under them.
          inherits=Inheritance("init", "refines a distilled student", (
              "scene", "control", "perception", "student", "task", "sim", "dagger.task"),
              (*RUN_SIM_FIELDS, *ADAPT_TASK_FIELDS), {"dagger.task": ("chase", "kick")})),
)}


def stage(name: str) -> Stage:
    """The stage of that name, or a ValueError that lists them."""
    if name not in STAGES:
        raise ValueError(f"unknown stage {name!r}; stages: {', '.join(STAGES)}")
    return STAGES[name]


def measured_defaults(cfg: StageConfig) -> dict[str, object]:
    """The `Measured` defaults of `cfg`'s stage, read from the records that `cfg` selects; a field whose
    record does not exist gets `StageConfig`'s own default (a cost limit of another task is never kept)."""
    out = {}
    for name, value in stage(cfg.stage).defaults.items():
        if isinstance(value, Measured):
            record = value.record(cfg)
            section, _, field = name.partition(".")
            out[name] = (json.loads(record.read_text())[value.key] if record is not None and record.is_file()
                         else getattr(getattr(StageConfig(), section), field))
    return out


def measured_record(cfg: StageConfig, name: str) -> Path | None:
    """The record a `Measured` default `name` ('np3o.cost_limit') of `cfg`'s stage is read from for `cfg`."""
    value = stage(cfg.stage).defaults.get(name)
    return value.record(cfg) if isinstance(value, Measured) else None


def default_config(name: str, device: str = "cuda", smoke: bool = False) -> StageConfig:
    """The default config of a stage: full size on CUDA; on a CPU a training configuration for the C MuJoCo
    backend; with `smoke` the tiny one that checks in a minute that everything runs (the tests')."""
    fixed = {k: v for k, v in stage(name).defaults.items() if not isinstance(v, Measured)}
    cfg = config.with_fields(StageConfig(stage=name), fixed)
    return config.sized(config.with_fields(cfg, measured_defaults(cfg)), device, smoke)


def variant_config(name: str, variant: str, device: str = "cuda") -> StageConfig:
    """A named variant of a stage's defaults (`Stage.variants`); an unknown name is an error."""
    return config.apply_overrides(default_config(name, device), stage(name).variant(variant))


def step_weights(cfg: StageConfig, overrides: Mapping[str, float] | None = None) -> np.ndarray:
    """The per-step reward weights w dt a config's env scores with: its stage's (a taught stage's teacher's
    stage's), with `overrides` by name (default: the config's own `task.reward_weights`)."""
    weights = stage(cfg.stage).scoring_stage(cfg.dagger.task).reward_weights
    return rewards.step_weights(weights, cfg.sim.control_dt, cfg.task.reward_weights if overrides is None else overrides)


def reward_table_markdown() -> str:
    """The reward table with the weights of every stage that has its own, and the paper's kick weights where
    the kick stage's differ."""
    columns = {name: {term: s.reward_weights.get(term, 0.0) for term in rewards.TERM_NAMES}
               for name, s in STAGES.items() if s.reward_weights is not None}
    columns["kick (paper)"] = PAPER_KICK_WEIGHTS
    return rewards.markdown_table(columns)


def validate(cfg: StageConfig) -> None:
    """Refuse `config.field_problems` and what the stage registry refuses: unknown reward terms, a teacher
    given to a stage that learns by itself."""
    problems = config.field_problems(cfg)
    unknown = sorted(set(cfg.task.reward_weights) - set(rewards.TERM_NAMES))
    if unknown:
        problems.append(f"unknown reward terms {unknown} in task.reward_weights; the table has: "
                        f"{', '.join(rewards.TERM_NAMES)}")
    if cfg.stage not in STAGES:
        problems.append(f"unknown stage {cfg.stage!r}; stages: {', '.join(STAGES)}")
    elif cfg.dagger.teacher and not stage(cfg.stage).teachers:
        taught = ", ".join(name for name, s in STAGES.items() if s.teachers)
        problems.append(f"--teacher is for a stage that learns from a teacher ({taught}); stage {cfg.stage!r} learns "
                        "by itself: leave --teacher out")
    config.refuse(problems)
