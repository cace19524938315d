"""What a simulated trial of the runtime draws, in `sim2sim` and the odometry's rollouts alike: the chase
protocol's robot annulus around the ball and reach distance, a point in an annulus, and a command from the
policy's trained ranges."""

from __future__ import annotations

import math

import numpy as np

from warpkick.deploy.runtime import Command

REACH_DISTANCE = 0.5
CHASE_ROBOT_ANNULUS = (0.5, 4.0)


def annulus_point(rng: np.random.Generator, center: np.ndarray, r_min: float, r_max: float) -> np.ndarray:
    """Uniform by area in r_min <= |p - center| <= r_max."""
    r = math.sqrt(rng.uniform(r_min**2, r_max**2))
    phi = rng.uniform(-math.pi, math.pi)
    return np.asarray(center) + r * np.array([math.cos(phi), math.sin(phi)])


def sample_command(rng: np.random.Generator, metadata) -> Command:
    return Command(rng.uniform(*metadata.lin_speed), rng.uniform(*metadata.yaw_rate),
                   rng.uniform(*metadata.gait_frequency))
