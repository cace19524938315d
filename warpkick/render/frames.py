"""Frames of recorded physics states (qpos of one world, step after step), seen by a camera that
follows the robot: from behind it and a little to the side, so that what it walks toward is in the
picture and its trunk does not hide a ball straight ahead.

`Renderer.frames` yields, per state, the picture (or, with `segmentation`, each pixel's geom id) and the
`View` it was taken with, which projects world points into the picture (overlays mark the perceived
ball with it). The GL backend is `backend.offscreen()`'s.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterator
from typing import Self

import mujoco
import numpy as np

from warpkick.render import backend
from warpkick.sim import t1


@dataclasses.dataclass(frozen=True)
class FollowCamera:
    distance: float = 3.5
    """From the robot's trunk [m]."""
    elevation_deg: float = -22.0
    side_deg: float = 35.0
    """How far round from straight behind the robot the camera stands [deg]."""
    lag_s: float = 0.5
    """Time constant with which the camera follows the trunk and its heading: the gait's sway and quick
    turns do not shake the picture."""
    jump_m: float = 1.0
    """A trunk that moves further than this between two frames (a new episode) is followed at once."""


@dataclasses.dataclass(frozen=True)
class View:
    """The camera of one frame, as OpenGL drew it."""

    pos: np.ndarray
    forward: np.ndarray
    up: np.ndarray
    frustum: tuple[float, float, float, float]
    """(horizontal centre, bottom, top, near) of the near plane [m]; its width follows the picture's aspect."""
    width: int
    height: int

    def project(self, points: np.ndarray) -> np.ndarray:
        """Pixel coordinates (x right, y down) of world points (n, 3); NaN for points behind the camera."""
        right = np.cross(self.forward, self.up)
        rel = np.atleast_2d(points) - self.pos
        depth = rel @ self.forward
        centre, bottom, top, near = self.frustum
        half_width = 0.5 * (top - bottom) * self.width / self.height
        with np.errstate(divide="ignore", invalid="ignore"):
            x = (rel @ right) * near / depth
            y = (rel @ self.up) * near / depth
        px = np.stack([(x - (centre - half_width)) / (2 * half_width) * self.width,
                       (top - y) / (top - bottom) * self.height], axis=-1)
        px[depth <= near] = np.nan
        return px


@dataclasses.dataclass(frozen=True)
class Frame:
    image: np.ndarray
    """(height, width, 3) uint8, or with segmentation (height, width) int32: the geom id of each pixel, -1
    where no geom is."""
    view: View


class Renderer:
    """MuJoCo's offscreen renderer for one model, with the follow camera."""

    def __init__(self, mjm, width: int = 640, height: int = 360, camera: FollowCamera = FollowCamera()):
        limit = (mjm.vis.global_.offwidth, mjm.vis.global_.offheight)
        if not (0 < width <= limit[0] and 0 < height <= limit[1]):
            raise ValueError(f"a frame of {width} x {height} does not fit the model's offscreen buffer "
                             f"({limit[0]} x {limit[1]}): give a width and height within it")
        backend.offscreen()
        self.mjm, self.width, self.height, self.camera = mjm, width, height, camera
        self._gl = mujoco.Renderer(mjm, height=height, width=width)
        self._data = mujoco.MjData(mjm)
        self._trunk = mjm.body(t1.TRUNK).id

    def frames(self, qpos: np.ndarray, frame_dt: float, segmentation: bool = False) -> Iterator[Frame]:
        """One frame per row of `qpos` (states `frame_dt` seconds apart)."""
        data, cam = self._data, mujoco.MjvCamera()
        cam.type = mujoco.mjtCamera.mjCAMERA_FREE
        if segmentation:
            self._gl.enable_segmentation_rendering()
        follow = self.camera
        alpha = 1.0 - math.exp(-frame_dt / follow.lag_s)
        lookat = heading = None
        try:
            for q in qpos:
                data.qpos[:] = q
                mujoco.mj_forward(self.mjm, data)
                trunk = data.xpos[self._trunk].copy()
                yaw = math.atan2(data.xmat[self._trunk][3], data.xmat[self._trunk][0])
                if lookat is None or np.linalg.norm(trunk[:2] - lookat[:2]) > follow.jump_m:
                    lookat, heading = trunk, yaw
                else:
                    lookat = lookat + alpha * (trunk - lookat)
                    heading += alpha * math.remainder(yaw - heading, 2 * math.pi)
                cam.lookat[:] = lookat
                cam.azimuth = math.degrees(heading) + follow.side_deg
                cam.elevation, cam.distance = follow.elevation_deg, follow.distance
                self._gl.update_scene(data, cam)
                image = self._gl.render()
                if segmentation:
                    image = np.where(image[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM), image[..., 0], -1)
                yield Frame(image, self._view())
        finally:
            self._gl.disable_segmentation_rendering()

    def _view(self) -> View:
        gl = mujoco.mjv_averageCamera(self._gl.scene.camera[0], self._gl.scene.camera[1])
        return View(np.array(gl.pos), np.array(gl.forward), np.array(gl.up),
                    (gl.frustum_center, gl.frustum_bottom, gl.frustum_top, gl.frustum_near),
                    self.width, self.height)

    def close(self) -> None:
        self._gl.close()

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

