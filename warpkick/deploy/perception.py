"""Ball perception on the robot (paper: Perception Pipeline): a detection's box centre and depth ->
a 3D point in the head camera -> the base frame through the head's forward kinematics, then the
timing and dropout the student was trained with.

Frames. The camera's *optical* frame is the image convention (x right, y down, z along the optical
axis); the project's *camera* frame is the head-camera site of the T1 model (x forward along the
optical axis, y left, z up), the frame training's field-of-view test uses; the *base* frame is the
trunk's. The head's kinematics (trunk -> head yaw -> head pitch -> camera site) is a
pytorch-kinematics serial chain built from the compiled project model, so it moves with the model.

A detection's depth is the z-depth of the ball's front surface at the box centre; the ball's centre
lies one radius further along that pixel's ray, and training observes the centre.

Timing as in training (`warpkick.kernels.perception`): the ball input is the detection's position on
the tick it arrives and zeros in between; detections come at ~10 Hz, so one is accepted at most every
`period - jitter` ticks; one outside the trained field of view or range, or older than `max_age_s`,
is dropped (zeros).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import torch
from pytorch_kinematics import chain as pk_chain
from pytorch_kinematics import frame as pk_frame
from pytorch_kinematics import transforms as pk_transforms

from warpkick.config import PerceptionConfig, SceneConfig
from warpkick.deploy.types import BallDetection
from warpkick.sim import t1

# camera site axes in optical coordinates: x_site = z_opt, y_site = -x_opt, z_site = -y_opt
OPTICAL_TO_SITE = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


@dataclasses.dataclass(frozen=True)
class CameraIntrinsics:
    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int

    @classmethod
    def from_fov(cls, hfov_deg: float, vfov_deg: float, width: int, height: int) -> CameraIntrinsics:
        """A pinhole camera whose image spans the given fields of view (the simulation's detector)."""
        fx = 0.5 * width / math.tan(math.radians(0.5 * hfov_deg))
        fy = 0.5 * height / math.tan(math.radians(0.5 * vfov_deg))
        return cls(fx, fy, 0.5 * width, 0.5 * height, width, height)


def ball_centre_in_camera(detection: BallDetection, camera: CameraIntrinsics, ball_radius: float) -> np.ndarray:
    """The ball's centre in the camera (site) frame: the surface point at the box centre's depth, moved
    one radius further along the pixel's ray."""
    ray = np.array([(detection.u - camera.cx) / camera.fx, (detection.v - camera.cy) / camera.fy, 1.0])
    centre_optical = detection.depth * ray + ball_radius * ray / np.linalg.norm(ray)
    return OPTICAL_TO_SITE @ centre_optical


def project_ball(centre_camera: np.ndarray, camera: CameraIntrinsics, ball_radius: float
                 ) -> tuple[float, float, float] | None:
    """The detection (u, v, surface depth) a perfect detector reports for a ball centred at
    `centre_camera` (site frame); None when it is behind the camera. The inverse of
    `ball_centre_in_camera`."""
    p = OPTICAL_TO_SITE.T @ np.asarray(centre_camera, np.float64)
    if p[2] <= 1e-6:
        return None
    u = camera.fx * p[0] / p[2] + camera.cx
    v = camera.fy * p[1] / p[2] + camera.cy
    return float(u), float(v), float(p[2] * (1.0 - ball_radius / np.linalg.norm(p)))


def _frame(name: str, pos, quat, joint: pk_frame.Joint | None = None, child: pk_frame.Frame | None = None):
    link = pk_frame.Link(name, offset=pk_transforms.Transform3d(rot=torch.tensor(quat), pos=torch.tensor(pos)))
    out = pk_frame.Frame(name, link=link, joint=joint)
    out.children = [] if child is None else [child]  # pytorch-kinematics 0.10 ignores Frame(children=...)
    return out


class HeadKinematics:
    """The camera site's pose in the base frame as a function of the two head joints."""

    def __init__(self):
        m = t1.t1_spec().compile()
        yaw, pitch = (m.joint(n) for n in t1.HEAD_JOINTS)
        neck, head, site = m.body(m.jnt_bodyid[yaw.id]), m.body(m.jnt_bodyid[pitch.id]), m.site(t1.HEAD_CAMERA)
        camera = _frame(t1.HEAD_CAMERA, site.pos, site.quat)
        head_frame = _frame(head.name, head.pos, head.quat,
                            pk_frame.Joint(pitch.name, axis=torch.tensor(pitch.axis), joint_type="revolute"), camera)
        neck_frame = _frame(neck.name, neck.pos, neck.quat,
                            pk_frame.Joint(yaw.name, axis=torch.tensor(yaw.axis), joint_type="revolute"), head_frame)
        root = pk_frame.Frame(t1.TRUNK)
        root.children = [neck_frame]
        self.chain = pk_chain.SerialChain(pk_chain.Chain(root, dtype=torch.float64), t1.HEAD_CAMERA,
                                          dtype=torch.float64)
        assert tuple(self.chain.get_joint_parameter_names()) == t1.HEAD_JOINTS
        self.head_joint_index = [t1.JOINT_NAMES.index(n) for n in t1.HEAD_JOINTS]

    def camera_pose_base(self, joint_pos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(rotation, position) of the camera site in the base frame, from all 23 joint positions."""
        head = torch.as_tensor(np.asarray(joint_pos, np.float64)[self.head_joint_index]).reshape(1, 2)
        with torch.no_grad():
            matrix = self.chain.forward_kinematics(head).get_matrix()[0].numpy()
        return matrix[:3, :3], matrix[:3, 3]


def in_field_of_view(p_camera: np.ndarray, perception: PerceptionConfig) -> bool:
    """Training's test (`perception.in_fov`): in front, inside both half-angles, within range."""
    x = p_camera[0]
    if x <= 1e-6:
        return False
    tan_h = math.tan(math.radians(0.5 * perception.hfov_deg))
    tan_v = math.tan(math.radians(0.5 * perception.vfov_deg))
    return (abs(p_camera[1]) <= tan_h * x and abs(p_camera[2]) <= tan_v * x
            and float(np.linalg.norm(p_camera)) <= perception.max_range)


class BallObserver:
    """The student's ball input from detections: (x, y) of the ball centre in the base frame on the tick
    a usable detection arrives, zeros otherwise."""

    def __init__(self, camera: CameraIntrinsics, perception: PerceptionConfig, control_dt: float,
                 ball_radius: float = SceneConfig().ball_radius, max_age_s: float | None = None,
                 kinematics: HeadKinematics | None = None):
        self.camera = camera
        self.perception = perception
        self.ball_radius = ball_radius
        period = max(1, round(1.0 / (perception.ball_rate_hz * control_dt)))
        self.min_interval_ticks = max(1, period - perception.ball_period_jitter)
        self.max_age_s = period * control_dt if max_age_s is None else max_age_s
        self.kinematics = kinematics or HeadKinematics()
        self.last_accepted_tick: int | None = None
        self.last_ball_base: np.ndarray | None = None

    def reset(self) -> None:
        self.last_accepted_tick = None
        self.last_ball_base = None

    def ball_in_base(self, detection: BallDetection, joint_pos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(centre in the camera frame, centre in the base frame) of a detection."""
        p_camera = ball_centre_in_camera(detection, self.camera, self.ball_radius)
        rotation, position = self.kinematics.camera_pose_base(joint_pos)
        return p_camera, rotation @ p_camera + position

    def observe(self, detections: tuple[BallDetection, ...], joint_pos: np.ndarray, now: float,
                tick: int) -> np.ndarray:
        self.last_ball_base = None
        if not detections:
            return np.zeros(2, np.float32)
        newest = detections[-1]
        too_soon = self.last_accepted_tick is not None and tick - self.last_accepted_tick < self.min_interval_ticks
        if too_soon or now - newest.stamp > self.max_age_s:
            return np.zeros(2, np.float32)
        p_camera, p_base = self.ball_in_base(newest, joint_pos)
        if not in_field_of_view(p_camera, self.perception):
            return np.zeros(2, np.float32)
        self.last_accepted_tick = tick
        self.last_ball_base = p_base
        return p_base[:2].astype(np.float32)
