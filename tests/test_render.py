"""The one offscreen renderer: backend choice and its message, the follow camera's projection, events,
the overlay and video files."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from warpkick.render import backend, clip, video
from warpkick.render.frames import Renderer
from warpkick.render.record import Recording
from warpkick.sim import scene, t1
from warpkick.stages import default_config


@pytest.fixture
def fresh_backend(monkeypatch):
    monkeypatch.setattr(backend, "_chosen", None)
    monkeypatch.delenv("MUJOCO_GL", raising=False)


def renders() -> str:
    try:
        return backend.offscreen()
    except backend.RenderError as e:
        pytest.skip(str(e))


def test_no_backend_says_what_each_answered_and_what_to_install(fresh_backend, monkeypatch):
    monkeypatch.setattr(backend, "why_not", lambda name: f"{name} is broken here")
    with pytest.raises(backend.RenderError) as e:
        backend.offscreen()
    assert all(f"{n}: {n} is broken here" in str(e.value) for n in backend.CANDIDATES)
    assert "libegl1" in str(e.value) and "libosmesa6" in str(e.value)


def test_the_first_backend_that_renders_is_used(fresh_backend, monkeypatch):
    monkeypatch.setattr(backend, "why_not", lambda name: None if name == "osmesa" else "no")
    monkeypatch.setattr(backend, "_use", lambda name: None)
    assert backend.offscreen() == "osmesa"


def test_a_backend_asked_for_is_the_only_one_tried(fresh_backend, monkeypatch):
    monkeypatch.setenv("MUJOCO_GL", "osmesa")
    tried = []
    monkeypatch.setattr(backend, "why_not", lambda name: tried.append(name) or "libOSMesa not found")
    with pytest.raises(backend.RenderError, match="MUJOCO_GL=osmesa cannot render offscreen here"):
        backend.offscreen()
    assert tried == ["osmesa"]


def test_osmesa_here_is_refused_with_its_reason_not_a_traceback():
    reason = backend.why_not("osmesa")
    if reason is None:
        pytest.skip("OSMesa renders on this machine")
    assert "libosmesa6" in reason or "OSMesa" in reason


@pytest.fixture(scope="module")
def model():
    return scene.soccer_model(default_config("chase", "cpu", smoke=True).scene)


def test_the_view_projects_the_ball_onto_its_own_pixels(model):
    renders()
    q = t1.standing_qpos(model)
    ball = model.jnt_qposadr[model.joint(scene.BALL_JOINT).id]
    q[ball:ball + 3] = (1.5, 0.3, 0.11)
    with Renderer(model, 160, 96) as r:
        (frame,) = r.frames(q[None], 0.02, segmentation=True)
    x, y = frame.view.project(np.array([1.5, 0.3, 0.11]))[0]
    assert frame.image[int(y), int(x)] == model.geom(scene.BALL).id
    assert np.isnan(frame.view.project(frame.view.pos - frame.view.forward)).all()  # behind the camera


def test_a_frame_bigger_than_the_offscreen_buffer_is_refused(model):
    with pytest.raises(ValueError, match="offscreen buffer"):
        Renderer(model, 4000, 100)


def recording(steps: int, **rows) -> Recording:
    zeros = {f.name: np.zeros((steps, 1)) for f in dataclasses.fields(Recording) if f.name != "control_dt"}
    zeros |= {"qpos": np.zeros((steps, 1, 7)), "command": np.zeros((steps, 1, 3)),
              "ball_obs_base": np.zeros((steps, 1, 2)), "ball_vel": np.zeros((steps, 1, 3))}
    return Recording(0.02, **(zeros | rows))


def test_events_are_a_touch_then_a_kick_free_of_the_foot_then_a_goal_and_a_fall():
    n = 8
    contacts = np.array([0, 1, 1, 0, 0, 0, 0, 0])[:, None]
    speed = np.array([0, 0, 0.3, 0.8, 0.9, 0.9, 0, 0])
    since = np.array([99, 0, 0, 1, 2, 3, 4, 5])[:, None]
    rec = recording(n, ball_robot_count=contacts, ball_vel=np.stack([speed, 0 * speed, 0 * speed], -1)[:, None],
                    steps_since_touch=since, scored=np.eye(n)[5][:, None], done=np.eye(n)[7][:, None])
    ev = clip.events(rec, 0)
    assert ev.touch.nonzero()[0].tolist() == [1] and ev.kick.nonzero()[0].tolist() == [3]
    assert ev.goal.nonzero()[0].tolist() == [5] and ev.fall.nonzero()[0].tolist() == [7]
    assert not ev.new_episode.any()
    assert ev.banners(speed) == ["", "TOUCH", "", "KICK 0.8 m/s", "", "GOAL", "", "FALL"]


def test_a_kick_long_after_the_touch_is_not_one():
    speed = np.full(3, 2.0)
    rec = recording(3, ball_vel=np.stack([speed, 0 * speed, 0 * speed], -1)[:, None],
                    steps_since_touch=np.full((3, 1), 50))
    assert not clip.events(rec, 0).kick.any()


def test_video_files_mp4_and_gif_never_over_a_file_unasked(tmp_path):
    frames = [np.full((32, 48, 3), v, np.uint8) for v in (0, 120, 240)]
    for name in ("a.mp4", "a.gif"):
        path = video.write(tmp_path / name, frames, 25.0)
        assert path.stat().st_size > 0
        with pytest.raises(video.VideoError, match="already exists"):
            video.write(path, frames, 25.0)
        video.write(path, frames, 25.0, overwrite=True)
    import imageio.v3 as iio

    assert iio.imread(tmp_path / "a.mp4", index=None).shape == (3, 32, 48, 3)
    with pytest.raises(video.VideoError, match=r"\.mp4 or a \.gif"):
        video.write(tmp_path / "a.avi", frames, 25.0)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.gif", "a.mp4"]  # no temporary file left
