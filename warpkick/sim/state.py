"""The per-world state of a batched env: the state groups of `warpkick.kernels`, by owner.

Every field is declared once, with its shape, frame and unit, in its group (`kernels/types.py`, and
beside their tables `episode.Episode`, `observations.Observations`, `rewards.Scores`); here the groups
are put together and allocated. The arrays are never replaced after allocation (a captured CUDA graph
keeps their addresses): write into them.
"""

import dataclasses

from warpkick.kernels import episode, observations, rewards
from warpkick.kernels import types as t


@dataclasses.dataclass
class CoreState:
    """Written by the simulation core: actuation, pushes, time, contacts, health, the randomized model."""

    actuation: t.Actuation
    pushes: t.Pushes
    clock: t.Clock
    contacts: t.Contacts
    health: t.Health
    world: t.WorldParams


@dataclasses.dataclass
class TaskState:
    """Written by the striker task: robot, camera and ball in named frames, placements, commands,
    perception, episodes and the observation groups."""

    robot: t.Robot
    camera: t.Camera
    ball: t.Ball
    placement: t.Placement
    commands: t.Commands
    perception: t.Perception
    episode: episode.Episode
    observations: observations.Observations


@dataclasses.dataclass
class ScorerState:
    """One reward design's tracking targets and scores."""

    target: t.ChaseTarget
    scores: rewards.Scores


def allocate(cls, nworld: int, device):
    """A `CoreState`, `TaskState` or `ScorerState` with every group allocated for `nworld` worlds."""
    return cls(*(t.allocate(f.type, nworld, device) for f in dataclasses.fields(cls)))
