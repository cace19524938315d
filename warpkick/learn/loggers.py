"""Where a run's numbers and clips go: TensorBoard's event files in the run folder (always), and with
`--runner.logger wandb` Weights & Biases too (an optional dependency: `pip install -e ".[wandb]"`).

W&B writes into the run folder (`wandb/`); `--runner.wandb-mode offline` needs no network or account
(`wandb sync runs/<run>/wandb/offline-run-*` uploads it later). Clips go to TensorBoard as animated
GIF images (its image plugin plays them; its video summaries need moviepy) and to W&B as MP4 files.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from warpkick.config import StageConfig
from warpkick.render import video


def check(cfg: StageConfig) -> None:
    """Refuse a logger that cannot run here, before anything is built."""
    if cfg.runner.logger == "wandb":
        try:
            import wandb  # noqa: F401
        except ImportError:
            raise ValueError("--runner.logger wandb needs the wandb package: pip install -e \".[wandb]\" (or use "
                             "the default, tensorboard)") from None


class Logger:
    """TensorBoard, and W&B when the config asks for it."""

    def __init__(self, cfg: StageConfig, run_dir: Path):
        from torch.utils.tensorboard import SummaryWriter

        self.writer = SummaryWriter(str(run_dir))
        self.wandb = None
        r = cfg.runner
        if r.logger == "wandb":
            import wandb

            self.wandb = wandb.init(project=r.wandb_project, name=run_dir.name, dir=str(run_dir), config=cfg.to_dict(),
                                    mode=r.wandb_mode, job_type=cfg.stage, reinit="create_new")

    def scalars(self, row: dict, iteration: int) -> None:
        logged = {k: v for k, v in row.items()
                  if k != "iteration" and isinstance(v, (int, float)) and math.isfinite(v)}
        for key, value in logged.items():
            self.writer.add_scalar(key, value, iteration)
        if self.wandb:
            self.wandb.log(logged, step=iteration)

    def clip(self, tag: str, path: Path, frames: list[np.ndarray], fps: float, iteration: int) -> None:
        """A clip already written to `path` (an .mp4), with its frames for TensorBoard's GIF."""
        from tensorboard.compat.proto.summary_pb2 import Summary

        height, width = frames[0].shape[:2]
        image = Summary.Image(height=height, width=width, colorspace=3, encoded_image_string=video.gif_bytes(frames, fps))
        self.writer._get_file_writer().add_summary(Summary(value=[Summary.Value(tag=tag, image=image)]), iteration)
        if self.wandb:
            import wandb

            self.wandb.log({tag: wandb.Video(str(path), format=path.suffix.lstrip("."))}, step=iteration)

    def close(self) -> None:
        self.writer.close()
        if self.wandb:
            self.wandb.finish()
