"""β → capsules kernel: Warp vs NumPy twin, capsule inertia vs trimesh, m_J vs a direct subtree sum."""

import numpy as np
import pytest
import trimesh
import warp as wp

from shapeverse_warp.body import fit
from shapeverse_warp.body.character import BodyBatch
from shapeverse_warp.body.shape_space import PARAM_COUNT, SLICES, ShapeSpace
from shapeverse_warp.body.skeleton import BODY_COUNT, BODY_PARENTS, SKELETON
from shapeverse_warp.kernels import body as kb
from shapeverse_warp.kernels.twins import body as ref


def _random_model(rng, component_count=3):
    """Random coefficients with plausible magnitudes: positive radii/lengths/masses at β = 0."""
    coef = rng.normal(0.0, 0.01, (3, kb.FEATURE_COUNT, PARAM_COUNT))
    coef[:, 0, SLICES["capsule_half_length"]] = rng.uniform(0.05, 0.2, (3, BODY_COUNT))
    coef[:, 0, SLICES["capsule_radius"]] = rng.uniform(0.03, 0.12, (3, BODY_COUNT))
    coef[:, 0, SLICES["mass"]] = rng.uniform(0.5, 10.0, (3, BODY_COUNT))
    coef[:, 0, SLICES["capsule_axis"]] = rng.normal(0.0, 1.0, (3, 3 * BODY_COUNT))
    components = rng.normal(0.0, 0.005, (component_count, PARAM_COUNT))
    return coef, components


def test_kernel_matches_twin(device, rng):
    coef, components = _random_model(rng)
    env_count = 7
    betas = rng.uniform(-1.0, 1.0, (env_count, 5))
    gender = rng.integers(0, 3, env_count).astype(np.int32)
    outputs = {
        "joint_offset": wp.vec3,
        "capsule_center": wp.vec3,
        "capsule_axis": wp.vec3,
        "capsule_half_length": float,
        "capsule_radius": float,
        "mass": float,
        "com": wp.vec3,
        "inertia": wp.mat33,
    }
    out = {}
    for name, dtype in outputs.items():
        arr = wp.empty((env_count, BODY_COUNT), dtype=dtype)
        arr.fill_(float("nan"))  # poison: an unwritten element fails the comparison
        out[name] = arr
    wp.launch(
        kb.eval_bodies_kernel,
        dim=env_count,
        inputs=[wp.array(coef, dtype=float), wp.array(components, dtype=float), wp.array(BODY_PARENTS, dtype=int),
                wp.array(betas, dtype=float), wp.array(gender, dtype=int)],
        outputs=list(out.values()),
    )
    expected = ref.eval_bodies(coef, components, BODY_PARENTS, betas, gender)
    for name in outputs:
        got = out[name].numpy()
        assert np.all(np.isfinite(got)), name
        scale = np.abs(expected[name]).max()
        np.testing.assert_allclose(got, expected[name], rtol=2e-5, atol=2e-6 * scale, err_msg=name)


def _subtree_by_definition(mass):
    out = np.zeros_like(mass)
    for b in range(BODY_COUNT):
        members = []
        for c in range(BODY_COUNT):
            k = c
            while k >= 0 and k != b:
                k = SKELETON[k].parent
            if k == b:
                members.append(c)
        out[:, b] = mass[:, members].sum(1)
    return out


def test_subtree_mass_is_mass_below_each_joint(rng):
    coef, components = _random_model(rng, 0)
    out = ref.eval_bodies(coef, components, BODY_PARENTS, rng.uniform(-1, 1, (3, 2)), np.array([0, 1, 2]))
    mass = out["mass"]
    subtree = BodyBatch(betas=np.zeros((3, 2)), gender=["male"] * 3, **out).subtree_mass
    # Direct definition: sum over every body whose ancestor chain contains b.
    np.testing.assert_allclose(subtree, _subtree_by_definition(mass), rtol=1e-12)
    np.testing.assert_allclose(subtree[:, 0], mass.sum(1), rtol=1e-12)


@pytest.mark.parametrize("radius,half_length", [(0.05, 0.2), (0.1, 0.03), (0.04, 0.0)])
def test_capsule_inertia_matches_trimesh(device, radius, half_length):
    axis = np.array([0.3, -0.5, 0.8])
    axis /= np.linalg.norm(axis)
    mesh = trimesh.creation.capsule(height=2 * half_length, radius=radius, count=[128, 128])
    # trimesh's capsule lies along z; rotate it onto `axis`.
    rot = trimesh.geometry.align_vectors([0, 0, 1], axis)
    mesh.apply_transform(rot)
    mesh.density = 1000.0
    mass = mesh.mass
    expected = mesh.moment_inertia  # about the centre of mass, world axes
    got = ref.capsule_inertia(np.array(mass), np.array(radius), np.array(half_length), axis)
    np.testing.assert_allclose(got, expected, rtol=3e-3, atol=1e-3 * np.abs(expected).max())
    # The package's own host version (body/fit.py) agrees with the twin.
    np.testing.assert_allclose(fit.capsule_inertia(mass, radius, half_length, axis), got, rtol=1e-12, atol=1e-15)

    @wp.kernel
    def inertia_kernel(m: float, r: float, h: float, a: wp.vec3, out: wp.array(dtype=wp.mat33)):
        out[0] = kb.capsule_inertia(m, r, h, a)

    out = wp.empty(1, dtype=wp.mat33)
    out.fill_(float("nan"))
    wp.launch(inertia_kernel, dim=1, inputs=[float(mass), radius, half_length, wp.vec3(*axis)], outputs=[out])
    np.testing.assert_allclose(out.numpy()[0], got, rtol=1e-5, atol=1e-9)


def test_launcher_on_shipped_space(device, rng):
    space = ShapeSpace.load()
    betas = rng.uniform(-2.5, 2.5, (5, space.beta_count))
    batch = space.bodies_from_betas(betas, gender=["male", "female", "neutral", "male", "female"], device=device)
    gidx = np.array([0, 1, 2, 0, 1])
    expected = ref.eval_bodies(space.coef, space.components, BODY_PARENTS, betas, gidx)
    np.testing.assert_allclose(batch.capsule_radius, expected["capsule_radius"], rtol=1e-5)
    np.testing.assert_allclose(batch.inertia, expected["inertia"], rtol=1e-4, atol=1e-7)
    np.testing.assert_allclose(batch.subtree_mass, _subtree_by_definition(expected["mass"]), rtol=1e-5)
