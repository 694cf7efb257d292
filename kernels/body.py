"""β → capsule bodies in batch: shape-space evaluation, capsule inertia (closed form) and m_J.

One thread per env: it evaluates every capsule parameter from the env's β and gender, computes each body's
solid-capsule inertia about its COM in the body frame, then sums subtree masses (m_J) in one reverse pass
over the bodies (parents precede children).

Parameter layout (P = 12·B, B bodies), shared with :mod:`shapeverse_warp.body.shape_space`:
``[joint_offset (B·3) | capsule_center (B·3) | capsule_axis (B·3) | half_length (B) | radius (B) | mass (B)]``.
Features of (β0, β1): ``[1, β0, β1, β0², β0·β1, β1²]``.
"""

import warp as wp

wp.set_module_options({"enable_backward": False})

FEATURE_COUNT = 6
MIN_RADIUS = 0.005
"""Smallest capsule radius the model returns [m]."""
MIN_MASS = 0.001
"""Smallest segment mass the model returns [kg]."""


@wp.func
def shape_feature(f: int, b0: float, b1: float) -> float:
    """Feature f of (β0, β1): 1, β0, β1, β0², β0·β1, β1²."""
    if f == 0:
        return 1.0
    if f == 1:
        return b0
    if f == 2:
        return b1
    if f == 3:
        return b0 * b0
    if f == 4:
        return b0 * b1
    return b1 * b1


@wp.func
def shape_param(
    coef: wp.array3d(dtype=float),
    components: wp.array2d(dtype=float),
    betas: wp.array2d(dtype=float),
    env: int,
    g: int,
    p: int,
) -> float:
    """Parameter p of env's body: features · coef[g, :, p] + Σ_k β_(2+k) · components[k, p]."""
    b0 = betas[env, 0]
    b1 = betas[env, 1]
    value = wp.float32(0.0)
    for f in range(FEATURE_COUNT):
        value += shape_feature(f, b0, b1) * coef[g, f, p]
    for k in range(betas.shape[1] - 2):
        value += betas[env, 2 + k] * components[k, p]
    return value


@wp.func
def capsule_inertia(mass: float, radius: float, half_length: float, axis: wp.vec3) -> wp.mat33:
    """Inertia [kg m²] of a solid capsule about its centre, in the frame where its unit axis is ``axis``.

    Cylinder (length L = 2·half_length) plus two hemispheres of the same density; each hemisphere's own
    inertia about its centroid (3r/8 from its flat face) is moved to the capsule centre (parallel axis).
    """
    r2 = radius * radius
    length = 2.0 * half_length
    v_cyl = wp.pi * r2 * length
    v_hemi = 2.0 / 3.0 * wp.pi * r2 * radius
    density = mass / (v_cyl + 2.0 * v_hemi)
    m_cyl = density * v_cyl
    m_hemi = density * v_hemi
    axial = 0.5 * m_cyl * r2 + 2.0 * (0.4 * m_hemi * r2)
    d = half_length + 0.375 * radius
    transverse = m_cyl * (0.25 * r2 + length * length / 12.0) + 2.0 * m_hemi * (83.0 / 320.0 * r2 + d * d)
    aat = wp.outer(axis, axis)
    return transverse * (wp.identity(n=3, dtype=float) - aat) + axial * aat


@wp.kernel
def eval_bodies_kernel(
    # Model:
    coef: wp.array3d(dtype=float),
    components: wp.array2d(dtype=float),
    body_parent: wp.array(dtype=int),
    # State in:
    betas: wp.array2d(dtype=float),
    gender: wp.array(dtype=int),
    # Out:
    joint_offset_out: wp.array2d(dtype=wp.vec3),
    capsule_center_out: wp.array2d(dtype=wp.vec3),
    capsule_axis_out: wp.array2d(dtype=wp.vec3),
    half_length_out: wp.array2d(dtype=float),
    radius_out: wp.array2d(dtype=float),
    mass_out: wp.array2d(dtype=float),
    com_out: wp.array2d(dtype=wp.vec3),
    inertia_out: wp.array2d(dtype=wp.mat33),
):
    env = wp.tid()
    g = gender[env]
    body_count = body_parent.shape[0]
    for b in range(body_count):
        offset = wp.vec3(0.0)
        center = wp.vec3(0.0)
        axis = wp.vec3(0.0)
        for c in range(3):
            offset[c] = shape_param(coef, components, betas, env, g, 3 * b + c)
            center[c] = shape_param(coef, components, betas, env, g, 3 * body_count + 3 * b + c)
            axis[c] = shape_param(coef, components, betas, env, g, 6 * body_count + 3 * b + c)
        axis = wp.normalize(axis)
        half_length = wp.max(shape_param(coef, components, betas, env, g, 9 * body_count + b), 0.0)
        radius = wp.max(shape_param(coef, components, betas, env, g, 10 * body_count + b), MIN_RADIUS)
        mass = wp.max(shape_param(coef, components, betas, env, g, 11 * body_count + b), MIN_MASS)
        joint_offset_out[env, b] = offset
        capsule_center_out[env, b] = center
        capsule_axis_out[env, b] = axis
        half_length_out[env, b] = half_length
        radius_out[env, b] = radius
        mass_out[env, b] = mass
        com_out[env, b] = center
        inertia_out[env, b] = capsule_inertia(mass, radius, half_length, axis)
