"""Shared Warp types."""

import warp as wp

NUM_JOINTS = 23
"""Actuated joints of the Booster T1 (`warpkick.sim.t1.NUM_JOINTS` is checked against it)."""

vecj = wp.types.vector(length=NUM_JOINTS, dtype=wp.float32)
"""One value per actuated joint, in the SDK's serial joint order."""
