"""The real T1 through Booster's Python SDK (`booster-robotics-sdk-python`, module
`booster_robotics_sdk_python`), written against version 1.6.3's API.

- state: `B1LowStateSubscriber` callbacks (`LowState.motor_state_serial[i].q / .dq` in the serial
  joint order, `imu_state.rpy` and `.gyro`) become a `RobotState` stamped with the runtime's clock;
  gravity in the base frame is R(rpy)^T (0, 0, -1), as Booster's own deploy code computes it.
- commands: a `LowCmd` of type `LowCmdType.SERIAL` with one `MotorCmd` (q, dq = 0, tau, kp, kd) per
  joint in the SDK's serial order, which is the project's joint order (`warpkick.sim.t1.JOINT_NAMES`).
  The four ankle motors drive a parallel linkage; as in Booster's deploy code their PD runs here, on the
  latest measured position (tau = clip(kp (q* - q), +-effort), with kp = 0 sent), so the publisher
  thread re-sends the command at `publish_hz` with fresh ankle torques between the 50 Hz policy ticks.
- modes: `B1LocoClient.ChangeMode`: `prepare()` sends the default pose and enters `kCustom` (the
  robot must be standing, held, in `kPrepare` first, as with Booster's tools); `damp()` enters
  `kDamping` and stops publishing.
- ball detections come from outside the SDK (a detector on the head camera's images): it calls
  `push_detection`, and `read_state` hands the new ones to the runtime.

The module imports without the SDK; `connect()` imports it (or takes a stand-in module with the same
names, as the tests do) and says how to install it when it is missing.
"""

from __future__ import annotations

import importlib
import threading
import time

import numpy as np

from warpkick.deploy.runtime import Clock, MonotonicClock
from warpkick.deploy.types import BallDetection, RobotState
from warpkick.sim import t1

SDK_MODULE = "booster_robotics_sdk_python"
# the ankle motors of the parallel linkage, in the serial order (Booster's deploy config: parallel_mech_indexes)
PARALLEL_JOINTS = tuple(t1.JOINT_NAMES.index(n) for n in (
    "Left_Ankle_Pitch", "Left_Ankle_Roll", "Right_Ankle_Pitch", "Right_Ankle_Roll"))
DOWN = np.array([0.0, 0.0, -1.0])


def import_sdk(module: str = SDK_MODULE):
    try:
        return importlib.import_module(module)
    except ImportError as e:
        raise RuntimeError(f"the Booster SDK ({module}) is not installed: pip install 'warpkick[robot]' "
                           "(booster-robotics-sdk-python) on the robot's computer") from e


def rpy_matrix(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """R = Rz(yaw) Ry(pitch) Rx(roll): the base's orientation from the IMU's Euler angles."""
    cr, sr, cp, sp, cy, sy = np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch), np.cos(yaw), np.sin(yaw)
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


def decode_low_state(msg, stamp: float) -> RobotState:
    motors = msg.motor_state_serial
    if len(motors) != t1.NUM_JOINTS:
        raise ValueError(f"LowState has {len(motors)} serial motor states, the T1 has {t1.NUM_JOINTS}")
    rpy = msg.imu_state.rpy
    return RobotState(
        stamp=stamp, joint_pos=np.array([m.q for m in motors], np.float32),
        joint_vel=np.array([m.dq for m in motors], np.float32),
        gravity_base=(rpy_matrix(*rpy).T @ DOWN).astype(np.float32),
        ang_vel_base=np.array(msg.imu_state.gyro, np.float32))


def build_low_cmd(sdk, q_target: np.ndarray, kp: np.ndarray, kd: np.ndarray, joint_pos: np.ndarray,
                  effort_limit: np.ndarray = t1.EFFORT_LIMIT, parallel: tuple[int, ...] = PARALLEL_JOINTS):
    """A serial-order LowCmd: position targets with the PD gains, except the parallel-linkage ankles,
    whose torque is the PD law on the latest measured position (sent with kp = 0)."""
    cmd = sdk.LowCmd()
    cmd.cmd_type = sdk.LowCmdType.SERIAL
    motors = [sdk.MotorCmd() for _ in range(t1.NUM_JOINTS)]
    for i, m in enumerate(motors):
        m.q, m.dq, m.kp, m.kd, m.tau, m.weight = float(q_target[i]), 0.0, float(kp[i]), float(kd[i]), 0.0, 1.0
    for i in parallel:
        motors[i].tau = float(np.clip(kp[i] * (q_target[i] - joint_pos[i]), -effort_limit[i], effort_limit[i]))
        motors[i].kp = 0.0
    cmd.motor_cmd = motors
    return cmd


class BoosterBackend:
    def __init__(self, clock: Clock | None = None, network_interface: str = "127.0.0.1", domain_id: int = 0,
                 publish_hz: float = 500.0, sdk=None):
        self.clock = clock or MonotonicClock()
        self.network_interface = network_interface
        self.domain_id = domain_id
        self.publish_period = 1.0 / publish_hz
        self.sdk = sdk
        self.lock = threading.Lock()
        self.latest: RobotState | None = None
        self.detections: list[BallDetection] = []
        self.command: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self.publishing = False
        self.thread: threading.Thread | None = None

    # --- connection and modes ------------------------------------------------------------------

    def connect(self) -> None:
        sdk = self.sdk = self.sdk or import_sdk()
        sdk.ChannelFactory.Instance().Init(self.domain_id, self.network_interface)
        self.client = sdk.B1LocoClient()
        self.client.Init()
        self.publisher = sdk.B1LowCmdPublisher()
        self.publisher.InitChannel()
        self.subscriber = sdk.B1LowStateSubscriber(self.on_low_state)
        self.subscriber.InitChannel()

    def prepare(self, q_default: np.ndarray, kp: np.ndarray, kd: np.ndarray, timeout_s: float = 2.0) -> None:
        """Hold the default pose and enter custom (low-level) mode; start the command publisher."""
        deadline = self.clock.now() + timeout_s
        while self.latest is None:
            if self.clock.now() > deadline:
                raise RuntimeError(f"no LowState from the robot within {timeout_s} s on {self.network_interface!r}: "
                                   "check the network interface and that the robot is on")
            time.sleep(0.01)
        self.send_targets(q_default, kp, kd)
        self.publish_once()
        self.client.ChangeMode(self.sdk.RobotMode.kCustom)
        self.publishing = True
        self.thread = threading.Thread(target=self._publish_loop, name="booster-lowcmd", daemon=True)
        self.thread.start()

    def damp(self) -> None:
        self.publishing = False
        if self.sdk is not None and hasattr(self, "client"):
            self.client.ChangeMode(self.sdk.RobotMode.kDamping)

    def close(self) -> None:
        self.publishing = False
        if self.thread is not None:
            self.thread.join(timeout=1.0)
        for channel in ("publisher", "subscriber"):
            if hasattr(self, channel):
                getattr(self, channel).CloseChannel()

    # --- the backend interface -----------------------------------------------------------------

    def on_low_state(self, msg) -> None:
        state = decode_low_state(msg, self.clock.now())
        with self.lock:
            self.latest = state

    def push_detection(self, detection: BallDetection) -> None:
        with self.lock:
            self.detections.append(detection)

    def read_state(self) -> RobotState | None:
        with self.lock:
            state, detections, self.detections = self.latest, tuple(self.detections), []
        if state is None:
            return None
        return RobotState(state.stamp, state.joint_pos, state.joint_vel, state.gravity_base, state.ang_vel_base,
                          detections)

    def send_targets(self, q_target: np.ndarray, kp: np.ndarray, kd: np.ndarray) -> None:
        with self.lock:
            self.command = (np.asarray(q_target, np.float64), np.asarray(kp, np.float64), np.asarray(kd, np.float64))

    # --- publishing ----------------------------------------------------------------------------

    def publish_once(self) -> None:
        with self.lock:
            command, state = self.command, self.latest
        if command is None or state is None:
            return
        self.publisher.Write(build_low_cmd(self.sdk, *command, state.joint_pos))

    def _publish_loop(self) -> None:
        next_time = self.clock.now()
        while self.publishing:
            self.publish_once()
            next_time += self.publish_period
            self.clock.sleep(next_time - self.clock.now())
