"""Capsule fitting on anny meshes and the shipped shape space's fidelity against direct anny fits.

Needs anny (test extra). One anny model build per test session (module fixture); the first build on a
clean machine takes ≈ 70 s and writes ≈ 780 MB to ~/.cache/anny, later runs load the cache.
"""

import numpy as np
import pytest

pytest.importorskip("anny")
trimesh = pytest.importorskip("trimesh")

from shapeverse_warp.body import anny_fit  # noqa: E402
from shapeverse_warp.body.fit import DENSITY_KG_M3, batch_from_fits  # noqa: E402
from shapeverse_warp.body.shape_space import ShapeSpace, betas_of, error_report, flatten_fit  # noqa: E402
from shapeverse_warp.body.skeleton import body_index  # noqa: E402

# Held-out adults (not drawn by the build script's seed): gender, height, weight, muscle, proportions.
HELD_OUT = [
    (0.0, 0.30, 0.50, 0.40, 0.50),
    (0.0, 0.45, 0.85, 0.10, 0.45),
    (0.0, 0.20, 0.20, 0.60, 0.55),
    (1.0, 0.35, 0.50, 0.40, 0.50),
    (1.0, 0.50, 1.10, 0.10, 0.60),
    (1.0, 0.25, 0.15, 0.50, 0.40),
]


@pytest.fixture(scope="module")
def held_out():
    rows = np.array(HELD_OUT)
    phen = dict(gender=rows[:, 0], age=np.full(len(rows), 0.8), height=rows[:, 1], weight=rows[:, 2],
                muscle=rows[:, 3], proportions=rows[:, 4])
    meshes = anny_fit.anny_meshes(phen)
    fits = anny_fit.fit_anny(phen)
    return rows, meshes, fits


def test_mass_matches_density_times_mesh_volume(held_out):
    _, meshes, fits = held_out
    for vertices, fit in zip(meshes["vertices"], fits):
        mesh = trimesh.Trimesh(vertices, meshes["faces"], process=False)
        assert mesh.is_watertight
        assert abs(fit.total_mass / (DENSITY_KG_M3 * mesh.volume) - 1.0) < 0.03
        assert 1.0 < fit.hull_volume.sum() / mesh.volume < 1.25


def test_fit_follows_project_conventions(held_out):
    _, meshes, fits = held_out
    batch = batch_from_fits(fits)
    pos = batch.rest_positions()
    left, right = body_index("left_hip"), body_index("right_hip")
    assert np.all(pos[:, left, 1] > 0.05) and np.all(pos[:, right, 1] < -0.05)  # left is +Y
    toe, ankle = body_index("left_toe"), body_index("left_ankle")
    assert np.all(pos[:, toe, 0] - pos[:, ankle, 0] > 0.08)  # feet point +X
    for name, sign in (("left_shoulder", 1), ("left_elbow", 1), ("right_wrist", -1)):
        b = body_index(name)
        np.testing.assert_allclose(batch.capsule_axis[:, b], np.tile([0, sign, 0], (len(fits), 1)), atol=1e-9)
        np.testing.assert_allclose(batch.joint_offset[:, b, [0, 2]], 0.0, atol=1e-9)  # arms horizontal
    lo, hi = batch._capsule_z_extent()
    np.testing.assert_allclose(lo, 0.0, atol=1e-9)  # standing on z = 0
    stature = np.array([f.mesh_stature for f in fits])
    assert np.all(np.abs(batch.height() - stature) < 0.03)
    # The whole-mesh vertex centroid of a standing body lies near the mass-weighted capsule COM.
    com = ((pos + batch.com) * batch.mass[..., None]).sum(1) / batch.total_mass[:, None]
    assert np.all(com[:, 2] / batch.height() > 0.5) and np.all(com[:, 2] / batch.height() < 0.62)


def test_shape_space_fidelity_against_direct_fits(held_out):
    rows, _, fits = held_out
    space = ShapeSpace.load()
    genders = ["male" if g == 0.0 else "female" for g in rows[:, 0]]
    betas = np.stack([betas_of(g, f.height, f.total_mass) for g, f in zip(genders, fits)])
    batch = space.bodies_from_betas(betas, gender=genders)
    pred = np.concatenate(
        [batch.joint_offset.reshape(len(fits), -1), batch.capsule_center.reshape(len(fits), -1),
         batch.capsule_axis.reshape(len(fits), -1), batch.capsule_half_length, batch.capsule_radius,
         batch.mass], axis=1)
    truth = np.stack([flatten_fit(f) for f in fits])
    report = error_report(pred, truth)
    print("held-out fidelity:", {k: round(v, 4) for k, v in report.items()})
    assert report["length_rms_mm"] <= 6.0
    assert report["radius_rms_mm"] <= 2.0
    assert report["offset_rms_mm"] <= 4.0
    assert report["total_mass_rel_max"] <= 0.03
    np.testing.assert_allclose(batch.height(), [f.height for f in fits], atol=0.005)
