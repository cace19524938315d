"""The `mujoco_warp` backend: MJWarp on the Warp device (a GPU, or Warp's CPU device for tests).

Its `Data` holds every world; the view's qpos / qvel / overflow are Data's own arrays, its frames are
written from the kinematics of the new state after each step and reset (`kernels.physics.frames`). A
control step is `substeps` x (the Warp PD kernel -> `mujoco_warp.step` -> this substep's ball
touches), then the contact classes of the last contact list. Every launch is graph-capturable. The randomized model fields are batched over the
worlds in `Model` (`BATCHED_MODEL_FIELDS`), followed by `mujoco_warp.set_const`.
"""

from __future__ import annotations

import mujoco
import mujoco_warp as mjw
import numpy as np
import warp as wp

from warpkick.config import SimConfig
from warpkick.kernels import contacts, control, physics
from warpkick.kernels.health import OverflowBits
from warpkick.kernels.types import Actuation, Contacts, PhysicsView, Pushes, RobotModel, allocate

BATCHED_MODEL_FIELDS = ("body_mass", "body_ipos", "body_inertia", "body_subtreemass", "body_invweight0",
                        "dof_invweight0", "dof_frictionloss", "pair_friction", "actuator_acc0")
# per-world overflows that corrupt only that world, and the shared-buffer ones that corrupt all
OVERFLOW_BITS = OverflowBits(constraints=int(mjw.OverflowType.NEFC | mjw.OverflowType.NJMAX_NNZ),
                             shared_contacts=int(mjw.OverflowType.BROADPHASE | mjw.OverflowType.NARROWPHASE),
                             unstable=0)


class MjWarpPhysics:
    name = "mujoco_warp"
    overflow_bits = OVERFLOW_BITS
    skips_idle = False

    def __init__(self, mjm: mujoco.MjModel, mjd: mujoco.MjData, m: RobotModel, sim: SimConfig, nworld: int,
                 device: str):
        self.m, self.substeps = m, sim.substeps
        with wp.ScopedDevice(device):
            self.model = mjw.put_model(mjm, batch_sizes={f: nworld for f in BATCHED_MODEL_FIELDS})
            self.model.opt.warn_overflow = 0  # overflows are flagged per world and reported by the health check
            self.data = mjw.put_data(mjm, mjd, nworld=nworld, nconmax=sim.nconmax, njmax=sim.njmax)
            view = allocate(PhysicsView, nworld, device)
        view.qpos, view.qvel, view.overflow = self.data.qpos, self.data.qvel, self.data.overflow
        self.view = view
        self.model_fields = self.model
        self.refresh_frames()

    def set_const(self) -> None:
        mjw.set_const(self.model, self.data)

    def step(self, actuation: Actuation, pushes: Pushes, contact_counts: Contacts) -> None:
        m, d = self.m, self.data
        physics.trunk_wrench(m.trunk_body, pushes, d)
        contact_counts.ball_robot_count.zero_()
        for k in range(self.substeps):
            control.pd_substep(m, d, actuation, k, self.substeps)
            mjw.step(self.model, d)
            contacts.add_ball_touches(m, d, contact_counts)
        contacts.classify(m, d, contact_counts)
        self.refresh_frames()

    def idle(self, worlds: np.ndarray) -> None:
        """Every world is stepped anyway: the kernels cost the same for all of them."""

    def restart(self, mask: wp.array) -> None:
        mjw.reset_data(self.model, self.data, mask)

    def settle(self, mask: wp.array, actuation: Actuation) -> None:
        self.refresh_frames()

    def refresh_frames(self) -> None:
        """The kinematics of the current qpos / qvel (every world's), then the view's frames."""
        m = self.m
        mjw.kinematics(self.model, self.data)
        mjw.com_pos(self.model, self.data)
        mjw.com_vel(self.model, self.data)
        physics.frames(m.trunk_body, m.foot_bodies, m.head_body, m.camera_site, self.data, self.view)

    @property
    def contacts_per_world(self) -> float:
        """Contacts in the shared list per world, after the last step (a host read; benchmarks)."""
        return float(self.data.nacon.numpy()[0]) / self.data.nworld
