"""Small helpers to launch a kernel on the cpu device with NumPy inputs and read NumPy outputs."""

from __future__ import annotations

import numpy as np
import warp as wp

from warpkick.kernels.types import NUM_JOINTS, vecj


def arr(x, dtype=float, requires_grad=False) -> wp.array:
    return wp.array(np.asarray(x), dtype=dtype, device="cpu", requires_grad=requires_grad)


def vec_arr(x, requires_grad=False) -> wp.array:
    x = np.asarray(x, dtype=np.float32)
    dtype = {2: wp.vec2, 3: wp.vec3, 4: wp.quat, NUM_JOINTS: vecj}[x.shape[-1]]
    if x.ndim == 3:
        return wp.array(x, dtype=dtype, shape=x.shape[:2], device="cpu", requires_grad=requires_grad)
    return wp.array(x, dtype=dtype, device="cpu", requires_grad=requires_grad)


def vj(x) -> vecj:
    return vecj(*np.asarray(x, dtype=np.float32).tolist())


def launch(kernel, dim, inputs, outputs=()):
    wp.launch(kernel, dim=dim, inputs=list(inputs), outputs=list(outputs), device="cpu")
    wp.synchronize_device("cpu")
