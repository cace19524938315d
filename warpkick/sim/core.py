"""The batched T1 + ball simulation: the environment core the tasks plug into.

`SimCore` owns the MuJoCo model, the physics backend of `nworld` worlds (`sim.physics`: mujoco-warp,
or C MuJoCo on a CPU) with its physics view, and the core's state (`sim.state.CoreState`: actuation,
pushes, clock, contacts, health, the randomized model). One control step (`control_step`) is: trunk
pushes, actions -> joint targets, the backend's `substeps` physics steps under the PD law (contacts
and ball touches included), a health check and the clock. `reset_worlds` is the one reset sequence:
it restarts only the worlds in the mask, in place, with the new state written by whoever asks (the
task's placements, or given states). With mujoco-warp every launch is graph-capturable: the env
records a whole step once as a CUDA graph (`GraphedCall`) and replays it.

Model-level domain randomization (masses, CoMs, joint friction, foot and ball friction, ball mass) is
drawn once per world by a Warp kernel into the backend's model fields, which then recomputes the
derived constants (subtree masses, inverse weights) for each world's parameters.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Callable

import mujoco
import numpy as np
import torch
import warp as wp

from warpkick.config import StageConfig
from warpkick.kernels import contacts, control, health, randomization, reset
from warpkick.kernels.types import NQ, NUM_JOINTS, NV, RobotModel, vecj
from warpkick.sim import physics, scene, t1
from warpkick.sim.params import actuation_ranges, model_ranges, push_params
from warpkick.sim.state import CoreState, allocate

MAX_ABS_QVEL = 200.0
assert t1.NUM_JOINTS == NUM_JOINTS


def resolve_device(name: str) -> str:
    """'auto' -> the GPU when Warp sees one (under torchrun `cuda:LOCAL_RANK`, one GPU per process), else 'cpu'."""
    if name == "auto":
        return f"cuda:{int(os.environ.get('LOCAL_RANK', '0'))}" if wp.is_cuda_available() else "cpu"
    if name.startswith("cuda") and not wp.is_cuda_available():
        raise RuntimeError(f"device {name!r} requested but Warp finds no CUDA device; use --sim.device cpu")
    return name


def checked_device(name: str) -> str:
    """The device a run will use ('auto' resolved), or a ValueError that says what to use instead."""
    try:
        return resolve_device(name)
    except RuntimeError as e:
        raise ValueError(str(e)) from None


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
        self.backend = physics.resolve_backend(cfg.sim.backend, self.device)
        self.randomized = cfg.randomization.enabled
        self.actuation_ranges, self.push_params = actuation_ranges(cfg), push_params(cfg)
        spec = scene.soccer_spec(cfg.scene, cfg.sim)
        self.mjm = spec.copy().compile()
        if (self.mjm.nq, self.mjm.nv) != (NQ, NV):
            raise ValueError(f"the scene has nq {self.mjm.nq}, nv {self.mjm.nv}; the kernels expect {NQ}, {NV}")
        self.index = ModelIndex.of(self.mjm)
        self.standing_qpos = t1.standing_qpos(self.mjm, clearance=0.005)
        mjd = mujoco.MjData(self.mjm)
        mjd.qpos[:] = self.standing_qpos
        mujoco.mj_forward(self.mjm, mjd)
        n, ix = self.nworld, self.index
        with wp.ScopedDevice(self.device):
            self.m = RobotModel(
                joint_qposadr=wp.array(ix.joint_qposadr, dtype=int), joint_dofadr=wp.array(ix.joint_dofadr, dtype=int),
                geom_class=wp.array(ix.geom_class, dtype=int), trunk_body=ix.trunk_body, head_body=ix.head_body,
                foot_bodies=wp.vec2i(*ix.foot_bodies), camera_site=ix.camera_site, ball_body=ix.ball_body,
                ball_qposadr=ix.ball_qposadr, ball_dofadr=ix.ball_dofadr, default_joint_pos=_vecj(t1.DEFAULT_JOINT_POS),
                joint_lower=_vecj(t1.JOINT_RANGE[:, 0]), joint_upper=_vecj(t1.JOINT_RANGE[:, 1]),
                effort_limit=_vecj(t1.EFFORT_LIMIT), kp=_vecj(t1.KP), kd=_vecj(t1.KD),
                standing_height=float(self.standing_qpos[2]))
            self.state = allocate(CoreState, n, self.device)
            self.physics = physics.make(self.backend, spec, self.mjm, mjd, self.m, cfg.sim, n, self.device)
        self.view = self.physics.view
        a, world = self.state.actuation, self.state.world
        a.q_target.assign(np.tile(t1.DEFAULT_JOINT_POS, (n, 1)))
        a.q_target_prev.assign(np.tile(t1.DEFAULT_JOINT_POS, (n, 1)))
        a.kp.assign(np.tile(t1.KP, (n, 1)))
        a.kd.assign(np.tile(t1.KD, (n, 1)))
        world.ball_mass.fill_(float(self.mjm.body_mass[ix.ball_body]))
        world.ball_friction.fill_(float(self.mjm.pair_friction[ix.ball_pairs[0], 0]))
        if self.randomized:
            randomization.randomize_worlds(self.mjm, self.m, ix.foot_pairs, ix.ball_pairs, self.physics.model_fields,
                                           model_ranges(cfg), self.seed, world)
            with wp.ScopedDevice(self.device):
                self.physics.set_const()

    # --- the control step ------------------------------------------------------------------------

    def control_step(self) -> None:
        """Pushes, targets from the actions, `substeps` x (PD + physics) with contacts, health, the clock."""
        cfg, m, s = self.cfg, self.m, self.state
        randomization.push_trunk(self.push_params, self.seed, s.clock, s.pushes)
        control.targets_from_actions(m, s.actuation, cfg.control.action_scale, cfg.control.action_clip)
        self.physics.step(s.actuation, s.pushes, s.contacts)
        health.check(self.view, self.physics.overflow_bits, s.health, MAX_ABS_QVEL)
        control.advance_clock(s.clock)

    # --- masked reset ----------------------------------------------------------------------------

    def reset_worlds(self, mask: wp.array, write_state: Callable[[wp.array], None]) -> None:
        """Restart the masked worlds: clear their simulator state (time, forces, warm starts, overflow
        flags) and actuation, draw their episode's gains and delay, let `write_state(mask)` write their
        new qpos / qvel into the view, then the frames of the new state (the next step does the rest)."""
        s = self.state
        self.physics.restart(mask)
        control.hold_default_pose(self.m, mask, s.actuation, s.clock, s.pushes)
        randomization.sample_episode_actuation(self.m, mask, self.actuation_ranges, self.randomized, self.seed, s.clock,
                                               s.actuation, s.pushes)
        write_state(mask)
        self.physics.settle(mask, s.actuation)

    def reset(self, mask: np.ndarray | None = None, qpos: np.ndarray | None = None,
              qvel: np.ndarray | None = None) -> None:
        """Reset the worlds in `mask` (all by default) to `qpos`/`qvel` (the standing robot by default).
        For tests and tools: it copies from the host."""
        n = self.nworld
        mask = np.ones(n, dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
        qpos = np.tile(self.standing_qpos, (n, 1)) if qpos is None else np.broadcast_to(qpos, (n, self.mjm.nq))
        qvel = np.zeros((n, self.mjm.nv)) if qvel is None else np.broadcast_to(qvel, (n, self.mjm.nv))
        with wp.ScopedDevice(self.device):
            reset_mask = self.state.clock.reset_mask
            reset_mask.assign(mask)
            qpos_wp = wp.array(np.asarray(qpos, np.float32), dtype=float)
            qvel_wp = wp.array(np.asarray(qvel, np.float32), dtype=float)
            self.reset_worlds(reset_mask, lambda m: reset.write_rows(m, qpos_wp, qvel_wp, self.view))

    def read_health(self) -> tuple[int, int]:
        """(bad world-steps, contact-overflow steps) since the last read; clears the counters.
        Raises when the shared contact buffer overflowed: every world's contacts were then incomplete."""
        h = self.state.health
        bad, overflow = int(h.bad_total.numpy()[0]), int(h.contact_overflow_total.numpy()[0])
        h.bad_total.zero_()
        h.contact_overflow_total.zero_()
        if overflow:
            raise RuntimeError(
                f"the contact buffer ({self.cfg.sim.nconmax} per world x {self.nworld} worlds) overflowed in "
                f"{overflow} control steps, so contacts were dropped in every world: raise --sim.nconmax")
        return bad, overflow


def _vecj(values: np.ndarray) -> vecj:
    return vecj(*values.tolist())
