"""SE(2) poses (x, y, yaw) as arrays whose last axis has 3 entries; NumPy arrays or torch tensors.

compose(a, b) is a then b (b expressed in a's frame); relative(a, b) = inverse(a) o b is b seen from a.
"""

from __future__ import annotations

import math

import numpy as np
import torch


def _lib(a):
    return torch if isinstance(a, torch.Tensor) else np


def wrap_angle(angle):
    return _lib(angle).remainder(angle + math.pi, 2.0 * math.pi) - math.pi


def compose(a, b):
    xp = _lib(a)
    c, s = xp.cos(a[..., 2]), xp.sin(a[..., 2])
    x = a[..., 0] + c * b[..., 0] - s * b[..., 1]
    y = a[..., 1] + s * b[..., 0] + c * b[..., 1]
    return xp.stack([x, y, wrap_angle(a[..., 2] + b[..., 2])], -1)


def inverse(a):
    xp = _lib(a)
    c, s = xp.cos(a[..., 2]), xp.sin(a[..., 2])
    return xp.stack([-c * a[..., 0] - s * a[..., 1], s * a[..., 0] - c * a[..., 1], -a[..., 2]], -1)


def relative(a, b):
    return compose(inverse(a), b)


def compose_sequence(start, deltas):
    """Poses after each of deltas[..., k, :] applied in turn from start[..., :]: (..., K, 3), in closed
    form (the heading is the running sum of the yaw changes; each translation is rotated by the heading
    before it). Angles are left unwrapped."""
    xp = _lib(start)
    heading = start[..., 2:3] + xp.cumsum(deltas[..., 2], -1)
    before = xp.concatenate([start[..., 2:3], heading[..., :-1]], -1)
    c, s = xp.cos(before), xp.sin(before)
    x = start[..., 0:1] + xp.cumsum(c * deltas[..., 0] - s * deltas[..., 1], -1)
    y = start[..., 1:2] + xp.cumsum(s * deltas[..., 0] + c * deltas[..., 1], -1)
    return xp.stack([x, y, heading], -1)


def transform_point(pose, point_xy):
    """A point given in the pose's frame, in the outer frame."""
    xp = _lib(pose)
    c, s = xp.cos(pose[..., 2]), xp.sin(pose[..., 2])
    return xp.stack([pose[..., 0] + c * point_xy[..., 0] - s * point_xy[..., 1],
                     pose[..., 1] + s * point_xy[..., 0] + c * point_xy[..., 1]], -1)
