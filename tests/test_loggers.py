"""What a run logs besides metrics.jsonl: TensorBoard (the default), W&B offline, and training clips."""

from __future__ import annotations

import pytest
from test_learn import tiny

from warpkick.learn.runner import Runner
from warpkick.render import backend


def tensorboard_tags(folder) -> dict[str, set[str]]:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = EventAccumulator(str(folder), size_guidance={"images": 0})
    events.Reload()
    return events.Tags()


def test_a_clip_every_video_interval_iterations_to_the_run_folder_and_tensorboard(tmp_path, capsys):
    try:
        backend.offscreen()
    except backend.RenderError as e:
        pytest.skip(str(e))
    cfg = tiny("chase", tmp_path, "clips", iterations=3, video_interval=2, video_length_s=0.2, video_size=(96, 64))
    path = Runner(cfg).learn()
    videos = path.parent / "videos"
    # 0.2 s = 10 steps: iteration 0's clip fills in its 8-step rollout and the next; iteration 2's in the last one
    assert sorted(p.name for p in videos.iterdir()) == ["iteration_0.mp4", "iteration_2.mp4"]
    import imageio.v3 as iio

    assert iio.imread(videos / "iteration_0.mp4", index=None).shape == (5, 64, 96, 3)  # 10 states, every 2nd (25 fps)
    assert "video/world0" in tensorboard_tags(path.parent)["images"]
    assert "clip " in capsys.readouterr().out


def test_no_clips_by_default_and_tensorboard_is_the_logger(tmp_path):
    path = Runner(tiny("chase", tmp_path, "plain", iterations=1)).learn()
    assert not (path.parent / "videos").exists() and not (path.parent / "wandb").exists()
    assert "train/mean_step_reward" in tensorboard_tags(path.parent)["scalars"]


def test_wandb_offline_writes_its_files_into_the_run_folder(tmp_path, monkeypatch):
    pytest.importorskip("wandb")
    monkeypatch.setenv("WANDB_SILENT", "true")
    cfg = tiny("chase", tmp_path, "wb", iterations=1, logger="wandb", wandb_mode="offline")
    path = Runner(cfg).learn()
    [run] = (path.parent / "wandb").glob("offline-run-*")
    assert list(run.glob("run-*.wandb")) and (run / "files").is_dir()
    assert "train/mean_step_reward" in tensorboard_tags(path.parent)["scalars"]  # TensorBoard as well


def test_wandb_missing_is_refused_before_anything_is_built(tmp_path, monkeypatch):
    import builtins

    real_import = builtins.__import__

    def no_wandb(name, *args, **kwargs):
        if name == "wandb":
            raise ImportError("No module named 'wandb'")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_wandb)
    with pytest.raises(ValueError, match=r"needs the wandb package: pip install -e \"\.\[wandb\]\""):
        Runner(tiny("chase", tmp_path, "x", logger="wandb"))
    assert not (tmp_path / "x").exists()
