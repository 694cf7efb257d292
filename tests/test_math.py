"""kernels/math.py against its NumPy twin and against scipy's Rotation (an independent oracle)."""

import numpy as np
import pytest
import warp as wp
from scipy.spatial.transform import Rotation, Slerp

from shapeverse_warp.kernels import math as km
from shapeverse_warp.kernels.twins import math as rm


@wp.kernel
def _eval_kernel(
    a: wp.array(dtype=wp.quat),
    b: wp.array(dtype=wp.quat),
    v: wp.array(dtype=wp.vec3),
    t: wp.array(dtype=float),
    mul_out: wp.array(dtype=wp.quat),
    conj_out: wp.array(dtype=wp.quat),
    rot_out: wp.array(dtype=wp.vec3),
    rot_inv_out: wp.array(dtype=wp.vec3),
    rotvec_out: wp.array(dtype=wp.vec3),
    from_rotvec_out: wp.array(dtype=wp.quat),
    log_out: wp.array(dtype=wp.vec3),
    exp_out: wp.array(dtype=wp.quat),
    slerp_out: wp.array(dtype=wp.quat),
    heading_out: wp.array(dtype=float),
    heading_inv_out: wp.array(dtype=wp.quat),
    tan_norm_out: wp.array(dtype=wp.spatial_vector),
    twist_out: wp.array(dtype=float),
    angvel_out: wp.array(dtype=wp.vec3),
):
    i = wp.tid()
    mul_out[i] = km.quat_mul(a[i], b[i])
    conj_out[i] = km.quat_conj(a[i])
    rot_out[i] = km.quat_rotate(a[i], v[i])
    rot_inv_out[i] = km.quat_rotate_inv(a[i], v[i])
    rotvec_out[i] = km.quat_to_rotvec(a[i])
    from_rotvec_out[i] = km.quat_from_rotvec(v[i])
    log_out[i] = km.quat_log(a[i])
    exp_out[i] = km.quat_exp(v[i])
    slerp_out[i] = km.quat_slerp(a[i], b[i], t[i])
    heading_out[i] = km.heading_angle(a[i])
    heading_inv_out[i] = km.heading_quat_inv(a[i])
    tan_norm_out[i] = km.quat_to_tan_norm(a[i])
    twist_out[i] = km.quat_twist_angle(a[i], wp.normalize(v[i]))
    angvel_out[i] = km.angular_velocity(a[i], b[i], t[i] + 0.01)


def _random_quats(rng, count):
    q = rng.normal(size=(count, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    return q


def _run(a, b, v, t):
    count = len(a)
    inputs = [
        wp.array(a.astype(np.float32), dtype=wp.quat),
        wp.array(b.astype(np.float32), dtype=wp.quat),
        wp.array(v.astype(np.float32), dtype=wp.vec3),
        wp.array(t.astype(np.float32), dtype=float),
    ]
    specs = {
        "mul": wp.quat, "conj": wp.quat, "rot": wp.vec3, "rot_inv": wp.vec3, "rotvec": wp.vec3,
        "from_rotvec": wp.quat, "log": wp.vec3, "exp": wp.quat, "slerp": wp.quat, "heading": float,
        "heading_inv": wp.quat, "tan_norm": wp.spatial_vector, "twist": float, "angvel": wp.vec3,
    }
    outs = {}
    for name, dtype in specs.items():
        arr = wp.empty(count, dtype=dtype)
        arr.fill_(float("nan"))  # poison: an element the kernel fails to write stays NaN
        outs[name] = arr
    wp.launch(_eval_kernel, dim=count, inputs=inputs, outputs=list(outs.values()))
    return {k: o.numpy() for k, o in outs.items()}


def _quat_close(actual, expected, atol):
    # q and -q are the same rotation.
    sign = np.sign(np.sum(actual * expected, axis=-1, keepdims=True))
    sign[sign == 0] = 1.0
    np.testing.assert_allclose(actual * sign, expected, atol=atol)


def test_math_kernels_match_twin_and_scipy(device, rng):
    count = 257
    a = _random_quats(rng, count)
    b = _random_quats(rng, count)
    v = rng.normal(size=(count, 3)) * rng.uniform(0.1, 2.5, size=(count, 1))
    t = rng.uniform(0.0, 1.0, size=count)
    # Edge cases: identity, near-identity, 180° turns, nearly parallel slerp ends.
    a[0] = [0, 0, 0, 1]
    a[1] = rm.quat_from_rotvec([1e-8, 0, 0])
    a[2] = [0, 0, 1, 0]
    b[3] = a[3] * (1 - 1e-7)
    v[4] = [0.0, 0.0, 1e-9]

    out = _run(a, b, v, t)

    # Twin.
    tol = 2e-5
    _quat_close(out["mul"], rm.quat_mul(a, b), tol)
    np.testing.assert_allclose(out["conj"], rm.quat_conj(a), atol=tol)
    np.testing.assert_allclose(out["rot"], rm.quat_rotate(a, v), atol=1e-4)
    np.testing.assert_allclose(out["rot_inv"], rm.quat_rotate_inv(a, v), atol=1e-4)
    np.testing.assert_allclose(out["rotvec"], rm.quat_to_rotvec(a), atol=2e-4)
    _quat_close(out["from_rotvec"], rm.quat_from_rotvec(v), tol)
    np.testing.assert_allclose(out["log"], rm.quat_log(a), atol=1e-4)
    _quat_close(out["exp"], rm.quat_exp(v), tol)
    _quat_close(out["slerp"], rm.quat_slerp(a, b, t), 1e-4)
    np.testing.assert_allclose(out["heading"], rm.heading_angle(a), atol=1e-4)
    _quat_close(out["heading_inv"], rm.heading_quat_inv(a), tol)
    np.testing.assert_allclose(out["tan_norm"], rm.quat_to_tan_norm(a), atol=1e-5)
    np.testing.assert_allclose(out["twist"], rm.quat_twist_angle(a, v / np.linalg.norm(v, axis=1)[:, None]),
                               atol=2e-4)
    np.testing.assert_allclose(out["angvel"], rm.angular_velocity(a, b, t + 0.01), rtol=2e-3, atol=2e-2)

    # Independent oracle: scipy (also x, y, z, w).
    ra, rb = Rotation.from_quat(a), Rotation.from_quat(b)
    _quat_close(out["mul"], (ra * rb).as_quat(), tol)
    np.testing.assert_allclose(out["rot"], ra.apply(v), atol=1e-4)
    np.testing.assert_allclose(out["rot_inv"], ra.inv().apply(v), atol=1e-4)
    np.testing.assert_allclose(out["rotvec"], ra.as_rotvec(), atol=2e-4)
    _quat_close(out["from_rotvec"], Rotation.from_rotvec(v).as_quat(), tol)
    forward = ra.apply([1.0, 0.0, 0.0])
    np.testing.assert_allclose(out["heading"], np.arctan2(forward[:, 1], forward[:, 0]), atol=1e-4)
    np.testing.assert_allclose(out["tan_norm"][:, :3], ra.as_matrix()[:, :, 0], atol=1e-5)
    np.testing.assert_allclose(out["tan_norm"][:, 3:], ra.as_matrix()[:, :, 2], atol=1e-5)
    expected_slerp = np.array([Slerp([0, 1], Rotation.from_quat([a[i], b[i]]))(t[i]).as_quat()
                               for i in range(count)])
    _quat_close(out["slerp"], expected_slerp, 1e-4)
    # Angular velocity: rotating a by ω·dt gives b.
    dt = t + 0.01
    recon = Rotation.from_rotvec(out["angvel"] * dt[:, None]) * ra
    _quat_close(recon.as_quat(), b, 2e-3)
    # No NaN anywhere, including the identity and near-identity cases.
    for name, value in out.items():
        assert np.all(np.isfinite(value)), name


def test_heading_frame_removes_yaw_only(device, rng):
    """Composing heading_quat_inv with q leaves a rotation whose forward axis points along +X (yaw 0)."""
    q = _random_quats(rng, 64)
    out = _run(q, q, rng.normal(size=(64, 3)), np.zeros(64))
    local = rm.quat_mul(out["heading_inv"], q)
    assert np.allclose(rm.heading_angle(local), 0.0, atol=1e-4)
    # The heading rotation is about Z only.
    assert np.allclose(out["heading_inv"][:, :2], 0.0, atol=1e-7)


@pytest.mark.parametrize("angle", [0.0, 1e-7, 0.3, np.pi - 1e-3])
def test_rotvec_round_trip_closed_form(device, angle):
    """quat_from_rotvec(angle·axis) equals the closed form (axis sin(angle/2), cos(angle/2))."""
    axis = np.array([[0.48, -0.6, 0.64]])
    v = axis * angle
    out = _run(np.tile([0.0, 0.0, 0.0, 1.0], (1, 1)), np.tile([0.0, 0.0, 0.0, 1.0], (1, 1)), v, np.zeros(1))
    expected = np.concatenate([axis[0] * np.sin(angle / 2), [np.cos(angle / 2)]])
    np.testing.assert_allclose(out["from_rotvec"][0], expected, atol=1e-6)


def test_matrix_conversions_match_scipy(rng):
    q = _random_quats(rng, 100)
    np.testing.assert_allclose(rm.quat_to_matrix(q), Rotation.from_quat(q).as_matrix(), atol=1e-12)
    _quat_close(rm.quat_from_matrix(Rotation.from_quat(q).as_matrix()), q, 1e-12)
