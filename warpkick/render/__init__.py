"""Pictures of the soccer scene: the one offscreen renderer behind `python -m warpkick.play`, the
evaluation's `--video` and the training clips (`--runner.video-interval`).

- `backend`: which OpenGL backend MuJoCo renders offscreen with (EGL, OSMesa, GLFW), picked once per
  process, with one clear message when none works.
- `frames`: frames of recorded physics states through a camera that follows the robot; segmentation
  frames and the projection of world points into the picture, for overlays and tests.
- `overlay`: text, banners and markers drawn on frames with Pillow.
- `video`: MP4 (ffmpeg, through imageio) and GIF files, written atomically and never over a file that
  exists unless asked; GIF bytes for TensorBoard.
"""
