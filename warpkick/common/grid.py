"""The evaluation's grid protocol as data, for the batched evaluation (`eval.protocol`) and the deploy
runtime's sim-to-sim (`deploy.sim2sim`) alike: the ball at the points of a 9 x 9 grid over
[-1.5, 6.5] x [-4, 4] (1 m steps), the robot drawn around it as the kick task starts, 20 s a trial."""

from __future__ import annotations

import numpy as np

GRID_X = (-1.5, 6.5)
GRID_Y = (-4.0, 4.0)
GRID_STEP = 1.0
"""The paper's grid [m]: ball x (the goal at +x), ball y, spacing."""
GRID_ROBOT_ANNULUS = (0.5, 2.0)
"""The robot starts uniform by area this far from the ball [m], with a uniform heading (the kick task's start)."""
KICK_TRIAL_S = 20.0
"""Time limit of a kick trial [s] (the grid and the real-world protocols)."""


def grid_points(lo: float, hi: float, step: float) -> np.ndarray:
    n = int(round((hi - lo) / step)) + 1
    return lo + step * np.arange(n)


def grid_positions(grid_x: tuple[float, float], grid_y: tuple[float, float],
                   step: float) -> tuple[np.ndarray, tuple[int, int]]:
    """The grid's ball positions, (nx * ny, 2) with x the slower index, and (nx, ny)."""
    xs, ys = grid_points(*grid_x, step), grid_points(*grid_y, step)
    return np.array([(x, y) for x in xs for y in ys], dtype=np.float32), (len(xs), len(ys))
