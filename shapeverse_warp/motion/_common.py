"""Helpers shared by the motion loaders: error messages, validation, rest-pose corrections."""

from __future__ import annotations

import numpy as np

from shapeverse_warp import maths as rm
from shapeverse_warp.body import skeleton
from shapeverse_warp.errors import MotionFormatError, as_given
from shapeverse_warp.motion.clip import MotionClip

UNIT_QUAT_TOLERANCE = 1.0e-2
"""Largest accepted | |q| - 1 | for quaternions read from files (stored with few decimals)."""
MIN_FPS = 1.0
"""Lowest accepted frame rate of a motion file [Hz] (a Frame Time above 1 s is not motion capture)."""
MAX_FPS = 10000.0
"""Highest accepted frame rate of a motion file [Hz]."""
MAX_ROOT_M = 1.0e4
"""Largest accepted root coordinate [m] after unit conversion (10 km: anything further is a unit error)."""
SOURCE_LEG_M = (0.1, 3.0)
"""Plausible leg length (hip -> knee -> ankle, the mean of both sides) of a motion's source skeleton [m], after
unit conversion: a small child's to far beyond any adult's. A leg outside it is a unit or file error (a unit of
1e-12 m per unit gave a 1e-10 m leg and a retarget scaled by 1e10)."""
UNIT_M_PER_UNIT = (1.0e-6, 1.0e3)
"""Accepted number of metres per file unit (``unit`` as a number): a micrometre to a kilometre."""
MAX_OFFSET_UNITS = 1.0e7
"""Largest accepted OFFSET coordinate of a BVH joint [file units] (10 km in millimetres): read before the unit is
known, it keeps the rest-pose arithmetic finite (an OFFSET of 1e300 overflowed and the forward axis came out
wrong)."""
MAX_RIG_EXTENT_M = 10.0
"""Largest accepted distance of a rest-pose joint from the root [m], after unit conversion (a human rig spans
about 2 m)."""
MAX_ANGLE_RAD = 1.0e3
"""Largest accepted rotation angle read from a file [rad] (rotations are periodic; 1e3 rad keeps float64
trigonometry exact to ~1e-13 and no capture system writes more than a few turns)."""


def fail(path, field: str, message: str) -> MotionFormatError:
    """A :class:`MotionFormatError` naming the file and the field: ``"walk.txt: Frames[3][5]: ..."``."""
    return MotionFormatError(f"{path}: {field}: {message}")


def read_text(path) -> str:
    """A text file's content as UTF-8 (a leading byte-order mark is accepted).

    Raises:
        MotionFormatError: not UTF-8, naming the line and byte offset of the first bad byte.
    """
    data = path.read_bytes()
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = data.count(b"\n", 0, exc.start) + 1
        raise fail(path, f"line {line}", f"not UTF-8 text (byte 0x{data[exc.start]:02x} at offset {exc.start}); "
                                          "save the file as UTF-8") from None


def round_fps(fps: float) -> float:
    """A frame rate rounded to the nearest integer when within ``max(1e-3, 1e-4 fps)`` of it.

    Files store the frame time with few digits (CMU's 0.008333 s is 120.0048 Hz): the integer is the rate
    the capture ran at.
    """
    nearest = round(fps)
    return float(nearest) if nearest > 0 and abs(fps - nearest) <= max(1.0e-3, 1.0e-4 * fps) else float(fps)


def check_fps(path, field: str, fps: float, given: str | None = None) -> float:
    """Raise unless ``MIN_FPS <= fps <= MAX_FPS``; return it as a float. ``given``: the value as the file
    states it (a frame time), named in the message before the rate it gives."""
    fps = float(fps)
    if not np.isfinite(fps) or not MIN_FPS <= fps <= MAX_FPS:
        stated = f"{given} gives a " if given is not None else ""
        raise fail(path, field, f"{stated}frame rate {as_given(fps)} Hz must be positive and within "
                                 f"{MIN_FPS:g}..{MAX_FPS:g} Hz")
    return fps


def parse_unit(path, unit) -> float:
    """Metres per file unit from ``unit`` (a name of :data:`orient.UNITS` or a number), within
    :data:`UNIT_M_PER_UNIT`; raise naming the file and ``unit`` otherwise."""
    from shapeverse_warp.motion import orient

    try:
        scale = orient.parse_unit(unit)
    except ValueError as exc:
        raise fail(path, "unit", str(exc).split(": ", 1)[1]) from None
    low, high = UNIT_M_PER_UNIT
    if not low <= scale <= high:
        raise fail(path, "unit", f"{unit} m per unit is not a length unit of a motion file; it must be "
                                 f"within {low:g}..{high:g} m per unit (m, cm, mm, inch, cmu)")
    return scale


def check_leg_length(path, field: str, leg_m: float, given: str | None = None) -> float:
    """Raise unless the source leg length ``leg_m`` [m] is within :data:`SOURCE_LEG_M`; ``given`` says how it was
    obtained (``"83 units x 1e-12 m per unit"``)."""
    low, high = SOURCE_LEG_M
    if not (np.isfinite(leg_m) and low <= leg_m <= high):
        how = f" ({given})" if given else ""
        raise fail(path, field, f"leg length {as_given(float(leg_m))} m{how} is not a human leg; it must be within "
                                f"{low:g}..{high:g} m")
    return float(leg_m)


def check_magnitude(path, field: str, values: np.ndarray, limit: float, unit: str) -> None:
    """Raise naming the first entry of ``values`` with ``|value| > limit`` (after :func:`check_finite`)."""
    bad = np.argwhere(np.abs(values) > limit)
    if len(bad):
        index = tuple(int(i) for i in bad[0])
        raise fail(path, f"{field}{list(index)}",
                   f"value {as_given(float(values[index]))} {unit} is beyond ±{limit:g} {unit}")


def check_clip_arrays(path, joint_rot: np.ndarray, root_pos: np.ndarray) -> None:
    """Final check of a converted clip: finite rotations and root, root within :data:`MAX_ROOT_M`."""
    check_finite(path, "converted rotations", joint_rot)
    check_finite(path, "root position", root_pos)
    check_magnitude(path, "root position", root_pos, MAX_ROOT_M, "m")


def converted_clip(path, name: str | None, fps: float, joint_rot: np.ndarray, root_pos: np.ndarray, loop: bool,
                   **fields) -> MotionClip:
    """The loaded clip (named ``name`` or after the file) once :func:`check_clip_arrays` passes; ``fields``
    are the remaining :class:`MotionClip` fields (source, mapping, metadata)."""
    check_clip_arrays(path, joint_rot, root_pos)
    return MotionClip(name=name or path.stem, fps=fps, joint_rot=joint_rot, root_pos=root_pos, loop=loop, **fields)


def check_finite(path, field: str, values: np.ndarray) -> None:
    """Raise naming the first non-finite entry of ``values``."""
    bad = np.argwhere(~np.isfinite(values))
    if len(bad):
        index = tuple(int(i) for i in bad[0])
        raise fail(path, f"{field}{list(index)}", f"value {values[index]} is not finite")


def check_unit_quats(path, field: str, quats: np.ndarray) -> np.ndarray:
    """Raise if any quaternion (last axis 4) is far from unit length; return them normalized."""
    norms = np.linalg.norm(quats, axis=-1)
    bad = np.argwhere(np.abs(norms - 1.0) > UNIT_QUAT_TOLERANCE)
    if len(bad):
        index = tuple(int(i) for i in bad[0])
        raise fail(path, f"{field}{list(index)}", f"quaternion norm {norms[index]:.4f} is not 1")
    return quats / norms[..., None]


def minimal_rotation(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Shortest-arc rotations (x, y, z, w) taking unit vectors ``a`` onto ``b``, shapes (..., 3)."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    a = a / np.linalg.norm(a, axis=-1, keepdims=True)
    b = b / np.linalg.norm(b, axis=-1, keepdims=True)
    axis = np.cross(a, b)
    dot = np.sum(a * b, axis=-1, keepdims=True)
    q = np.concatenate([axis, 1.0 + dot], axis=-1)
    # Opposite vectors: rotate by π about any axis perpendicular to a.
    opposite = (1.0 + dot[..., 0]) < 1.0e-9
    if np.any(opposite):
        perp = np.cross(a, np.array([1.0, 0.0, 0.0]))
        small = np.linalg.norm(perp, axis=-1) < 1.0e-6
        perp = np.where(small[..., None], np.cross(a, np.array([0.0, 1.0, 0.0])), perp)
        q = np.where(opposite[..., None], np.concatenate([perp, np.zeros_like(dot)], axis=-1), q)
    return rm.quat_normalize(q)


def rest_corrections(source_directions: np.ndarray) -> np.ndarray:
    """Per-body rest correction ``A_b`` (B, 4) taking our T-pose bone direction onto the source's.

    ``source_directions`` (B, 3): each canonical body's bone direction in the source skeleton's rest pose,
    expressed in our axes. With ``A_b d_ours = d_source``, a source local rotation ``L_b`` becomes
    ``A_parent⁻¹ L_b A_b`` (see :func:`apply_rest_corrections`), so world bone directions match.
    """
    return minimal_rotation(skeleton.rest_directions(), source_directions)


def apply_rest_corrections(joint_rot: np.ndarray, corrections: np.ndarray) -> np.ndarray:
    """``L'_b = A_parent(b)⁻¹ L_b A_b`` for every body; the root uses ``L'_0 = L_0 A_0``. Shape (F, B, 4)."""
    out = np.empty_like(joint_rot)
    for b, parent in enumerate(skeleton.BODY_PARENTS):
        q = rm.quat_mul(joint_rot[:, b], corrections[b])
        out[:, b] = q if parent < 0 else rm.quat_mul(rm.quat_conj(corrections[parent]), q)
    return out


def undo_rest_corrections(joint_rot: np.ndarray, corrections: np.ndarray) -> np.ndarray:
    """Inverse of :func:`apply_rest_corrections`."""
    out = np.empty_like(joint_rot)
    for b, parent in enumerate(skeleton.BODY_PARENTS):
        q = rm.quat_mul(joint_rot[:, b], rm.quat_conj(corrections[b]))
        out[:, b] = q if parent < 0 else rm.quat_mul(corrections[parent], q)
    return out


def conjugate(q: np.ndarray, r: np.ndarray) -> np.ndarray:
    """``r q r⁻¹``: a rotation expressed in axes rotated by ``r``."""
    return rm.quat_mul(rm.quat_mul(r, q), rm.quat_conj(r))


def resample_uniform(times: np.ndarray, root_pos: np.ndarray, joint_rot: np.ndarray, fps: float):
    """Resample frames given at increasing ``times`` (F,) [s] onto a uniform grid at ``fps`` [Hz].

    Returns (root_pos (F', 3), joint_rot (F', B, 4)); the grid spans ``[times[0], times[-1]]``.
    """
    duration = times[-1] - times[0]
    count = max(int(round(duration * fps)) + 1, 1)
    grid = times[0] + np.linspace(0.0, duration, count)
    idx = np.clip(np.searchsorted(times, grid, side="right") - 1, 0, len(times) - 2)
    span = times[idx + 1] - times[idx]
    w = np.clip((grid - times[idx]) / np.where(span > 0, span, 1.0), 0.0, 1.0)
    pos = root_pos[idx] * (1.0 - w)[:, None] + root_pos[idx + 1] * w[:, None]
    rot = rm.quat_slerp(joint_rot[idx], joint_rot[idx + 1], np.broadcast_to(w[:, None], joint_rot.shape[:2]))
    return pos, rot
