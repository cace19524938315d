"""The `mujoco` backend: C MuJoCo on the CPU's cores, one `MjModel` and `MjData` per world.

The worlds run the scene's model variant `pd_sensor_spec`: each actuator is the PD law of
`control.pd_torque` (gain kp, bias -kp q - kd qdot, force clamped to the joint's effort limit, its
control the joint target), so a world's control step (`substeps` x `mj_step`) runs without a return to
Python between substeps, and sensors record what the contacts and the power need, every substep. A
pool of `sim.threads` threads steps the worlds in chunks (MuJoCo releases Python's lock while it
steps). Each `MjData` persists across steps, so the solver warm-starts as in one long C MuJoCo
simulation. Per control step and world: the view's qpos / qvel (float32: what the kernels wrote) into
its Data, the trunk push into `xfrc_applied`, each substep's targets into `ctrl`, the substeps, back
into the view, then the kinematics of the new state (as MJWarp's env computes them every step); the
Warp kernels of `kernels.physics` turn the kinematics into the view's frames (the kernel MJWarp's
Data goes through) and the substeps' sensor values into the contact counts, the torque and the power.

Same physics as `mujoco_warp` on the same model: the same integrator, solver and iterations, contact
pairs and parameters, and per-world randomized fields (drawn by the same kernel, then `mj_setConst`).
The state of record between control steps is the view's float32 qpos / qvel, as in MJWarp (which
runs in float32 throughout); C MuJoCo integrates its substeps in float64. MuJoCo's own guards against
an unstable world (a bad position, velocity, acceleration or control: it restarts the world) and
against full buffers (a warning, or an error when its arena is exhausted mid-step: the world is then
restarted) set the world's `overflow` bits, which the health check reports.
"""

from __future__ import annotations

import copy
import os
from concurrent.futures import ThreadPoolExecutor

import mujoco
import numpy as np
import warp as wp

from warpkick.config import SimConfig
from warpkick.kernels import physics
from warpkick.kernels.health import OverflowBits
from warpkick.kernels.types import NUM_JOINTS, Actuation, Contacts, PhysicsView, Pushes, RobotModel, allocate, vecj
from warpkick.sim import scene, t1

OVERFLOW_BITS = OverflowBits(constraints=1, shared_contacts=0, unstable=2)
_W = mujoco.mjtWarning
FULL_WARNINGS = np.array([int(_W.mjWARN_CONTACTFULL), int(_W.mjWARN_CNSTRFULL)])
UNSTABLE_WARNINGS = np.array([int(w) for w in (_W.mjWARN_BADQPOS, _W.mjWARN_BADQVEL, _W.mjWARN_BADQACC,
                                                _W.mjWARN_BADCTRL)])
ARENA_BYTES = 4 << 20
"""Each world's MjData arena (contacts, constraints, solver): a fallen T1 with the ball uses about
0.2 MB. MuJoCo's default for this model is 16 MB, which 4096 worlds would not need."""
CHUNKS_PER_THREAD = 4
"""Worlds are stepped in this many chunks per thread, so that a thread whose worlds have more contacts
(fallen robots) does not leave the others waiting."""

_S, _O = mujoco.mjtSensor, mujoco.mjtObj


def pd_sensor_spec(spec: mujoco.MjSpec) -> mujoco.MjSpec:
    """The C MuJoCo worlds' variant of the soccer scene's `spec` (a copy): PD actuators at the nominal
    gains (each episode's are set per world) and the sensors that `SensorLayout` addresses."""
    spec = spec.copy()
    for j, actuator in enumerate(spec.actuators):
        actuator.gaintype = mujoco.mjtGain.mjGAIN_FIXED
        actuator.biastype = mujoco.mjtBias.mjBIAS_AFFINE
        actuator.gainprm[0] = t1.KP[j]
        actuator.biasprm[:3] = (0.0, -t1.KP[j], -t1.KD[j])
        actuator.ctrllimited = mujoco.mjtLimited.mjLIMITED_FALSE
        actuator.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
        actuator.forcerange = (-t1.EFFORT_LIMIT[j], t1.EFFORT_LIMIT[j])
    # contact counts ('found'); an XBODY is its subtree: the whole robot under the trunk
    counts = {"left_foot_floor": (_O.mjOBJ_BODY, t1.FEET[0], _O.mjOBJ_GEOM, scene.FLOOR),
              "right_foot_floor": (_O.mjOBJ_BODY, t1.FEET[1], _O.mjOBJ_GEOM, scene.FLOOR),
              "robot_floor": (_O.mjOBJ_XBODY, t1.TRUNK, _O.mjOBJ_GEOM, scene.FLOOR),
              "robot_robot": (_O.mjOBJ_XBODY, t1.TRUNK, _O.mjOBJ_XBODY, t1.TRUNK),
              "ball_robot": (_O.mjOBJ_GEOM, scene.BALL, _O.mjOBJ_XBODY, t1.TRUNK)}
    for name, (objtype, objname, reftype, refname) in counts.items():
        sensor = spec.add_sensor(name=name, type=_S.mjSENS_CONTACT, objtype=objtype, objname=objname,
                                 reftype=reftype, refname=refname)
        sensor.intprm[0], sensor.intprm[2] = 1, 1  # data: the number found; one slot (MuJoCo needs >= 1)
    for j, joint in enumerate(t1.JOINT_NAMES):
        spec.add_sensor(name=f"force_{j}", type=_S.mjSENS_ACTUATORFRC, objtype=_O.mjOBJ_ACTUATOR, objname=joint)
    for j, joint in enumerate(t1.JOINT_NAMES):
        spec.add_sensor(name=f"joint_vel_{j}", type=_S.mjSENS_JOINTVEL, objtype=_O.mjOBJ_JOINT, objname=joint)
    spec.memory = ARENA_BYTES
    return spec


def sensor_layout(m: mujoco.MjModel) -> physics.SensorLayout:
    def adr(name: str) -> int:
        return int(m.sensor_adr[m.sensor(name).id])

    layout = physics.SensorLayout()
    for name in ("left_foot_floor", "right_foot_floor", "robot_floor", "robot_robot", "ball_robot"):
        setattr(layout, name, adr(name))
    layout.actuator_force, layout.joint_vel = adr("force_0"), adr("joint_vel_0")
    # the per-joint sensors are consecutive (added in order, one value each)
    assert adr(f"force_{NUM_JOINTS - 1}") == layout.actuator_force + NUM_JOINTS - 1
    assert adr(f"joint_vel_{NUM_JOINTS - 1}") == layout.joint_vel + NUM_JOINTS - 1
    return layout


class FrameArrays:
    """Every world's kinematics that `kernels.physics.frames_from_data` reads, (nworld, ...) float32
    Warp arrays on the CPU in MJWarp Data's shapes (a `physics.FrameSource`)."""

    FIELDS = {"xpos": wp.vec3, "xquat": wp.quat, "cvel": wp.spatial_vector, "subtree_com": wp.vec3,
              "site_xpos": wp.vec3, "site_xmat": wp.mat33}

    def __init__(self, qpos: wp.array, m: mujoco.MjModel, nworld: int):
        self.qpos = qpos
        for name, dtype in self.FIELDS.items():
            rows = m.nsite if name.startswith("site") else m.nbody
            setattr(self, name, wp.zeros((nworld, rows), dtype=dtype, device="cpu"))

    def rows(self) -> list[np.ndarray]:
        """NumPy views (nworld, rows, ...) in `FIELDS` order, shaped as MjData's arrays."""
        arrays = (getattr(self, name).numpy() for name in self.FIELDS)
        return [a.reshape(a.shape[0], a.shape[1], -1) for a in arrays]


class ModelArrays:
    """Every world's randomized model fields as (nworld, ...) Warp arrays on the CPU, at the nominal
    values until randomization writes them (`randomization.ModelFields`)."""

    NAMES = ("body_mass", "body_ipos", "body_inertia", "dof_frictionloss", "pair_friction")

    def __init__(self, m: mujoco.MjModel, nworld: int):
        vec5 = wp.types.vector(length=5, dtype=float)
        tiled = {"body_mass": (m.body_mass, float), "body_ipos": (m.body_ipos, wp.vec3),
                 "body_inertia": (m.body_inertia, wp.vec3), "dof_frictionloss": (m.dof_frictionloss, float),
                 "pair_friction": (m.pair_friction, vec5)}
        for name, (nominal, dtype) in tiled.items():
            rows = np.broadcast_to(nominal.astype(np.float32), (nworld, *nominal.shape))
            setattr(self, name, wp.array(np.ascontiguousarray(rows), dtype=dtype, device="cpu"))


class CMujocoPhysics:
    name = "mujoco"
    overflow_bits = OVERFLOW_BITS
    skips_idle = True

    def __init__(self, spec: mujoco.MjSpec, mjd: mujoco.MjData, m: RobotModel, sim: SimConfig, nworld: int):
        variant = pd_sensor_spec(spec).compile()
        self.layout = sensor_layout(variant)
        self.substeps = sim.substeps
        self.models = [copy.copy(variant) for _ in range(nworld)]
        self.datas = [mujoco.MjData(model) for model in self.models]
        # each world's arrays as NumPy views of its MjData, made once: a view costs more than its copy
        self.io = [(d.qpos, d.qvel, d.ctrl, d.sensordata, d.xfrc_applied[m.trunk_body], d.warning.number,
                    (d.xpos, d.xquat, d.cvel, d.subtree_com, d.site_xpos, d.site_xmat)) for d in self.datas]
        self.m = m
        self.view = allocate(PhysicsView, nworld, "cpu")
        self.view.qpos.assign(np.tile(mjd.qpos, (nworld, 1)).astype(np.float32))
        self.view.qvel.assign(np.tile(mjd.qvel, (nworld, 1)).astype(np.float32))
        self.model_fields = ModelArrays(variant, nworld)
        self.kinematics = FrameArrays(self.view.qpos, variant, nworld)
        self.targets = wp.zeros((nworld, sim.substeps), dtype=vecj, device="cpu")
        self.values = wp.zeros((nworld, sim.substeps, variant.nsensordata), dtype=float, device="cpu")
        self.threads = sim.threads or len(os.sched_getaffinity(0))
        self.pool = ThreadPoolExecutor(self.threads, thread_name_prefix="mujoco")
        self.idle(np.zeros(nworld, dtype=bool))
        self._settle_worlds(np.arange(nworld))

    def set_const(self) -> None:
        fields = {name: getattr(self.model_fields, name).numpy() for name in ModelArrays.NAMES}
        for w, (model, data) in enumerate(zip(self.models, self.datas)):
            for name, rows in fields.items():
                getattr(model, name)[:] = rows[w]
            mujoco.mj_setConst(model, data)

    def step(self, actuation: Actuation, pushes: Pushes, contacts: Contacts) -> None:
        physics.targets_per_substep(actuation, self.targets)
        wrench = np.concatenate([pushes.push_force.numpy(), pushes.push_torque.numpy()], axis=1)
        delay = actuation.delay_substeps.numpy()
        list(self.pool.map(lambda chunk: self._step_worlds(chunk, wrench, delay), self.chunks))
        physics.from_sensors(self.layout, self.values, contacts, actuation)
        self._refresh_frames()

    def idle(self, worlds: np.ndarray) -> None:
        """Step only the other worlds from now on, in chunks of equal counts of them (the rest keep their state,
        sensors and frames)."""
        stepped = np.flatnonzero(~worlds)
        self.chunks = np.array_split(stepped, max(1, min(len(stepped), self.threads * CHUNKS_PER_THREAD)))

    def _step_worlds(self, worlds, wrench: np.ndarray, delay: np.ndarray) -> None:
        qpos, qvel, overflow = self.view.qpos.numpy(), self.view.qvel.numpy(), self.view.overflow.numpy()
        targets, values, frames = self.targets.numpy(), self.values.numpy(), self.kinematics.rows()
        models, datas, io, substeps, step = self.models, self.datas, self.io, self.substeps, mujoco.mj_step
        for w in worlds:
            model, data = models[w], datas[w]
            data_qpos, data_qvel, ctrl, sensors, trunk_wrench, warnings, data_frames = io[w]
            data_qpos[:], data_qvel[:], trunk_wrench[:] = qpos[w], qvel[w], wrench[w]
            try:
                for k in range(substeps):
                    if k == 0 or k == delay[w]:  # the targets change only where the delay ends
                        ctrl[:] = targets[w, k]
                    step(model, data)
                    values[w, k] = sensors
                overflow[w] = _take_warnings(warnings) if warnings.any() else 0
            except mujoco.FatalError:  # out of arena memory mid-step: the world is restarted and reported
                mujoco.mj_resetData(model, data)
                overflow[w] = OVERFLOW_BITS.constraints
            qpos[w], qvel[w] = data_qpos, data_qvel
            _kinematics(model, data)
            for out, source in zip(frames, data_frames):
                out[w] = source

    def restart(self, mask: wp.array) -> None:
        for w in np.flatnonzero(mask.numpy()):
            mujoco.mj_resetData(self.models[w], self.datas[w])

    def settle(self, mask: wp.array, actuation: Actuation) -> None:
        worlds = np.flatnonzero(mask.numpy())
        kp, kd = actuation.kp.numpy(), actuation.kd.numpy()
        for w in worlds:
            model = self.models[w]
            model.actuator_gainprm[:, 0] = kp[w]
            model.actuator_biasprm[:, 1] = -kp[w]
            model.actuator_biasprm[:, 2] = -kd[w]
        self._settle_worlds(worlds)

    def _settle_worlds(self, worlds: np.ndarray) -> None:
        """The worlds' Data at the view's state and its kinematics, then the view's frames."""
        qpos, qvel, frames = self.view.qpos.numpy(), self.view.qvel.numpy(), self.kinematics.rows()
        for w in worlds:
            data_qpos, data_qvel, *_, data_frames = self.io[w]
            data_qpos[:], data_qvel[:] = qpos[w], qvel[w]
            _kinematics(self.models[w], self.datas[w])
            for out, source in zip(frames, data_frames):
                out[w] = source
        self._refresh_frames()

    def _refresh_frames(self) -> None:
        m = self.m
        physics.frames(m.trunk_body, m.foot_bodies, m.head_body, m.camera_site, self.kinematics, self.view)


def _kinematics(model: mujoco.MjModel, data: mujoco.MjData) -> None:
    """Body and site poses and com-based velocities of the Data's qpos / qvel (MJWarp's kinematics,
    com_pos and com_vel, which its env runs after every step)."""
    mujoco.mj_kinematics(model, data)
    mujoco.mj_comPos(model, data)
    mujoco.mj_comVel(model, data)


def _take_warnings(counts: np.ndarray) -> int:
    """A world's overflow bits from MuJoCo's warning counts since its last step, which it then clears."""
    bits = (OVERFLOW_BITS.constraints * bool(counts[FULL_WARNINGS].any())
            | OVERFLOW_BITS.unstable * bool(counts[UNSTABLE_WARNINGS].any()))
    counts[:] = 0
    return bits
