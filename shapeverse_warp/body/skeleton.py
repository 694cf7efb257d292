"""The canonical skeleton every body shape shares: 22 bodies, SMPL's 24 joints without the two hand bodies.

Conventions (the whole project uses them):

* World: Z up, metres, kilograms, seconds. In the rest pose the character faces +X, its left is +Y.
* Rest pose: a T-pose. Legs straight down, spine up, arms horizontal along +Y (left) and -Y (right),
  feet pointing +X. In the rest pose every body frame is parallel to the world frame, so a joint's local
  rotation is the identity at rest (the SMPL convention) and a pose is a list of local rotations.
* A body's frame has its origin at the body's joint (the point it rotates about its parent).
* Bodies are listed in depth-first order: a parent always comes before its children, so one pass over
  the list in order (forward kinematics) or in reverse (subtree sums) is enough.
* Quaternions are stored x, y, z, w (Warp's order) everywhere inside the package.

Joint types: spherical (3 DOF) by default; revolute (1 DOF) for knees, elbows and toes, about the axis
given here (positive angle = flexion for knees and elbows, dorsiflexion for toes).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from shapeverse_warp.kernels.joint_types import JOINT_FREE, JOINT_REVOLUTE, JOINT_SPHERICAL

JOINT_TYPE_NAMES = {JOINT_FREE: "free", JOINT_SPHERICAL: "spherical", JOINT_REVOLUTE: "revolute"}


@dataclass(frozen=True)
class JointSpec:
    """One body of the canonical skeleton and the joint that attaches it to its parent.

    Attributes:
        name: body name (SMPL joint names; ``*_toe`` is SMPL's ``*_foot`` joint).
        parent: index of the parent body, -1 for the root.
        smpl_index: index of the corresponding joint in SMPL's 24-joint order.
        joint_type: ``JOINT_FREE``, ``JOINT_SPHERICAL`` or ``JOINT_REVOLUTE`` (default type; config may
            switch revolute joints to spherical).
        axis: hinge axis in the parent frame at rest (unit vector), used when revolute.
        limit_deg: (lower, upper) hinge limit [deg] for revolute joints; for spherical joints the
            symmetric per-axis limit (swing/twist about the parent frame's x, y, z) as ((lo, hi), ...).
        rest_direction: unit direction of the bone (joint toward its child / end) in the T-pose.
    """

    name: str
    parent: int
    smpl_index: int
    joint_type: int
    axis: tuple[float, float, float]
    limit_deg: tuple
    rest_direction: tuple[float, float, float]


_Z = (0.0, 0.0, 1.0)
_DOWN = (0.0, 0.0, -1.0)
_FWD = (1.0, 0.0, 0.0)
_LEFT = (0.0, 1.0, 0.0)
_RIGHT = (0.0, -1.0, 0.0)
_LAT = (0.0, 1.0, 0.0)

# Per-axis limits for spherical joints, in the parent frame (x = forward/roll, y = left/pitch,
# z = up/yaw), degrees. Wide enough for walking and running, tight enough to keep ragdolls human.
_HIP = ((-60.0, 60.0), (-140.0, 40.0), (-60.0, 60.0))
_ANKLE = ((-40.0, 40.0), (-50.0, 50.0), (-40.0, 40.0))
_SPINE = ((-40.0, 40.0), (-40.0, 50.0), (-40.0, 40.0))
_NECK = ((-50.0, 50.0), (-50.0, 60.0), (-70.0, 70.0))
_COLLAR = ((-30.0, 30.0), (-30.0, 30.0), (-30.0, 30.0))
_SHOULDER = ((-180.0, 180.0), (-180.0, 180.0), (-180.0, 180.0))
_WRIST = ((-70.0, 70.0), (-70.0, 70.0), (-70.0, 70.0))
_ROOT = ((-180.0, 180.0),) * 3

# Knee: rotation about +Y moves the shank's lower end backward (-X): positive = flexion.
# Elbow (arm along +Y for the left side): flexion brings the forearm forward, a rotation about -Z on the
# left and +Z on the right. Toe: rotation about -Y lifts the toes (dorsiflexion positive).
SKELETON: tuple[JointSpec, ...] = (
    JointSpec("pelvis", -1, 0, JOINT_FREE, _Z, _ROOT, _Z),
    JointSpec("left_hip", 0, 1, JOINT_SPHERICAL, _Z, _HIP, _DOWN),
    JointSpec("left_knee", 1, 4, JOINT_REVOLUTE, _LAT, (-5.0, 150.0), _DOWN),
    JointSpec("left_ankle", 2, 7, JOINT_SPHERICAL, _Z, _ANKLE, _FWD),
    JointSpec("left_toe", 3, 10, JOINT_REVOLUTE, (0.0, -1.0, 0.0), (-30.0, 60.0), _FWD),
    JointSpec("right_hip", 0, 2, JOINT_SPHERICAL, _Z, _HIP, _DOWN),
    JointSpec("right_knee", 5, 5, JOINT_REVOLUTE, _LAT, (-5.0, 150.0), _DOWN),
    JointSpec("right_ankle", 6, 8, JOINT_SPHERICAL, _Z, _ANKLE, _FWD),
    JointSpec("right_toe", 7, 11, JOINT_REVOLUTE, (0.0, -1.0, 0.0), (-30.0, 60.0), _FWD),
    JointSpec("spine1", 0, 3, JOINT_SPHERICAL, _Z, _SPINE, _Z),
    JointSpec("spine2", 9, 6, JOINT_SPHERICAL, _Z, _SPINE, _Z),
    JointSpec("spine3", 10, 9, JOINT_SPHERICAL, _Z, _SPINE, _Z),
    JointSpec("neck", 11, 12, JOINT_SPHERICAL, _Z, _NECK, _Z),
    JointSpec("head", 12, 15, JOINT_SPHERICAL, _Z, _NECK, _Z),
    JointSpec("left_collar", 11, 13, JOINT_SPHERICAL, _Z, _COLLAR, _LEFT),
    JointSpec("left_shoulder", 14, 16, JOINT_SPHERICAL, _Z, _SHOULDER, _LEFT),
    JointSpec("left_elbow", 15, 18, JOINT_REVOLUTE, (0.0, 0.0, -1.0), (-5.0, 150.0), _LEFT),
    JointSpec("left_wrist", 16, 20, JOINT_SPHERICAL, _Z, _WRIST, _LEFT),
    JointSpec("right_collar", 11, 14, JOINT_SPHERICAL, _Z, _COLLAR, _RIGHT),
    JointSpec("right_shoulder", 18, 17, JOINT_SPHERICAL, _Z, _SHOULDER, _RIGHT),
    JointSpec("right_elbow", 19, 19, JOINT_REVOLUTE, (0.0, 0.0, 1.0), (-5.0, 150.0), _RIGHT),
    JointSpec("right_wrist", 20, 21, JOINT_SPHERICAL, _Z, _WRIST, _RIGHT),
)

BODY_COUNT = len(SKELETON)
BODY_NAMES: tuple[str, ...] = tuple(j.name for j in SKELETON)
BODY_PARENTS = np.array([j.parent for j in SKELETON], dtype=np.int32)
"""Parent index per body, shape (body_count,), -1 for the root."""
SMPL_INDEX = np.array([j.smpl_index for j in SKELETON], dtype=np.int32)
"""SMPL joint index per body, shape (body_count,)."""

END_EFFECTORS = ("left_wrist", "right_wrist", "left_ankle", "right_ankle")
"""Bodies whose positions the end-effector reward tracks (hands and feet)."""
FOOT_BODIES = ("left_ankle", "left_toe", "right_ankle", "right_toe")
"""Bodies allowed to touch the ground without ending an episode."""


def body_index(name: str) -> int:
    """Index of a body by name; raises ``KeyError`` naming the unknown body and the valid names."""
    try:
        return BODY_NAMES.index(name)
    except ValueError:
        raise KeyError(f"unknown body {name!r}; bodies are: {', '.join(BODY_NAMES)}") from None


def joint_types(revolute_as_spherical: bool = False) -> np.ndarray:
    """Joint type per body, shape (body_count,), int32; optionally every hinge made a ball joint."""
    types = np.array([j.joint_type for j in SKELETON], dtype=np.int32)
    if revolute_as_spherical:
        types[types == JOINT_REVOLUTE] = JOINT_SPHERICAL
    return types


def joint_axes() -> np.ndarray:
    """Hinge axis per body in the parent frame, shape (body_count, 3)."""
    return np.array([j.axis for j in SKELETON], dtype=np.float32)


def joint_limits(revolute_as_spherical: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Per-axis joint limits [rad] per body, (lower, upper), each shape (body_count, 3).

    Spherical joints: the limits of the rotation vector's parent-frame x, y, z components; revolute joints:
    the hinge angle in x (y, z zero). The root, and hinges made spherical, get ±π (no limit).
    """
    lower = np.full((BODY_COUNT, 3), -np.pi)
    upper = np.full((BODY_COUNT, 3), np.pi)
    for i, spec in enumerate(SKELETON):
        if spec.joint_type == JOINT_SPHERICAL:
            limits = np.deg2rad(np.array(spec.limit_deg, dtype=np.float64))
            lower[i], upper[i] = np.maximum(limits[:, 0], -np.pi), np.minimum(limits[:, 1], np.pi)
        elif spec.joint_type == JOINT_REVOLUTE and not revolute_as_spherical:
            lower[i], upper[i] = 0.0, 0.0
            lower[i, 0], upper[i, 0] = np.deg2rad(spec.limit_deg)
    return lower.astype(np.float32), upper.astype(np.float32)


def rest_directions() -> np.ndarray:
    """Bone direction per body in the T-pose, shape (body_count, 3)."""
    return np.array([j.rest_direction for j in SKELETON], dtype=np.float32)


def children(index: int) -> list[int]:
    """Indices of the direct children of a body."""
    return [i for i, j in enumerate(SKELETON) if j.parent == index]


def subtree_sum(values: np.ndarray) -> np.ndarray:
    """Sum of ``values[..., b]`` over each body's subtree (itself and all descendants), same shape.

    Used for m_J, the mass a joint carries. Relies on parents preceding children.
    """
    out = np.array(values, dtype=np.float64, copy=True)
    for b in range(BODY_COUNT - 1, 0, -1):
        out[..., SKELETON[b].parent] += out[..., b]
    return out


def dof_counts(types: np.ndarray | None = None) -> np.ndarray:
    """Number of actuated DOF per body (0 for the free root), shape (body_count,)."""
    types = joint_types() if types is None else types
    return np.where(types == JOINT_SPHERICAL, 3, np.where(types == JOINT_REVOLUTE, 1, 0)).astype(np.int32)
