"""Joint effort against the strength model: how often each joint's PD torque sits at its torque limit.

Input: ``Rollout.torque`` (T, N, B, 3) [N m] (ball joints: 3 components, each clamped by the PD to ± the
limit; hinges: the x component) and ``Rollout.torque_limit`` (N, B) [N m] (``PDControl.torque_limit``;
0 for the unactuated root). The ``muscle`` strength model clamps the whole torque; the ``similar`` one only
the spring part, so there the recorded torque, damping included, may exceed the limit. Pure NumPy.
Definitions are listed in ``docs/REPORT_FORMAT.md`` ("Joint effort").
"""

from __future__ import annotations

import numpy as np

from shapeverse_warp.analysis._common import GRAVITY, check_array
from shapeverse_warp.body.skeleton import BODY_COUNT, BODY_NAMES
from shapeverse_warp.body.strength import leg_length

AT_LIMIT = 0.98
"""A torque component counts as at the limit when |τ_k| ≥ AT_LIMIT · limit."""

JOINT_GROUPS: dict[str, tuple[str, ...]] = {
    "hip": ("left_hip", "right_hip"),
    "knee": ("left_knee", "right_knee"),
    "ankle": ("left_ankle", "right_ankle"),
    "toe": ("left_toe", "right_toe"),
    "spine": ("spine1", "spine2", "spine3"),
    "neck": ("neck", "head"),
    "collar": ("left_collar", "right_collar"),
    "shoulder": ("left_shoulder", "right_shoulder"),
    "elbow": ("left_elbow", "right_elbow"),
    "wrist": ("left_wrist", "right_wrist"),
}
"""Joints merged in the report's table (the max over the group's joints), canonical ``BODY_NAMES``."""

NO_LIMIT_NOTE = (
    "Joint effort not computed: the rollout records no torque limits (`Rollout.torque_limit`), "
    "so saturation cannot be measured."
)
NO_TORQUE_NOTE = "Joint effort not computed: the rollout records no joint torques (`Rollout.torque`)."



def live_mask(done, frame_count: int, character_count: int) -> np.ndarray:
    """Frames strictly before each character's first termination, shape (T, N), bool (all without ``done``).

    Unlike the tracking metrics' valid frames, the terminating frame itself is left out: the torque recorded
    with it may already belong to the environment's reset.
    """
    if done is None:
        return np.ones((frame_count, character_count), dtype=bool)
    d = np.asarray(done).astype(bool).reshape(frame_count, character_count)
    return np.cumsum(d, axis=0) == 0


def torque_limit_of(rollout):
    """The rollout's torque limits (N, B) [N m], or None when it records none (older callers)."""
    limit = getattr(rollout, "torque_limit", None)
    if limit is None:
        return None
    return check_array("torque_limit", limit, (rollout.character_count, BODY_COUNT))


def _nan_max(values) -> float:
    values = [v for v in values if v is not None and np.isfinite(v)]
    return float(max(values)) if values else float("nan")


def joint_effort(rollout, index: int, at_limit: float = AT_LIMIT, gravity: float = GRAVITY) -> dict | None:
    """Saturation and peak torques of every actuated joint of character ``index``; None without limits.

    Returns:
        ``{"available", "note", "at_limit", "live_frames", "mass_kg", "leg_length_m", "mgl_nm",
        "joints": {name: {...}}, "groups": {group: {...}}}``; per joint (every bone with a limit > 0):
        ``torque_limit_nm``, ``frames_at_limit`` (live frames with some |τ_k| ≥ at_limit · limit),
        ``frames_at_limit_fraction`` (of the live frames), ``peak_torque_over_limit`` (max over live frames
        and components of |τ_k| / limit), ``peak_torque_nm`` (max ‖τ‖) and ``peak_torque_over_mgl``
        (max ‖τ‖ / (M g L), M total mass, L :func:`leg_length`). A group holds the max of its joints'
        values. Fractions and peaks are NaN when the character has no live frame.
        None when the rollout has no ``torque_limit``; ``available`` False (with a ``note``) when it has
        limits but no torques.
    """
    limit_all = torque_limit_of(rollout)
    if limit_all is None:
        return None
    if rollout.torque is None:
        return {"available": False, "note": NO_TORQUE_NOTE}
    tau = check_array("torque", rollout.torque, rollout.body_pos.shape[:3], 3)[:, index].astype(np.float64)
    limit = limit_all[index].astype(np.float64)  # (B,)
    alive = live_mask(rollout.done, rollout.frame_count, rollout.character_count)[:, index]  # (T,)
    live = tau[alive]  # (T_live, B, 3)
    mass = float(rollout.bodies.total_mass[index])
    leg = float(leg_length(rollout.bodies.select([index]))[0])
    mgl = mass * gravity * leg
    joints = {}
    for b, name in enumerate(BODY_NAMES):
        if b == 0 or not limit[b] > 0.0:
            continue  # the root (and any joint without a limit) is not actuated by the PD
        comp = np.abs(live[:, b])  # (T_live, 3)
        hit = (comp >= at_limit * limit[b]).any(axis=-1)
        count = int(hit.sum())
        norm = np.linalg.norm(live[:, b], axis=-1)
        empty = live.shape[0] == 0
        joints[name] = {
            "torque_limit_nm": float(limit[b]),
            "frames_at_limit": count,
            "frames_at_limit_fraction": float("nan") if empty else count / live.shape[0],
            "peak_torque_over_limit": float("nan") if empty else float(comp.max() / limit[b]),
            "peak_torque_nm": float("nan") if empty else float(norm.max()),
            "peak_torque_over_mgl": float("nan") if empty or mgl <= 0 else float(norm.max() / mgl),
        }
    groups = {}
    for group, names in JOINT_GROUPS.items():
        present = [n for n in names if n in joints]
        if not present:
            continue
        groups[group] = {"joints": present}
        for key in ("frames_at_limit_fraction", "peak_torque_over_limit", "peak_torque_over_mgl"):
            groups[group][key] = _nan_max(joints[n][key] for n in present)
    return {
        "available": True,
        "note": None,
        "at_limit": float(at_limit),
        "live_frames": int(alive.sum()),
        "mass_kg": mass,
        "leg_length_m": leg,
        "mgl_nm": mgl,
        "joints": joints,
        "groups": groups,
    }
