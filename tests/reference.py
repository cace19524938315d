"""NumPy references of the Warp kernels, written from the formulas (float64 unless noted)."""

from __future__ import annotations

import numpy as np

U32 = np.uint32


def pcg(x):
    x = np.asarray(x, dtype=U32)
    with np.errstate(over="ignore"):
        b = x * U32(747796405) + U32(2891336453)
        c = ((b >> ((b >> U32(28)) + U32(4))) ^ b) * U32(277803737)
    return (c >> U32(22)) ^ c


def rng_key(seed, stream, counter, world):
    with np.errstate(over="ignore"):
        k = pcg(U32(seed) + pcg(U32(stream)))
        k = pcg(k + U32(counter))
        return pcg(k + np.asarray(world, dtype=U32))


def uniform(key, index):
    with np.errstate(over="ignore"):
        h = pcg(np.asarray(key, dtype=U32) + pcg(U32(index)))
    return (h >> U32(8)).astype(np.float64) / 16777216.0


def uniform_range(key, index, lo, hi):
    return lo + (hi - lo) * uniform(key, index)


def normal(key, index):
    u1 = uniform(key, 2 * index) + 5.96e-8
    u2 = uniform(key, 2 * index + 1)
    return np.sqrt(-2.0 * np.log(u1)) * np.cos(2 * np.pi * u2)


# --- frames (quaternions w, x, y, z) --------------------------------------------------------------

def quat_to_mat(q):
    q = np.asarray(q, dtype=np.float64)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
    ], -2)


def rotate(q, v):
    return np.einsum("...ij,...j->...i", quat_to_mat(q), v)


def rotate_inv(q, v):
    return np.einsum("...ji,...j->...i", quat_to_mat(q), v)


def yaw_of(q):
    w, x, y, z = (q[..., i] for i in range(4))
    return np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


def roll_of(q):
    w, x, y, z = (q[..., i] for i in range(4))
    return np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))


def wrap(a):
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def heading_xy(yaw, v):
    c, s = np.cos(yaw), np.sin(yaw)
    return np.stack([c * v[..., 0] + s * v[..., 1], -s * v[..., 0] + c * v[..., 1]], -1)


def random_quat(rng, n):
    q = rng.normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


# --- commands -------------------------------------------------------------------------------------

def approach_point(robot, ball, goal, gain, clearance):
    d = goal - ball
    d = d / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-6)
    across = np.stack([-d[:, 1], d[:, 0]], 1)
    rel = robot - ball
    behind = -np.sum(rel * d, 1)
    lateral = np.sum(rel * across, 1)
    on_line = ball - (gain * np.abs(lateral))[:, None] * d
    side = np.where(lateral >= 0, 1.0, -1.0)[:, None]
    round_ball = ball + clearance * (side * across - d)
    return np.where((behind > 0)[:, None], on_line, round_ball)


def chase_commands(base_pos, base_quat, ball_pos, lin_speed, yaw_rate, deadband, goal=None, gain=1.0, clearance=0.6):
    """The paper's commands toward the ball; with `goal`, toward the behind-the-ball approach point."""
    target = ball_pos[:, :2] if goal is None else approach_point(base_pos[:, :2], ball_pos[:, :2],
                                                                  np.broadcast_to(goal, (len(ball_pos), 2)), gain,
                                                                  clearance)
    r = target - base_pos[:, :2]
    dist = np.linalg.norm(r, axis=1)
    direction = np.where(dist[:, None] > 1e-4, r / np.maximum(dist, 1e-12)[:, None], 0.0)
    theta = wrap(np.arctan2(direction[:, 1], direction[:, 0]) - yaw_of(base_quat))
    theta = np.where(dist > 1e-4, theta, 0.0)
    turn = np.where(np.abs(theta) > deadband, np.sign(theta), 0.0)
    return lin_speed[:, None] * direction, yaw_rate * turn, theta


# --- control --------------------------------------------------------------------------------------

def pd_torque(q, qd, target, kp, kd, effort):
    return np.clip(kp * (target - q) - kd * qd, -effort, effort)


# --- rewards (the paper's table, in REWARD_TABLE order) -------------------------------------------

def in_swing(phase, center, freq, swing_period):
    return (np.abs(phase - center) < 0.5 * swing_period) & (freq > 1e-8)


def reward_terms(s: dict, p: dict) -> dict[str, np.ndarray]:
    """`s` holds the fields of `rewards.RewardInputs`' groups by name (as the kernel reads them), `p` the parameters."""
    v = s["base_lin_vel_world"]
    yaw = yaw_of(s["base_quat"])
    contact = (s["foot_contact_count"] > 0).astype(np.float64)
    phase, freq = s["gait_phase"], s["gait_frequency"]
    jv, jp, tau = s["joint_vel"], s["joint_pos"], s["torque"]
    left_sw = in_swing(phase, 0.25, freq, p["swing_period"])
    right_sw = in_swing(phase, 0.75, freq, p["swing_period"])
    to_goal = p["goal_pos"][None] - s["ball_pos"][:, :2]
    d = to_goal / np.maximum(np.linalg.norm(to_goal, axis=1, keepdims=True), 1e-6)
    dt = p["control_dt"]
    lateral = heading_xy(yaw, s["feet_pos"][:, 0] - s["feet_pos"][:, 1])[:, 1]
    return {
        "chase_lin_vel": np.exp(-np.sum((s["target_lin_vel_world"] - v[:, :2]) ** 2, 1) / p["tracking_sigma"]),
        "chase_ang_vel": np.exp(-(s["target_yaw_rate"] - s["base_ang_vel_base"][:, 2]) ** 2 / p["tracking_sigma"]),
        "feet_swing": (left_sw & (contact[:, 0] < 0.5)).astype(float) + (right_sw & (contact[:, 1] < 0.5)).astype(float),
        "arm_swing": (left_sw & (jv[:, p["right_shoulder_pitch"]] < 0)).astype(float)
        + (right_sw & (jv[:, p["left_shoulder_pitch"]] < 0)).astype(float),
        "head_tracking_ball": s["ball_in_fov"],
        "ball_velocity": np.where((p["ball_credit_steps"] <= 0) | (s["steps_since_touch"] <= p["ball_credit_steps"]),
                                  np.clip(np.sum(s["ball_vel"][:, :2] * d, 1), p["min_ball_speed_reward"],
                                          p["max_ball_speed_reward"]), 0.0),
        "survival": np.ones(len(v)),
        "base_height": (p["base_height_target"] - s["base_pos"][:, 2]) ** 2,
        "orientation": np.sum(s["gravity_base"][:, :2] ** 2, 1),
        "torque": np.sum(tau ** 2, 1),
        "torque_tiredness": np.sum(np.minimum(np.abs(tau / p["effort_limit"]), 1.0) ** 2, 1),
        "power": np.sum(np.maximum(tau * jv, 0.0), 1),
        "near_ball": (np.linalg.norm((s["ball_pos"] - s["base_pos"])[:, :2], axis=1) < 0.5).astype(float),
        "power_near_ball": np.where(np.linalg.norm((s["ball_pos"] - s["base_pos"])[:, :2], axis=1) < 0.5,
                                    s["power_abs"], 0.0),
        "lin_vel_z": s["base_lin_vel_base"][:, 2] ** 2,
        "ang_vel_xy": np.sum(s["base_ang_vel_base"][:, :2] ** 2, 1),
        "ang_speed": np.sum(s["base_ang_vel_base"] ** 2, 1),
        "joint_velocity": np.sum(jv ** 2, 1),
        "joint_acceleration": np.sum(((jv - s["joint_vel_prev"]) / dt) ** 2, 1),
        "base_acceleration": np.sum(((v - s["base_lin_vel_world_prev"]) / dt) ** 2, 1)
        + np.sum(((s["base_ang_vel_world"] - s["base_ang_vel_world_prev"]) / dt) ** 2, 1),
        "action_rate": np.sum((s["action"] - s["action_prev"]) ** 2, 1),
        "upper_body_symmetry": np.sum(p["upper_body_mask"] * (jp - p["default_joint_pos"]) ** 2, 1),
        "joint_pos_limits": np.sum((jp > p["joint_upper"]) | (jp < p["joint_lower"]), 1).astype(float),
        "collision": s["collision_count"].astype(float),
        "feet_slip": np.sum(contact * np.sum(s["feet_vel"] ** 2, 2), 1),
        "feet_yaw": np.sum(wrap(s["feet_yaw"] - yaw[:, None]) ** 2, 1),
        "feet_roll": np.sum(s["feet_roll"] ** 2, 1),
        "feet_distance": np.maximum(p["feet_distance_ref"] - np.abs(lateral), 0.0),
    }


# --- perception -----------------------------------------------------------------------------------

def in_fov(p_cam, tan_h, tan_v, max_range):
    x = p_cam[..., 0]
    return (x > 1e-6) & (np.abs(p_cam[..., 1]) <= tan_h * x) & (np.abs(p_cam[..., 2]) <= tan_v * x) & (
        np.linalg.norm(p_cam, axis=-1) <= max_range)


def velocity_in_camera(cam_rot, cam_pos, cam_lin_vel, cam_ang_vel, obj_pos, obj_vel):
    rel = obj_vel - cam_lin_vel - np.cross(cam_ang_vel, obj_pos - cam_pos)
    return np.einsum("nji,nj->ni", cam_rot, rel)


def draw_steps(key, index, lo, hi):
    return lo + np.minimum((uniform(key, index) * (hi - lo + 1)).astype(int), hi - lo)


def rotate_z(angle, v):
    c, s = np.cos(angle), np.sin(angle)
    return np.stack([c * v[..., 0] - s * v[..., 1], s * v[..., 0] + c * v[..., 1]], -1)


def detected_ball(key, t, images_cam, images_speed, cam_rot, cam_pos, base_pos, base_quat, p):
    """A due detection's base-frame xy (zeros if missed or out of view): the camera image of `latency` steps
    ago (images_cam[k]: the ball in the camera frame at episode step k) into the base frame of now, its depth
    along the ray and its position noised. p: c_vel, c_min, tan_h, tan_v, max_range, latency, miss_prob,
    depth_noise."""
    n = len(key)
    latency = np.minimum(draw_steps(key, 103, *p["latency"]), t)
    p_image = images_cam[t - latency, np.arange(n)]
    speed = images_speed[t - latency, np.arange(n)]
    ray_world = np.einsum("nij,nj->ni", cam_rot, p_image)
    seen = cam_pos + ray_world * (1.0 + p["depth_noise"] * p_image[:, 0] * normal(key, 6))[:, None]
    sigma = speed / p["c_vel"] + p["c_min"]
    seen = seen + sigma[:, None] * np.stack([normal(key, i) for i in range(3)], 1)
    obs = rotate_inv(base_quat, seen - base_pos)[:, :2]
    detected = in_fov(p_image, p["tan_h"], p["tan_v"], p["max_range"]) & (uniform(key, 102) >= p["miss_prob"])
    return np.where(detected[:, None], obs, 0.0)


def odometry_goal(key, drift, walked, goal, base_pos, base_quat, drift_xy, drift_yaw):
    """The drift after one step that walked `walked` (world xy), and the goal seen from the drifted pose."""
    root = np.sqrt(np.linalg.norm(walked, axis=1))
    xy = drift[:, :2] + rotate_z(drift[:, 2], walked) - walked + drift_xy * root[:, None] * np.stack(
        [normal(key, 7), normal(key, 8)], 1)
    drift = np.concatenate([xy, (drift[:, 2] + drift_yaw * root * normal(key, 9))[:, None]], 1)
    d = goal - base_pos - np.concatenate([drift[:, :2], np.zeros((len(key), 1))], 1)
    d = np.concatenate([rotate_z(-drift[:, 2], d), d[:, 2:]], 1)
    return drift, rotate_inv(base_quat, d)[:, :2]


# --- ball -----------------------------------------------------------------------------------------

def annulus_point(key, index, center, r_min, r_max):
    r = np.sqrt(uniform_range(key, index, r_min ** 2, r_max ** 2))
    phi = uniform_range(key, index + 1, -np.pi, np.pi)
    return center + r[:, None] * np.stack([np.cos(phi), np.sin(phi)], 1)
