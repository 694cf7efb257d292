"""Hand-made capsule characters for tests that must not depend on the fitted body model."""

import numpy as np

from shapeverse_warp.body.character import BodyBatch
from shapeverse_warp.body.skeleton import BODY_COUNT, BODY_NAMES, BODY_PARENTS, rest_directions

# Bone lengths [m] and radii [m] of a ~1.75 m body, per body (length along rest direction to the child).
_LENGTH = {
    "pelvis": 0.10, "left_hip": 0.40, "left_knee": 0.40, "left_ankle": 0.14, "left_toe": 0.05,
    "spine1": 0.12, "spine2": 0.12, "spine3": 0.14, "neck": 0.10, "head": 0.14,
    "left_collar": 0.12, "left_shoulder": 0.27, "left_elbow": 0.25, "left_wrist": 0.08,
}
_RADIUS = {
    "pelvis": 0.10, "left_hip": 0.075, "left_knee": 0.05, "left_ankle": 0.045, "left_toe": 0.035,
    "spine1": 0.10, "spine2": 0.10, "spine3": 0.11, "neck": 0.05, "head": 0.09,
    "left_collar": 0.05, "left_shoulder": 0.045, "left_elbow": 0.038, "left_wrist": 0.035,
}


def _side(name):
    return name.replace("right_", "left_")


def capsule_inertia(mass, radius, half_length):
    """Solid capsule inertia about its COM, axis along z: returns (I_perp, I_axial) [kg m^2]."""
    h = 2.0 * half_length
    v_cyl = np.pi * radius**2 * h
    v_sph = 4.0 / 3.0 * np.pi * radius**3
    rho = mass / (v_cyl + v_sph)
    m_c, m_s = rho * v_cyl, rho * v_sph
    i_axial = m_c * radius**2 / 2 + m_s * 2 * radius**2 / 5
    i_perp = m_c * (radius**2 / 4 + h**2 / 12) + m_s * (2 * radius**2 / 5 + h**2 / 4 + 3 * h * radius / 8)
    return i_perp, i_axial


def make_bodies(scales=(1.0,), girths=None, density=1000.0) -> BodyBatch:
    """Characters whose lengths scale by ``scales`` and radii by ``girths`` (per character)."""
    scales = np.asarray(scales, dtype=np.float64)
    girths = np.ones_like(scales) if girths is None else np.asarray(girths, dtype=np.float64)
    n = len(scales)
    dirs = rest_directions().astype(np.float64)
    length = np.array([_LENGTH[_side(b)] for b in BODY_NAMES])
    radius = np.array([_RADIUS[_side(b)] for b in BODY_NAMES])
    offset = np.zeros((n, BODY_COUNT, 3))
    for b in range(1, BODY_COUNT):
        p = BODY_PARENTS[b]
        name = BODY_NAMES[b]
        if name.endswith("_hip"):
            offset[:, b] = [0.0, 0.09 if "left" in name else -0.09, -0.05]
        elif name.endswith("_collar"):
            offset[:, b] = [0.0, 0.03 if "left" in name else -0.03, 0.10]
        elif name == "spine1":
            offset[:, b] = [0.0, 0.0, 0.08]
        else:
            offset[:, b] = dirs[p] * length[p]
        offset[:, b] *= scales[:, None]
    half = np.zeros((n, BODY_COUNT))
    rad = radius[None] * girths[:, None]
    center = np.zeros((n, BODY_COUNT, 3))
    for b in range(BODY_COUNT):
        seg = length[b] * scales
        half[:, b] = np.maximum(seg / 2 - rad[:, b] * 0.5, 0.005)
        center[:, b] = dirs[b] * (seg / 2)[:, None]
    for b in ("pelvis",):
        i = BODY_NAMES.index(b)
        center[:, i] = 0.0
        half[:, i] = 0.06 * scales
    axis = np.tile(dirs, (n, 1, 1))
    pelvis = BODY_NAMES.index("pelvis")
    axis[:, pelvis] = [0.0, 1.0, 0.0]
    volume = np.pi * rad**2 * 2 * half + 4 / 3 * np.pi * rad**3
    mass = density * volume
    inertia = np.zeros((n, BODY_COUNT, 3, 3))
    for i in range(n):
        for b in range(BODY_COUNT):
            ip, ia = capsule_inertia(mass[i, b], rad[i, b], half[i, b])
            a = axis[i, b]
            inertia[i, b] = ip * np.eye(3) + (ia - ip) * np.outer(a, a)
    bodies = BodyBatch(
        betas=np.stack([scales - 1, girths - 1], 1), gender=["neutral"] * n, joint_offset=offset,
        capsule_center=center, capsule_axis=axis, capsule_half_length=half, capsule_radius=rad, mass=mass,
        com=center.copy(), inertia=inertia,
    )
    # Stand on the ground: the lowest capsule point at z = 0.
    lo, _ = bodies._capsule_z_extent()
    bodies.joint_offset[:, 0, 2] = -lo
    return bodies
