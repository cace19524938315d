"""The goal estimate the runtime feeds a student: the trunk's field pose integrated from a known start
by the learned odometry, and the goal centre seen from it.

Every tick the newest sensor frame enters the 50-frame history (filled with copies of the first frame
at the start: the robot stands still before it moves), the network's one-period pose change is
composed onto the pose, and the goal's field position is expressed in the base frame. Training's
goal input is the base-frame (tilted trunk) xy of the goal, so the heading-frame estimate is rotated
by the IMU's roll and pitch with the goal `base_height` below the trunk.
"""

from __future__ import annotations

import numpy as np

from warpkick.config import TaskConfig
from warpkick.deploy.frames import quat_rotate_inv, roll_pitch_from_gravity
from warpkick.deploy.observation import History
from warpkick.deploy.odometry import se2
from warpkick.deploy.odometry.model import FEATURE_DIM, WINDOW, ExportedOdometry, features
from warpkick.deploy.types import RobotState


def heading_to_base(vector_heading: np.ndarray, gravity_base: np.ndarray) -> np.ndarray:
    """A vector in the heading frame (yaw-only) expressed in the tilted base frame (ZYX: R = Rz Ry Rx)."""
    roll, pitch = roll_pitch_from_gravity(gravity_base)
    cr, sr, cp, sp = np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch)
    rot_y = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])
    rot_x = np.array([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]])
    return (rot_y @ rot_x).T @ vector_heading


class GoalTracker:
    def __init__(self, odometry: ExportedOdometry, goal_xy: tuple[float, float],
                 start_pose: tuple[float, float, float] = (0.0, 0.0, 0.0),
                 base_height: float = TaskConfig().base_height_target):
        self.odometry = odometry
        self.goal_xy = np.asarray(goal_xy, np.float64)
        self.start_pose = start_pose
        self.base_height = base_height
        self.history = History(WINDOW, FEATURE_DIM)
        self.reset()

    def reset(self) -> None:
        self.pose = np.asarray(self.start_pose, np.float64)
        self.started = False
        self.goal_base = np.zeros(2, np.float32)

    def update(self, state: RobotState) -> np.ndarray:
        return self.update_frame(features(state.gravity_base, state.ang_vel_base, state.joint_pos, state.joint_vel))

    def update_frame(self, frame: np.ndarray) -> np.ndarray:
        """One tick from an odometry frame (`model.features`; its first 3 entries are the gravity)."""
        if not self.started:
            for _ in range(WINDOW):
                self.history.push(frame)
            self.started = True
        else:
            self.history.push(frame)
            step = self.odometry(self.history.ordered())[:3].astype(np.float64)
            self.pose = se2.compose(self.pose, step)
        goal_heading = se2.transform_point(se2.inverse(self.pose), self.goal_xy)
        goal = heading_to_base(np.array([goal_heading[0], goal_heading[1], -self.base_height]), frame[0:3])
        self.goal_base = goal[:2].astype(np.float32)
        return self.goal_base

    def goal_error(self, base_pos: np.ndarray, base_quat: np.ndarray) -> float:
        """|estimated - true| goal position in the base frame [m], the true one as training computes it."""
        true = quat_rotate_inv(base_quat, np.array([self.goal_xy[0], self.goal_xy[1], 0.0]) - base_pos)[:2]
        return float(np.linalg.norm(self.goal_base - true))
