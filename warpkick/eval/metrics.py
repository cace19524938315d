"""Metrics of the evaluation, per trial, per ball position and overall.

- success rate: trials whose ball crossed the goal line between the posts
- kick accuracy: mean cosine between the post-kick ball velocity and the ball->goal direction, over the
  trials with a kick (as the paper reports it), beside the kick rate (the fraction of trials with a
  kick) and `kick_accuracy_all`: the mean over all trials, a trial without a kick counting 0
- max ball velocity: mean over trials of the trial's peak ball speed (`peak_ball_velocity`: the
  largest of all)
- energy cost: mean over trials of the mechanical joint power [J/s] while within 0.5 m of the ball
- max angular velocity: mean over trials of the trial's peak base angular speed
- falls: fraction of trials that ended in a fall; reach_10s: fraction that came within 0.5 m of the
  ball inside 10 s (the chase criterion)
- cost per step: N-P3O's cost (the regularization penalties, survival's bonus excluded) per control
  step of the trial, under the evaluated policy's reward weights; mean over trials (adapt's limit h is
  a per-step cost of the same kind)
"""

from __future__ import annotations

import numpy as np

from warpkick.kernels import evaluation as col

# the paper's two ablation tables as printed: "Comparison between N-P3O and PPO with fixed regularization
# coefficients" (constrained_rl) and "Evaluation of student policies before and after adaptation, and a
# teacher policy with perfect perception" (adaptation); N-P3O's row of the first is the adapted student
PAPER_TABLES = {
    "constrained_rl": {
        "N-P3O": {"success_rate": 0.795, "max_ball_velocity": 1.05, "max_angular_velocity": 2.13, "energy_j_per_s": 108.6},
        "PPO-1.0": {"success_rate": 0.648, "max_ball_velocity": 1.41, "max_angular_velocity": 3.21,
                    "energy_j_per_s": 255.8},
        "PPO-1.5": {"success_rate": 0.434, "max_ball_velocity": 1.21, "max_angular_velocity": 2.86,
                    "energy_j_per_s": 185.7},
    },
    "adaptation": {
        "student after adaptation": {"success_rate": 0.795, "kick_accuracy": 0.956, "energy_j_per_s": 110.8},
        "student before adaptation": {"success_rate": 0.523, "kick_accuracy": 0.807, "energy_j_per_s": 256.2},
        "teacher (w/o sensor noise)": {"success_rate": 0.811, "kick_accuracy": 0.954, "energy_j_per_s": 240.1},
    },
}
# one row per policy for the evaluation's summary (the adapted student's energy as the adaptation table has it)
_RL, _ADAPT = PAPER_TABLES["constrained_rl"], PAPER_TABLES["adaptation"]
PAPER_ROWS = {
    "paper: student after adaptation (N-P3O)": {**_RL["N-P3O"], **_ADAPT["student after adaptation"]},
    "paper: student before adaptation": _ADAPT["student before adaptation"],
    "paper: teacher (w/o sensor noise)": _ADAPT["teacher (w/o sensor noise)"],
    "paper: PPO-1.0": _RL["PPO-1.0"],
    "paper: PPO-1.5": _RL["PPO-1.5"],
}
METRICS = ("success_rate", "kick_accuracy", "kick_rate", "kick_accuracy_all", "max_ball_velocity", "peak_ball_velocity",
           "max_angular_velocity", "energy_j_per_s", "fall_rate", "reach_10s", "mean_reach_time_s", "cost_per_step")


def per_trial(record: np.ndarray, control_dt: float, survival_per_step: float = 0.0) -> dict[str, np.ndarray]:
    """Each trial's metrics; `survival_per_step` is the survival bonus's share of the regularization
    reward (`np3o.survival_per_step`), which the cost leaves out."""
    kicked = record[:, col.KICKED] > 0
    steps = record[:, col.STEPS]
    near = record[:, col.NEAR_STEPS]
    reach = record[:, col.REACH_STEP]
    reach_time = np.where(reach >= 0, reach * control_dt, np.nan)
    return {
        "success": record[:, col.SUCCESS] > 0,
        "kicked": kicked,
        "kick_cos": np.where(kicked, record[:, col.KICK_COS], np.nan),
        "max_ball_speed": record[:, col.MAX_BALL_SPEED],
        "max_ang_speed": record[:, col.MAX_ANG_SPEED],
        "energy_j_per_s": np.where(near > 0, record[:, col.ENERGY_J] / np.maximum(near * control_dt, 1e-9), np.nan),
        "fell": record[:, col.FELL] > 0,
        "reach_time_s": reach_time,
        "cost_per_step": np.where(steps > 0, survival_per_step - record[:, col.REGULARIZATION] / np.maximum(steps, 1),
                                  np.nan),
    }


def _nanmean(x: np.ndarray) -> float:
    return float(np.nanmean(x)) if np.isfinite(x).any() else float("nan")


def summarize(t: dict[str, np.ndarray]) -> dict[str, float]:
    reach = t["reach_time_s"]
    return {
        "trials": len(t["success"]),
        "success_rate": float(t["success"].mean()),
        "kick_accuracy": _nanmean(t["kick_cos"]),
        "kick_rate": float(t["kicked"].mean()),
        "kick_accuracy_all": float(np.nan_to_num(t["kick_cos"], nan=0.0).mean()),
        "max_ball_velocity": float(t["max_ball_speed"].mean()),
        "peak_ball_velocity": float(t["max_ball_speed"].max()),
        "max_angular_velocity": float(t["max_ang_speed"].mean()),
        "energy_j_per_s": _nanmean(t["energy_j_per_s"]),
        "fall_rate": float(t["fell"].mean()),
        "reach_10s": float(np.mean(np.nan_to_num(reach, nan=np.inf) <= 10.0)),
        "mean_reach_time_s": _nanmean(reach),
        "cost_per_step": _nanmean(t["cost_per_step"]),
    }


BEARING_BINS_DEG = (0.0, 55.0, 120.0, 180.0)
"""Where a trial's ball starts, by its bearing from the trunk's heading [deg]: within the head camera's
half field of view with the head centred (110 deg wide), beside the robot, behind it."""


def start_geometry(base_pos: np.ndarray, base_quat: np.ndarray, ball_pos: np.ndarray) -> dict[str, np.ndarray]:
    """The ball's distance [m] and absolute bearing [deg] from the trunk's heading at each trial's start,
    from the (n, 3) trunk positions, (n, 4) orientations (w, x, y, z) and (n, 3) ball positions."""
    w, x, y, z = base_quat.T
    yaw = np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    to_ball = ball_pos[:, :2] - base_pos[:, :2]
    bearing = np.arctan2(to_ball[:, 1], to_ball[:, 0]) - yaw
    return {"start_ball_distance_m": np.linalg.norm(to_ball, axis=1),
            "start_ball_bearing_deg": np.abs(np.degrees(np.angle(np.exp(1j * bearing))))}


def by_start_bearing(t: dict[str, np.ndarray]) -> list[dict[str, float]]:
    """`summarize` over the trials whose ball started in each bin of `BEARING_BINS_DEG` (empty bins left out),
    with their mean start distance."""
    bearing = t["start_ball_bearing_deg"]
    rows = []
    for lo, hi in zip(BEARING_BINS_DEG[:-1], BEARING_BINS_DEG[1:]):
        inside = (bearing >= lo) & (bearing <= hi if hi == BEARING_BINS_DEG[-1] else bearing < hi)
        if inside.any():
            rows.append({"bearing_deg": [lo, hi], "mean_start_distance_m": float(t["start_ball_distance_m"][inside].mean()),
                         **summarize({k: v[inside] for k, v in t.items()})})
    return rows


def by_position(t: dict[str, np.ndarray], position: np.ndarray, npos: int) -> list[dict[str, float]]:
    return [summarize({k: v[position == p] for k, v in t.items()}) for p in range(npos)]
