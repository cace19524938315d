"""The OpenGL backend MuJoCo renders offscreen with, chosen once per process.

MuJoCo reads `$MUJOCO_GL` when it is first imported and, when it is unset, uses GLFW, which needs a
display. `offscreen()` keeps a `$MUJOCO_GL` that the user set and otherwise tries EGL (a GPU's driver,
or Mesa's on a CPU), then OSMesa (Mesa's software rasterizer), then GLFW where a display exists. Each
is tried in a short subprocess: a backend that fails in this process would leave PyOpenGL bound to its
platform and the next one could not load. The first that renders is used here too, also when mujoco was
imported before (its `Renderer` is pointed at that backend's context). When none renders, `RenderError`
says what each one answered and what to install.
"""

from __future__ import annotations

import ctypes.util
import importlib
import os
import subprocess
import sys

CANDIDATES = ("egl", "osmesa", "glfw")
LIBRARIES = {"egl": ("EGL", "libegl1 (Mesa's EGL) or a GPU driver"), "osmesa": ("OSMesa", "libosmesa6")}
PROBE = """
import mujoco
m = mujoco.MjModel.from_xml_string("<mujoco><worldbody><geom size='1'/></worldbody></mujoco>")
r = mujoco.Renderer(m, 8, 8)
r.update_scene(mujoco.MjData(m))
r.render()
"""
PROBE_TIMEOUT_S = 120

_chosen: str | None = None


class RenderError(ValueError):
    """No OpenGL backend can render offscreen here (or the one asked for with $MUJOCO_GL cannot)."""


def has_display() -> bool:
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def why_not(name: str) -> str | None:
    """None if MuJoCo renders with backend `name` here, else the reason in a few words."""
    library = LIBRARIES.get(name)
    if library and ctypes.util.find_library(library[0]) is None:
        return f"lib{library[0]} not found (apt-get install {library[1]})"
    if name == "glfw" and not has_display():
        return "no display (DISPLAY is not set)"
    env = {k: v for k, v in os.environ.items() if k != "PYOPENGL_PLATFORM"}
    env["MUJOCO_GL"] = name
    try:
        run = subprocess.run([sys.executable, "-c", PROBE], check=False, env=env, capture_output=True, text=True,
                             timeout=PROBE_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        return f"a test render did not finish in {PROBE_TIMEOUT_S} s"
    if run.returncode == 0:
        return None
    lines = [line.strip() for line in run.stderr.splitlines() if line.strip()]
    return (lines[-1] if lines else f"a test render exited with code {run.returncode}")[:200]


def _use(name: str) -> None:
    os.environ["MUJOCO_GL"] = name
    if "mujoco" in sys.modules:  # imported before a backend was chosen: its Renderer reads this attribute
        from mujoco.rendering.classic import gl_context

        gl_context.GLContext = importlib.import_module(f"mujoco.{name}").GLContext


def offscreen() -> str:
    """The backend this process renders with (probed on the first call); a RenderError if there is none."""
    global _chosen
    if _chosen is None:
        asked = os.environ.get("MUJOCO_GL", "").strip().lower()
        names = (asked,) if asked else CANDIDATES
        failures = {}
        for name in names:
            reason = why_not(name)
            if reason is None:
                _use(name)
                _chosen = name
                break
            failures[name] = reason
        else:
            tried = "; ".join(f"{n}: {r}" for n, r in failures.items())
            if asked:
                raise RenderError(f"MUJOCO_GL={asked} cannot render offscreen here ({tried}); unset MUJOCO_GL to "
                                  f"try {', '.join(CANDIDATES)} in turn")
            raise RenderError(f"no OpenGL backend renders offscreen here ({tried}): install Mesa's EGL (libegl1) "
                              "or OSMesa (libosmesa6), or run where a GPU driver or a display is")
    return _chosen
