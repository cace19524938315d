"""Detect worlds whose simulation can no longer be trusted, so they are reported and reset."""

from __future__ import annotations

import dataclasses

import warp as wp

from warpkick.kernels.types import Health, PhysicsView

BAD_NONFINITE = 1
BAD_CONSTRAINTS = 2  # this world's constraints or contacts did not fit its buffers: some were dropped
BAD_CONTACTS = 4  # the shared contact buffer overflowed: every world's contacts are suspect
BAD_VELOCITY = 8  # an exploding state (|qvel| above the limit)
BAD_UNSTABLE = 16  # the simulator found the state unstable and restarted the world itself (C MuJoCo)


@dataclasses.dataclass(frozen=True)
class OverflowBits:
    """Which bits of a backend's `PhysicsView.overflow` mean what."""

    constraints: int
    """This world's constraints or contacts were dropped (its own buffers were too small)."""
    shared_contacts: int
    """The contact buffer that all worlds share overflowed."""
    unstable: int
    """The simulator restarted the world after a bad position, velocity or acceleration."""


@wp.kernel
def check_worlds(
    # Data in:
    qpos: wp.array2d(dtype=float),
    qvel: wp.array2d(dtype=float),
    overflow: wp.array(dtype=int),
    # In:
    constraint_overflow_bits: int,
    contact_overflow_bits: int,
    unstable_bits: int,
    max_abs_qvel: float,
    # Out:
    bad: wp.array(dtype=int),
    bad_total: wp.array(dtype=int),
    contact_overflow_total: wp.array(dtype=int),
):
    """bad[w] is a bitmask of BAD_*; totals accumulate until the host reads and clears them."""
    w = wp.tid()
    flags = int(0)
    for i in range(qpos.shape[1]):
        if not wp.isfinite(qpos[w, i]):
            flags = flags | BAD_NONFINITE
    for i in range(qvel.shape[1]):
        v = qvel[w, i]
        if not wp.isfinite(v):
            flags = flags | BAD_NONFINITE
        elif wp.abs(v) > max_abs_qvel:
            flags = flags | BAD_VELOCITY
    if (overflow[w] & constraint_overflow_bits) != 0:
        flags = flags | BAD_CONSTRAINTS
    if (overflow[w] & contact_overflow_bits) != 0:
        flags = flags | BAD_CONTACTS
        if w == 0:
            wp.atomic_add(contact_overflow_total, 0, 1)
    if (overflow[w] & unstable_bits) != 0:
        flags = flags | BAD_UNSTABLE
    bad[w] = flags
    if flags != 0:
        wp.atomic_add(bad_total, 0, 1)


def check(view: PhysicsView, bits: OverflowBits, h: Health, max_abs_qvel: float) -> None:
    wp.launch(check_worlds, dim=h.bad.shape[0], device=h.bad.device, inputs=[
        view.qpos, view.qvel, view.overflow, bits.constraints, bits.shared_contacts, bits.unstable, max_abs_qvel,
    ], outputs=[h.bad, h.bad_total, h.contact_overflow_total])
