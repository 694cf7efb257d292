"""Rotation and quaternion helpers shared by every kernel.

Quaternion convention: Warp's ``wp.quat`` is stored **x, y, z, w** (scalar last) and represents the
rotation ``v' = q v q*``. Every array in the package uses that order; only loaders and the simulator
adapter convert at their boundaries (DeepMimic files are w, x, y, z).

Rotation vectors ("axis-angle" in the paper) are ``angle * unit_axis`` with the angle in radians, in
[0, π] for :func:`quat_to_rotvec` (the shorter way round). The quaternion logarithm is half of that.
The heading of a body is the yaw of its forward axis (+X at rest) projected on the ground plane (Z up).
"""

import warp as wp

wp.set_module_options({"enable_backward": False})

SMALL_ANGLE = wp.constant(1.0e-6)


@wp.func
def quat_mul(a: wp.quat, b: wp.quat) -> wp.quat:
    """Hamilton product ``a * b`` (apply b first, then a)."""
    return a * b


@wp.func
def quat_conj(q: wp.quat) -> wp.quat:
    """Conjugate, the inverse of a unit quaternion."""
    return wp.quat(-q[0], -q[1], -q[2], q[3])


@wp.func
def quat_rotate(q: wp.quat, v: wp.vec3) -> wp.vec3:
    """Rotate vector ``v`` by unit quaternion ``q``."""
    return wp.quat_rotate(q, v)


@wp.func
def quat_rotate_inv(q: wp.quat, v: wp.vec3) -> wp.vec3:
    """Rotate vector ``v`` by the inverse of unit quaternion ``q``."""
    return wp.quat_rotate_inv(q, v)


@wp.func
def quat_canonical(q: wp.quat) -> wp.quat:
    """The same rotation with w >= 0 (q and -q are one rotation)."""
    if q[3] < 0.0:
        return wp.quat(-q[0], -q[1], -q[2], -q[3])
    return q


@wp.func
def quat_from_rotvec(r: wp.vec3) -> wp.quat:
    """Quaternion of rotation vector ``r`` (angle * axis, radians); exact at r = 0."""
    angle = wp.length(r)
    half = 0.5 * angle
    # sin(half)/angle -> 0.5 - angle^2/48 near zero: avoids 0/0 at the identity.
    if angle < SMALL_ANGLE:
        s = 0.5 - angle * angle / 48.0
    else:
        s = wp.sin(half) / angle
    return wp.quat(r[0] * s, r[1] * s, r[2] * s, wp.cos(half))


@wp.func
def quat_to_rotvec(q: wp.quat) -> wp.vec3:
    """Rotation vector of ``q`` with angle in [0, π]; safe at the identity (no NaN axis)."""
    qc = quat_canonical(q)
    v = wp.vec3(qc[0], qc[1], qc[2])
    s = wp.length(v)
    w = wp.min(qc[3], 1.0)
    angle = 2.0 * wp.atan2(s, w)
    # angle / sin(angle/2) -> 2 + angle^2/12 near zero.
    if s < SMALL_ANGLE:
        k = 2.0 + angle * angle / 12.0
    else:
        k = angle / s
    return v * k


@wp.func
def quat_log(q: wp.quat) -> wp.vec3:
    """Quaternion logarithm of a unit quaternion: half the rotation vector, ``(angle/2) * axis``."""
    return 0.5 * quat_to_rotvec(q)


@wp.func
def quat_exp(v: wp.vec3) -> wp.quat:
    """Quaternion exponential of a pure-imaginary ``v``: the inverse of :func:`quat_log`."""
    return quat_from_rotvec(2.0 * v)


@wp.func
def quat_angle(q: wp.quat) -> float:
    """Rotation angle of ``q`` in [0, π] [rad]."""
    return wp.length(quat_to_rotvec(q))


@wp.func
def quat_slerp(a: wp.quat, b: wp.quat, t: float) -> wp.quat:
    """Spherical linear interpolation from ``a`` (t = 0) to ``b`` (t = 1) along the shorter arc."""
    d = wp.dot(a, b)
    bb = b
    if d < 0.0:
        bb = -b
        d = -d
    if d > 0.9995:
        # Nearly parallel: normalized lerp is exact to float precision and avoids 0/0.
        return wp.normalize(a * (1.0 - t) + bb * t)
    theta = wp.acos(d)
    s = wp.sin(theta)
    return a * (wp.sin((1.0 - t) * theta) / s) + bb * (wp.sin(t * theta) / s)


@wp.func
def heading_angle(q: wp.quat) -> float:
    """Yaw [rad] of the body's forward axis (+X at rest) projected on the ground plane (Z up)."""
    f = wp.quat_rotate(q, wp.vec3(1.0, 0.0, 0.0))
    return wp.atan2(f[1], f[0])


@wp.func
def heading_quat(q: wp.quat) -> wp.quat:
    """Rotation about +Z by :func:`heading_angle` of ``q``."""
    return wp.quat_from_axis_angle(wp.vec3(0.0, 0.0, 1.0), heading_angle(q))


@wp.func
def heading_quat_inv(q: wp.quat) -> wp.quat:
    """Inverse of :func:`heading_quat`: takes world vectors into the heading frame."""
    return wp.quat_from_axis_angle(wp.vec3(0.0, 0.0, 1.0), -heading_angle(q))


@wp.func
def quat_to_tan_norm(q: wp.quat) -> wp.spatial_vector:
    """Continuous 6-D rotation encoding: the rotated X axis (tangent) then the rotated Z axis (normal)."""
    t = wp.quat_rotate(q, wp.vec3(1.0, 0.0, 0.0))
    n = wp.quat_rotate(q, wp.vec3(0.0, 0.0, 1.0))
    return wp.spatial_vector(t[0], t[1], t[2], n[0], n[1], n[2])


@wp.func
def quat_twist_angle(q: wp.quat, axis: wp.vec3) -> float:
    """Signed angle [rad] of the twist of ``q`` about unit ``axis`` (swing-twist decomposition)."""
    qc = quat_canonical(q)
    p = wp.dot(wp.vec3(qc[0], qc[1], qc[2]), axis)
    return 2.0 * wp.atan2(p, qc[3])


@wp.func
def angular_velocity(q_prev: wp.quat, q_next: wp.quat, dt: float) -> wp.vec3:
    """World-frame angular velocity [rad/s] that takes ``q_prev`` to ``q_next`` in ``dt`` seconds."""
    return quat_to_rotvec(q_next * quat_conj(q_prev)) / dt
