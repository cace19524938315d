"""Watch a policy: `python -m warpkick.play --checkpoint checkpoints/chase/checkpoint.pt`.

Runs the policy (deterministic: the Gaussian's mean) in `--worlds` worlds on the checkpoint's own
training config, without pushes, as the evaluation does, and either opens MuJoCo's interactive viewer
on world 0 (where a display exists) or writes an MP4 / GIF of every world, one after another, seen by
a camera that follows the robot, with an overlay of the command, the perceived ball (the student's
noisy, 10 Hz, dropped-out detection) and the events: touch, kick, goal, fall (`warpkick.render.clip`).
Offscreen rendering picks EGL, then OSMesa (`warpkick.render.backend`), or says why neither works.

Starts: by default the ball anywhere in the checkpoint's ball region and the robot 0.5-4 m from it,
as the chase task draws them; `--ball X Y` (world frame [m]) or `--grid I J` (the evaluation grid's
point: x = -1.5 + I, y = -4 + J for the default 1 m grid) fix the ball, `--robot X Y YAW_DEG` the robot
too; `--real K` is the real-world protocol's position K (0-4) with its robot start, on its field.
`--checkpoint` takes a file, a run folder (its latest checkpoint) or `runs/<run>@<iteration>`.
"""

from __future__ import annotations

import dataclasses
import math
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Literal

import numpy as np
import torch
import tyro

from warpkick import quiet_warp
from warpkick.common.checkpoint import CheckpointError, checkpoint_path
from warpkick.common.grid import grid_points
from warpkick.eval.protocol import (
    EvalConfig,
    eval_stage_config,
    evaluated_policy,
    make_trials,
    protocol_stage_config,
)
from warpkick.render import backend, clip, video
from warpkick.render.frames import FollowCamera
from warpkick.render.record import Recorder, Recording
from warpkick.sim.core import checked_device, resolve_device
from warpkick.sim.env import StrikerEnv


@dataclasses.dataclass
class PlayConfig:
    checkpoint: str = ""
    """The policy: a checkpoint file, a run folder (its latest checkpoint) or runs/<run>@<iteration>."""
    mode: Literal["auto", "viewer", "video"] = "auto"
    """viewer: MuJoCo's interactive viewer (needs a display); video: write --out; auto: the viewer where a
    display exists and no --out is given, else a video."""
    out: str = ""
    """The video (.mp4 or .gif); default: runs/play/<run folder>-<iteration>.mp4."""
    seconds: float = 10.0
    """How long to play [s]; an episode ends at a fall or after this long (the viewer then starts another)."""
    worlds: int = 1
    """Worlds played side by side; the video shows them one after another, the viewer world 0."""
    ball: tuple[float, float] | None = None
    """The ball's start, world xy [m] (the opponent goal is at x = +field_length / 2)."""
    grid: tuple[int, int] | None = None
    """The ball at point (I, J) of the evaluation's 9 x 9 grid (I along x from -1.5 m, J along y from -4 m)."""
    robot: tuple[float, float, float] | None = None
    """The robot's start: x [m], y [m], heading [deg] (with --ball or --grid); default: 0.5-4 m from the ball."""
    real: int | None = None
    """The real-world protocol's ball position K (0-4) and robot start, on the Kid-Size field."""
    seed: int = 0
    randomize: bool = False
    """Domain-randomize the robot's dynamics as in training (pushes stay off)."""
    device: str = "auto"
    width: int = 640
    height: int = 360
    fps: float = clip.FPS
    overwrite: bool = False
    """Replace a video file that exists."""


def protocol_of(cfg: PlayConfig) -> EvalConfig:
    """The evaluation protocol whose field and starts the options ask for."""
    if sum(x is not None for x in (cfg.ball, cfg.grid, cfg.real)) > 1:
        raise ValueError("give at most one of --ball, --grid and --real")
    if cfg.robot is not None and cfg.ball is None and cfg.grid is None:
        raise ValueError("--robot needs the ball's start too: give --ball X Y or --grid I J")
    if not (math.isfinite(cfg.seconds) and cfg.seconds > 0):
        raise ValueError(f"--seconds must be a number > 0, got {cfg.seconds}")
    if cfg.worlds < 1:
        raise ValueError(f"--worlds must be >= 1, got {cfg.worlds}")
    protocol = "real" if cfg.real is not None else "grid" if cfg.ball is not None or cfg.grid is not None else "chase"
    return EvalConfig(protocol=protocol, trials=cfg.worlds, episode_s=cfg.seconds, seed=cfg.seed,
                      randomize=cfg.randomize, device=cfg.device)


def placements(cfg: PlayConfig, ecfg: EvalConfig, stage_cfg) -> tuple[np.ndarray, np.ndarray | None] | None:
    """Per world the ball's start and, if fixed, the robot's (x, y, yaw [rad]); None: drawn as in training."""
    half_l, half_w = stage_cfg.scene.field_length / 2, stage_cfg.scene.field_width / 2
    n = cfg.worlds
    if cfg.real is not None:
        trials = make_trials(ecfg, stage_cfg)
        if not 0 <= cfg.real < len(trials.positions):
            raise ValueError(f"--real is a position 0-{len(trials.positions) - 1}, got {cfg.real}")
        first = int(np.argmax(trials.position == cfg.real))
        return np.tile(trials.ball_xy[first], (n, 1)), np.tile(trials.robot_pose[first], (n, 1))
    if cfg.grid is not None:
        xs, ys = grid_points(*ecfg.grid_x, ecfg.grid_step), grid_points(*ecfg.grid_y, ecfg.grid_step)
        i, j = cfg.grid
        if not (0 <= i < len(xs) and 0 <= j < len(ys)):
            raise ValueError(f"--grid is a point (I, J) with I in 0-{len(xs) - 1} and J in 0-{len(ys) - 1}, got {cfg.grid}")
        ball = (xs[i], ys[j])
    elif cfg.ball is not None:
        ball = cfg.ball
    else:
        return None
    for name, (x, y) in (("--ball", ball), ("--robot", cfg.robot[:2] if cfg.robot else ball)):
        if not (abs(x) < half_l and abs(y) < half_w):
            raise ValueError(f"{name} ({x:g}, {y:g}) is off the {2 * half_l:g} x {2 * half_w:g} m field "
                             f"(|x| < {half_l:g}, |y| < {half_w:g})")
    ball_xy = np.tile(np.array(ball, np.float32), (n, 1))
    if cfg.robot is None:
        return ball_xy, None
    x, y, yaw_deg = cfg.robot
    return ball_xy, np.tile(np.array([x, y, math.radians(yaw_deg)], np.float32), (n, 1))


def use_viewer(cfg: PlayConfig) -> bool:
    if cfg.mode == "viewer":
        if not backend.has_display():
            raise ValueError("--mode viewer needs a display (DISPLAY is not set); write a video with --mode video")
        if cfg.out:
            raise ValueError("--out is a video file: give --mode video (or auto) with it, not --mode viewer")
        return True
    return cfg.mode == "auto" and not cfg.out and backend.has_display()


def default_out(path: Path, ckpt: dict) -> Path:
    return Path("runs") / "play" / f"{path.resolve().parent.name}-{ckpt.get('iteration', 0)}.mp4"


@dataclasses.dataclass
class Session:
    """A policy in its env, ready to play (everything checked, nothing written)."""

    env: StrikerEnv
    act: Callable[[dict[str, torch.Tensor]], torch.Tensor]
    title: str
    out: Path | None
    """The video to write; None: the viewer."""


def prepare(cfg: PlayConfig) -> Session:
    """Check the options, load the policy and build its env with the starts asked for."""
    if not cfg.checkpoint:
        raise ValueError("give --checkpoint PATH (a checkpoint file, a run folder or runs/<run>@<iteration>)")
    ecfg = protocol_of(cfg)
    checked_device(cfg.device)
    viewer = use_viewer(cfg)
    path = checkpoint_path(cfg.checkpoint)
    device = torch.device(resolve_device(cfg.device))
    ckpt, policy, group = evaluated_policy(str(path), device)
    base = protocol_stage_config(ecfg, ckpt)
    start = placements(cfg, ecfg, base)
    out = None
    if not viewer:
        out = Path(cfg.out) if cfg.out else default_out(path, ckpt)
        video.check_path(out, cfg.overwrite)
        if not (0 < cfg.width <= 1280 and 0 < cfg.height <= 720 and cfg.width % 2 == 0 and cfg.height % 2 == 0):
            raise ValueError(f"--width and --height must be even numbers within 1280 x 720, got {cfg.width} x "
                             f"{cfg.height}")
        print(f"[play] rendering offscreen with {backend.offscreen()}", flush=True)
    env = StrikerEnv(eval_stage_config(ecfg, base, cfg.worlds), history=group == "history")
    if start is not None:
        env.fix_placements(*start)

    def act(observations: dict[str, torch.Tensor]) -> torch.Tensor:
        return policy(observations[group])

    return Session(env, act, f"{ckpt['stage']} it {ckpt.get('iteration', '?')}", out)


def record(session: Session, seconds: float) -> Recording:
    """Every world from a reset for `seconds`."""
    env = session.env
    recorder = Recorder(env, env.nworld)
    env.reset()
    recorder.capture()
    with torch.no_grad():
        for _ in range(env.steps(seconds)):
            env.step(session.act(env.observations))
            recorder.capture()
    return recorder.recording()


def play(cfg: PlayConfig) -> Path | None:
    """Play as `cfg` asks; returns the video written (None after the viewer)."""
    session = prepare(cfg)
    if session.out is None:
        view(session)
        return None
    rec = record(session, cfg.seconds)
    return clip.write(session.out, session.env.mjm, rec, range(rec.worlds), cfg.fps, (cfg.width, cfg.height),
                      session.title, cfg.overwrite)


def view(session: Session) -> None:
    """MuJoCo's viewer on world 0, in real time, with the overlay's text and a sphere at the perceived
    ball, until its window is closed; an episode's annotations start again when it ends."""
    import mujoco
    import mujoco.viewer

    env, act, title = session.env, session.act, session.title
    data = mujoco.MjData(env.mjm)
    recorder = Recorder(env, 1)
    env.reset()
    recorder.capture()
    dt = env.cfg.sim.control_dt
    with mujoco.viewer.launch_passive(env.mjm, data) as handle, torch.no_grad():
        handle.cam.type = mujoco.mjtCamera.mjCAMERA_TRACKING
        handle.cam.trackbodyid = env.index.trunk_body
        handle.cam.distance, handle.cam.elevation = FollowCamera.distance, FollowCamera.elevation_deg
        while handle.is_running():
            tick = time.perf_counter()
            _, _, done, _ = env.step(act(env.observations))
            if bool(done[0]):
                recorder.clear()
            recorder.capture()
            rec = recorder.recording()
            notes = clip.Annotations(env.mjm, rec, 0, title)
            t = rec.steps - 1
            handle.set_texts((None, mujoco.mjtGridPos.mjGRID_TOPLEFT, "\n".join([*notes.lines(t), notes.banner(t)]),
                              ""))
            with handle.lock():
                data.qpos[:] = rec.qpos[t, 0]
                mujoco.mj_forward(env.mjm, data)
                handle.user_scn.ngeom = 0
                perceived = notes.perceived(t)
                if perceived is not None:
                    mujoco.mjv_initGeom(handle.user_scn.geoms[0], mujoco.mjtGeom.mjGEOM_SPHERE, np.full(3, 0.06),
                                        perceived, np.eye(3).ravel(), np.array([*clip.PERCEIVED_COLOR, 255]) / 255)
                    handle.user_scn.ngeom = 1
            handle.sync()
            time.sleep(max(0.0, dt - (time.perf_counter() - tick)))


def main(argv: list[str] | None = None) -> int:
    quiet_warp()
    cfg = tyro.cli(PlayConfig, args=sys.argv[1:] if argv is None else argv, description=__doc__)
    try:
        out = play(cfg)
    except (CheckpointError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if out is not None:
        print(f"[play] wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
