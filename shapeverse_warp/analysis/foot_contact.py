"""Foot contact of one character of a rollout (pure NumPy), the events the gait analysis
(:mod:`shapeverse_warp.analysis.gait`) cuts cycles at: the one contact rule (:data:`CONTACT_RULE`, the foot
capsules' geometry, with hysteresis and a speed gate; or the simulator's flags), the stance per foot
(:func:`foot_stance`), heel strikes and toe-offs (:func:`contact_events`).
"""

from __future__ import annotations

import numpy as np

from shapeverse_warp.analysis._common import alive_mask, check_array
from shapeverse_warp.body.skeleton import body_index
from shapeverse_warp.errors import AnalysisError
from shapeverse_warp.maths import quat_rotate, quat_rotate_inv

SIDES = ("left", "right")

CONTACT_RULES = ("geometry", "flags")
CONTACT_RULE = "geometry"
"""The contact rule of every rollout the report analyses, simulated or kinematic: the foot capsules'
geometry (:func:`foot_stance`). ``"flags"``: the simulator's per-body flags when the rollout records them
(capsule bottom below 1 cm, no hysteresis, no speed gate), the rule rollouts were judged by before."""


# --------------------------------------------------------------------------------------------- contacts


def contact_from_height(height: np.ndarray, on_height: float, off_height: float) -> np.ndarray:
    """Contact flags from a foot height with hysteresis.

    Args:
        height: foot height above its ground level [m], shape (T,).
        on_height: contact starts when the height drops to or below this [m].
        off_height: contact ends when the height rises above this [m] (>= ``on_height``).

    Returns:
        Contact flag per frame, shape (T,), bool. A contact starts at a frame at or below ``on_height``
        and lasts until the last frame at or below ``on_height`` before the height rises above
        ``off_height``; excursions between the two thresholds inside it do not end it.
    """
    if off_height < on_height:
        raise AnalysisError(f"contact_from_height: off_height {off_height} < on_height {on_height}")
    h = np.asarray(height, dtype=np.float64)
    out = np.zeros(h.shape[0], dtype=bool)
    state = False
    for t, value in enumerate(h):
        state = value <= off_height if state else value <= on_height
        out[t] = state
    # The hysteresis only decides that a contact has ended; it ended after the last frame at or below
    # on_height (removes the lag of waiting for off_height).
    for start, end, value in _runs(out):
        if value:
            last = start + int(np.flatnonzero(h[start:end] <= on_height)[-1])
            out[last + 1 : end] = False
    return out


def start_when(flags: np.ndarray, allowed: np.ndarray) -> np.ndarray:
    """Contact runs of ``flags`` started only at their first ``allowed`` frame (a run with none is dropped).

    Args:
        flags: contact flag per frame, shape (T,).
        allowed: where a contact may start, shape (T,) (e.g. the point is slow enough to be resting).

    Returns:
        The flags with each run's frames before its first allowed frame cleared, shape (T,), bool.
    """
    out = np.asarray(flags, dtype=bool).copy()
    allowed = np.asarray(allowed, dtype=bool)
    for start, end, value in _runs(out):
        if value:
            first = np.flatnonzero(allowed[start:end])
            out[start : end if first.size == 0 else start + int(first[0])] = False
    return out


def remove_short_runs(flags: np.ndarray, min_frames: int) -> np.ndarray:
    """Remove contact blips and gaps shorter than ``min_frames`` frames (gaps first, then blips).

    Runs touching the start or the end of the sequence are kept as they are (their length is unknown).
    """
    out = np.asarray(flags, dtype=bool).copy()
    if min_frames <= 1:
        return out
    for value in (False, True):
        runs = _runs(out)
        for start, end, v in runs:
            if v == value and start > 0 and end < out.shape[0] and end - start < min_frames:
                out[start:end] = not value
    return out


def _runs(flags: np.ndarray) -> list[tuple[int, int, bool]]:
    """Maximal constant runs as (start, end_exclusive, value)."""
    if flags.shape[0] == 0:
        return []
    change = np.flatnonzero(flags[1:] != flags[:-1]) + 1
    starts = np.concatenate([[0], change])
    ends = np.concatenate([change, [flags.shape[0]]])
    return [(int(s), int(e), bool(flags[s])) for s, e in zip(starts, ends)]


def contact_events(contact: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Heel strikes and toe-offs of one foot from its contact flags.

    Args:
        contact: contact flag per frame, shape (T,).

    Returns:
        (heel_strike_frames, toe_off_frames), int arrays: a heel strike is a frame in contact whose previous
        frame is not; a toe-off is a frame out of contact whose previous frame is in contact. Frame 0 is
        never an event (what came before is unknown).
    """
    c = np.asarray(contact, dtype=bool)
    rise = np.flatnonzero(c[1:] & ~c[:-1]) + 1
    fall = np.flatnonzero(~c[1:] & c[:-1]) + 1
    return rise.astype(np.int64), fall.astype(np.int64)


FOOT_PARTS = ("ankle", "toe")
"""The bodies of one foot, in ``skeleton.FOOT_BODIES`` order within a side."""


def capsule_bottom_points(body_pos, body_quat, center, axis, half_length, radius) -> np.ndarray:
    """World positions of the bottoms of a capsule's two end spheres [m]: where a capsule given in its
    body frame can touch a horizontal ground (the lower one is its lowest point; both, when it lies level).

    Args:
        body_pos: body frame positions [m], shape (..., 3).
        body_quat: body frame orientations (x, y, z, w), shape (..., 4).
        center: capsule centre in the body frame [m], shape (..., 3).
        axis: unit capsule axis in the body frame, shape (..., 3).
        half_length: half-length of the cylindrical part [m], shape (...).
        radius: capsule radius [m], shape (...).

    Returns:
        c + s h a − r ẑ for s = −1, +1 (the end at −axis first), with c = p + R center and a = R axis, shape
        (..., 2, 3). The lower of the two has z = c_z − |a_z| h − r.
    """
    body_pos = np.asarray(body_pos, dtype=np.float64)
    c = body_pos + quat_rotate(body_quat, center)
    reach = quat_rotate(body_quat, axis) * np.asarray(half_length, dtype=np.float64)[..., None]
    down = np.asarray(radius, dtype=np.float64)[..., None] * np.array([0.0, 0.0, 1.0])
    return np.stack([c - reach - down, c + reach - down], axis=-2)


def material_speed(point: np.ndarray, body_pos: np.ndarray, body_quat: np.ndarray, fps: float) -> np.ndarray:
    """Speed [m/s] of the body-fixed point that lies at ``point`` at each frame.

    The point is expressed in its body's frame at frame t and carried by the body to frames t − 1 and t + 1
    (central difference; one-sided at the ends). For a capsule's lowest point it is the speed of the bit of
    surface touching the ground: zero for a foot resting or rolling on it, the foot's swing speed for one
    passing over it.

    Args:
        point: world positions [m], shape (T, ..., 3).
        body_pos: body frame positions [m], shape (T, ..., 3).
        body_quat: body frame orientations (x, y, z, w), shape (T, ..., 4).
        fps: frame rate [Hz].

    Returns:
        Speed per frame, shape (T, ...).
    """
    pos = np.asarray(body_pos, dtype=np.float64)
    quat = np.asarray(body_quat, dtype=np.float64)
    t_count = pos.shape[0]
    if t_count < 2:
        return np.zeros(pos.shape[:-1])
    local = quat_rotate_inv(quat, np.asarray(point, dtype=np.float64) - pos)
    after = np.minimum(np.arange(t_count) + 1, t_count - 1)
    before = np.maximum(np.arange(t_count) - 1, 0)
    moved = (pos[after] + quat_rotate(quat[after], local)) - (pos[before] + quat_rotate(quat[before], local))
    steps = (after - before).astype(np.float64).reshape((t_count,) + (1,) * (pos.ndim - 1))
    return np.linalg.norm(moved * (float(fps) / steps), axis=-1)


def _foot_geometry(bodies, character: int) -> dict | None:
    """{side: (center (2, 3), axis (2, 3), half_length (2,), radius (2,))} of the [ankle, toe] capsules, or
    None when ``bodies`` carries no capsule for a foot body (a field missing, a zero axis or a radius not > 0).

    Raises:
        AnalysisError: a foot capsule field that is not finite, an axis that is not a unit vector, or a
            negative half-length, naming the field and the body.
    """
    fields = ("capsule_center", "capsule_axis", "capsule_half_length", "capsule_radius")
    if bodies is None or any(getattr(bodies, name, None) is None for name in fields):
        return None
    out = {}
    for side in SIDES:
        idx = [body_index(f"{side}_{part}") for part in FOOT_PARTS]
        arrays = tuple(np.asarray(getattr(bodies, name), dtype=np.float64)[character, idx] for name in fields)
        for name, value in zip(fields, arrays):
            bad = np.flatnonzero(~np.isfinite(value).reshape(len(idx), -1).all(axis=1))
            if bad.size:
                raise AnalysisError(f"bodies: field {name!r} of body {side}_{FOOT_PARTS[bad[0]]} "
                                    f"(character {character}) is not finite")
        center, axis, half, radius = arrays
        norm = np.linalg.norm(axis, axis=-1)
        if np.any(radius <= 0.0) or np.any(norm == 0.0):
            return None
        for k, part in enumerate(FOOT_PARTS):
            if abs(norm[k] - 1.0) > 1e-3:
                raise AnalysisError(f"bodies: field 'capsule_axis' of body {side}_{part} (character {character}) "
                                    f"must be a unit vector, has length {norm[k]:.6g}")
            if half[k] < 0.0:
                raise AnalysisError(f"bodies: field 'capsule_half_length' of body {side}_{part} "
                                    f"(character {character}) must be >= 0, got {half[k]:.6g}")
        out[side] = arrays
    return out


def foot_ground_points(rollout, character: int = 0) -> dict[str, tuple[np.ndarray, np.ndarray]] | None:
    """Where each foot can touch the ground, per frame, and how fast that bit of the foot moves.

    Returns:
        {side: (points (T, 4, 3) [m], speed (T, 4) [m/s])}: the bottoms of the two end spheres of the
        ankle capsule, then of the toe capsule (:func:`capsule_bottom_points`, the −axis end first: the
        heel end, the foot capsules' axes pointing forward), and the speed of the body-fixed point at each
        (:func:`material_speed`); None when the rollout's bodies carry no usable foot capsule.
    """
    geometry = _foot_geometry(rollout.bodies, character)
    if geometry is None:
        return None
    out = {}
    for side in SIDES:
        idx = [body_index(f"{side}_{part}") for part in FOOT_PARTS]
        center, axis, half, radius = geometry[side]
        pos = rollout.body_pos[:, character, idx].astype(np.float64)
        quat = rollout.body_quat[:, character, idx].astype(np.float64)
        points = capsule_bottom_points(pos, quat, center[None], axis[None], half[None], radius[None])  # (T, 2, 2, 3)
        speed = material_speed(points, np.repeat(pos[:, :, None], 2, axis=2), np.repeat(quat[:, :, None], 2, axis=2),
                               rollout.fps)
        frames = pos.shape[0]
        out[side] = (points.reshape(frames, 4, 3), speed.reshape(frames, 4))
    return out


def foot_stance(
    rollout,
    character: int = 0,
    on_height: float = 0.02,
    off_height: float = 0.04,
    min_frames: int = 3,
    contact_speed: float = 1.0,
    rule: str = CONTACT_RULE,
) -> tuple[dict[str, np.ndarray], str]:
    """Stance per foot of one character (ground contact flags, (T,) bool per foot), and where they came from.

    A foot is its ankle and toe bodies (``skeleton.FOOT_BODIES``) and touches the ground when either does.
    With ``rule="geometry"`` (the default, :data:`CONTACT_RULE`) a simulated rollout and a kinematic clip are
    judged alike, by the foot capsules' geometry, and ``rollout.foot_contact`` is not read; with
    ``rule="flags"`` the simulator's flags are used when the rollout has them:

    * ``"contact"`` (``rule="flags"`` only): the body's flag in ``rollout.foot_contact`` (the simulator's).
    * ``"geometry"``: the kinematic counterpart of the simulator's flag. The
      body's capsule touches where the bottom of one of its end spheres (:func:`capsule_bottom_points`:
      the heel or the front end of the foot capsule, either end of the toe capsule) is within
      ``on_height`` of the foot's floor, with hysteresis (:func:`contact_from_height`); such a contact
      starts only at a frame where that bit of the capsule moves slower than ``contact_speed``
      (:func:`material_speed`, :func:`start_when`): a heel still swinging forward within 2 cm of the
      floor, or a toe skimming it in swing, is not down. Once down, a foot that slides (a clip's foot
      skate) stays in contact while it stays low, as the simulator's geometric flag would. The floor of a
      foot is the lowest of these points over the frames up to the character's first termination
      (``rollout.done``; later frames may hold the reset) — a retargeted clip's feet float or sink, each
      by its own amount (walk_mocap's right foot rests about 2 cm above its left), a simulated foot sinks
      a few millimetres into the ground.
    * ``"height"`` (no flags and no foot capsules: a zero axis or radius): the ankle and toe joint heights,
      each against its own lowest height over the rollout, with the same hysteresis (no speed condition: a
      joint origin above a rolling heel or toe moves while the foot rests).

    Returns:
        ({"left": (T,) bool, "right": (T,) bool}, source) with source "contact", "geometry" or "height".
    """
    if rule not in CONTACT_RULES:
        raise AnalysisError(f"foot_stance: rule {rule!r} is not one of {', '.join(CONTACT_RULES)}")
    if rollout.foot_contact is not None:
        fc = check_array("foot_contact", rollout.foot_contact, (rollout.frame_count, rollout.character_count), 4)
    if rollout.foot_contact is not None and rule == "flags":
        fc = fc[:, character].astype(bool)
        raw = {"left": fc[:, 0] | fc[:, 1], "right": fc[:, 2] | fc[:, 3]}
        return {side: remove_short_runs(raw[side], min_frames) for side in SIDES}, "contact"
    if not contact_speed > 0:
        raise AnalysisError(f"foot_stance: contact_speed must be > 0 m/s, got {contact_speed}")
    check_array("body_quat", rollout.body_quat, (rollout.frame_count, rollout.character_count, None), 4)
    points = foot_ground_points(rollout, character)
    alive = alive_mask(rollout.done, rollout.frame_count, rollout.character_count)[:, character]
    raw = {}
    if points is not None:
        for side in SIDES:
            point, speed = points[side]
            height = point[..., 2] - point[alive, :, 2].min()
            raw[side] = np.zeros(rollout.frame_count, dtype=bool)
            for k in range(point.shape[1]):
                raw[side] |= start_when(contact_from_height(height[:, k], on_height, off_height),
                                        speed[:, k] < contact_speed)
        source = "geometry"
    else:
        for side in SIDES:
            raw[side] = np.zeros(rollout.frame_count, dtype=bool)
            for part in FOOT_PARTS:
                z = rollout.body_pos[:, character, body_index(f"{side}_{part}"), 2].astype(np.float64)
                raw[side] |= contact_from_height(z - z[alive].min(), on_height, off_height)
        source = "height"
    return {side: remove_short_runs(raw[side], min_frames) for side in SIDES}, source


__all__ = [
    "CONTACT_RULE",
    "CONTACT_RULES",
    "FOOT_PARTS",
    "SIDES",
    "capsule_bottom_points",
    "contact_events",
    "contact_from_height",
    "foot_ground_points",
    "foot_stance",
    "material_speed",
    "remove_short_runs",
    "start_when",
]
