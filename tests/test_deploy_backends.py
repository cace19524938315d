"""Backends: the C MuJoCo simulation's PD law, delay and clock, a chase through the runtime; the Booster
SDK backend's messages with the real SDK types where they load, and with a stand-in of them."""

from __future__ import annotations

import importlib.util
import types

import numpy as np
import pytest
from deploy_recording import chase_config

from warpkick.deploy.backends import booster
from warpkick.deploy.backends.mujoco_sim import MujocoBackend
from warpkick.deploy.frames import roll_pitch_from_gravity
from warpkick.deploy.runtime import ManualClock
from warpkick.sim import t1

HAS_SDK = importlib.util.find_spec(booster.SDK_MODULE) is not None


@pytest.fixture
def sim():
    clock = ManualClock()
    return MujocoBackend(chase_config(1), clock), clock


def test_physics_catches_up_with_the_clock_one_substep_at_a_time(sim):
    backend, clock = sim
    backend.reset((1.0, -2.0, 0.5), (3.0, 0.0))
    state = backend.read_state()
    assert backend.data.time == 0.0 and state.stamp == 0.0
    np.testing.assert_allclose(backend.base_pos()[:2], [1.0, -2.0])
    clock.advance(0.02)
    backend.read_state()
    assert backend.data.time == pytest.approx(0.02) and backend.substeps_since_target == 4
    clock.advance(0.013)  # not a whole substep further: 2 substeps of 5 ms, the rest waits
    backend.read_state()
    assert backend.data.time == pytest.approx(0.03)


@pytest.mark.parametrize("delay", [0, 2, 3])
def test_pd_torque_and_actuation_delay_as_in_training(sim, delay):
    backend, _ = sim
    backend.reset((0.0, 0.0, 0.0), (3.0, 0.0), delay_substeps=delay)
    d = backend.data
    old = t1.DEFAULT_JOINT_POS.astype(np.float64)
    new = old + 0.3
    backend.send_targets(new, t1.KP, t1.KD)
    saturated = []
    for k in range(4):
        q, qd = d.qpos[backend.joint_qposadr].copy(), d.qvel[backend.joint_dofadr].copy()
        power = backend.substep()
        target = old if k < delay else new  # the first `delay` substeps still track the previous target
        expected = np.clip(t1.KP * (target - q) - t1.KD * qd, -t1.EFFORT_LIMIT, t1.EFFORT_LIMIT)
        np.testing.assert_allclose(d.ctrl, expected, rtol=1e-6, atol=1e-6)
        assert power == pytest.approx(np.abs(expected * qd).sum(), rel=1e-5, abs=1e-9)  # the env's power_abs term
        saturated.append(bool(np.any(np.abs(d.ctrl) == t1.EFFORT_LIMIT)))
    assert saturated[delay]  # the first substep on the new target: 0.3 rad x 200 N m/rad saturates the legs
    backend.damp()
    backend.send_targets(new, t1.KP, t1.KD)  # ignored in damping mode
    qd = d.qvel[backend.joint_dofadr].copy()
    backend.substep()
    np.testing.assert_allclose(d.ctrl, np.clip(-t1.KD * qd, -t1.EFFORT_LIMIT, t1.EFFORT_LIMIT), rtol=1e-6, atol=1e-6)


def test_state_is_what_the_imu_and_encoders_report(sim):
    backend, _ = sim
    backend.reset((0.0, 0.0, 1.0), (2.0, 0.0))
    state = backend.read_state()
    np.testing.assert_allclose(state.joint_pos, t1.DEFAULT_JOINT_POS, atol=1e-6)
    roll, pitch = roll_pitch_from_gravity(state.gravity_base)
    assert abs(roll) < 1e-6 and abs(pitch) < 1e-6
    # the ball 2 m ahead in the world, the robot facing 1 rad to the left: the ball is to its right
    np.testing.assert_allclose(state.privileged["ball_position"], [2 * np.cos(1.0), -2 * np.sin(1.0)], atol=1e-5)
    np.testing.assert_allclose(state.privileged["goal_position"], [7 * np.cos(1.0), -7 * np.sin(1.0)], atol=1e-5)


class StandInSDK:
    """The names of booster_robotics_sdk_python that the backend uses, as plain Python objects."""

    class MotorCmd:
        def __init__(self):
            self.q = self.dq = self.tau = self.kp = self.kd = self.weight = 0.0

    class LowCmd:
        def __init__(self):
            self.cmd_type = None
            self.motor_cmd = []

    LowCmdType = types.SimpleNamespace(SERIAL="SERIAL", PARALLEL="PARALLEL")
    RobotMode = types.SimpleNamespace(kDamping="kDamping", kCustom="kCustom", kPrepare="kPrepare")


def sdk_variants():
    variants = [pytest.param(StandInSDK, id="stand-in")]
    if HAS_SDK:
        variants.append(pytest.param(booster.import_sdk(), id="booster-sdk"))
    return variants


@pytest.mark.parametrize("sdk", sdk_variants())
def test_low_cmd_in_serial_order_with_the_ankles_pd_on_the_host(sdk):
    q_target = t1.DEFAULT_JOINT_POS + np.linspace(-0.2, 0.2, 23)
    joint_pos = t1.DEFAULT_JOINT_POS.astype(np.float64)
    cmd = booster.build_low_cmd(sdk, q_target, t1.KP, t1.KD, joint_pos)
    assert cmd.cmd_type == sdk.LowCmdType.SERIAL and len(cmd.motor_cmd) == 23
    for i, m in enumerate(cmd.motor_cmd):
        assert m.q == pytest.approx(q_target[i]) and m.kd == pytest.approx(t1.KD[i]) and m.dq == 0.0
        if i in booster.PARALLEL_JOINTS:
            tau = np.clip(t1.KP[i] * (q_target[i] - joint_pos[i]), -t1.EFFORT_LIMIT[i], t1.EFFORT_LIMIT[i])
            assert m.kp == 0.0 and m.tau == pytest.approx(tau, abs=1e-5)
        else:
            assert m.kp == pytest.approx(t1.KP[i]) and m.tau == 0.0
    names = [t1.JOINT_NAMES[i] for i in booster.PARALLEL_JOINTS]
    assert names == ["Left_Ankle_Pitch", "Left_Ankle_Roll", "Right_Ankle_Pitch", "Right_Ankle_Roll"]


@pytest.mark.skipif(not HAS_SDK, reason="booster-robotics-sdk-python is not installed")
def test_sdk_joint_order_is_the_projects():
    sdk = booster.import_sdk()
    assert sdk.kJointCnt == t1.NUM_JOINTS
    index = {k: int(v.value) for k, v in sdk.JointIndex.__members__.items()}
    assert index["kHeadYaw"] == t1.JOINT_NAMES.index("AAHead_yaw") and index["kWaist"] == t1.JOINT_NAMES.index("Waist")
    assert index["kLeftHipPitch"] == t1.JOINT_NAMES.index("Left_Hip_Pitch")
    assert index["kRightKneePitch"] == t1.JOINT_NAMES.index("Right_Knee_Pitch")
    # the SDK's parallel-order names of the ankle motors sit where the serial ankle joints are
    assert [index[n] for n in ("kCrankUpLeft", "kCrankDownLeft", "kCrankUpRight", "kCrankDownRight")] == list(
        booster.PARALLEL_JOINTS)


def low_state(sdk, rpy, gyro, q, dq):
    if sdk is StandInSDK:
        motors = [types.SimpleNamespace(q=a, dq=b) for a, b in zip(q, dq)]
        return types.SimpleNamespace(motor_state_serial=motors, imu_state=types.SimpleNamespace(rpy=rpy, gyro=gyro))
    # the SDK's MotorState fields are read-only from Python: its messages carry zero joint states here
    assert not np.any(q) and not np.any(dq)
    msg = sdk.LowState()
    msg.motor_state_serial = [sdk.MotorState() for _ in q]
    msg.imu_state.rpy, msg.imu_state.gyro = list(rpy), list(gyro)
    return msg


@pytest.mark.parametrize("sdk", sdk_variants())
def test_low_state_decodes_to_the_runtime_state(sdk):
    q, dq = np.linspace(-1, 1, 23), np.linspace(2, -2, 23)
    if sdk is not StandInSDK:
        q, dq = np.zeros(23), np.zeros(23)
    state = booster.decode_low_state(low_state(sdk, (0.3, -0.2, 2.0), (0.1, 0.2, 0.3), q, dq), stamp=5.0)
    np.testing.assert_allclose(state.joint_pos, q, atol=1e-6)
    np.testing.assert_allclose(state.joint_vel, dq, atol=1e-6)
    np.testing.assert_allclose(state.ang_vel_base, (0.1, 0.2, 0.3), atol=1e-6)
    roll, pitch = roll_pitch_from_gravity(state.gravity_base)
    assert (roll, pitch) == pytest.approx((0.3, -0.2), abs=1e-6) and state.stamp == 5.0
    with pytest.raises(ValueError, match="22 serial motor states"):
        booster.decode_low_state(low_state(sdk, (0, 0, 0), (0, 0, 0), q[:22], dq[:22]), 0.0)


class RecordingClient:
    def __init__(self):
        self.modes = []

    def ChangeMode(self, mode):
        self.modes.append(mode)


class RecordingPublisher:
    def __init__(self):
        self.sent = []

    def Write(self, cmd):
        self.sent.append(cmd)
        return True


def test_backend_state_targets_and_damping_without_a_robot():
    clock = ManualClock(10.0)
    backend = booster.BoosterBackend(clock, sdk=StandInSDK)
    backend.client, backend.publisher = RecordingClient(), RecordingPublisher()
    assert backend.read_state() is None  # nothing received yet: the runtime's safety stop handles it
    backend.on_low_state(low_state(StandInSDK, (0, 0, 0), (0, 0, 0), t1.DEFAULT_JOINT_POS, np.zeros(23)))
    backend.push_detection(booster.BallDetection(10.0, 600.0, 300.0, 2.0))
    state = backend.read_state()
    assert state.stamp == 10.0 and len(state.detections) == 1 and not backend.read_state().detections
    backend.send_targets(t1.DEFAULT_JOINT_POS + 0.1, t1.KP, t1.KD)
    backend.publish_once()
    assert backend.publisher.sent[-1].motor_cmd[0].q == pytest.approx(t1.DEFAULT_JOINT_POS[0] + 0.1)
    backend.damp()
    assert backend.client.modes == ["kDamping"] and not backend.publishing


def test_sdk_import_error_says_how_to_install():
    with pytest.raises(RuntimeError, match=r"pip install 'warpkick\[robot\]'"):
        booster.import_sdk("booster_robotics_sdk_python_not_here")
