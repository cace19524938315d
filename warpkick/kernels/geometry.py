"""Frame helpers. Quaternions are MuJoCo's (w, x, y, z), stored in a `wp.quat` as q[0..3] = w, x, y, z:
never pass them to Warp's own quat functions, which read (x, y, z, w)."""

import warp as wp

PI = 3.141592653589793


@wp.func
def quat_rotate(q: wp.quat, v: wp.vec3) -> wp.vec3:
    """Rotate v from the body frame of orientation q into the world frame."""
    w = q[0]
    u = wp.vec3(q[1], q[2], q[3])
    return v + 2.0 * wp.cross(u, wp.cross(u, v) + w * v)


@wp.func
def quat_rotate_inv(q: wp.quat, v: wp.vec3) -> wp.vec3:
    """Rotate v from the world frame into the body frame of orientation q."""
    w = q[0]
    u = wp.vec3(-q[1], -q[2], -q[3])
    return v + 2.0 * wp.cross(u, wp.cross(u, v) + w * v)


@wp.func
def quat_from_yaw(yaw: float) -> wp.quat:
    return wp.quat(wp.cos(0.5 * yaw), 0.0, 0.0, wp.sin(0.5 * yaw))


@wp.func
def yaw_of(q: wp.quat) -> float:
    w = q[0]
    x = q[1]
    y = q[2]
    z = q[3]
    return wp.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


@wp.func
def roll_of(q: wp.quat) -> float:
    w = q[0]
    x = q[1]
    y = q[2]
    z = q[3]
    return wp.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))


@wp.func
def wrap_to_pi(angle: float) -> float:
    a = wp.mod(angle + PI, 2.0 * PI)
    if a < 0.0:
        a += 2.0 * PI
    return a - PI


@wp.func
def to_heading_frame(yaw: float, v: wp.vec3) -> wp.vec2:
    """The xy part of a world vector, in the frame rotated by yaw about z."""
    c = wp.cos(yaw)
    s = wp.sin(yaw)
    return wp.vec2(c * v[0] + s * v[1], -s * v[0] + c * v[1])
