"""A recorded world as a clip: the follow camera's frames with an overlay of what the policy is told
and sees, and of what happens.

The overlay's text gives the episode time, the command (v^x, omega^z), the ball's distance and speed,
the perceived ball (the student's input: the last detection, its age, or that the ball is out of the
head camera's view) and the touches, kicks and goals so far; a ring marks the last detection in the
picture, and a banner shows each event (touch, kick, goal, fall, a new episode) for `EVENT_HOLD_S`.
A kick is what the evaluation counts as one (`kernels.evaluation`): the ball, free of the robot,
reaching `KICK_SPEED` within `TOUCH_WINDOW` steps of a touch.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator, Sequence
from pathlib import Path

import mujoco
import numpy as np

from warpkick.kernels.evaluation import KICK_SPEED, TOUCH_WINDOW
from warpkick.render import overlay, video
from warpkick.render.frames import Renderer
from warpkick.render.record import Recording
from warpkick.sim import scene, t1

EVENT_HOLD_S = 1.0
"""How long an event's banner stays on [s]."""
PERCEIVED_HOLD_S = 0.5
"""A detection is marked until it is this old [s] (the next one is due 0.1 s after it)."""
PERCEIVED_COLOR = (60, 200, 255)
FPS = 25.0
"""Frames per second of a clip: every second control step at 50 Hz."""


@dataclasses.dataclass(frozen=True)
class Events:
    """Per step of one world: where each kind of event happens (the first step of a touch)."""

    touch: np.ndarray
    kick: np.ndarray
    goal: np.ndarray
    fall: np.ndarray
    new_episode: np.ndarray
    """A time-out: the episode ended and the world was reset."""

    def banners(self, ball_speed: np.ndarray) -> list[str]:
        """The banner of each step's event ('' where none); the most telling wins in a step of several."""
        out = []
        for t in range(len(self.touch)):
            if self.goal[t]:
                out.append("GOAL")
            elif self.fall[t]:
                out.append("FALL")
            elif self.kick[t]:
                out.append(f"KICK {ball_speed[t]:.1f} m/s")
            elif self.touch[t]:
                out.append("TOUCH")
            elif self.new_episode[t]:
                out.append("NEW EPISODE")
            else:
                out.append("")
        return out


def _rising(flags: np.ndarray) -> np.ndarray:
    return flags & ~np.concatenate([[False], flags[:-1]])


def events(rec: Recording, world: int) -> Events:
    touching = rec.ball_robot_count[:, world] > 0
    speed = np.linalg.norm(rec.ball_vel[:, world, :2], axis=-1)
    kicking = (speed >= KICK_SPEED) & (rec.steps_since_touch[:, world] <= TOUCH_WINDOW) & ~touching
    done, time_out = rec.done[:, world].astype(bool), rec.time_out[:, world].astype(bool)
    return Events(_rising(touching), _rising(kicking), rec.scored[:, world] > 0, done & ~time_out, done & time_out)


def _rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate vectors v (n, 3) by unit quaternions q (n, 4) (w, x, y, z)."""
    w, u = q[:, :1], q[:, 1:]
    c = np.cross(u, v)
    return v + 2.0 * w * c + 2.0 * np.cross(u, c)


def _conjugate(q: np.ndarray) -> np.ndarray:
    return q * np.array([1.0, -1.0, -1.0, -1.0])


@dataclasses.dataclass(frozen=True)
class Track:
    """One world's trunk, ball and perceived ball per step, world frame."""

    trunk: np.ndarray
    ball: np.ndarray
    perceived: np.ndarray
    """The last detection at each step, world frame [m] (NaN before the episode's first one)."""
    perceived_age: np.ndarray
    """Steps since that detection (-1: none yet this episode)."""

    @classmethod
    def of(cls, mjm: mujoco.MjModel, rec: Recording, world: int) -> Track:
        trunk_adr = mjm.jnt_qposadr[mjm.body_jntadr[mjm.body(t1.TRUNK).id]]
        ball_adr = mjm.jnt_qposadr[mjm.joint(scene.BALL_JOINT).id]
        q = rec.qpos[:, world]
        trunk, quat, ball = q[:, trunk_adr:trunk_adr + 3], q[:, trunk_adr + 3:trunk_adr + 7], q[:, ball_adr:ball_adr + 3]
        quat = quat / np.linalg.norm(quat, axis=-1, keepdims=True)
        # the detection gives base-frame xy; its height in that frame is taken as the true ball's
        ball_base = _rotate(_conjugate(quat), ball - trunk)
        obs = rec.ball_obs_base[:, world]
        seen_base = np.concatenate([obs, ball_base[:, 2:]], axis=-1)
        seen_world = trunk + _rotate(quat, seen_base)
        detected = np.any(obs != 0.0, axis=-1)
        perceived = np.full_like(seen_world, np.nan)
        age = np.full(len(q), -1)
        last = -1
        for t in range(len(q)):
            if rec.done[t, world]:
                last = -1
            if detected[t]:
                last = t
            if last >= 0:
                perceived[t], age[t] = seen_world[last], t - last
        return cls(trunk, ball, perceived, age)


def frame_stride(control_dt: float, fps: float) -> int:
    """Control steps per video frame that play a recording in real time at about `fps`."""
    if fps <= 0:
        raise ValueError(f"a video needs fps > 0, got {fps}")
    return max(1, round(1.0 / (fps * control_dt)))


class Annotations:
    """What the overlay shows at each step of one recorded world."""

    def __init__(self, mjm: mujoco.MjModel, rec: Recording, world: int, title: str = ""):
        self.rec, self.world, self.title = rec, world, title
        self.track, ev = Track.of(mjm, rec, world), events(rec, world)
        self.banners = ev.banners(np.linalg.norm(rec.ball_vel[:, world, :2], axis=-1))
        self.counts = np.cumsum(np.stack([ev.touch, ev.kick, ev.goal]), axis=1)
        self.hold = round(EVENT_HOLD_S / rec.control_dt)
        self.perceived_hold = round(PERCEIVED_HOLD_S / rec.control_dt)

    def lines(self, t: int) -> list[str]:
        rec, w, track, dt = self.rec, self.world, self.track, self.rec.control_dt
        cmd, age = rec.command[t, w], track.perceived_age[t]
        seen = "none yet" if age < 0 else f"{age * dt:.2f} s old"
        if not rec.ball_in_fov[t, w]:
            seen += ", ball out of view"
        return [f"{self.title}  t {rec.episode_step[t, w] * dt:4.1f} s".strip(),
                f"command  v {cmd[0]:.2f} m/s  yaw {cmd[2]:+.2f} rad/s",
                (f"ball {np.linalg.norm((track.ball[t] - track.trunk[t])[:2]):.2f} m away, "
                 f"{np.linalg.norm(rec.ball_vel[t, w, :2]):.2f} m/s"),
                f"perceived ball: {seen}",
                f"touches {self.counts[0, t]}  kicks {self.counts[1, t]}  goals {self.counts[2, t]}"]

    def banner(self, t: int) -> str:
        """The latest event's banner while it is held ('' when none)."""
        recent = [b for b in self.banners[max(0, t - self.hold + 1):t + 1] if b]
        return recent[-1] if recent else ""

    def perceived(self, t: int) -> np.ndarray | None:
        """The last detection, world frame, while it is recent enough to mark."""
        age = self.track.perceived_age[t]
        return self.track.perceived[t] if 0 <= age <= self.perceived_hold else None


def frames(renderer: Renderer, rec: Recording, world: int, fps: float, title: str = "") -> Iterator[np.ndarray]:
    """The annotated frames of world `world` of a recording, at about `fps` (real time)."""
    stride = frame_stride(rec.control_dt, fps)
    notes = Annotations(renderer.mjm, rec, world, title)
    for t, frame in zip(range(0, rec.steps, stride), renderer.frames(rec.qpos[::stride, world], stride * rec.control_dt)):
        markers = []
        perceived = notes.perceived(t)
        if perceived is not None:
            x, y = frame.view.project(perceived)[0]
            markers.append(overlay.Marker((float(x), float(y)), PERCEIVED_COLOR, "perceived"))
        yield overlay.draw(frame.image, notes.lines(t), notes.banner(t), markers)


def render(mjm: mujoco.MjModel, rec: Recording, worlds: Sequence[int] = (0,), fps: float = FPS,
           size: tuple[int, int] = (640, 360), title: str = "") -> Iterator[np.ndarray]:
    """The clips of `worlds`, one after another: frames (height, width, 3), rendered as they are taken."""
    for w in worlds:
        if not 0 <= w < rec.worlds:
            raise ValueError(f"world {w} was not recorded (worlds 0-{rec.worlds - 1} were)")
    renderer = Renderer(mjm, *size)

    def clips() -> Iterator[np.ndarray]:
        with renderer:
            for w in worlds:
                yield from frames(renderer, rec, w, fps, f"{title}  world {w}".strip() if len(worlds) > 1 else title)

    return clips()


def write(path: str | Path, mjm: mujoco.MjModel, rec: Recording, worlds: Sequence[int] = (0,), fps: float = FPS,
          size: tuple[int, int] = (640, 360), title: str = "", overwrite: bool = False) -> Path:
    """Render the clips of `worlds` into one video file (.mp4 or .gif); an existing file only with `overwrite`."""
    path = Path(path)
    video.check_path(path, overwrite)
    images = render(mjm, rec, worlds, fps, size, title)
    return video.write(path, images, 1.0 / (frame_stride(rec.control_dt, fps) * rec.control_dt), overwrite)
