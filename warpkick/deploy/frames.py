"""Frame helpers in NumPy, as `warpkick.kernels.geometry` computes them. Quaternions are MuJoCo's
(w, x, y, z)."""

from __future__ import annotations

import numpy as np


def quat_rotate_inv(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate v from the world frame into the body frame of orientation q (float32, like the kernel)."""
    q = np.asarray(q, np.float32)
    v = np.asarray(v, np.float32)
    w, u = q[0], -q[1:4]
    return v + np.float32(2.0) * cross3(u, cross3(u, v) + w * v)


def cross3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """np.cross of two 3-vectors, bit for bit, without its array machinery (8x faster: it runs 10 times a tick)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]], a.dtype)


def yaw_of(q: np.ndarray) -> float:
    w, x, y, z = (float(c) for c in q)
    return float(np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z)))


def roll_pitch_from_gravity(gravity_base: np.ndarray) -> tuple[float, float]:
    """Roll and pitch [rad] of the base (ZYX Euler) from the gravity direction in the base frame,
    g_base = (sin p, -sin r cos p, -cos r cos p)."""
    gx, gy, gz = (float(c) for c in gravity_base)
    return float(np.arctan2(-gy, -gz)), float(np.arcsin(np.clip(gx, -1.0, 1.0)))
