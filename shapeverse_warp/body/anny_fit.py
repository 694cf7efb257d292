"""Capsule bodies fitted to anny meshes (build and test time only; imports anny, torch, trimesh lazily).

anny (PyPI, Apache-2.0 code, CC0 MakeHuman data) is built with ``rig="game_engine", topology="anny"``.
Its game-engine rig has 53 bones; the 22 body bones map onto the canonical skeleton as below, and the
finger bones (``index_*``, ``middle_*``, ``pinky_*``, ``ring_*``, ``thumb_*``) and ``Root`` are folded into
the hand and the pelvis. Joint positions are the bone *heads* (the neck, clavicles and thighs start away
from their parent's tail).

anny's frame: Z up, metres, −Y is the front, +X is the ``_l`` side. Ours faces +X with the left on +Y:
a +90° rotation about Z, ``(x, y, z) → (−y, x, z)``. anny's rest pose is an A-pose with bent elbows; the
fitting re-poses the arm chain to the T-pose (see :mod:`shapeverse_warp.body.fit`).

Phenotypes are anny's (all in [0, 1]; gender 0 = male, 1 = female; age ≈ 0.8 is an adult).
"""

from __future__ import annotations

import os

import numpy as np

from shapeverse_warp.body.fit import DENSITY_KG_M3, CapsuleFit, fit_capsules
from shapeverse_warp.body.skeleton import BODY_NAMES

ANNY_TO_CANONICAL = {
    "pelvis": "pelvis",
    "spine_01": "spine1",
    "spine_02": "spine2",
    "spine_03": "spine3",
    "neck_01": "neck",
    "head": "head",
    "thigh_l": "left_hip",
    "calf_l": "left_knee",
    "foot_l": "left_ankle",
    "ball_l": "left_toe",
    "thigh_r": "right_hip",
    "calf_r": "right_knee",
    "foot_r": "right_ankle",
    "ball_r": "right_toe",
    "clavicle_l": "left_collar",
    "upperarm_l": "left_shoulder",
    "lowerarm_l": "left_elbow",
    "hand_l": "left_wrist",
    "clavicle_r": "right_collar",
    "upperarm_r": "right_shoulder",
    "lowerarm_r": "right_elbow",
    "hand_r": "right_wrist",
}
"""anny game-engine bone → canonical body (the 22 body bones)."""

PHENOTYPE_KEYS = ("gender", "age", "muscle", "weight", "height", "proportions")

ANNY_TO_OURS = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
"""Rotation from anny's frame to ours (+90° about Z)."""

_MODEL = None


def _bone_to_body(label: str) -> int:
    if label in ANNY_TO_CANONICAL:
        return BODY_NAMES.index(ANNY_TO_CANONICAL[label])
    if label == "Root":
        return BODY_NAMES.index("pelvis")
    for finger in ("index", "middle", "pinky", "ring", "thumb"):
        if label.startswith(finger):
            side = "left" if label.endswith("_l") else "right"
            return BODY_NAMES.index(f"{side}_wrist")
    raise KeyError(f"anny bone {label!r} has no canonical body")


def model():
    """The anny model (built once per process; the first build takes ≈ 70 s and fills ~/.cache/anny)."""
    global _MODEL
    if _MODEL is None:
        import anny

        _MODEL = anny.Anny(rig="game_engine", topology="anny", extrapolate_phenotypes=True)
        labels = list(_MODEL.bone_labels)
        _MODEL._shapeverse_bone_body = np.array([_bone_to_body(lbl) for lbl in labels], dtype=np.int64)
        _MODEL._shapeverse_joint_bone = np.array(
            [labels.index(next(k for k, v in ANNY_TO_CANONICAL.items() if v == name)) for name in BODY_NAMES]
        )
        _MODEL._shapeverse_faces = _MODEL.get_triangular_faces().cpu().numpy()
    return _MODEL


def anny_meshes(phenotypes: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Standing meshes for a batch of phenotypes, in our frame.

    Args:
        phenotypes: arrays of shape (N,) for each of ``PHENOTYPE_KEYS`` (anny units).

    Returns:
        ``vertices`` (N, V, 3) [m] standing on z = 0, ``joints`` (N, 22, 3) [m] (canonical order),
        ``vertex_body`` (V,) canonical body per vertex, ``faces`` (F, 3).
    """
    import torch

    m = model()
    count = len(np.atleast_1d(phenotypes["height"]))
    kwargs = {
        k: torch.as_tensor(np.broadcast_to(np.asarray(phenotypes[k], dtype=np.float64), (count,)).copy(),
                           dtype=torch.float32)
        for k in PHENOTYPE_KEYS
    }
    with torch.no_grad():
        out = m(phenotype_kwargs=kwargs, return_bone_ends=True)
    vertices = out["vertices"].cpu().numpy().astype(np.float64) @ ANNY_TO_OURS.T
    heads = out["bone_heads"].cpu().numpy().astype(np.float64) @ ANNY_TO_OURS.T
    weights = m.vertex_bone_weights.cpu().numpy()
    bones = m.vertex_bone_indices.cpu().numpy()
    best_bone = bones[np.arange(bones.shape[0]), np.argmax(weights, axis=1)]
    return {
        "vertices": vertices,
        "joints": heads[:, m._shapeverse_joint_bone],
        "vertex_body": m._shapeverse_bone_body[best_bone],
        "faces": m._shapeverse_faces,
    }


def fit_anny(phenotypes: dict[str, np.ndarray], density: float = DENSITY_KG_M3) -> list[CapsuleFit]:
    """Capsule fits of a batch of anny phenotypes (see :func:`anny_meshes` for the argument)."""
    meshes = anny_meshes(phenotypes)
    return [
        fit_capsules(v, meshes["faces"], meshes["vertex_body"], j, density=density)
        for v, j in zip(meshes["vertices"], meshes["joints"])
    ]


def cache_dir() -> str:
    """Where anny caches its built model (``ANNY_CACHE_DIR`` or ~/.cache/anny)."""
    return os.environ.get("ANNY_CACHE_DIR", os.path.expanduser("~/.cache/anny"))
