"""Physics backends: who steps the worlds' physics, behind the one view the kernels read.

`SimCore` asks a backend (`make`) for the physics of `nworld` worlds and drives it through this
interface; everything else (actuation targets, pushes, rewards, perception, ball logic, resets,
randomization draws) is the same Warp kernels whichever backend runs, reading and writing
`types.PhysicsView`:

- `mujoco_warp` (`mjwarp.MjWarpPhysics`): MJWarp on the Warp device, the whole step one CUDA graph on
  a GPU; the PD law is the Warp kernel `control.pd_torque` before every substep.
- `mujoco` (`cmujoco.CMujocoPhysics`): C MuJoCo on the CPU's cores, one `MjModel` / `MjData` per
  world, stepped by a pool of threads (MuJoCo releases Python's lock while it steps); the PD law is
  each world's actuators (the same law, gains and limits), the view filled from per-substep sensors.

`sim.backend` 'auto' is `mujoco_warp` on CUDA and `mujoco` on a CPU.
"""

from __future__ import annotations

from typing import Protocol

import mujoco
import numpy as np
import warp as wp

from warpkick.config import SimConfig
from warpkick.kernels.health import OverflowBits
from warpkick.kernels.randomization import ModelFields
from warpkick.kernels.types import Actuation, Contacts, PhysicsView, Pushes, RobotModel

BACKENDS = ("mujoco_warp", "mujoco")


class Physics(Protocol):
    """One backend's physics of `nworld` worlds (see the module docstring)."""

    name: str
    view: PhysicsView
    """The state the kernels read and write (Warp arrays on the env's device, never replaced)."""
    overflow_bits: OverflowBits
    """What the bits of `view.overflow` mean."""
    model_fields: ModelFields
    """The per-world model fields that randomization writes (then `set_const`)."""
    skips_idle: bool
    """Whether `idle` spares the idle worlds' physics (else it is a no-op and not worth telling)."""

    def set_const(self) -> None:
        """Put `model_fields` into every world's model and recompute the derived constants."""

    def step(self, actuation: Actuation, pushes: Pushes, contacts: Contacts) -> None:
        """One control step's physics substeps with these targets, gains and delay, and this push:
        then the view, `contacts` (ball touches summed over the substeps), the torque and power."""

    def restart(self, mask: wp.array) -> None:
        """Forget the masked worlds' simulator state (time, forces, warm starts, flags): a reset
        writes their new qpos / qvel next."""

    def settle(self, mask: wp.array, actuation: Actuation) -> None:
        """After a reset wrote the masked worlds' qpos / qvel and drew their episode's gains: their
        frames in the view, and their actuators' gains."""

    def idle(self, worlds: np.ndarray) -> None:
        """A hint: the worlds where `worlds` (bool, nworld) is True are no longer read (an evaluation's finished
        trials), so `step` may leave them as they are (`skips_idle`); a backend that steps every world at the
        same cost (mujoco-warp's kernels) goes on stepping them."""


def resolve_backend(name: str, device: str) -> str:
    """'auto' -> `mujoco_warp` on CUDA, `mujoco` on a CPU; a backend that cannot run on `device` is refused."""
    if name == "auto":
        return "mujoco_warp" if wp.get_device(device).is_cuda else "mujoco"
    if name not in BACKENDS:
        raise ValueError(f"unknown physics backend {name!r}; backends: auto, {', '.join(BACKENDS)}")
    if name == "mujoco" and wp.get_device(device).is_cuda:
        raise ValueError("the mujoco backend steps C MuJoCo on the CPU's cores: run it with --sim.device cpu, or "
                         "use --sim.backend mujoco_warp on a GPU")
    return name


def make(name: str, spec: mujoco.MjSpec, mjm: mujoco.MjModel, mjd: mujoco.MjData, m: RobotModel, sim: SimConfig,
         nworld: int, device: str) -> Physics:
    """The backend `name` (resolved: not 'auto') for `nworld` worlds of the scene `spec` (compiled: `mjm`),
    every world in state `mjd`."""
    if name == "mujoco_warp":
        from warpkick.sim.physics.mjwarp import MjWarpPhysics

        return MjWarpPhysics(mjm, mjd, m, sim, nworld, device)
    from warpkick.sim.physics.cmujoco import CMujocoPhysics

    return CMujocoPhysics(spec, mjd, m, sim, nworld)
