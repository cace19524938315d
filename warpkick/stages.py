"""The four training stages as data: `chase` -> `kick` -> `distill` -> `adapt`.

One row per stage: what it trains, the algorithm (`warpkick.learn.algorithms`), the column of the
reward table its env scores with (`kernels/rewards.py`), what each of its networks reads (observation
groups of `kernels/observations.py`), the stage whose checkpoints warm-start it (every stage also
resumes its own), whether its checkpoints can be evaluated (`python -m warpkick.eval`) and whether it
is implemented yet. Every other module asks this table; an unknown stage, column or group is an
error here, never a fallback. A stage's config defaults are `config.stage_config`'s.

A stage with `teachers` learns from a teacher's checkpoint (`--teacher`): `distill` from a `chase` or a
`kick` teacher. It practises its teacher's task: its run takes the teacher's task layout and control
settings from that checkpoint (`learn.teacher.inherit`), and its `reward_column` is None, meaning the
column of the teacher's stage (`scored_column`; its config records that stage). A chase student thus
runs the chase layout and logs chase rewards, a kick student the kick ones; a teacher of another
stage is refused.
"""

from __future__ import annotations

import dataclasses

from warpkick.kernels import observations, rewards


@dataclasses.dataclass(frozen=True)
class Stage:
    name: str
    summary: str
    algorithm: str
    """A name of `warpkick.learn.algorithms.ALGORITHMS`."""
    reward_column: str | None
    """The reward table's weight column the env scores this stage with; None: its teacher's stage's."""
    observations: dict[str, str]
    """Network -> the observation group it reads (`observations.GROUPS`); `actor` is the policy."""
    init_from: str | None
    """The stage whose checkpoint warm-starts this one (`--init`)."""
    evaluable: bool
    implemented: bool
    teachers: tuple[str, ...] = ()
    """The stages whose checkpoints may teach this one (`--teacher`); it then runs their task."""

    def __post_init__(self):
        if self.reward_column is None and not self.teachers:
            raise ValueError(f"stage {self.name!r} scores with its teacher's reward column but names no teachers")
        if self.reward_column is not None and self.reward_column not in rewards.STAGE_COLUMNS:
            raise ValueError(f"stage {self.name!r}: the reward table has no column {self.reward_column!r}; it has "
                             f"{', '.join(rewards.STAGE_COLUMNS)}")
        unknown = sorted(set(self.observations.values()) - set(observations.GROUPS))
        if unknown:
            raise ValueError(f"stage {self.name!r}: unknown observation groups {unknown}; the env writes "
                             f"{', '.join(observations.GROUPS)}")

    @property
    def noisy_perception(self) -> bool:
        """Whether its policy sees the perceived ball and goal (a student) rather than the true ones."""
        return self.observations["actor"] != "teacher"

    def scored_column(self, teacher_stage: str = "") -> str:
        """The reward column its env scores with: its own, or a taught stage's teacher's stage's."""
        if self.reward_column is not None:
            return self.reward_column
        if teacher_stage not in self.teachers:
            raise ValueError(f"stage {self.name!r} scores with its teacher's reward column, and its teacher is a "
                             f"{' or '.join(map(repr, self.teachers))} checkpoint, not {teacher_stage or 'unset'!r}")
        return stage(teacher_stage).scored_column()

    @property
    def warm_starts(self) -> tuple[str, ...]:
        """Stages whose checkpoints may initialise this one: its `init_from` and itself."""
        return (self.name,) if self.init_from is None else (self.init_from, self.name)


TEACHER = {"actor": "teacher", "critic": "teacher"}
STAGES: dict[str, Stage] = {s.name: s for s in (
    Stage("chase", "teacher: walk fast to the ball from 0.5-4 m away", "ppo", "chase", TEACHER, None, True, True),
    Stage("kick", "teacher, from chase: directional kicks, continual kick cycles", "ppo", "kick", TEACHER, "chase",
          True, True),
    Stage("distill", "student (noisy perception, 50-frame history): imitate a chase or kick teacher", "dagger",
          None, {"actor": "history", "teacher": "teacher"}, None, True, True, teachers=("chase", "kick")),
    Stage("adapt", "student, from distill: refine under noise; smooth, efficient motion (constrained)", "np3o",
          "kick", {"actor": "history", "critic": "teacher"}, "distill", True, True),
)}
IMPLEMENTED: tuple[str, ...] = tuple(name for name, s in STAGES.items() if s.implemented)


def stage(name: str) -> Stage:
    """The stage of that name, or a ValueError that lists them."""
    if name not in STAGES:
        raise ValueError(f"unknown stage {name!r}; stages: {', '.join(STAGES)}")
    return STAGES[name]


def trainable(name: str) -> Stage:
    """The stage of that name if it can be trained, or a ValueError that says why not."""
    s = stage(name)
    if not s.implemented:
        raise ValueError(f"stage {name!r} is not implemented yet; available: {', '.join(IMPLEMENTED)}")
    return s


def evaluable() -> tuple[str, ...]:
    """The stages whose checkpoints `python -m warpkick.eval` runs."""
    return tuple(name for name, s in STAGES.items() if s.evaluable and s.implemented)
