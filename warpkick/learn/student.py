"""The student an `adapt` run refines: the settings it takes from the `--init` checkpoint.

`inherit(cfg, path, ckpt)` is what `--stage adapt --init CKPT` does to a run's defaults. The student's
weights mean something only with the robot, perception and network it was distilled with, so those
come from its checkpoint: the scene, control (action scale and clip, actuation delay), physics (dt,
substeps, solver), the perception model, the student network and its frame normalizer. So does the
reward it imitated a policy for: the task section its teacher was trained with (the distill run took
it from the teacher's checkpoint), i.e. the commands, the reward's shaping (approach target,
ball-velocity floor and credit window, the per-step clip, the terms' parameters) and the weight
overrides; refining a student under another reward than its teacher's would first unteach it. Where
the episodes start and how the ball is disturbed (`ADAPT_TASK_FIELDS`) and the domain randomization
stay the adapt stage's (the kick task with smaller perturbations, `config.stage_config`), as the paper
adapts under them. Options given on the command line still override all of it.
"""

from __future__ import annotations

import copy
import dataclasses
from pathlib import Path

from warpkick import stages
from warpkick.config import StageConfig
from warpkick.learn.checkpoint import CheckpointError
from warpkick.learn.resume import saved_config
from warpkick.learn.teacher import RUN_SIM_FIELDS

INHERITED_SECTIONS = ("scene", "control", "perception", "student", "task")
ADAPT_TASK_FIELDS = ("episode_length_s", "ball_region_x", "ball_region_y", "robot_annulus", "replace_annulus",
                     "ball_push_interval_s", "ball_push_speed")
"""The task fields that stay the adapt stage's: the layout of its episodes and its (smaller) ball pushes."""


def inherit(cfg: StageConfig, path: str | Path, ckpt: dict) -> StageConfig:
    """`cfg` with the student's scene, control, physics, perception and network, its frame normalizer's
    setting, its teacher's task but for the adapt stage's layout and ball pushes, and the stage of the
    teacher it imitated."""
    refined = stages.stage(cfg.stage)
    if ckpt["stage"] not in refined.warm_starts:
        raise CheckpointError(f"{path} is a {ckpt['stage']!r} checkpoint; --stage {cfg.stage} refines a student: give "
                              f"--init with a {' or '.join(map(repr, refined.warm_starts))} checkpoint")
    student = saved_config(ckpt)
    if student.dagger.teacher_stage != refined.reward_column:
        raise CheckpointError(f"{path} imitated a {student.dagger.teacher_stage or 'unknown'!r} teacher; --stage "
                              f"{cfg.stage} refines a student of a {refined.reward_column!r} teacher in its task")
    out = copy.deepcopy(cfg)
    for section in INHERITED_SECTIONS:
        setattr(out, section, copy.deepcopy(getattr(student, section)))
    out.sim = dataclasses.replace(student.sim, **{k: getattr(cfg.sim, k) for k in RUN_SIM_FIELDS})
    out.dagger = dataclasses.replace(cfg.dagger, normalize_observations=student.dagger.normalize_observations,
                                     teacher_stage=student.dagger.teacher_stage)
    out.task = dataclasses.replace(out.task, **{k: copy.deepcopy(getattr(cfg.task, k)) for k in ADAPT_TASK_FIELDS})
    out.runner.init = str(path)
    return out
