"""What a clip shows of a few worlds of a running env, captured step after step.

`Recorder(env, worlds)` keeps, after every `capture()` (call it after `env.reset()` and each
`env.step`), the physics state and what the overlay tells of the first `worlds` worlds: the command,
the perceived ball (the student's input: noisy, zeros between detections and out of view), the
ball's velocity and touches, goals and episode ends. A capture copies those rows on the env's device
(no host synchronization on CUDA); `recording()` moves them to the host once, as a `Recording`.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import torch

from warpkick.sim.core import torch_view
from warpkick.sim.env import StrikerEnv


@dataclasses.dataclass(frozen=True)
class Recording:
    """(steps, worlds, ...) arrays, one row per capture, `control_dt` seconds apart."""

    control_dt: float
    qpos: np.ndarray
    command: np.ndarray
    """Observed command magnitudes (v^x, v^y, omega^z) [m/s, m/s, rad/s]."""
    ball_obs_base: np.ndarray
    """Perceived ball, base frame xy [m]; zeros between detections and out of view."""
    ball_in_fov: np.ndarray
    ball_vel: np.ndarray
    """World frame [m/s]."""
    ball_robot_count: np.ndarray
    """Ball-robot contacts in the step (> 0: a touch)."""
    steps_since_touch: np.ndarray
    scored: np.ndarray
    done: np.ndarray
    """The episode ended in the step; the state captured is then the next episode's start."""
    time_out: np.ndarray
    episode_step: np.ndarray

    @property
    def steps(self) -> int:
        return self.qpos.shape[0]

    @property
    def worlds(self) -> int:
        return self.qpos.shape[1]


class Recorder:
    def __init__(self, env: StrikerEnv, worlds: int = 1):
        if not 1 <= worlds <= env.nworld:
            raise ValueError(f"cannot record {worlds} worlds of an env of {env.nworld}")
        task, core = env.state.task, env.state.core
        self.worlds, self.control_dt = worlds, env.cfg.sim.control_dt
        self._sources: dict[str, torch.Tensor] = {
            "qpos": env.physics["qpos"], "command": torch_view(task.commands.command),
            "ball_obs_base": torch_view(task.perception.ball_obs_base),
            "ball_in_fov": torch_view(task.perception.ball_in_fov), "ball_vel": torch_view(task.ball.ball_vel),
            "ball_robot_count": torch_view(core.contacts.ball_robot_count),
            "steps_since_touch": torch_view(task.ball.steps_since_touch), "scored": torch_view(task.ball.scored),
            "done": env.done, "time_out": env.time_out, "episode_step": torch_view(core.clock.episode_step),
        }
        self._rows: dict[str, list[torch.Tensor]] = {name: [] for name in self._sources}

    def capture(self) -> None:
        for name, source in self._sources.items():
            self._rows[name].append(source[:self.worlds].clone())

    @property
    def steps(self) -> int:
        return len(self._rows["qpos"])

    def recording(self) -> Recording:
        if not self.steps:
            raise ValueError("nothing was captured")
        arrays = {name: torch.stack(rows).cpu().numpy() for name, rows in self._rows.items()}
        return Recording(self.control_dt, **arrays)

    def clear(self) -> None:
        for rows in self._rows.values():
            rows.clear()
