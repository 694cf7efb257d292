"""Orientation, units and foot alignment of converted clips, found from the rig and the motion itself.

Loaders convert a file to our axes with the file format's convention (BVH: Y up, facing +Z); this module
then checks that guess against the motion and fixes what the convention got wrong:

* **Up** (:func:`detect_up`): the direction from the feet to the head averaged over the clip
  (head-above-hips), plus the normal of the plane the stance feet touch (the gravity direction of the
  ground contacts, when the feet cover enough ground to span a plane), snapped to the nearest signed axis.
* **Forward** (:func:`detect_forward`): the travel direction (first -> last root position in the ground
  plane) when the clip goes somewhere, signed by the facing direction (walking backwards stays backwards);
  else the mean facing direction (left hip -> right hip turned about up). The clip is turned about up so
  that forward is +X.
* **Units** (:func:`detect_unit`): the unit whose leg length (hip -> knee -> ankle) is closest to an
  adult's (0.85 m, on a log scale) among m, cm, mm, inch (and CMU's 0.05644 m for CMU-named rigs).
* **Stance feet** (:func:`flatten_stance_feet`): rigs disagree on what a foot bone at rest means (ankle ->
  toe pitched 30° down in one, along the shin in another), so a rest correction alone can leave feet
  pitched in stance. The ankle's correction gets a constant pitch that makes the foot flat during stance
  (the toe compensates, keeping its world orientation): the ankle's motion is unchanged, only its neutral.

Everything here works on the canonical skeleton with :data:`NOMINAL_OFFSETS` (the base body's proportions,
scaled to the source leg), so it needs neither Warp nor the body model.
"""

from __future__ import annotations

import numpy as np

from shapeverse_warp import maths as rm
from shapeverse_warp.body import skeleton

UNITS = {"m": 1.0, "cm": 0.01, "mm": 0.001, "inch": 0.0254, "in": 0.0254, "cmu": 0.056444}
"""Unit names -> metres per unit. ``cmu``: the CMU database's unit (1/0.45 inch)."""
TYPICAL_LEG_M = 0.85
"""Hip -> knee -> ankle of an adult [m], the target of unit detection."""
PLAUSIBLE_LEG_M = (0.3, 1.5)
"""Leg lengths [m] a detected unit must give (a toddler to a tall adult)."""

# The base body's joint offsets [m] (rounded), parent frame, T-pose: proportions for the FK used here.
NOMINAL_OFFSETS = np.array([
    [0.0, 0.0, 0.94],
    [-0.011, 0.121, -0.016], [0.033, 0.031, -0.387], [-0.026, 0.041, -0.455], [0.137, 0.003, -0.066],
    [-0.011, -0.121, -0.016], [0.033, -0.031, -0.387], [-0.026, -0.041, -0.455], [0.137, -0.003, -0.066],
    [-0.032, 0.0, 0.089], [0.008, 0.0, 0.072], [-0.018, 0.0, 0.067], [0.05, 0.0, 0.334], [0.031, 0.0, 0.093],
    [0.061, 0.023, 0.257], [0.0, 0.169, 0.0], [0.0, 0.265, 0.0], [0.0, 0.251, 0.0],
    [0.061, -0.023, 0.257], [0.0, -0.169, 0.0], [0.0, -0.265, 0.0], [0.0, -0.251, 0.0],
])
NOMINAL_LEG_M = 0.5 * sum(np.linalg.norm(NOMINAL_OFFSETS[skeleton.body_index(f"{s}_{p}")])
                          for s in ("left", "right") for p in ("knee", "ankle"))
_AXIS_NAMES = {"x": 0, "y": 1, "z": 2}


def parse_axis(text, field: str = "axis") -> np.ndarray:
    """``"x"``, ``"-y"``, ``"+z"`` (case-insensitive) -> a unit vector (3,).

    Raises:
        ValueError: anything else (the message names ``field``).
    """
    key = str(text).strip().lower()
    sign = -1.0 if key.startswith("-") else 1.0
    key = key.lstrip("+-")
    if key not in _AXIS_NAMES:
        raise ValueError(f"{field}: {text!r} is not an axis (x, y, z, -x, -y or -z)")
    v = np.zeros(3)
    v[_AXIS_NAMES[key]] = sign
    return v


def axis_name(v) -> str:
    """The signed axis name of a (nearly) axis-aligned vector, e.g. ``"-z"``."""
    i = int(np.argmax(np.abs(v)))
    return ("-" if v[i] < 0 else "") + "xyz"[i]


def parse_unit(unit, field: str = "unit") -> float:
    """A unit name (:data:`UNITS`) or a positive number of metres per file unit -> metres per unit."""
    if isinstance(unit, str) and unit.strip().lower() in UNITS:
        return UNITS[unit.strip().lower()]
    try:
        factor = float(unit)
    except (TypeError, ValueError):
        raise ValueError(f"{field}: {unit!r} is not m, cm, mm, inch or a number of metres per unit") from None
    if not np.isfinite(factor) or factor <= 0.0:
        raise ValueError(f"{field}: {unit!r} must be a positive number of metres per unit")
    return factor


def detect_unit(leg_units: float, cmu_rig: bool = False) -> tuple[str, float]:
    """(unit name, metres per unit) whose leg length is closest to :data:`TYPICAL_LEG_M` (log scale).

    Raises:
        ValueError: no unit gives a plausible leg (:data:`PLAUSIBLE_LEG_M`).
    """
    names = ["m", "cm", "mm", "inch"] + (["cmu"] if cmu_rig else [])
    best = min(names, key=lambda n: abs(np.log(leg_units * UNITS[n] / TYPICAL_LEG_M)))
    leg = leg_units * UNITS[best]
    if not PLAUSIBLE_LEG_M[0] <= leg <= PLAUSIBLE_LEG_M[1]:
        raise ValueError(f"legs are {leg_units:g} units long: no unit among {', '.join(names)} gives a human "
                         f"leg ({PLAUSIBLE_LEG_M[0]}-{PLAUSIBLE_LEG_M[1]} m)")
    return best, UNITS[best]


def nominal_positions(joint_rot: np.ndarray, root_pos: np.ndarray, leg_length: float) -> np.ndarray:
    """Body positions (F, B, 3) [m] of a clip on the nominal skeleton scaled to ``leg_length`` [m]."""
    offsets = NOMINAL_OFFSETS * (leg_length / NOMINAL_LEG_M)
    world = _world_quats(joint_rot)
    pos = np.empty(joint_rot.shape[:2] + (3,))
    for b, parent in enumerate(skeleton.BODY_PARENTS):
        pos[:, b] = root_pos if parent < 0 else pos[:, parent] + rm.quat_rotate(world[:, parent], offsets[b])
    return pos


def rest_skeleton_positions(joint_rot: np.ndarray, root_pos: np.ndarray, leg_length: float) -> np.ndarray:
    """Joint positions (F, B, 3) [m] of a clip's own rotations on the straight T-pose skeleton its rotations are
    relative to (limb joints along their parent's ``skeleton.rest_directions()``, the other offsets nominal;
    lengths scaled to ``leg_length``): the source's forward kinematics for formats that hold rotations only
    (AMASS without an SMPL model file)."""
    offsets = NOMINAL_OFFSETS * (leg_length / NOMINAL_LEG_M)
    directions = skeleton.rest_directions().astype(np.float64)
    offsets = offsets.copy()
    for side in ("left", "right"):
        for part in ("knee", "ankle", "toe", "elbow", "wrist"):
            b = skeleton.body_index(f"{side}_{part}")
            offsets[b] = directions[skeleton.BODY_PARENTS[b]] * np.linalg.norm(offsets[b])
    world = _world_quats(joint_rot)
    pos = np.empty(joint_rot.shape[:2] + (3,))
    for b, parent in enumerate(skeleton.BODY_PARENTS):
        pos[:, b] = root_pos if parent < 0 else pos[:, parent] + rm.quat_rotate(world[:, parent], offsets[b])
    return pos


def _world_quats(joint_rot: np.ndarray) -> np.ndarray:
    out = np.empty_like(joint_rot)
    for b, parent in enumerate(skeleton.BODY_PARENTS):
        out[:, b] = joint_rot[:, b] if parent < 0 else rm.quat_mul(out[:, parent], joint_rot[:, b])
    return out


def stance_mask(foot_pos: np.ndarray, fps: float, up: np.ndarray, leg_length: float) -> np.ndarray:
    """Frames (F,) where a foot (positions (F, 3)) is in stance: low (within 8 % of the leg above its
    lowest) and slow (under 25 % of the leg length per second)."""
    height = foot_pos @ up
    if len(foot_pos) < 3:
        return np.ones(len(foot_pos), bool)
    speed = np.linalg.norm(np.gradient(foot_pos, axis=0), axis=-1) * fps
    return (height < height.min() + 0.08 * leg_length) & (speed < 0.25 * leg_length)


def detect_up(joint_rot, root_pos, fps, leg_length) -> np.ndarray | None:
    """The up axis of a clip in its current axes (a signed unit axis), or None when the motion does not
    tell (the body is on average more lying than standing)."""
    pos = nominal_positions(joint_rot, root_pos, leg_length)
    idx = skeleton.body_index
    ankles = 0.5 * (pos[:, idx("left_ankle")] + pos[:, idx("right_ankle")])
    body = (pos[:, idx("head")] - ankles).mean(axis=0)
    evidence = body / max(np.linalg.norm(body), 1e-12)
    strength = np.linalg.norm(body) / (2.0 * leg_length)
    # Ground plane of the stance contacts: the feet's low, slow positions, when they span a plane.
    rough_up = parse_axis(axis_name(evidence)) if strength > 0.2 else None
    if rough_up is not None:
        points = []
        for side in ("left", "right"):
            p = pos[:, idx(f"{side}_ankle")]
            points.append(p[stance_mask(p, fps, rough_up, leg_length)])
        points = np.concatenate(points)
        if len(points) >= 6:
            centered = points - points.mean(axis=0)
            _, sv, vt = np.linalg.svd(centered, full_matrices=False)
            if sv[1] > 0.1 * leg_length * np.sqrt(len(points)) and sv[2] < 0.25 * sv[1]:
                normal = vt[2] * np.sign(vt[2] @ evidence)
                evidence = evidence + normal
    if strength < 0.2:
        return None
    return parse_axis(axis_name(evidence))


def facing_direction(joint_rot, root_pos, leg_length) -> np.ndarray:
    """Mean facing direction in the XY plane (Z up): the pelvis's left (left hip - right hip) turned by
    -90° about Z, averaged over the clip; length < 1 when the facing varies."""
    pos = nominal_positions(joint_rot, root_pos, leg_length)
    left = pos[:, skeleton.body_index("left_hip")] - pos[:, skeleton.body_index("right_hip")]
    left[:, 2] = 0.0
    left /= np.maximum(np.linalg.norm(left, axis=-1, keepdims=True), 1e-12)
    return np.cross(left, [0.0, 0.0, 1.0]).mean(axis=0)


def path_length(root_pos: np.ndarray, fps: float) -> float:
    """Length [m] of the root's ground-plane path, smoothed over min(0.2 s, half the clip) so that capture
    jitter does not count (1 mm of noise a frame at 120 Hz would add 0.12 m/s; the pelvis's side-to-side
    sway adds under 1 %)."""
    xy = root_pos[:, :2]
    window = int(min(fps * 0.2, len(xy) / 2))
    if window >= 2:
        kernel = np.ones(window) / window
        xy = np.stack([np.convolve(xy[:, k], kernel, mode="valid") for k in range(2)], -1)
        # The averaging shortens the path by one window at the ends: add the straight ends back.
        ends = np.linalg.norm(xy[0] - root_pos[0, :2]) + np.linalg.norm(root_pos[-1, :2] - xy[-1])
    else:
        ends = 0.0
    return float(np.linalg.norm(np.diff(xy, axis=0), axis=-1).sum() + ends)


def detect_forward(joint_rot, root_pos, fps, leg_length) -> tuple[np.ndarray | None, str]:
    """Forward direction in the XY plane (Z up) and how it was found (``"travel"``, ``"facing"``), or
    (None, "none") when the clip neither travels nor faces a consistent way."""
    travel = root_pos[-1] - root_pos[0]
    travel[2] = 0.0
    distance = np.linalg.norm(travel)
    facing = facing_direction(joint_rot, root_pos, leg_length)
    facing[2] = 0.0
    path = path_length(root_pos, fps)
    if distance > max(0.25 * leg_length, 0.3 * path):
        direction = travel / distance
        if np.linalg.norm(facing) > 0.3 and direction @ facing < 0.0:
            direction = -direction  # walking backwards: forward is where the body faces
        return direction, "travel"
    if np.linalg.norm(facing) > 0.3:
        return facing / np.linalg.norm(facing), "facing"
    return None, "none"


def yaw_to_x(direction: np.ndarray) -> np.ndarray:
    """The rotation about +Z taking a ground-plane direction onto +X."""
    return rm.quat_from_axis_angle(np.array([0.0, 0.0, 1.0]), -np.arctan2(direction[1], direction[0]))


def rotate_world(joint_rot: np.ndarray, root_pos: np.ndarray, q: np.ndarray):
    """A clip turned by the world rotation ``q``: root rotation ``q R`` and root position ``q p``."""
    rot = joint_rot.copy()
    rot[:, 0] = rm.quat_mul(np.broadcast_to(q, rot[:, 0].shape), rot[:, 0])
    return rot, rm.quat_rotate(q, root_pos)


def orient(joint_rot, root_pos, fps, leg_length, up=None, forward=None) -> tuple[np.ndarray, np.ndarray, dict]:
    """Turn a converted clip so that up is +Z and forward is +X.

    Args:
        joint_rot, root_pos: the clip in its current axes (F, B, 4), (F, 3) [m].
        up: the up axis in the current axes (given by the user), or None: detected (:func:`detect_up`;
            +Z, the format's convention, when the motion does not tell).
        forward: forward in the current axes (given by the user; its part along up is dropped), or None:
            detected (:func:`detect_forward`; +X when the motion does not tell).

    Returns:
        (joint_rot, root_pos, info) with info ``{"up": "...", "forward": "..."}`` saying how each was found
        (``given``, ``motion``, ``travel``, ``facing``, ``convention``) and ``"rotation"``: the world rotation
        applied (x, y, z, w).
    """
    info = {}
    if up is None:
        found = detect_up(joint_rot, root_pos, fps, leg_length)
        info["up"] = "motion" if found is not None else "convention"
        up = np.array([0.0, 0.0, 1.0]) if found is None else found
    else:
        info["up"] = "given"
    up = np.asarray(up, dtype=np.float64) / np.linalg.norm(up)
    z = np.array([0.0, 0.0, 1.0])
    if up @ z < -0.999:
        first = rm.quat_from_axis_angle(np.array([1.0, 0.0, 0.0]), np.pi)
    else:
        first = rm.quat_normalize(np.concatenate([np.cross(up, z), [1.0 + up @ z]]))
    joint_rot, root_pos = rotate_world(joint_rot, root_pos, first)
    info["rotation"] = first
    if forward is None:
        found, how = detect_forward(joint_rot, root_pos, fps, leg_length)
        info["forward"] = how if found is not None else "convention"
    else:
        found = rm.quat_rotate(first, np.asarray(forward, dtype=np.float64))
        found[2] = 0.0
        if np.linalg.norm(found) < 1e-6:
            raise ValueError("forward: the forward axis is the up axis")
        info["forward"] = "given"
    if found is not None:
        yaw = yaw_to_x(found / np.linalg.norm(found))
        joint_rot, root_pos = rotate_world(joint_rot, root_pos, yaw)
        info["rotation"] = rm.quat_mul(yaw, first)
    return joint_rot, root_pos, info


def describe_axes(to_ours: np.ndarray) -> dict:
    """``{"up": ..., "forward": ...}``: the file directions that became our +Z and +X, as signed axis names
    when axis-aligned, else rounded vectors. ``to_ours``: the total rotation file axes -> ours."""
    out = {}
    for key, ours in (("up", [0.0, 0.0, 1.0]), ("forward", [1.0, 0.0, 0.0])):
        v = rm.quat_rotate(rm.quat_conj(to_ours), np.array(ours))
        out[key] = axis_name(v) if np.max(np.abs(v)) > 0.9999 else [round(float(x), 4) for x in v]
    return out


def flatten_stance_feet(joint_rot: np.ndarray, root_pos: np.ndarray, fps: float, leg_length: float,
                        tolerance_deg: float = 1.0) -> tuple[np.ndarray, dict]:
    """Give each ankle a constant pitch so that its foot is flat (median over stance frames) in stance.

    The foot's sole direction is the ankle body's +X (our T-pose foot is flat). The toe's local rotation
    gets the opposite pitch, so the toe keeps its world orientation. Returns (joint_rot, {side: pitch
    removed [deg]}).
    """
    rot = joint_rot.copy()
    pos = nominal_positions(rot, root_pos, leg_length)
    world = _world_quats(rot)
    removed = {}
    y = np.array([0.0, 1.0, 0.0])
    for side in ("left", "right"):
        a, t = skeleton.body_index(f"{side}_ankle"), skeleton.body_index(f"{side}_toe")
        stance = stance_mask(pos[:, a], fps, np.array([0.0, 0.0, 1.0]), leg_length)
        if stance.sum() < max(3, 0.1 * fps):
            continue  # under 0.1 s of stance: not a foot on the ground
        sole = rm.quat_rotate(world[stance, a], np.array([1.0, 0.0, 0.0]))
        pitches = np.arctan2(-sole[:, 2], np.linalg.norm(sole[:, :2], axis=-1))  # toe-down positive
        pitch = float(np.median(pitches))
        spread = np.percentile(pitches, 75) - np.percentile(pitches, 25)
        if abs(np.degrees(pitch)) < tolerance_deg or np.degrees(spread) > 15.0:
            continue  # already flat, or no consistent stance (not a foot resting on the ground)
        # Rotating the foot about its own lateral axis by -pitch (toe up) levels it: local' = local R_y(-p)
        # where R_y(+) pitches toe-down (+X towards -Z).
        fix = rm.quat_from_axis_angle(y, -pitch)
        rot[:, a] = rm.quat_mul(rot[:, a], fix)
        rot[:, t] = rm.quat_mul(rm.quat_conj(fix), rot[:, t])
        removed[side] = float(np.degrees(pitch))
    return rot, removed
