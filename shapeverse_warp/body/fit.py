"""Capsule fitting: a skinned mesh (vertices labelled by body) and its joints → capsule bodies.

This is the path shared by every body-model reader (anny, SMPL). Inputs are already in the project's
frame (Z up, facing +X, left +Y, metres). For each of the 22 canonical bodies:

* its vertices are the mesh vertices whose largest skin weight belongs to it;
* their convex hull gives a volume ``V`` and a volume centroid (trimesh);
* the capsule lies along the body's bone. Bodies with a child joint along the chain ("bone" bodies) get a
  cylinder from their joint to that child joint, of length ``L``, and the radius that solves
  ``(4/3)πr³ + πLr² = V``. End bodies (head, hands, feet, toes) get a capsule spanning their vertices along
  the bone direction (total length = span, so the cylinder is ``span − 2r``), with the radius that keeps
  the volume. The capsule is shifted off the bone line by the hull centroid's perpendicular offset;
* mass = density × V, scaled so the masses sum to density × mesh volume (the hulls overlap: their volumes
  sum to ≈ 1.12 × the mesh volume on anny);
* the arm chain (collar, shoulder, elbow, wrist) is re-posed into the T-pose: each bone is rotated onto
  its rest direction (±Y) keeping its length; legs and spine keep their real directions.

The root's joint offset is the pelvis joint position when standing at rest with the lowest capsule point
on z = 0.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from shapeverse_warp.body.skeleton import BODY_COUNT, BODY_NAMES, SKELETON, body_index, rest_directions
from shapeverse_warp.errors import BodyError

DENSITY_KG_M3 = 985.0
"""Uniform body density [kg/m³] (whole-body density of adults with air in the lungs, ~0.98–1.0 g/cm³)."""

ARM_CHAIN = tuple(
    f"{side}_{part}" for side in ("left", "right") for part in ("collar", "shoulder", "elbow", "wrist")
)
"""Bodies re-posed to the horizontal T-pose (their rest direction) when the mesh's arms are not."""

SEGMENT_END = {
    "pelvis": "spine1",
    "spine1": "spine2",
    "spine2": "spine3",
    "spine3": "neck",
    "neck": "head",
    **{f"{s}_hip": f"{s}_knee" for s in ("left", "right")},
    **{f"{s}_knee": f"{s}_ankle" for s in ("left", "right")},
    **{f"{s}_collar": f"{s}_shoulder" for s in ("left", "right")},
    **{f"{s}_shoulder": f"{s}_elbow" for s in ("left", "right")},
    **{f"{s}_elbow": f"{s}_wrist" for s in ("left", "right")},
}
"""Bone bodies: the child joint their capsule's cylinder ends at. Every other body is an end body."""


@dataclass
class CapsuleFit:
    """Capsules fitted to one mesh. Arrays in the project's frame and units; B = 22 bodies.

    Attributes:
        joint_offset: joint position in the parent frame at rest [m], shape (B, 3); root: world position.
        capsule_center: capsule centre in the body frame [m], shape (B, 3).
        capsule_axis: unit capsule axis, shape (B, 3).
        capsule_half_length: half-length of the cylindrical part [m], shape (B,).
        capsule_radius: radius [m], shape (B,).
        mass: segment mass [kg], shape (B,).
        hull_volume: convex-hull volume of each body's vertices [m³], shape (B,).
        mesh_volume: volume of the whole (watertight) mesh [m³], or the hull sum when it is not watertight.
        mesh_stature: vertical extent of the mesh [m].
        height: vertical extent of the capsules at rest [m].
    """

    joint_offset: np.ndarray
    capsule_center: np.ndarray
    capsule_axis: np.ndarray
    capsule_half_length: np.ndarray
    capsule_radius: np.ndarray
    mass: np.ndarray
    hull_volume: np.ndarray
    mesh_volume: float
    mesh_stature: float
    height: float

    @property
    def total_mass(self) -> float:
        return float(self.mass.sum())


def _rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Smallest rotation matrix taking unit vector a onto unit vector b, shape (3, 3)."""
    v = np.cross(a, b)
    c = float(np.dot(a, b))
    if c < -1.0 + 1e-9:
        raise BodyError(f"bone direction {a} is opposite to its rest direction {b}")
    vx = np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])
    return np.eye(3) + vx + vx @ vx / (1.0 + c)


def radius_for_cylinder(volume: float, cylinder_length: float) -> float:
    """Radius r of a capsule with cylinder length L and volume V: (4/3)πr³ + πLr² = V (one positive root)."""
    roots = np.roots([4.0 / 3.0 * np.pi, np.pi * cylinder_length, 0.0, -volume])
    real = roots[np.abs(roots.imag) < 1e-9].real
    return float(real[real > 0].max())


def radius_for_span(volume: float, span: float) -> tuple[float, float]:
    """(radius, cylinder length) of a capsule of total length ``span`` and volume V.

    Solves (4/3)πr³ + π(span − 2r)r² = V for 0 < r ≤ span/2; when even a sphere of diameter span is too
    small, returns the sphere of volume V (cylinder length 0).
    """
    sphere = 4.0 / 3.0 * np.pi * (0.5 * span) ** 3
    if volume >= sphere:
        return float((3.0 * volume / (4.0 * np.pi)) ** (1.0 / 3.0)), 0.0
    # f(r) = π span r² − (2/3)π r³ is increasing on (0, span]; bisection on (0, span/2].
    lo, hi = 0.0, 0.5 * span
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        if np.pi * span * mid**2 - 2.0 / 3.0 * np.pi * mid**3 < volume:
            lo = mid
        else:
            hi = mid
    r = 0.5 * (lo + hi)
    return float(r), float(span - 2.0 * r)


def _hull(points: np.ndarray, name: str):
    import trimesh

    if points.shape[0] < 4:
        raise BodyError(f"body {name!r}: only {points.shape[0]} vertices carry it; cannot fit a capsule")
    hull = trimesh.convex.convex_hull(points)
    return float(hull.volume), np.asarray(hull.center_mass, dtype=np.float64)


def fit_capsules(
    vertices: np.ndarray,
    faces: np.ndarray,
    vertex_body: np.ndarray,
    joints: np.ndarray,
    end_axes: dict[str, np.ndarray] | None = None,
    density: float = DENSITY_KG_M3,
) -> CapsuleFit:
    """Fit the 22 capsules to one labelled mesh.

    Args:
        vertices: mesh vertices in the project frame [m], shape (V, 3), at the model's rest pose.
        faces: triangles, shape (F, 3), int.
        vertex_body: canonical body index of each vertex (argmax skin weight, hands folded in), shape (V,).
        joints: world position of each canonical body's joint [m], shape (22, 3).
        end_axes: optional bone direction (unit, mesh pose) per end body name; default for the wrists is
            the direction from the wrist joint to the hand's hull centroid, for the others the rest direction.
        density: tissue density [kg/m³].

    Returns:
        The fitted capsules (:class:`CapsuleFit`).
    """
    import trimesh

    vertices = np.asarray(vertices, dtype=np.float64)
    joints = np.asarray(joints, dtype=np.float64)
    end_axes = dict(end_axes or {})
    rest_dir = rest_directions().astype(np.float64)

    hull_volume = np.zeros(BODY_COUNT)
    hull_center = np.zeros((BODY_COUNT, 3))
    for b, name in enumerate(BODY_NAMES):
        hull_volume[b], hull_center[b] = _hull(vertices[vertex_body == b], name)

    # Actual bone direction (mesh pose) of every body, and the rotation that re-poses it.
    rotation = np.tile(np.eye(3), (BODY_COUNT, 1, 1))
    direction = np.zeros((BODY_COUNT, 3))
    for b, name in enumerate(BODY_NAMES):
        if name in SEGMENT_END:
            d = joints[body_index(SEGMENT_END[name])] - joints[b]
        elif name in end_axes:
            d = np.asarray(end_axes[name], dtype=np.float64)
        elif name.endswith("_wrist"):
            d = hull_center[b] - joints[b]
        elif name.endswith("_ankle") or name.endswith("_toe"):
            d = rest_dir[b].copy()  # horizontal forward: the sole stays flat on the ground
        else:
            d = rest_dir[b].copy()
        norm = np.linalg.norm(d)
        if not np.isfinite(norm) or norm < 1e-6:
            raise BodyError(f"body {name!r}: degenerate bone direction {d}")
        direction[b] = d / norm
        if name in ARM_CHAIN:
            rotation[b] = _rotation_between(direction[b], rest_dir[b])

    joint_offset = np.zeros((BODY_COUNT, 3))
    center = np.zeros((BODY_COUNT, 3))
    axis = np.zeros((BODY_COUNT, 3))
    half_length = np.zeros(BODY_COUNT)
    radius = np.zeros(BODY_COUNT)
    for b, spec in enumerate(SKELETON):
        name = spec.name
        rot = rotation[b]
        if spec.parent < 0:
            joint_offset[b] = joints[b]
        else:
            joint_offset[b] = rotation[spec.parent] @ (joints[b] - joints[spec.parent])
        a = rot @ direction[b]
        a /= np.linalg.norm(a)
        local_hull_center = rot @ (hull_center[b] - joints[b])
        perp = local_hull_center - np.dot(local_hull_center, a) * a
        if name in SEGMENT_END:
            length = float(np.linalg.norm(joints[body_index(SEGMENT_END[name])] - joints[b]))
            r = radius_for_cylinder(hull_volume[b], length)
            mid = 0.5 * length
        else:
            s = ((vertices[vertex_body == b] - joints[b]) @ rot.T) @ a
            r, length = radius_for_span(hull_volume[b], float(s.max() - s.min()))
            mid = 0.5 * float(s.max() + s.min())
        axis[b] = a
        center[b] = mid * a + perp
        half_length[b] = 0.5 * length
        radius[b] = r

    # Stand on z = 0: FK of the joint offsets, then lower the root by the lowest capsule point.
    positions = np.zeros((BODY_COUNT, 3))
    for b, spec in enumerate(SKELETON):
        positions[b] = joint_offset[b] if spec.parent < 0 else positions[spec.parent] + joint_offset[b]
    capsule_world = positions + center
    reach = np.abs(axis[:, 2]) * half_length + radius
    bottom = float((capsule_world[:, 2] - reach).min())
    top = float((capsule_world[:, 2] + reach).max())
    joint_offset[0, 2] -= bottom

    mesh = trimesh.Trimesh(vertices, np.asarray(faces), process=False)
    mesh_volume = float(mesh.volume) if mesh.is_watertight else float(hull_volume.sum())
    mass = density * hull_volume * (mesh_volume / hull_volume.sum())
    return CapsuleFit(
        joint_offset=joint_offset,
        capsule_center=center,
        capsule_axis=axis,
        capsule_half_length=half_length,
        capsule_radius=radius,
        mass=mass,
        hull_volume=hull_volume,
        mesh_volume=mesh_volume,
        mesh_stature=float(vertices[:, 2].max() - vertices[:, 2].min()),
        height=top - bottom,
    )


def capsule_inertia(mass, radius, half_length, axis) -> np.ndarray:
    """Inertia [kg m²] of solid capsules of uniform density about their centre, in the frame of ``axis``.

    A cylinder of length ``2 half_length`` plus a sphere of ``radius`` split at the ends; inputs (...) and
    ``axis`` (..., 3) unit vectors; returns (..., 3, 3). About the axis: ``m_cyl r²/2 + 2/5 m_sph r²``;
    across it: ``m_cyl (r²/4 + L²/12) + m_sph (2/5 r² + h² + 3/4 h r)`` (the hemispheres moved out by the
    parallel-axis theorem).
    """
    mass, r, h = (np.asarray(x, dtype=np.float64) for x in (mass, radius, half_length))
    axis = np.asarray(axis, dtype=np.float64)
    volume_cylinder = np.pi * r * r * 2.0 * h
    volume_sphere = 4.0 / 3.0 * np.pi * r ** 3
    m_cyl = mass * volume_cylinder / (volume_cylinder + volume_sphere)
    m_sph = mass - m_cyl
    along = m_cyl * r * r / 2.0 + 0.4 * m_sph * r * r
    across = m_cyl * (r * r / 4.0 + (2.0 * h) ** 2 / 12.0) + m_sph * (0.4 * r * r + h * h + 0.75 * h * r)
    outer = np.einsum("...i,...j->...ij", axis, axis)
    return across[..., None, None] * (np.eye(3) - outer) + along[..., None, None] * outer


def batch_from_fits(fits: list[CapsuleFit], betas=None, gender="neutral", names=None):
    """A :class:`~shapeverse_warp.body.character.BodyBatch` from direct capsule fits (no shape space).

    COM = capsule centre; inertia = solid capsule of the fitted mass (closed form, as the kernel).
    ``betas`` defaults to zeros of shape (N, 2); ``gender`` a str or one per fit.
    """
    from shapeverse_warp.body.character import BodyBatch

    n = len(fits)
    stack = {k: np.stack([getattr(f, k) for f in fits]) for k in (
        "joint_offset", "capsule_center", "capsule_axis", "capsule_half_length", "capsule_radius", "mass")}
    betas = np.zeros((n, 2)) if betas is None else np.atleast_2d(np.asarray(betas, dtype=np.float64))
    return BodyBatch(
        betas=betas,
        gender=[gender] * n if isinstance(gender, str) else list(gender),
        com=stack["capsule_center"].copy(),
        inertia=capsule_inertia(stack["mass"], stack["capsule_radius"], stack["capsule_half_length"],
                                stack["capsule_axis"]),
        names=list(names) if names is not None else [],
        **stack,
    )
