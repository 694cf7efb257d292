"""shapeverse_warp/maths.py (the package's host rotation maths) against the kernels' NumPy twin.

The two are written independently (matrix products, exponential map, Shepperd rows here; component
formulas there), so agreement to 1e-10 on seeded random and edge-case inputs checks both. A few
closed-form cases pin the conventions (x, y, z, w; Hamilton product; active rotations) without either.
"""

import inspect

import numpy as np
import pytest

from shapeverse_warp import maths as hm
from shapeverse_warp.kernels.twins import math as rm

TOL = 1e-10
X, Y, Z = np.eye(3)


def _close(actual, expected, tol=TOL):
    actual, expected = np.asarray(actual), np.asarray(expected)
    assert actual.shape == expected.shape
    assert actual.dtype == np.float64
    np.testing.assert_allclose(actual, expected, rtol=0.0, atol=tol)


def _unit(x):
    return x / np.linalg.norm(x, axis=-1, keepdims=True)


def _about(axis, angle):
    axis = _unit(np.asarray(axis, dtype=np.float64))
    return np.concatenate([axis * np.sin(0.5 * angle), [np.cos(0.5 * angle)]])


def _edge_quats():
    """Identity, 180° turns (w = 0), tiny angles either side of SMALL_ANGLE, w < 0, 90° ties."""
    rows = [
        [0.0, 0.0, 0.0, 1.0],
        [0.0, 0.0, 0.0, -1.0],
        [1.0, 0.0, 0.0, 0.0],
        [0.0, 1.0, 0.0, 0.0],
        [0.0, 0.0, 1.0, 0.0],
        [0.0, -1.0, 0.0, 0.0],
        _about([1.0, 1.0, 0.0], np.pi),
        _about([1.0, -2.0, 3.0], np.pi),
        _about([1.0, 0.0, 0.0], 0.5 * np.pi),
        _about([0.0, 1.0, 0.0], -0.5 * np.pi),
        _about([0.3, -0.2, 0.9], np.pi - 1e-9),
        _about([0.3, -0.2, 0.9], np.pi + 1e-9),
    ]
    for angle in (1e-12, 1e-9, 1.9e-6, 2.1e-6, 1e-4):
        rows.append(_about([0.6, -0.8, 0.1], angle))
        rows.append(-_about([-0.2, 0.5, 0.7], angle))
    return np.array(rows)


@pytest.fixture
def quats(rng):
    """Seeded random unit quaternions (both signs of w) followed by the edge cases, shape (N, 4)."""
    return np.concatenate([_unit(rng.normal(size=(64, 4))), _edge_quats()])


def test_same_public_functions_and_signatures():
    def public(module):
        return {n: inspect.signature(f) for n, f in vars(module).items()
                if inspect.isfunction(f) and not n.startswith("_") and f.__module__ == module.__name__}

    assert public(hm) == public(rm)
    assert hm.SMALL_ANGLE == rm.SMALL_ANGLE


@pytest.mark.parametrize("name", ["quat_conj", "quat_canonical", "quat_normalize", "quat_to_matrix",
                                  "heading_angle", "quat_to_tan_norm", "heading_quat", "heading_quat_inv",
                                  "quat_to_rotvec", "quat_log", "quat_angle"])
def test_unary_quaternion_functions(name, quats, rng):
    _close(getattr(hm, name)(quats), getattr(rm, name)(quats))
    batched = quats[:60].reshape(5, 3, 4, 4)
    _close(getattr(hm, name)(batched), getattr(rm, name)(batched))
    _close(getattr(hm, name)(quats[7]), getattr(rm, name)(quats[7]))
    _close(getattr(hm, name)(list(quats[3])), getattr(rm, name)(list(quats[3])))
    if name in ("quat_conj", "quat_canonical", "quat_normalize", "quat_to_matrix", "quat_to_tan_norm"):
        scaled = quats * rng.uniform(0.5, 2.0, size=(len(quats), 1))  # accepted unnormalized
        _close(getattr(hm, name)(scaled), getattr(rm, name)(scaled))


def test_quat_mul(quats, rng):
    other = np.roll(quats, 5, axis=0)
    _close(hm.quat_mul(quats, other), rm.quat_mul(quats, other))
    scaled = quats * rng.uniform(0.5, 2.0, size=(len(quats), 1))
    _close(hm.quat_mul(scaled, other * 3.0), rm.quat_mul(scaled, other * 3.0))
    a, b = quats[:6, None], quats[None, 10:17]  # (6, 1, 4) x (1, 7, 4)
    _close(hm.quat_mul(a, b), rm.quat_mul(a, b))
    _close(hm.quat_mul(quats[0], quats), rm.quat_mul(quats[0], quats))
    _close(hm.quat_mul(quats, quats[-1]), rm.quat_mul(quats, quats[-1]))
    _close(hm.quat_mul([0, 0, 0, 1], [1, 2, 3, 4]), np.array([1.0, 2.0, 3.0, 4.0]))


def test_quat_rotate_and_inverse(quats, rng):
    v = rng.normal(size=(len(quats), 3))
    scaled = quats * rng.uniform(0.5, 2.0, size=(len(quats), 1))
    for f in ("quat_rotate", "quat_rotate_inv"):
        hf, rf = getattr(hm, f), getattr(rm, f)
        _close(hf(quats, v), rf(quats, v))
        _close(hf(scaled, v), rf(scaled, v))
        _close(hf(quats, v[0]), rf(quats, v[0]))
        _close(hf(quats[3], v), rf(quats[3], v))
        q, w = quats[:6, None], v[None, :7]  # (6, 1, 4) with (1, 7, 3)
        _close(hf(q, w), rf(q, w))
    _close(hm.quat_rotate_inv(quats, hm.quat_rotate(quats, v)), v)


def test_rotvec_exp_log(quats, rng):
    r = np.concatenate([
        rng.normal(size=(40, 3)) * 2.0,  # angles beyond π too
        _unit(rng.normal(size=(6, 3))) * np.array([0.0, 1e-12, 1e-7, 1.9e-6, 2.1e-6, np.pi])[:, None],
    ])
    _close(hm.quat_from_rotvec(r), rm.quat_from_rotvec(r))
    _close(hm.quat_exp(r), rm.quat_exp(r))
    _close(hm.quat_from_rotvec(r.reshape(2, 23, 3)), rm.quat_from_rotvec(r.reshape(2, 23, 3)))
    _close(hm.quat_from_rotvec([0, 0, 0]), np.array([0.0, 0.0, 0.0, 1.0]))
    _close(hm.quat_to_rotvec(quats), rm.quat_to_rotvec(quats))
    small = r[np.linalg.norm(r, axis=-1) < np.pi]
    _close(hm.quat_to_rotvec(hm.quat_from_rotvec(small)), small)
    _close(hm.quat_exp(hm.quat_log(quats)), rm.quat_canonical(quats))


def test_quat_from_axis_angle(rng):
    axis = _unit(rng.normal(size=(10, 3)))
    angle = rng.uniform(-7.0, 7.0, size=10)
    _close(hm.quat_from_axis_angle(axis, angle), rm.quat_from_axis_angle(axis, angle))
    _close(hm.quat_from_axis_angle(Z, angle), rm.quat_from_axis_angle(Z, angle))
    _close(hm.quat_from_axis_angle(axis[0], 0.3), rm.quat_from_axis_angle(axis[0], 0.3))
    _close(hm.quat_from_axis_angle(axis * 2.0, angle), rm.quat_from_axis_angle(axis * 2.0, angle))
    grid = angle.reshape(2, 5)
    _close(hm.quat_from_axis_angle(axis.reshape(2, 5, 3), grid), rm.quat_from_axis_angle(axis.reshape(2, 5, 3), grid))


def test_quat_z_to(rng):
    axis = np.concatenate([
        _unit(rng.normal(size=(30, 3))),
        [Z, -Z, X, -X, Y, _unit([1e-6, 0.0, -1.0]), _unit([1e-3, 2e-3, -1.0]), _unit([1e-9, 0.0, 1.0])],
    ])
    _close(hm.quat_z_to(axis), rm.quat_z_to(axis))
    _close(hm.quat_z_to(axis.reshape(2, 19, 3)), rm.quat_z_to(axis.reshape(2, 19, 3)))
    _close(hm.quat_z_to(axis[3]), rm.quat_z_to(axis[3]))
    _close(hm.quat_z_to(-Z), np.array([1.0, 0.0, 0.0, 0.0]))
    _close(hm.quat_z_to(axis[:5] * 3.0), rm.quat_z_to(axis[:5] * 3.0))
    _close(hm.quat_rotate(hm.quat_z_to(axis[:30]), Z), axis[:30])


def test_quat_slerp(quats, rng):
    n = len(quats)
    b = np.concatenate([
        _unit(rng.normal(size=(n - 8, 4))),
        # equal, opposite sign, nearly equal (both sides of the 0.9995 cosine), exactly 90° in quaternion space
        [quats[-8], -quats[-7], hm.quat_mul(quats[-6], _about(X, 1e-5)), hm.quat_mul(quats[-5], _about(Y, 0.06)),
         hm.quat_mul(quats[-4], _about(Z, 0.07)), -hm.quat_mul(quats[-3], _about(X, 0.02)),
         hm.quat_mul(quats[-2], _about(Y, np.pi)), hm.quat_mul(quats[-1], _about(Z, 1e-9))],
    ])
    t = rng.uniform(-0.2, 1.2, size=n)
    _close(hm.quat_slerp(quats, b, t), rm.quat_slerp(quats, b, t))
    for tt in (0.0, 1.0, 0.5, 1.0 / 3.0):
        _close(hm.quat_slerp(quats, b, tt), rm.quat_slerp(quats, b, tt))
    a2, b2, t2 = quats[:60].reshape(6, 10, 4), b[:60].reshape(6, 10, 4), t[:60].reshape(6, 10)
    _close(hm.quat_slerp(a2, b2, t2), rm.quat_slerp(a2, b2, t2))
    ident = np.broadcast_to([0.0, 0.0, 0.0, 1.0], quats.shape)  # as deepmimic.py calls it
    _close(hm.quat_slerp(ident, quats, np.full(n, 1 / 3)), rm.quat_slerp(ident, quats, np.full(n, 1 / 3)))


def test_quat_twist_angle(quats, rng):
    axis = _unit(rng.normal(size=(len(quats), 3)))
    scaled = quats * rng.uniform(0.5, 2.0, size=(len(quats), 1))
    for ax in (X, Y, Z, axis[0], axis):
        _close(hm.quat_twist_angle(quats, ax), rm.quat_twist_angle(quats, ax))
        _close(hm.quat_twist_angle(scaled, ax), rm.quat_twist_angle(scaled, ax))
    _close(hm.quat_twist_angle(quats[4], [0, 0, 1]), rm.quat_twist_angle(quats[4], [0, 0, 1]))


def test_angular_velocity(quats, rng):
    prev = quats
    step = hm.quat_from_rotvec(rng.normal(size=(len(quats), 3)) * 0.3)
    step[:3] = [0.0, 0.0, 0.0, 1.0]  # no motion
    nxt = hm.quat_mul(step, prev)
    nxt[3] = -nxt[3]  # the same orientation with the other sign
    for dt in (1.0 / 30.0, 0.01, rng.uniform(0.01, 0.1, size=len(quats))):
        _close(hm.angular_velocity(prev, nxt, dt), rm.angular_velocity(prev, nxt, dt), tol=1e-8)
    p2, n2 = prev[:60].reshape(20, 3, 4), nxt[:60].reshape(20, 3, 4)
    _close(hm.angular_velocity(p2, n2, 0.02), rm.angular_velocity(p2, n2, 0.02), tol=1e-8)


def test_quat_from_matrix(quats, rng):
    m = rm.quat_to_matrix(quats)
    _close(hm.quat_from_matrix(m), rm.quat_from_matrix(m))
    _close(hm.quat_from_matrix(m[:60].reshape(5, 12, 3, 3)), rm.quat_from_matrix(m[:60].reshape(5, 12, 3, 3)))
    _close(hm.quat_from_matrix(m[5]), rm.quat_from_matrix(m[5]))
    noisy = m + rng.normal(size=m.shape) * 1e-7  # not exactly orthonormal, as loaders may build them
    _close(hm.quat_from_matrix(noisy), rm.quat_from_matrix(noisy))
    diagonal = np.array([np.eye(3), np.diag([1.0, -1.0, -1.0]), np.diag([-1.0, 1.0, -1.0]),
                         np.diag([-1.0, -1.0, 1.0])])
    _close(hm.quat_from_matrix(diagonal), rm.quat_from_matrix(diagonal))
    _close(hm.quat_to_matrix(hm.quat_from_matrix(m)), m)  # the sign of q is free where w = 0


def test_closed_forms():
    qz90 = _about(Z, 0.5 * np.pi)
    _close(hm.quat_rotate(qz90, X), Y)
    _close(hm.quat_rotate_inv(qz90, Y), X)
    _close(hm.quat_to_matrix(qz90), np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]))
    _close(hm.quat_mul([1, 0, 0, 0], [0, 1, 0, 0]), np.array([0.0, 0.0, 1.0, 0.0]))  # i j = k
    _close(hm.quat_from_rotvec([0.0, 0.0, np.pi]), np.array([0.0, 0.0, 1.0, 0.0]))
    _close(hm.quat_to_rotvec(_about(X, -0.4)), np.array([-0.4, 0.0, 0.0]))
    _close(hm.quat_angle(-_about([1, 2, 3], 2.5)), np.array(2.5))
    _close(hm.heading_angle(hm.quat_mul(_about(Z, 0.7), _about(Y, 0.3))), np.array(0.7))
    _close(hm.heading_quat_inv(_about(Z, -2.0)), _about(Z, 2.0))
    _close(hm.quat_slerp([0, 0, 0, 1], qz90, 0.5), _about(Z, 0.25 * np.pi))
    _close(hm.quat_twist_angle(hm.quat_mul(_about(Z, 0.3), _about(X, 0.0)), Z), np.array(0.3))
    _close(hm.quat_z_to(X), _about(Y, 0.5 * np.pi))
    _close(hm.quat_to_tan_norm(qz90), np.array([0.0, 1.0, 0.0, 0.0, 0.0, 1.0]))
    _close(hm.angular_velocity(_about(X, 0.1), _about(X, 0.3), 0.1), np.array([2.0, 0.0, 0.0]))
