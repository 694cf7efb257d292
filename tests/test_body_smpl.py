"""SMPL reader on a synthetic SMPL-format model written by the test (one box per joint)."""

import pickle
import sys
import types

import numpy as np
import pytest
import trimesh
from scipy.optimize import brentq

from shapeverse_warp.body.fit import DENSITY_KG_M3
from shapeverse_warp.body.skeleton import body_index
from shapeverse_warp.body.smpl import SMPL_PARENTS, bodies_from_smpl, fit_smpl, load_smpl
from shapeverse_warp.errors import BodyError

# SMPL frame: Y up, facing +Z, left +X. A T-pose: joint positions [m].
JOINTS = np.array([
    [0, 0.90, 0], [0.09, 0.82, 0], [-0.09, 0.82, 0], [0, 1.00, 0], [0.10, 0.45, 0], [-0.10, 0.45, 0],
    [0, 1.12, 0], [0.10, 0.08, 0], [-0.10, 0.08, 0], [0, 1.20, 0], [0.10, 0.03, 0.13], [-0.10, 0.03, 0.13],
    [0, 1.42, 0], [0.04, 1.36, 0], [-0.04, 1.36, 0], [0, 1.52, 0], [0.17, 1.36, 0], [-0.17, 1.36, 0],
    [0.44, 1.36, 0], [-0.44, 1.36, 0], [0.68, 1.36, 0], [-0.68, 1.36, 0], [0.76, 1.36, 0], [-0.76, 1.36, 0],
])
CHILD = {0: 3, 1: 4, 2: 5, 3: 6, 4: 7, 5: 8, 6: 9, 7: 10, 8: 11, 9: 12, 12: 15, 13: 16, 14: 17, 16: 18,
         17: 19, 18: 20, 19: 21, 20: 22, 21: 23}
ENDS = {10: [0.10, 0.03, 0.22], 11: [-0.10, 0.03, 0.22], 15: [0, 1.72, 0], 22: [0.84, 1.36, 0],
        23: [-0.84, 1.36, 0]}
HALF_WIDTH = {0: 0.12, 3: 0.11, 6: 0.11, 9: 0.13, 1: 0.07, 2: 0.07, 4: 0.05, 5: 0.05, 7: 0.04, 8: 0.04,
              10: 0.03, 11: 0.03, 12: 0.045, 15: 0.09, 13: 0.03, 14: 0.03, 16: 0.045, 17: 0.045, 18: 0.035,
              19: 0.035, 20: 0.03, 21: 0.03, 22: 0.03, 23: 0.03}


def _segment(j):
    return JOINTS[j], (JOINTS[CHILD[j]] if j in CHILD else np.array(ENDS[j], dtype=float))


def _boxes():
    """Per joint: an oriented box from the joint to its child (or end point); J_regressor picks the joint."""
    vertices, faces, weights, regressor, volumes = [], [], [], np.zeros((24, 0)), np.zeros(24)
    rows = []
    for j in range(24):
        p0, p1 = _segment(j)
        length = np.linalg.norm(p1 - p0)
        w = HALF_WIDTH[j]
        transform = trimesh.geometry.align_vectors([0, 0, 1], (p1 - p0) / length)
        transform[:3, 3] = 0.5 * (p0 + p1)
        box = trimesh.creation.box(extents=[2 * w, 2 * w, length], transform=transform)
        base = sum(len(v) for v in vertices)
        local = (box.vertices - 0.5 * (p0 + p1)) @ ((p1 - p0) / length)
        rows.append((j, base + np.flatnonzero(local < 0)))
        vertices.append(box.vertices)
        faces.append(box.faces + base)
        one_hot = np.zeros((8, 24))
        one_hot[:, j] = 1.0
        weights.append(one_hot)
        volumes[j] = box.volume
    v = np.concatenate(vertices)
    regressor = np.zeros((24, len(v)))
    for j, idx in rows:
        regressor[j, idx] = 1.0 / len(idx)
    return v, np.concatenate(faces), np.concatenate(weights), regressor, volumes


def _model_dict():
    v, f, w, reg, volumes = _boxes()
    shapedirs = np.zeros((len(v), 3, 2))
    shapedirs[:, :, 0] = 0.05 * v  # β0 = 1 scales the body by 5 % about the origin
    shapedirs[:, 0, 1] = 0.02 * np.sign(v[:, 0])  # β1 widens left-right
    kintree = np.array([[4294967295] + list(SMPL_PARENTS[1:]), list(range(24))], dtype=np.int64)
    return dict(v_template=v, shapedirs=shapedirs, J_regressor=reg, weights=w, kintree_table=kintree, f=f), volumes


@pytest.fixture
def npz_path(tmp_path):
    model, volumes = _model_dict()
    path = tmp_path / "SMPL_SYNTH.npz"
    np.savez(path, **model)
    return str(path), volumes


def test_npz_fit_volumes_masses_and_frame(npz_path):
    path, volumes = npz_path
    fit = fit_smpl(path)
    # Hull of each box is the box; the hand box continues the wrist box, so the wrist carries both.
    lw, rw = body_index("left_wrist"), body_index("right_wrist")
    np.testing.assert_allclose(fit.hull_volume[lw], volumes[20] + volumes[22], rtol=1e-9)
    np.testing.assert_allclose(fit.hull_volume[rw], volumes[21] + volumes[23], rtol=1e-9)
    np.testing.assert_allclose(fit.total_mass, DENSITY_KG_M3 * volumes.sum(), rtol=1e-9)
    # Bone bodies: capsule from joint to child with (4/3)πr³ + πLr² = V (root found independently).
    knee = body_index("left_knee")
    length = np.linalg.norm(JOINTS[7] - JOINTS[4])
    r = brentq(lambda x: 4 / 3 * np.pi * x**3 + np.pi * length * x**2 - volumes[4], 1e-6, 1.0)
    np.testing.assert_allclose(fit.capsule_radius[knee], r, rtol=1e-9)
    np.testing.assert_allclose(2 * fit.capsule_half_length[knee], length, rtol=1e-9)
    np.testing.assert_allclose(fit.capsule_axis[knee], [0, 0, -1], atol=1e-9)
    # Frame: SMPL +X (left) → our +Y; SMPL +Z (front) → our +X.
    np.testing.assert_allclose(fit.joint_offset[body_index("left_hip")], [0, 0.09, -0.08], atol=1e-9)
    np.testing.assert_allclose(fit.joint_offset[body_index("left_toe")], [0.13, 0, -0.05], atol=1e-9)
    np.testing.assert_allclose(fit.joint_offset[body_index("left_elbow")], [0, 0.27, 0], atol=1e-9)


def test_shape_directions_scale_the_body(npz_path):
    path, _ = npz_path
    batch = bodies_from_smpl(path, np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]]))
    h = batch.height()
    np.testing.assert_allclose(h[1] / h[0], 1.05, rtol=1e-9)
    np.testing.assert_allclose(batch.total_mass[1] / batch.total_mass[0], 1.05**3, rtol=1e-9)
    assert batch.total_mass[2] > batch.total_mass[0]
    assert np.all(np.linalg.eigvalsh(batch.inertia) > 0)


def test_pkl_without_chumpy(tmp_path):
    from scipy import sparse

    model, _ = _model_dict()
    chumpy = types.ModuleType("chumpy")
    chumpy_ch = types.ModuleType("chumpy.ch")

    class Ch:
        def __init__(self, x):
            self.x = x

    Ch.__module__ = "chumpy.ch"
    Ch.__qualname__ = "Ch"
    chumpy_ch.Ch = Ch
    sys.modules["chumpy"], sys.modules["chumpy.ch"] = chumpy, chumpy_ch
    try:
        model["shapedirs"] = Ch(model["shapedirs"])
        model["v_template"] = Ch(model["v_template"])
        model["J_regressor"] = sparse.csc_matrix(model["J_regressor"])
        path = tmp_path / "SMPL_SYNTH.pkl"
        path.write_bytes(pickle.dumps(model, protocol=2))
    finally:
        del sys.modules["chumpy"], sys.modules["chumpy.ch"]
    loaded = load_smpl(str(path))
    assert "chumpy" not in sys.modules
    ref, _ = _model_dict()
    np.testing.assert_array_equal(loaded.shapedirs, ref["shapedirs"])
    np.testing.assert_array_equal(loaded.J_regressor, ref["J_regressor"])
    np.testing.assert_allclose(fit_smpl(loaded).mass, fit_smpl(_load_npz_like(ref)).mass)


def _load_npz_like(model):
    from shapeverse_warp.body.smpl import SmplModel

    return SmplModel(model["v_template"], model["shapedirs"], model["J_regressor"], model["weights"],
                     model["kintree_table"], model["f"])


def test_bad_files_raise(tmp_path):
    class Evil:
        def __reduce__(self):
            import os

            return (os.system, ("true",))

    evil = tmp_path / "evil.pkl"
    evil.write_bytes(pickle.dumps({"v_template": Evil()}))
    with pytest.raises(BodyError, match="evil.pkl"):
        load_smpl(str(evil))
    model, _ = _model_dict()
    del model["weights"]
    broken = tmp_path / "broken.npz"
    np.savez(broken, **model)
    with pytest.raises(BodyError, match="weights"):
        load_smpl(str(broken))
    with pytest.raises(BodyError, match="no such"):
        load_smpl(str(tmp_path / "missing.npz"))
