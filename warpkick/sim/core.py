"""The batched T1 + ball simulation on mujoco-warp: the environment core the tasks plug into.

`SimCore` owns the MuJoCo model, the MJWarp `Model`/`Data` for `nworld` worlds and the per-world
actuation state. One control step (`control_step`) is: trunk pushes, actions -> joint targets, then
`substeps` x (Warp PD kernel -> `mujoco_warp.step`), then a health check. A masked reset
(`begin_reset` ... task writes the new state ... `end_reset`) restarts only the worlds in the mask,
in place, never by rebuilding Data. Every launch here is graph-capturable: the env records a whole
step once as a CUDA graph (`GraphedCall`) and replays it.

Model-level domain randomization (masses, CoMs, joint friction, foot and ball friction, ball mass) is
written once into batched model fields and followed by `mujoco_warp.set_const`, so the derived
constants (subtree masses, inverse weights) match each world's parameters.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import mujoco
import mujoco_warp as mjw
import numpy as np
import torch
import warp as wp

from warpkick.config import StageConfig
from warpkick.kernels import contacts, control, health, randomization, reset
from warpkick.kernels.types import NUM_JOINTS, vecj
from warpkick.sim import scene, t1

BATCHED_MODEL_FIELDS = ("body_mass", "body_ipos", "body_inertia", "body_subtreemass", "body_invweight0",
                        "dof_invweight0", "dof_frictionloss", "pair_friction", "actuator_acc0")
# per-world overflows that corrupt only that world, and the shared-buffer ones that corrupt all
CONSTRAINT_OVERFLOW = int(mjw.OverflowType.NEFC | mjw.OverflowType.NJMAX_NNZ)
CONTACT_OVERFLOW = int(mjw.OverflowType.BROADPHASE | mjw.OverflowType.NARROWPHASE)
MAX_ABS_QVEL = 200.0
assert t1.NUM_JOINTS == NUM_JOINTS


def resolve_device(name: str) -> str:
    """'auto' -> 'cuda:0' when Warp sees a GPU, else 'cpu'."""
    if name == "auto":
        return "cuda:0" if wp.is_cuda_available() else "cpu"
    if name.startswith("cuda") and not wp.is_cuda_available():
        raise RuntimeError(f"device {name!r} requested but Warp finds no CUDA device; use --sim.device cpu")
    return name


@dataclasses.dataclass(frozen=True)
class ModelIndex:
    """Where things live in the compiled model."""

    joint_qposadr: np.ndarray
    joint_dofadr: np.ndarray
    trunk_body: int
    head_body: int
    foot_bodies: tuple[int, int]
    ball_body: int
    ball_qposadr: int
    ball_dofadr: int
    camera_site: int
    geom_class: np.ndarray
    foot_pairs: np.ndarray
    ball_pairs: np.ndarray

    @classmethod
    def of(cls, m: mujoco.MjModel) -> ModelIndex:
        joints = [m.joint(n) for n in t1.JOINT_NAMES]
        geom_class = np.zeros(m.ngeom, dtype=np.int32)
        trunk = m.body(t1.TRUNK).id
        for g in range(m.ngeom):
            name = m.geom(g).name
            if name == scene.FLOOR:
                geom_class[g] = contacts.GEOM_FLOOR
            elif name in t1.FOOT_GEOMS[0]:
                geom_class[g] = contacts.GEOM_LEFT_FOOT
            elif name in t1.FOOT_GEOMS[1]:
                geom_class[g] = contacts.GEOM_RIGHT_FOOT
            elif name == scene.BALL:
                geom_class[g] = contacts.GEOM_BALL
            elif name in scene.GOAL_GEOMS:
                geom_class[g] = contacts.GEOM_GOAL
            elif m.body_rootid[m.geom_bodyid[g]] == trunk:
                geom_class[g] = contacts.GEOM_ROBOT
        feet = [g for pair in t1.FOOT_GEOMS for g in pair]
        foot_pairs = [m.pair(f"{g}__{scene.FLOOR}").id for g in feet]
        # the ball-floor pair first: its friction is the one the privileged observation reports
        ball_pairs = [m.pair(f"{scene.BALL}__{scene.FLOOR}").id]
        ball_pairs += [p for p in range(m.npair) if m.pair(p).name.startswith(f"{scene.BALL}__") and p not in ball_pairs]
        ball_joint = m.joint(scene.BALL_JOINT)
        return cls(
            joint_qposadr=np.array([j.qposadr[0] for j in joints], dtype=np.int32),
            joint_dofadr=np.array([j.dofadr[0] for j in joints], dtype=np.int32),
            trunk_body=m.body(t1.TRUNK).id,
            head_body=m.body(t1.HEAD).id,
            foot_bodies=(m.body(t1.FEET[0]).id, m.body(t1.FEET[1]).id),
            ball_body=m.body(scene.BALL).id,
            ball_qposadr=int(ball_joint.qposadr[0]),
            ball_dofadr=int(ball_joint.dofadr[0]),
            camera_site=m.site(t1.HEAD_CAMERA).id,
            geom_class=geom_class,
            foot_pairs=np.array(foot_pairs, dtype=np.int32),
            ball_pairs=np.array(ball_pairs, dtype=np.int32),
        )


class GraphedCall:
    """Runs `fn` eagerly the first time (compiling its kernels), then captures it as a CUDA graph and
    replays it. Replaying a graph whose arrays were replaced would silently use the old memory, so the
    pointers of `watched` arrays are recorded at capture and checked before every replay."""

    def __init__(self, fn: Callable[[], None], device: str, enabled: bool,
                 watched: Callable[[], dict[str, wp.array]] = dict):
        self.fn = fn
        self.enabled = enabled and wp.get_device(device).is_cuda
        self.device = device
        self.watched = watched
        self.graph = None
        self.pointers: dict[str, int] = {}
        self.calls = 0

    def __call__(self) -> None:
        self.calls += 1
        if not self.enabled or self.calls == 1:
            self.fn()
            return
        if self.graph is None:
            with wp.ScopedCapture(device=self.device) as capture:
                self.fn()
            self.graph = capture.graph
            self.pointers = {k: a.ptr for k, a in self.watched().items()}
        else:
            for k, a in self.watched().items():
                if a.ptr != self.pointers[k]:
                    raise RuntimeError(f"array {k!r} was replaced after the step was captured as a CUDA graph; "
                                       "write into the existing array (wp.copy / tensor.copy_) instead")
        wp.capture_launch(self.graph)


def torch_view(array: wp.array) -> torch.Tensor:
    """Zero-copy torch tensor over a Warp array (vector dtypes become a trailing dimension)."""
    return wp.to_torch(array, requires_grad=False)


class SimCore:
    def __init__(self, cfg: StageConfig, seed: int | None = None):
        self.cfg = cfg
        self.device = resolve_device(cfg.sim.device)
        self.nworld = cfg.sim.nworld
        self.seed = cfg.runner.seed if seed is None else seed
        self.mjm = scene.soccer_model(cfg.scene, cfg.sim)
        self.index = ModelIndex.of(self.mjm)
        self.standing_qpos = t1.standing_qpos(self.mjm, clearance=0.005)
        mjd = mujoco.MjData(self.mjm)
        mjd.qpos[:] = self.standing_qpos
        mujoco.mj_forward(self.mjm, mjd)
        n = self.nworld
        with wp.ScopedDevice(self.device):
            self.model = mjw.put_model(self.mjm, batch_sizes={f: n for f in BATCHED_MODEL_FIELDS})
            self.model.opt.warn_overflow = 0  # overflows are checked and reported by check_worlds
            self.data = mjw.put_data(self.mjm, mjd, nworld=n, nconmax=cfg.sim.nconmax, njmax=cfg.sim.njmax)
            ix = self.index
            self.joint_qposadr = wp.array(ix.joint_qposadr, dtype=int)
            self.joint_dofadr = wp.array(ix.joint_dofadr, dtype=int)
            self.geom_class = wp.array(ix.geom_class, dtype=int)
            self.action = wp.zeros(n, dtype=vecj)
            self.q_target = wp.array(np.tile(t1.DEFAULT_JOINT_POS, (n, 1)), dtype=vecj)
            self.q_target_prev = wp.clone(self.q_target)
            self.kp = wp.array(np.tile(t1.KP, (n, 1)), dtype=vecj)
            self.kd = wp.array(np.tile(t1.KD, (n, 1)), dtype=vecj)
            self.delay_substeps = wp.zeros(n, dtype=int)
            self.torque = wp.zeros(n, dtype=vecj)
            self.power_abs = wp.zeros(n, dtype=float)
            self.push_phase = wp.zeros(n, dtype=int)
            self.push_force = wp.zeros(n, dtype=wp.vec3)
            self.push_torque = wp.zeros(n, dtype=wp.vec3)
            self.episode_step = wp.zeros(n, dtype=int)
            self.counter = wp.zeros(1, dtype=int)
            self.reset_mask = wp.zeros(n, dtype=bool)
            self.bad = wp.zeros(n, dtype=int)
            self.bad_total = wp.zeros(1, dtype=int)
            self.contact_overflow_total = wp.zeros(1, dtype=int)
            self.foot_contact_count = wp.zeros((n, 2), dtype=int)
            self.collision_count = wp.zeros(n, dtype=int)
            self.ball_robot_count = wp.zeros(n, dtype=int)  # summed over the last control step's substeps
            self.trunk_mass_scale = wp.ones(n, dtype=float)
            self.trunk_com_offset = wp.zeros(n, dtype=wp.vec3)
            self.ball_mass = wp.full(n, float(self.mjm.body_mass[ix.ball_body]), dtype=float)
            self.ball_friction = wp.full(n, float(self.mjm.pair_friction[ix.ball_pairs[0], 0]), dtype=float)
        self.default_joint_pos = vecj(*t1.DEFAULT_JOINT_POS.tolist())
        self.effort_limit = vecj(*t1.EFFORT_LIMIT.tolist())
        self.kp0 = vecj(*t1.KP.tolist())
        self.kd0 = vecj(*t1.KD.tolist())
        if cfg.randomization.enabled:
            self.randomize_model()

    # --- randomization ---------------------------------------------------------------------------

    def randomize_model(self) -> None:
        r = self.cfg.randomization
        ranges = randomization.ModelRanges()
        ranges.trunk_mass_scale = wp.vec2(*r.trunk_mass_scale)
        ranges.link_mass_scale = wp.vec2(*r.link_mass_scale)
        ranges.trunk_com_offset = wp.vec2(*r.trunk_com_offset)
        ranges.link_com_offset = wp.vec2(*r.link_com_offset)
        ranges.joint_friction = wp.vec2(*r.joint_friction)
        ranges.foot_friction_scale = wp.vec2(*r.foot_friction_scale)
        ranges.ball_mass_scale = wp.vec2(*r.ball_mass_scale)
        ranges.ball_friction_scale = wp.vec2(*r.ball_friction_scale)
        m, ix = self.mjm, self.index
        vec5 = wp.types.vector(length=5, dtype=float)
        with wp.ScopedDevice(self.device):
            wp.launch(randomization.randomize_model, dim=self.nworld, inputs=[
                wp.array(m.body_mass, dtype=float), wp.array(m.body_ipos, dtype=wp.vec3),
                wp.array(m.body_inertia, dtype=wp.vec3), wp.array(m.pair_friction, dtype=vec5),
                self.joint_dofadr, wp.array(ix.foot_pairs, dtype=int),
                wp.array(ix.ball_pairs, dtype=int), ix.trunk_body, ix.ball_body, self.seed, ranges,
            ], outputs=[
                self.model.body_mass, self.model.body_ipos, self.model.body_inertia, self.model.dof_frictionloss,
                self.model.pair_friction, self.trunk_mass_scale, self.trunk_com_offset, self.ball_mass,
                self.ball_friction,
            ])
            mjw.set_const(self.model, self.data)

    def sample_actuation(self, mask: wp.array) -> None:
        r = self.cfg.randomization
        ranges = randomization.ActuationRanges()
        ranges.kp_scale = wp.vec2(*r.kp_scale)
        ranges.kd_scale = wp.vec2(*r.kd_scale)
        ranges.delay_substeps = wp.vec2i(*self.cfg.control.delay_substeps)
        ranges.push_interval_steps = self.steps(r.push_interval_s)
        wp.launch(randomization.sample_actuation, dim=self.nworld, device=self.device, inputs=[
            self.kp0, self.kd0, self.seed, self.counter, mask, ranges, int(r.enabled),
        ], outputs=[self.kp, self.kd, self.delay_substeps, self.push_phase])

    def steps(self, seconds: float) -> int:
        """A duration in control steps (0 stays 0)."""
        return int(round(seconds / self.cfg.sim.control_dt))

    # --- the control step ------------------------------------------------------------------------

    def control_step(self) -> None:
        """Pushes, targets from `self.action`, `substeps` x (PD + physics), contacts, health."""
        cfg, d, m = self.cfg, self.data, self.model
        r = cfg.randomization
        push_interval = self.steps(r.push_interval_s) if r.enabled else 0
        wp.launch(randomization.apply_push, dim=self.nworld, device=self.device, inputs=[
            self.index.trunk_body, self.seed, self.counter, self.episode_step, self.push_phase, push_interval,
            self.steps(r.push_duration_s), r.push_force_std, r.push_torque_std,
        ], outputs=[self.push_force, self.push_torque, d.xfrc_applied])
        wp.launch(control.actions_to_targets, dim=self.nworld, device=self.device, inputs=[
            self.action, self.default_joint_pos, cfg.control.action_scale, cfg.control.action_clip,
        ], outputs=[self.q_target_prev, self.q_target, self.power_abs])
        self.ball_robot_count.zero_()
        for k in range(cfg.sim.substeps):
            wp.launch(control.pd_torque, dim=self.nworld, device=self.device, inputs=[
                self.joint_qposadr, self.joint_dofadr, self.effort_limit, d.qpos, d.qvel, k, cfg.sim.substeps,
                self.q_target, self.q_target_prev, self.kp, self.kd, self.delay_substeps,
            ], outputs=[d.ctrl, self.torque, self.power_abs])
            mjw.step(m, d)
            self.count_ball_touches()
        self.classify_contacts()
        wp.launch(health.check_worlds, dim=self.nworld, device=self.device, inputs=[
            d.qpos, d.qvel, d.overflow, CONSTRAINT_OVERFLOW, CONTACT_OVERFLOW, MAX_ABS_QVEL,
        ], outputs=[self.bad, self.bad_total, self.contact_overflow_total])
        wp.launch(control.advance_counters, dim=self.nworld, device=self.device,
                  inputs=[self.episode_step, self.counter])

    def classify_contacts(self) -> None:
        """Foot contacts and penalized collisions of the current contact list."""
        d = self.data
        self.foot_contact_count.zero_()
        self.collision_count.zero_()
        wp.launch(contacts.classify_contacts, dim=d.naconmax, device=self.device, inputs=[
            self.geom_class, d.nacon, d.contact.geom, d.contact.worldid,
        ], outputs=[self.foot_contact_count, self.collision_count])

    def count_ball_touches(self) -> None:
        """Adds the current contact list's ball-robot contacts to `ball_robot_count`."""
        d = self.data
        wp.launch(contacts.count_ball_touches, dim=d.naconmax, device=self.device, inputs=[
            self.geom_class, d.nacon, d.contact.geom, d.contact.worldid,
        ], outputs=[self.ball_robot_count])

    # --- masked reset ----------------------------------------------------------------------------

    def begin_reset(self, mask: wp.array) -> None:
        """Clear the masked worlds' Data (time, forces, warm starts, overflow flags) and actuation state;
        the caller then writes their new qpos/qvel and calls `end_reset`."""
        mjw.reset_data(self.model, self.data, mask)
        wp.launch(control.reset_actuation, dim=self.nworld, device=self.device, inputs=[mask, self.default_joint_pos],
                  outputs=[self.action, self.q_target, self.q_target_prev, self.episode_step, self.push_force,
                           self.push_torque])
        self.sample_actuation(mask)

    def end_reset(self) -> None:
        """Positions of bodies, sites and cameras for the new states (the next step does the rest)."""
        mjw.kinematics(self.model, self.data)
        mjw.com_pos(self.model, self.data)
        mjw.com_vel(self.model, self.data)

    def write_state(self, mask: wp.array, qpos: wp.array, qvel: wp.array) -> None:
        """Copy (nworld, nq) / (nworld, nv) states into the masked worlds (for tests and tools)."""
        wp.launch(reset.copy_masked_rows, dim=(self.nworld, self.mjm.nq), device=self.device,
                  inputs=[mask, qpos], outputs=[self.data.qpos])
        wp.launch(reset.copy_masked_rows, dim=(self.nworld, self.mjm.nv), device=self.device,
                  inputs=[mask, qvel], outputs=[self.data.qvel])

    def reset(self, mask: np.ndarray | None = None, qpos: np.ndarray | None = None,
              qvel: np.ndarray | None = None) -> None:
        """Reset the worlds in `mask` (all by default) to `qpos`/`qvel` (the standing robot by default).
        A convenience over begin_reset / write_state / end_reset; it copies from the host."""
        n = self.nworld
        mask = np.ones(n, dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
        qpos = np.tile(self.standing_qpos, (n, 1)) if qpos is None else np.broadcast_to(qpos, (n, self.mjm.nq))
        qvel = np.zeros((n, self.mjm.nv)) if qvel is None else np.broadcast_to(qvel, (n, self.mjm.nv))
        with wp.ScopedDevice(self.device):
            self.reset_mask.assign(mask)
            self.begin_reset(self.reset_mask)
            self.write_state(self.reset_mask, wp.array(np.asarray(qpos, np.float32), dtype=float),
                             wp.array(np.asarray(qvel, np.float32), dtype=float))
            self.end_reset()

    def read_health(self) -> tuple[int, int]:
        """(bad world-steps, contact-overflow steps) since the last read; clears the counters.
        Raises when the shared contact buffer overflowed: every world's contacts were then incomplete."""
        bad, overflow = int(self.bad_total.numpy()[0]), int(self.contact_overflow_total.numpy()[0])
        self.bad_total.zero_()
        self.contact_overflow_total.zero_()
        if overflow:
            raise RuntimeError(
                f"the contact buffer ({self.cfg.sim.nconmax} per world x {self.nworld} worlds) overflowed in "
                f"{overflow} control steps, so contacts were dropped in every world: raise --sim.nconmax")
        return bad, overflow
