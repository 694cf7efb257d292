"""`BodyBatch`: the physical description of a batch of characters, one per environment.

This is the seam between the body model (which produces it from β) and everything that consumes bodies
(retargeting, the simulator, rewards, USD export). Host-side NumPy arrays; launchers copy them to Warp
arrays once. All bodies share the canonical skeleton of :mod:`shapeverse_warp.body.skeleton`
(``B = body_count = 22``); ``N`` is the number of characters.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from shapeverse_warp.body.skeleton import BODY_COUNT, BODY_NAMES, subtree_sum


@dataclass
class BodyBatch:
    """A batch of capsule characters.

    Attributes:
        betas: shape parameters, shape (N, K); β0 = stature, β1 = girth/BMI in population std devs.
        gender: one of "male", "female", "neutral" per character, length N.
        joint_offset: position of each body's joint in its parent's frame at rest [m], shape (N, B, 3).
            For the root (pelvis) it is the pelvis joint position in the world when standing at rest
            with the lowest point of the body on z = 0.
        capsule_center: capsule centre in the body frame [m], shape (N, B, 3).
        capsule_axis: unit capsule axis in the body frame, shape (N, B, 3).
        capsule_half_length: half-length of the capsule's cylindrical part [m], shape (N, B).
        capsule_radius: capsule radius [m], shape (N, B).
        mass: body mass [kg], shape (N, B).
        com: centre of mass in the body frame [m], shape (N, B, 3).
        inertia: inertia tensor about the COM, in the body frame [kg m^2], shape (N, B, 3, 3).
        names: optional display name per character (preset name or a β label), length N.
    """

    betas: np.ndarray
    gender: list[str]
    joint_offset: np.ndarray
    capsule_center: np.ndarray
    capsule_axis: np.ndarray
    capsule_half_length: np.ndarray
    capsule_radius: np.ndarray
    mass: np.ndarray
    com: np.ndarray
    inertia: np.ndarray
    names: list[str] = field(default_factory=list)

    def __post_init__(self):
        n = self.joint_offset.shape[0]
        expect = {
            "joint_offset": (n, BODY_COUNT, 3),
            "capsule_center": (n, BODY_COUNT, 3),
            "capsule_axis": (n, BODY_COUNT, 3),
            "capsule_half_length": (n, BODY_COUNT),
            "capsule_radius": (n, BODY_COUNT),
            "mass": (n, BODY_COUNT),
            "com": (n, BODY_COUNT, 3),
            "inertia": (n, BODY_COUNT, 3, 3),
        }
        for name, shape in expect.items():
            value = getattr(self, name)
            if value.shape != shape:
                raise ValueError(f"BodyBatch.{name}: expected shape {shape}, got {value.shape}")
        if not self.names:
            self.names = [f"body_{i}" for i in range(n)]

    @property
    def count(self) -> int:
        """Number of characters N."""
        return self.joint_offset.shape[0]

    @property
    def subtree_mass(self) -> np.ndarray:
        """m_J: mass carried by each body's joint (its subtree) [kg], shape (N, B)."""
        return subtree_sum(self.mass)

    @property
    def total_mass(self) -> np.ndarray:
        """Total mass per character [kg], shape (N,)."""
        return self.mass.sum(axis=1)

    def rest_positions(self) -> np.ndarray:
        """World positions of the body frames (joints) in the rest T-pose [m], shape (N, B, 3)."""
        from shapeverse_warp.body.skeleton import BODY_PARENTS

        pos = np.zeros_like(self.joint_offset)
        for b in range(BODY_COUNT):
            p = BODY_PARENTS[b]
            pos[:, b] = self.joint_offset[:, b] if p < 0 else pos[:, p] + self.joint_offset[:, b]
        return pos

    def height(self) -> np.ndarray:
        """Standing height in the rest pose: top of the highest capsule minus the lowest [m], shape (N,)."""
        lo, hi = self._capsule_z_extent()
        return hi - lo

    def _capsule_z_extent(self):
        centers = self.rest_positions() + self.capsule_center
        reach = np.abs(self.capsule_axis[..., 2]) * self.capsule_half_length + self.capsule_radius
        return (centers[..., 2] - reach).min(axis=1), (centers[..., 2] + reach).max(axis=1)

    def select(self, index) -> BodyBatch:
        """A sub-batch (index: int array, slice or list), arrays copied."""
        idx = np.atleast_1d(np.arange(self.count)[index])
        return BodyBatch(
            betas=self.betas[idx].copy(),
            gender=[self.gender[i] for i in idx],
            joint_offset=self.joint_offset[idx].copy(),
            capsule_center=self.capsule_center[idx].copy(),
            capsule_axis=self.capsule_axis[idx].copy(),
            capsule_half_length=self.capsule_half_length[idx].copy(),
            capsule_radius=self.capsule_radius[idx].copy(),
            mass=self.mass[idx].copy(),
            com=self.com[idx].copy(),
            inertia=self.inertia[idx].copy(),
            names=[self.names[i] for i in idx],
        )

    def body_table(self, index: int = 0) -> list[dict]:
        """Per-body description of one character (the JSON ``bodies`` list)."""
        from shapeverse_warp.body.skeleton import JOINT_TYPE_NAMES, SKELETON

        rows = []
        for b, spec in enumerate(SKELETON):
            rows.append(
                {
                    "name": BODY_NAMES[b],
                    "parent": None if spec.parent < 0 else BODY_NAMES[spec.parent],
                    "joint_type": JOINT_TYPE_NAMES[spec.joint_type],
                    "length_m": float(2.0 * self.capsule_half_length[index, b] + 2.0 * self.capsule_radius[index, b]),
                    "radius_m": float(self.capsule_radius[index, b]),
                    "mass_kg": float(self.mass[index, b]),
                    "com_m": [float(x) for x in self.com[index, b]],
                    "inertia_kgm2": [[float(x) for x in row] for row in self.inertia[index, b]],
                }
            )
        return rows
