"""What a backend hands the runtime each tick."""

from __future__ import annotations

import dataclasses

import numpy as np


@dataclasses.dataclass(frozen=True)
class BallDetection:
    """One ball detection of the head camera: the bounding box's centre pixel and the depth there."""

    stamp: float
    """When the image was taken [s], on the runtime's clock."""
    u: float
    """Pixel column of the box centre (x to the right)."""
    v: float
    """Pixel row of the box centre (y down)."""
    depth: float
    """z-depth [m] (along the optical axis, as the ZED reports it) of the ball's front surface at (u, v)."""


@dataclasses.dataclass
class RobotState:
    """The robot's sensors at one instant, joints in the SDK's serial order."""

    stamp: float
    """When the joints were measured [s], on the runtime's clock; the watchdog compares it to now."""
    joint_pos: np.ndarray
    """(23,) [rad]"""
    joint_vel: np.ndarray
    """(23,) [rad/s]"""
    gravity_base: np.ndarray
    """(3,) unit gravity direction in the base (trunk) frame, from the IMU."""
    ang_vel_base: np.ndarray
    """(3,) [rad/s] the IMU gyro, base frame."""
    detections: tuple[BallDetection, ...] = ()
    """Ball detections that arrived since the last read, oldest first."""
    privileged: dict[str, np.ndarray] | None = None
    """Simulation only: a teacher's privileged observation parts by layout name (true ball, base
    velocity, ...), unscaled."""
