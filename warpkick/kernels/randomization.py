"""Domain randomization: per-world model parameters, per-episode parameters and trunk pushes.

- `randomize_model` (once, at env construction) writes every world's model fields: link masses
  (inertia scaled with them) and CoMs, joint friction, foot-floor and ball friction, ball mass. The
  physics backend then puts them into its worlds and recomputes the derived constants (MuJoCo's
  `set_const`).
- `sample_actuation` (at each reset) draws what varies per episode: PD gain scales, actuation delay
  and the push schedule's phase.
- `apply_push` (every control step) writes the trunk push: a force N(0, s_f) per horizontal axis and
  a torque N(0, s_t) per axis, held for `duration` steps every `interval` steps.
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING, Protocol

import numpy as np
import warp as wp

from warpkick.kernels.random import (
    STREAM_MODEL,
    STREAM_PUSH,
    STREAM_WORLD_PARAMS,
    normal,
    rng_key,
    uniform,
    uniform_range,
)
from warpkick.kernels.types import NUM_JOINTS, Actuation, Clock, Pushes, RobotModel, WorldParams, vecj

if TYPE_CHECKING:
    import mujoco

BODY_DRAWS = 4  # mass scale + 3 CoM offsets per body
DOF_DRAW_BASE = 1 << 12
PAIR_DRAW_BASE = 1 << 13


@wp.struct
class ModelRanges:
    trunk_mass_scale: wp.vec2
    link_mass_scale: wp.vec2
    trunk_com_offset: wp.vec2
    link_com_offset: wp.vec2
    joint_friction: wp.vec2
    foot_friction_scale: wp.vec2
    ball_mass_scale: wp.vec2
    ball_friction_scale: wp.vec2


@wp.kernel
def randomize_model(
    # Model (nominal values):
    body_mass0: wp.array(dtype=float),
    body_ipos0: wp.array(dtype=wp.vec3),
    body_inertia0: wp.array(dtype=wp.vec3),
    pair_friction0: wp.array(dtype=wp.types.vector(length=5, dtype=float)),
    robot_dofs: wp.array(dtype=int),
    foot_pairs: wp.array(dtype=int),
    ball_pairs: wp.array(dtype=int),
    trunk_body: int,
    ball_body: int,
    # In:
    seed: int,
    ranges: ModelRanges,
    # Out (batched model fields):
    body_mass: wp.array2d(dtype=float),
    body_ipos: wp.array2d(dtype=wp.vec3),
    body_inertia: wp.array2d(dtype=wp.vec3),
    dof_frictionloss: wp.array2d(dtype=float),
    pair_friction: wp.array2d(dtype=wp.types.vector(length=5, dtype=float)),
    # Out (what the privileged observation reports):
    trunk_mass_scale: wp.array(dtype=float),
    trunk_com_offset: wp.array(dtype=wp.vec3),
    ball_mass: wp.array(dtype=float),
    ball_friction: wp.array(dtype=float),
):
    w = wp.tid()
    key = rng_key(seed, STREAM_MODEL, 0, w)
    for b in range(1, body_mass0.shape[0]):
        i = BODY_DRAWS * b
        mass_range = ranges.link_mass_scale
        com_range = ranges.link_com_offset
        if b == trunk_body:
            mass_range = ranges.trunk_mass_scale
            com_range = ranges.trunk_com_offset
        elif b == ball_body:
            mass_range = ranges.ball_mass_scale
            com_range = wp.vec2(0.0, 0.0)
        scale = uniform_range(key, i, mass_range[0], mass_range[1])
        offset = wp.vec3(uniform_range(key, i + 1, com_range[0], com_range[1]),
                         uniform_range(key, i + 2, com_range[0], com_range[1]),
                         uniform_range(key, i + 3, com_range[0], com_range[1]))
        body_mass[w, b] = scale * body_mass0[b]
        body_inertia[w, b] = scale * body_inertia0[b]
        body_ipos[w, b] = body_ipos0[b] + offset
        if b == trunk_body:
            trunk_mass_scale[w] = scale
            trunk_com_offset[w] = offset
        if b == ball_body:
            ball_mass[w] = scale * body_mass0[b]
    for k in range(robot_dofs.shape[0]):
        dof_frictionloss[w, robot_dofs[k]] = uniform_range(
            key, DOF_DRAW_BASE + k, ranges.joint_friction[0], ranges.joint_friction[1])
    foot_scale = uniform_range(key, PAIR_DRAW_BASE, ranges.foot_friction_scale[0], ranges.foot_friction_scale[1])
    ball_scale = uniform_range(key, PAIR_DRAW_BASE + 1, ranges.ball_friction_scale[0], ranges.ball_friction_scale[1])
    for k in range(foot_pairs.shape[0]):
        f = pair_friction0[foot_pairs[k]]
        f[0] = foot_scale * f[0]
        f[1] = foot_scale * f[1]
        pair_friction[w, foot_pairs[k]] = f
    for k in range(ball_pairs.shape[0]):
        f = pair_friction0[ball_pairs[k]]
        f[0] = ball_scale * f[0]
        f[1] = ball_scale * f[1]
        pair_friction[w, ball_pairs[k]] = f
    ball_friction[w] = ball_scale * pair_friction0[ball_pairs[0]][0]


class ModelFields(Protocol):
    """The per-world model fields `randomize_model` writes: an MJWarp `Model` batched over these, or
    arrays of the same names and shapes (nworld, ...) that a backend copies into its worlds' models."""

    body_mass: wp.array
    body_ipos: wp.array
    body_inertia: wp.array
    dof_frictionloss: wp.array
    pair_friction: wp.array


@wp.struct
class ActuationRanges:
    kp_scale: wp.vec2
    kd_scale: wp.vec2
    delay_substeps: wp.vec2i
    push_interval_steps: int


@wp.kernel
def sample_actuation(
    # Model:
    kp0: vecj,
    kd0: vecj,
    # In:
    seed: int,
    counter: wp.array(dtype=int),
    reset: wp.array(dtype=bool),
    ranges: ActuationRanges,
    randomize: int,
    # Out:
    kp: wp.array(dtype=vecj),
    kd: wp.array(dtype=vecj),
    delay_substeps: wp.array(dtype=int),
    push_phase: wp.array(dtype=int),
):
    """Per-episode actuation delay, PD gains and push phase. The delay is drawn from its range always:
    it is part of the control a policy was trained with, not a randomization, so an evaluation without
    randomization keeps it. With `randomize` = 0 the gains are nominal and pushes start at the first step."""
    w = wp.tid()
    if not reset[w]:
        return
    key = rng_key(seed, STREAM_WORLD_PARAMS, counter[0], w)
    p = kp0
    d = kd0
    span = ranges.delay_substeps[1] - ranges.delay_substeps[0] + 1
    delay = ranges.delay_substeps[0] + wp.min(int(uniform(key, 2 * NUM_JOINTS) * float(span)), span - 1)
    phase = int(0)
    if randomize != 0:
        for j in range(NUM_JOINTS):
            p[j] = kp0[j] * uniform_range(key, j, ranges.kp_scale[0], ranges.kp_scale[1])
            d[j] = kd0[j] * uniform_range(key, NUM_JOINTS + j, ranges.kd_scale[0], ranges.kd_scale[1])
        n = wp.max(ranges.push_interval_steps, 1)
        phase = wp.min(int(uniform(key, 2 * NUM_JOINTS + 1) * float(n)), n - 1)
    kp[w] = p
    kd[w] = d
    delay_substeps[w] = delay
    push_phase[w] = phase


@wp.kernel
def apply_push(
    # In:
    seed: int,
    counter: wp.array(dtype=int),
    episode_step: wp.array(dtype=int),
    push_phase: wp.array(dtype=int),
    interval_steps: int,
    duration_steps: int,
    force_std: float,
    torque_std: float,
    # In/Out:
    push_force: wp.array(dtype=wp.vec3),
    push_torque: wp.array(dtype=wp.vec3),
):
    w = wp.tid()
    if interval_steps <= 0:
        return
    t = (episode_step[w] + push_phase[w]) % interval_steps
    if t == 0:
        key = rng_key(seed, STREAM_PUSH, counter[0], w)
        push_force[w] = force_std * wp.vec3(normal(key, 0), normal(key, 1), 0.0)
        push_torque[w] = torque_std * wp.vec3(normal(key, 2), normal(key, 3), normal(key, 4))
    if t >= duration_steps:
        push_force[w] = wp.vec3(0.0)
        push_torque[w] = wp.vec3(0.0)


# --- launchers --------------------------------------------------------------------------------------

_vec5 = wp.types.vector(length=5, dtype=float)


@dataclasses.dataclass(frozen=True)
class PushParams:
    """The trunk pushes' schedule and size."""

    interval_steps: int
    """A push starts every this many control steps, per world phase-shifted (0: no pushes)."""
    duration_steps: int
    force_std: float
    """[N], per horizontal axis."""
    torque_std: float
    """[N m], per axis."""


def randomize_worlds(mjm: mujoco.MjModel, m: RobotModel, foot_pairs: np.ndarray, ball_pairs: np.ndarray,
                     model: ModelFields, ranges: ModelRanges, seed: int, world: WorldParams) -> None:
    """Writes every world's randomized model fields from the nominal `mjm` into `model`'s (nworld, ...)
    arrays (the caller then recomputes the derived constants)."""
    device = world.ball_mass.device
    with wp.ScopedDevice(device):
        wp.launch(randomize_model, dim=world.ball_mass.shape[0], inputs=[
            wp.array(mjm.body_mass, dtype=float), wp.array(mjm.body_ipos, dtype=wp.vec3),
            wp.array(mjm.body_inertia, dtype=wp.vec3), wp.array(mjm.pair_friction, dtype=_vec5), m.joint_dofadr,
            wp.array(foot_pairs, dtype=int), wp.array(ball_pairs, dtype=int), m.trunk_body, m.ball_body, seed, ranges,
        ], outputs=[
            model.body_mass, model.body_ipos, model.body_inertia, model.dof_frictionloss, model.pair_friction,
            world.trunk_mass_scale, world.trunk_com_offset, world.ball_mass, world.ball_friction,
        ])


def sample_episode_actuation(m: RobotModel, mask: wp.array, ranges: ActuationRanges, randomize: bool, seed: int,
                             clock: Clock, a: Actuation, pushes: Pushes) -> None:
    wp.launch(sample_actuation, dim=a.kp.shape[0], device=a.kp.device, inputs=[
        m.kp, m.kd, seed, clock.counter, mask, ranges, int(randomize),
    ], outputs=[a.kp, a.kd, a.delay_substeps, pushes.push_phase])


def push_trunk(p: PushParams, seed: int, clock: Clock, pushes: Pushes) -> None:
    """This step's trunk push, into `pushes` (the physics backend applies it)."""
    wp.launch(apply_push, dim=pushes.push_phase.shape[0], device=pushes.push_phase.device, inputs=[
        seed, clock.counter, clock.episode_step, pushes.push_phase, p.interval_steps, p.duration_steps, p.force_std,
        p.torque_std,
    ], outputs=[pushes.push_force, pushes.push_torque])
