"""NumPy twins of :mod:`shapeverse_warp.kernels.math`; quaternions x, y, z, w; batched over leading axes.

Test oracles only: the package's own host rotation helpers are :mod:`shapeverse_warp.maths`.
"""

import numpy as np

SMALL_ANGLE = 1.0e-6


def quat_mul(a, b):
    """Hamilton product ``a * b``, shape (..., 4)."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    ax, ay, az, aw = np.moveaxis(a, -1, 0)
    bx, by, bz, bw = np.moveaxis(b, -1, 0)
    return np.stack(
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ],
        axis=-1,
    )


def quat_conj(q):
    """Conjugate (inverse of a unit quaternion)."""
    q = np.asarray(q, dtype=np.float64)
    return np.concatenate([-q[..., :3], q[..., 3:]], axis=-1)


def quat_rotate(q, v):
    """Rotate vectors ``v`` (..., 3) by unit quaternions ``q`` (..., 4)."""
    q = np.asarray(q, dtype=np.float64)
    v = np.asarray(v, dtype=np.float64)
    u = q[..., :3]
    w = q[..., 3:4]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def quat_rotate_inv(q, v):
    """Rotate vectors by the inverse of ``q``."""
    return quat_rotate(quat_conj(q), v)


def quat_canonical(q):
    """Same rotation with w >= 0."""
    q = np.asarray(q, dtype=np.float64)
    return np.where(q[..., 3:4] < 0.0, -q, q)


def quat_normalize(q):
    """Unit quaternion of the same direction."""
    q = np.asarray(q, dtype=np.float64)
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def quat_from_rotvec(r):
    """Quaternion of rotation vectors (..., 3) [rad]."""
    r = np.asarray(r, dtype=np.float64)
    angle = np.linalg.norm(r, axis=-1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        s = np.where(angle < SMALL_ANGLE, 0.5 - angle * angle / 48.0, np.sin(0.5 * angle) / angle)
    return np.concatenate([r * s, np.cos(0.5 * angle)], axis=-1)


def quat_to_rotvec(q):
    """Rotation vectors (..., 3) with angle in [0, π]; safe at the identity."""
    q = quat_canonical(q)
    v = q[..., :3]
    s = np.linalg.norm(v, axis=-1, keepdims=True)
    w = np.minimum(q[..., 3:4], 1.0)
    angle = 2.0 * np.arctan2(s, w)
    with np.errstate(invalid="ignore", divide="ignore"):
        k = np.where(s < SMALL_ANGLE, 2.0 + angle * angle / 12.0, angle / s)
    return v * k


def quat_log(q):
    """Half the rotation vector."""
    return 0.5 * quat_to_rotvec(q)


def quat_exp(v):
    """Inverse of :func:`quat_log`."""
    return quat_from_rotvec(2.0 * np.asarray(v, dtype=np.float64))


def quat_angle(q):
    """Rotation angle in [0, π] [rad], shape (...)."""
    return np.linalg.norm(quat_to_rotvec(q), axis=-1)


def quat_from_axis_angle(axis, angle):
    """Quaternion of a rotation by ``angle`` [rad] about unit ``axis`` (..., 3)."""
    axis = np.asarray(axis, dtype=np.float64)
    angle = np.asarray(angle, dtype=np.float64)[..., None]
    return np.concatenate([axis * np.sin(0.5 * angle), np.broadcast_to(np.cos(0.5 * angle), angle.shape)], -1)


def quat_z_to(axis):
    """Shortest rotation taking +Z onto each unit vector ``axis`` (..., 3), as x, y, z, w (host helper)."""
    axis = np.asarray(axis, dtype=np.float64)
    z = np.zeros_like(axis)
    z[..., 2] = 1.0
    dot = axis[..., 2]
    q = np.concatenate((np.cross(z, axis), (1.0 + dot)[..., None]), axis=-1)
    q[dot < -1.0 + 1e-9] = (1.0, 0.0, 0.0, 0.0)  # opposite: 180 degrees about X
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def quat_slerp(a, b, t):
    """Spherical linear interpolation along the shorter arc; ``t`` broadcasts over leading axes."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64)[..., None]
    d = np.sum(a * b, axis=-1, keepdims=True)
    b = np.where(d < 0.0, -b, b)
    d = np.abs(d)
    near = d > 0.9995
    theta = np.arccos(np.clip(d, -1.0, 1.0))
    s = np.sin(theta)
    with np.errstate(invalid="ignore", divide="ignore"):
        wa = np.where(near, 1.0 - t, np.sin((1.0 - t) * theta) / s)
        wb = np.where(near, t, np.sin(t * theta) / s)
    out = a * wa + b * wb
    return np.where(near, quat_normalize(out), out)


def heading_angle(q):
    """Yaw [rad] of the rotated +X axis on the ground plane, shape (...)."""
    f = quat_rotate(q, np.array([1.0, 0.0, 0.0]))
    return np.arctan2(f[..., 1], f[..., 0])


def heading_quat(q):
    """Rotation about +Z by the heading angle."""
    return quat_from_axis_angle(np.array([0.0, 0.0, 1.0]), heading_angle(q))


def heading_quat_inv(q):
    """Inverse of :func:`heading_quat`."""
    return quat_from_axis_angle(np.array([0.0, 0.0, 1.0]), -heading_angle(q))


def quat_to_tan_norm(q):
    """6-D encoding: rotated X axis then rotated Z axis, shape (..., 6)."""
    t = quat_rotate(q, np.array([1.0, 0.0, 0.0]))
    n = quat_rotate(q, np.array([0.0, 0.0, 1.0]))
    return np.concatenate([t, n], axis=-1)


def quat_twist_angle(q, axis):
    """Signed twist angle [rad] of ``q`` about unit ``axis``."""
    q = quat_canonical(q)
    p = np.sum(q[..., :3] * np.asarray(axis, dtype=np.float64), axis=-1)
    return 2.0 * np.arctan2(p, q[..., 3])


def angular_velocity(q_prev, q_next, dt):
    """World-frame angular velocity [rad/s] taking ``q_prev`` to ``q_next`` in ``dt`` seconds."""
    dt = np.asarray(dt, dtype=np.float64)
    return quat_to_rotvec(quat_mul(q_next, quat_conj(q_prev))) / (dt[..., None] if dt.ndim else dt)


def quat_from_matrix(m):
    """Unit quaternions (x, y, z, w) from rotation matrices (..., 3, 3)."""
    m = np.asarray(m, dtype=np.float64)
    tr = m[..., 0, 0] + m[..., 1, 1] + m[..., 2, 2]
    cands = np.stack(
        [
            np.stack([m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0], m[..., 1, 0] - m[..., 0, 1],
                      1.0 + tr], -1),
            np.stack([1.0 + m[..., 0, 0] - m[..., 1, 1] - m[..., 2, 2], m[..., 0, 1] + m[..., 1, 0],
                      m[..., 0, 2] + m[..., 2, 0], m[..., 2, 1] - m[..., 1, 2]], -1),
            np.stack([m[..., 0, 1] + m[..., 1, 0], 1.0 - m[..., 0, 0] + m[..., 1, 1] - m[..., 2, 2],
                      m[..., 1, 2] + m[..., 2, 1], m[..., 0, 2] - m[..., 2, 0]], -1),
            np.stack([m[..., 0, 2] + m[..., 2, 0], m[..., 1, 2] + m[..., 2, 1],
                      1.0 - m[..., 0, 0] - m[..., 1, 1] + m[..., 2, 2], m[..., 1, 0] - m[..., 0, 1]], -1),
        ],
        axis=-2,
    )
    # Pick the numerically largest candidate (Shepperd's method).
    norms = np.linalg.norm(cands, axis=-1)
    best = np.argmax(norms, axis=-1)
    q = np.take_along_axis(cands, best[..., None, None], axis=-2)[..., 0, :]
    return quat_canonical(quat_normalize(q))


def quat_to_matrix(q):
    """Rotation matrices (..., 3, 3) of unit quaternions (x, y, z, w)."""
    q = np.asarray(q, dtype=np.float64)
    x, y, z, w = np.moveaxis(q, -1, 0)
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
            np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
            np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
        ],
        axis=-2,
    )
