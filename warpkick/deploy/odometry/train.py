"""Train the odometry network on recorded rollouts, export it, and measure it as the runtime uses it.

Training samples windows of `WINDOW - 1 + K` frames (K consecutive ticks, each with its own 50-frame
history; the frames before a trajectory's start are copies of its first, standing, frame) and
minimizes `odometry_losses` with Adam and a cosine learning-rate decay. The evaluation integrates the
exported network through `GoalTracker`, tick by tick from the true start pose, over held-out
trajectories (of one task's cycles, chase or kick), and reports the trunk position error at their end (mean +- std),
its growth over time (the plot) and the goal-estimate error.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import time
from pathlib import Path

import numpy as np
import torch

from warpkick.deploy.odometry import se2
from warpkick.deploy.odometry.model import (
    WINDOW,
    OdometryNet,
    export_odometry,
    load_odometry,
    odometry_losses,
)
from warpkick.deploy.odometry.tracker import GoalTracker

PAPER_ERROR_M = (0.14, 0.09)


@dataclasses.dataclass
class TrainConfig:
    steps: int = 3000
    batch: int = 32
    ticks_per_window: int = 150
    """K consecutive predictions per training window (> 49, the longest multi-step horizon)."""
    channels: int = 64
    learning_rate: float = 1e-3
    consistency_weight: float = 1.0
    validation_fraction: float = 0.1
    seed: int = 0
    log_every: int = 100
    threads: int = 2
    """torch threads for training (the rollouts and the evaluation use one)."""


def trajectories(data: dict) -> list[tuple[np.ndarray, np.ndarray]]:
    off = data["offsets"]
    return [(data["frames"][a:b], data["poses"][a:b]) for a, b in itertools.pairwise(off)]


class WindowSampler:
    """Random training windows from trajectories padded at the start with their first frame."""

    def __init__(self, trajs: list[tuple[np.ndarray, np.ndarray]], length: int, rng: np.random.Generator):
        pad = WINDOW - 1
        self.frames = [np.concatenate([np.repeat(f[:1], pad, 0), f]) for f, _ in trajs]
        self.poses = [np.concatenate([np.repeat(p[:1], pad, 0), p]) for _, p in trajs]
        self.length = length
        self.starts = [(i, s) for i, f in enumerate(self.frames) for s in range(len(f) - length + 1)]
        self.rng = rng

    def batch(self, n: int) -> tuple[torch.Tensor, torch.Tensor]:
        picks = self.rng.integers(len(self.starts), size=n)
        f = np.stack([self.frames[self.starts[k][0]][self.starts[k][1]:self.starts[k][1] + self.length] for k in picks])
        p = np.stack([self.poses[self.starts[k][0]][self.starts[k][1]:self.starts[k][1] + self.length] for k in picks])
        return torch.from_numpy(f), torch.from_numpy(p).float()


def train(data: dict, cfg: TrainConfig, progress=print) -> tuple[OdometryNet, list[dict]]:
    torch.manual_seed(cfg.seed)
    threads = torch.get_num_threads()
    torch.set_num_threads(cfg.threads)
    rng = np.random.default_rng(cfg.seed)
    trajs = trajectories(data)
    order = rng.permutation(len(trajs))
    n_val = max(1, int(round(cfg.validation_fraction * len(trajs))))
    val = [trajs[i] for i in order[:n_val]]
    fit = [trajs[i] for i in order[n_val:]]
    frames = np.concatenate([f for f, _ in fit])
    net = OdometryNet(float(data["control_dt"]), cfg.channels, torch.from_numpy(frames.mean(0)),
                      torch.from_numpy(np.maximum(frames.std(0), 1e-2)))
    length = WINDOW - 1 + cfg.ticks_per_window
    sampler, val_sampler = WindowSampler(fit, length, rng), WindowSampler(val, length, np.random.default_rng(1))
    val_batch = val_sampler.batch(512)
    optimizer = torch.optim.Adam(net.parameters(), lr=cfg.learning_rate)
    schedule = torch.optim.lr_scheduler.CosineAnnealingLR(optimizer, cfg.steps, eta_min=cfg.learning_rate * 0.01)
    dt = net.control_dt
    history, t0 = [], time.time()
    for step in range(1, cfg.steps + 1):
        x, poses = sampler.batch(cfg.batch)
        losses = odometry_losses(net(x), poses, dt)
        loss = losses.total(cfg.consistency_weight)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(net.parameters(), 1.0)
        optimizer.step()
        schedule.step()
        if step % cfg.log_every == 0 or step == cfg.steps:
            with torch.no_grad():
                v = odometry_losses(net(val_batch[0]), val_batch[1], dt)
            row = {"step": step, "loss": float(loss.detach()), **{f"train/{k}": x for k, x in losses.values().items()},
                   **{f"val/{k}": x for k, x in v.values().items()}}
            history.append(row)
            rate = step / (time.time() - t0)
            progress(f"[odometry train] step {step}/{cfg.steps}: loss {row['loss']:.4f} (val step {row['val/step']:.4f}, "
                     f"multi {row['val/multi_step']:.4f}, window {row['val/window']:.4f}, consistency "
                     f"{row['val/consistency']:.4f}), {rate:.1f} steps/s, ETA {(cfg.steps - step) / rate:.0f} s",
                     flush=True)
    torch.set_num_threads(threads)
    return net.eval(), history


def evaluate(odometry_path: str | Path, data: dict, progress=print) -> dict:
    """Integrate the exported odometry through the runtime's GoalTracker over each trajectory."""
    tracker = GoalTracker(load_odometry(odometry_path), goal_xy=(0.0, 0.0))
    dt = float(data["control_dt"])
    errors, final, final_yaw, paths, t0 = [], [], [], [], time.time()
    trajs = trajectories(data)
    for i, (frames, poses) in enumerate(trajs):
        tracker.start_pose = tuple(poses[0])
        tracker.reset()
        estimate = np.empty_like(poses)
        for k, frame in enumerate(frames):
            tracker.update_frame(frame)
            estimate[k] = tracker.pose
        e = np.hypot(*(estimate[:, :2] - poses[:, :2]).T)
        errors.append(e)
        final.append(float(e[-1]))
        final_yaw.append(float(abs(se2.wrap_angle(estimate[-1, 2] - poses[-1, 2]))))
        paths.append((poses, estimate))
        if (i + 1) % 25 == 0 or i + 1 == len(trajs):
            rate = (i + 1) / (time.time() - t0)
            progress(f"[odometry eval] {i + 1}/{len(trajs)} trajectories, final error so far "
                     f"{np.mean(final):.3f} +- {np.std(final):.3f} m, {rate:.1f}/s", flush=True)
    durations = np.array([len(e) * dt for e in errors])
    distances = np.array([np.sum(np.hypot(*np.diff(p[:, :2], axis=0).T)) for p, _ in paths])
    return {
        "trajectories": len(trajs), "final_position_error_m": {"mean": float(np.mean(final)), "std": float(np.std(final)),
                                                                "median": float(np.median(final)),
                                                                "p90": float(np.percentile(final, 90))},
        "final_yaw_error_rad": {"mean": float(np.mean(final_yaw)), "std": float(np.std(final_yaw))},
        "mean_position_error_m": float(np.mean([e.mean() for e in errors])),
        "duration_s": {"mean": float(durations.mean()), "min": float(durations.min()), "max": float(durations.max())},
        "distance_m": {"mean": float(distances.mean()), "min": float(distances.min()), "max": float(distances.max())},
        "error_per_distance": float(np.mean(np.array(final) / np.maximum(distances, 1e-6))),
        "_errors": errors, "_paths": paths, "_dt": dt,
    }


def plot(result: dict, path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    errors, dt = result["_errors"], result["_dt"]
    fig, (ax, ax_path) = plt.subplots(1, 2, figsize=(12, 4.8))
    longest = max(len(e) for e in errors)
    t = np.arange(longest) * dt
    stacked = np.full((len(errors), longest), np.nan)
    for i, e in enumerate(errors):
        stacked[i, :len(e)] = e
    for e in errors[:40]:
        ax.plot(np.arange(len(e)) * dt, e, color="0.8", lw=0.6)
    mean, std = np.nanmean(stacked, 0), np.nanstd(stacked, 0)
    count = np.sum(~np.isnan(stacked), 0)
    keep = count >= max(5, len(errors) // 10)
    ax.plot(t[keep], mean[keep], color="C0", lw=2, label="mean over trajectories")
    ax.fill_between(t[keep], (mean - std)[keep], (mean + std)[keep], color="C0", alpha=0.25, label="+- 1 std")
    f = result["final_position_error_m"]
    ax.axhline(PAPER_ERROR_M[0], color="C3", ls="--", label=f"paper, 4 kick cycles: {PAPER_ERROR_M[0]} m")
    ax.set(xlabel="time since start [s]", ylabel="trunk position error [m]",
           title=f"end of 4 cycles: {f['mean']:.3f} +- {f['std']:.3f} m ({result['trajectories']} trajectories)")
    ax.legend(loc="upper left", fontsize=8)
    for i, (true, est) in enumerate(result["_paths"][:4]):
        ax_path.plot(true[:, 0] - true[0, 0], true[:, 1] - true[0, 1], color=f"C{i}", lw=1.5)
        ax_path.plot(est[:, 0] - true[0, 0], est[:, 1] - true[0, 1], color=f"C{i}", lw=1.0, ls="--")
    ax_path.set(xlabel="x - x0 [m]", ylabel="y - y0 [m]", title="true (solid) and odometry (dashed) trunk paths")
    ax_path.set_aspect("equal", adjustable="datalim")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def public(result: dict) -> dict:
    return {k: v for k, v in result.items() if not k.startswith("_")}


def save_outputs(net: OdometryNet, history: list[dict], out: Path, metadata: dict) -> dict[str, Path]:
    out.mkdir(parents=True, exist_ok=True)
    paths = export_odometry(net, out, metadata)
    (out / "training.jsonl").write_text("".join(json.dumps(r) + "\n" for r in history))
    return paths


def total_distance(data: dict) -> float:
    return float(sum(np.sum(np.hypot(*np.diff(p[:, :2], axis=0).T)) for _, p in trajectories(data)))


def describe(data: dict) -> str:
    n = len(data["offsets"]) - 1
    ticks = int(data["offsets"][-1])
    return (f"{n} trajectories, {ticks} ticks ({ticks * float(data['control_dt']) / 60:.0f} min), "
            f"{total_distance(data) / 1000:.2f} km walked")


def finite_or_raise(data: dict, source: str) -> None:
    if not (np.all(np.isfinite(data["frames"])) and np.all(np.isfinite(data["poses"]))):
        raise ValueError(f"{source} holds non-finite frames or poses; record it again")
