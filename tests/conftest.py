"""Shared fixtures: every test runs Warp on the `cpu` device; the Booster reference is optional."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
import warp as wp

from warpkick import quiet_warp

quiet_warp()
wp.init()

REFERENCE_DIR = Path(os.environ.get("WARPKICK_T1_REFERENCE", Path(__file__).resolve().parents[1] / ".." / "shared"
                                    / "reference" / "booster_t1"))


@pytest.fixture(scope="session")
def reference_dir() -> Path:
    if not (REFERENCE_DIR / "T1_serial.urdf").is_file():
        pytest.skip(f"Booster T1 reference description not found at {REFERENCE_DIR} (set WARPKICK_T1_REFERENCE)")
    return REFERENCE_DIR


@pytest.fixture(autouse=True)
def warp_cpu():
    with wp.ScopedDevice("cpu"):
        yield
