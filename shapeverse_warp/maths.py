"""Host rotation maths for the package (loaders, exporters, analysis, world building): quaternions x, y, z, w,
NumPy, batched over leading axes, float64.

Production code takes its host maths from here. ``math.py`` among the kernels' twins is the
NumPy twin of the Warp maths and serves the tests only (an oracle must not be part of what it tests). The
two are written independently on purpose: here products and rotations go through matrices (the 4x4
left-multiplication matrix, the rotation matrix ``I + 2 (w K + K K)``), the exponential map is primary and
the rotation vector is twice its logarithm; ``tests/test_maths_host.py`` compares the two.
"""

import numpy as np

SMALL_ANGLE = 1.0e-6
_Z = np.array([0.0, 0.0, 1.0])


def _f64(x):
    return np.asarray(x, dtype=np.float64)


def _skew(u):
    """Cross-product matrices ``K`` with ``K @ v == u x v``, shape (..., 3, 3)."""
    x, y, z = np.moveaxis(u, -1, 0)
    o = np.zeros_like(x)
    return np.stack([o, -z, y, z, o, -x, -y, x, o], axis=-1).reshape(x.shape + (3, 3))


def _apply(mat, v):
    """Matrix-vector products over broadcast leading axes."""
    return np.einsum("...ij,...j->...i", mat, _f64(v))


def quat_mul(a, b):
    """Hamilton product ``a * b``, shape (..., 4): ``L(a) @ b`` with ``L(a) = [[w I + [u]x, u], [-u^T, w]]``."""
    x, y, z, w = np.moveaxis(_f64(a), -1, 0)
    left = np.stack([w, -z, y, x,
                     z, w, -x, y,
                     -y, x, w, z,
                     -x, -y, -z, w], axis=-1).reshape(x.shape + (4, 4))
    return _apply(left, b)


def quat_conj(q):
    """Conjugate (inverse of a unit quaternion)."""
    return _f64(q) * np.array([-1.0, -1.0, -1.0, 1.0])


def quat_to_matrix(q):
    """Rotation matrices (..., 3, 3) of unit quaternions (x, y, z, w): ``I + 2 (w K + K K)``, ``K = [u]x``."""
    q = _f64(q)
    k = _skew(q[..., :3])
    return np.eye(3) + 2.0 * (q[..., 3, None, None] * k + k @ k)


def quat_rotate(q, v):
    """Rotate vectors ``v`` (..., 3) by unit quaternions ``q`` (..., 4)."""
    return _apply(quat_to_matrix(q), v)


def quat_rotate_inv(q, v):
    """Rotate vectors by the inverse of ``q`` (the transposed rotation matrix)."""
    return _apply(np.swapaxes(quat_to_matrix(q), -1, -2), v)


def quat_canonical(q):
    """Same rotation with w >= 0."""
    q = _f64(q)
    return q * np.where(q[..., 3:] < 0.0, -1.0, 1.0)


def quat_normalize(q):
    """Unit quaternion of the same direction."""
    q = _f64(q)
    return q / np.sqrt(np.einsum("...i,...i->...", q, q))[..., None]


def quat_exp(v):
    """Unit quaternion ``(sin|v| v/|v|, cos|v|)`` of half rotation vectors ``v`` (..., 3)."""
    v = _f64(v)
    half = np.linalg.norm(v, axis=-1, keepdims=True)
    return np.concatenate([v * np.sinc(half / np.pi), np.cos(half)], axis=-1)  # sinc(x/pi) = sin(x)/x


def quat_log(q):
    """Half the rotation vector (angle in [0, π]); safe at the identity."""
    q = quat_canonical(q)
    s = np.linalg.norm(q[..., :3], axis=-1, keepdims=True)
    half = np.arctan2(s, np.minimum(q[..., 3:], 1.0))
    small = s < SMALL_ANGLE
    # half / s = asin(s) / s -> 1 + half^2 / 6 near the identity
    return q[..., :3] * np.where(small, 1.0 + half * half / 6.0, half / np.where(small, 1.0, s))


def quat_from_rotvec(r):
    """Quaternion of rotation vectors (..., 3) [rad]."""
    return quat_exp(0.5 * _f64(r))


def quat_to_rotvec(q):
    """Rotation vectors (..., 3) with angle in [0, π]; safe at the identity."""
    return 2.0 * quat_log(q)


def quat_angle(q):
    """Rotation angle in [0, π] [rad], shape (...)."""
    q = _f64(q)
    return 2.0 * np.arctan2(np.linalg.norm(q[..., :3], axis=-1), np.minimum(np.abs(q[..., 3]), 1.0))


def quat_from_axis_angle(axis, angle):
    """Quaternion of a rotation by ``angle`` [rad] about unit ``axis`` (..., 3)."""
    half = 0.5 * _f64(angle)[..., None]
    xyz = _f64(axis) * np.sin(half)
    return np.concatenate([xyz, np.cos(half) * np.ones_like(xyz[..., :1])], axis=-1)


def quat_z_to(axis):
    """Shortest rotation taking +Z onto each unit vector ``axis`` (..., 3), as x, y, z, w (host helper).

    Built from the halfway vector ``h = axis + z``: ``(z x h, z . h)``, normalized.
    """
    axis = _f64(axis)
    h = axis + _Z
    q = np.stack([-h[..., 1], h[..., 0], np.zeros_like(h[..., 2]), h[..., 2]], axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        q = quat_normalize(q)
    opposite = (axis[..., 2] < -1.0 + 1e-9)[..., None]
    return np.where(opposite, np.array([1.0, 0.0, 0.0, 0.0]), q)  # opposite: 180 degrees about X


def quat_slerp(a, b, t):
    """Spherical linear interpolation along the shorter arc; ``t`` broadcasts over leading axes.

    ``a exp(t log(a^-1 b))``; nearly equal ends (cosine > 0.9995) take the normalized linear blend.
    """
    a, b, t = _f64(a), _f64(b), _f64(t)[..., None]
    rel = quat_mul(quat_conj(a), b)
    flip = np.where(rel[..., 3:] < 0.0, -1.0, 1.0)
    rel, b = rel * flip, b * flip
    arc = quat_mul(a, quat_exp(t * quat_log(rel)))
    blend = quat_normalize((1.0 - t) * a + t * b)
    return np.where(rel[..., 3:] > 0.9995, blend, arc)


def heading_angle(q):
    """Yaw [rad] of the rotated +X axis (the matrix's first column) on the ground plane, shape (...)."""
    m = quat_to_matrix(q)
    return np.arctan2(m[..., 1, 0], m[..., 0, 0])


def heading_quat(q):
    """Rotation about +Z by the heading angle."""
    return quat_from_axis_angle(_Z, heading_angle(q))


def heading_quat_inv(q):
    """Inverse of :func:`heading_quat`."""
    return quat_conj(heading_quat(q))


def quat_to_tan_norm(q):
    """6-D encoding: rotated X axis then rotated Z axis, shape (..., 6)."""
    m = quat_to_matrix(q)
    return np.concatenate([m[..., :, 0], m[..., :, 2]], axis=-1)


def quat_twist_angle(q, axis):
    """Signed twist angle [rad] of ``q`` about unit ``axis``."""
    q = quat_canonical(q)
    along = np.einsum("...i,...i->...", q[..., :3], _f64(axis))
    return 2.0 * np.arctan2(along, q[..., 3])


def angular_velocity(q_prev, q_next, dt):
    """World-frame angular velocity [rad/s] taking ``q_prev`` to ``q_next`` in ``dt`` seconds."""
    return quat_to_rotvec(quat_mul(q_next, quat_conj(q_prev))) / _f64(dt)[..., None]


def quat_from_matrix(m):
    """Unit quaternions (x, y, z, w) from rotation matrices (..., 3, 3).

    Rows of ``B = [[M + M^T + (1 - tr) I, vee(M - M^T)], [vee(M - M^T)^T, 1 + tr]]`` (x, y, z, w order) are
    ``4 q_i q`` for a rotation; the row of largest norm is the best-conditioned estimate (Shepperd's method).
    """
    m = _f64(m)
    mt = np.swapaxes(m, -1, -2)
    tr = np.trace(m, axis1=-2, axis2=-1)[..., None, None]
    d = m - mt
    vee = np.stack([d[..., 2, 1], d[..., 0, 2], d[..., 1, 0]], axis=-1)
    top = np.concatenate([m + mt + (1.0 - tr) * np.eye(3), vee[..., :, None]], axis=-1)
    b = np.concatenate([top, np.concatenate([vee[..., None, :], 1.0 + tr], axis=-1)], axis=-2)
    best = np.argmax(np.linalg.norm(b, axis=-1), axis=-1)
    q = np.take_along_axis(b, best[..., None, None], axis=-2)[..., 0, :]
    return quat_canonical(quat_normalize(q))
