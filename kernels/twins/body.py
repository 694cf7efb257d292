"""NumPy twin of kernels/body.py (same maths, vectorised over envs)."""

import numpy as np

FEATURE_COUNT = 6
MIN_RADIUS = 0.005
MIN_MASS = 0.001


def shape_features(b0: np.ndarray, b1: np.ndarray) -> np.ndarray:
    """Features [1, β0, β1, β0², β0·β1, β1²], shape (N, 6)."""
    return np.stack([np.ones_like(b0), b0, b1, b0 * b0, b0 * b1, b1 * b1], axis=-1)


def capsule_inertia(mass, radius, half_length, axis) -> np.ndarray:
    """Solid-capsule inertia about its centre [kg m²]; inputs (...), axis (..., 3); returns (..., 3, 3)."""
    mass, radius, half_length = (np.asarray(x, dtype=np.float64) for x in (mass, radius, half_length))
    r2 = radius * radius
    length = 2.0 * half_length
    v_cyl = np.pi * r2 * length
    v_hemi = 2.0 / 3.0 * np.pi * r2 * radius
    density = mass / (v_cyl + 2.0 * v_hemi)
    m_cyl, m_hemi = density * v_cyl, density * v_hemi
    axial = 0.5 * m_cyl * r2 + 0.8 * m_hemi * r2
    d = half_length + 0.375 * radius
    transverse = m_cyl * (0.25 * r2 + length**2 / 12.0) + 2.0 * m_hemi * (83.0 / 320.0 * r2 + d * d)
    aat = axis[..., :, None] * axis[..., None, :]
    return transverse[..., None, None] * (np.eye(3) - aat) + axial[..., None, None] * aat


def eval_bodies(coef, components, body_parent, betas, gender) -> dict:
    """Twin of ``eval_bodies_kernel``. coef (G, 6, P), components (C, P), betas (N, K), gender (N,)."""
    betas = np.asarray(betas, dtype=np.float64)
    body_count = len(body_parent)
    params = np.einsum("nf,nfp->np", shape_features(betas[:, 0], betas[:, 1]), coef[gender])
    extra = betas.shape[1] - 2
    if extra:
        params = params + betas[:, 2:] @ components[:extra]
    n, bc = betas.shape[0], body_count
    axis = params[:, 6 * bc : 9 * bc].reshape(n, bc, 3)
    axis = axis / np.linalg.norm(axis, axis=-1, keepdims=True)
    half_length = np.maximum(params[:, 9 * bc : 10 * bc], 0.0)
    radius = np.maximum(params[:, 10 * bc : 11 * bc], MIN_RADIUS)
    mass = np.maximum(params[:, 11 * bc : 12 * bc], MIN_MASS)
    center = params[:, 3 * bc : 6 * bc].reshape(n, bc, 3)
    return {
        "joint_offset": params[:, : 3 * bc].reshape(n, bc, 3),
        "capsule_center": center,
        "capsule_axis": axis,
        "capsule_half_length": half_length,
        "capsule_radius": radius,
        "mass": mass,
        "com": center.copy(),
        "inertia": capsule_inertia(mass, radius, half_length, axis),
    }
