"""The C MuJoCo backend's kernels (`kernels.physics`) against NumPy: each substep's targets under the
actuation delay, and the contacts, torque and power from the substeps' sensor values."""

from __future__ import annotations

import numpy as np
import warp as wp
from kernel_utils import arr, launch, vec_arr

from warpkick.kernels import physics
from warpkick.kernels.types import NUM_JOINTS, vecj


def test_each_substep_gets_the_previous_targets_during_the_delay():
    n, substeps = 4, 4
    rng = np.random.default_rng(0)
    now, before = rng.normal(size=(n, NUM_JOINTS)), rng.normal(size=(n, NUM_JOINTS))
    delay = np.array([0, 1, 3, 2])
    targets = wp.zeros((n, substeps), dtype=vecj, device="cpu")
    launch(physics.substep_targets, (n, substeps), [vec_arr(now), vec_arr(before), arr(delay, int)], [targets])
    expected = np.where((np.arange(substeps)[None, :] < delay[:, None])[..., None], before[:, None], now[:, None])
    np.testing.assert_allclose(targets.numpy(), expected, atol=1e-6)


def test_contacts_torque_and_power_from_the_sensor_values():
    n, substeps = 3, 4
    layout = physics.SensorLayout()
    names = ("left_foot_floor", "right_foot_floor", "robot_floor", "robot_robot", "ball_robot")
    for i, name in enumerate(names):
        setattr(layout, name, i)
    layout.actuator_force, layout.joint_vel = len(names), len(names) + NUM_JOINTS
    rng = np.random.default_rng(1)
    values = rng.normal(size=(n, substeps, len(names) + 2 * NUM_JOINTS))
    counts = rng.integers(0, 3, size=(n, substeps, len(names)))
    counts[..., 2] += counts[..., 0] + counts[..., 1]  # the whole robot's floor contacts include the feet's
    values[..., :len(names)] = counts
    feet, collisions = wp.zeros((n, 2), dtype=int, device="cpu"), wp.zeros(n, dtype=int, device="cpu")
    touches, torque, power = (wp.zeros(n, dtype=int, device="cpu"), wp.zeros(n, dtype=vecj, device="cpu"),
                              wp.zeros(n, dtype=float, device="cpu"))
    launch(physics.read_sensors, n, [layout, arr(values.astype(np.float32))], [feet, collisions, touches, torque, power])
    last = counts[:, -1]
    np.testing.assert_array_equal(feet.numpy(), last[:, :2])
    np.testing.assert_array_equal(collisions.numpy(), last[:, 2] - last[:, 0] - last[:, 1] + last[:, 3])
    np.testing.assert_array_equal(touches.numpy(), counts[..., 4].sum(1))  # every substep's touches
    tau, qdot = values[..., 5:5 + NUM_JOINTS], values[..., 5 + NUM_JOINTS:]
    np.testing.assert_allclose(torque.numpy(), tau[:, -1], rtol=1e-5)
    np.testing.assert_allclose(power.numpy(), np.abs(tau * qdot).sum(-1).mean(1), rtol=1e-4)
