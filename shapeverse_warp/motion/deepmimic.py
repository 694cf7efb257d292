"""DeepMimic motion files (``humanoid3d_*.txt``, JSON) to and from the canonical skeleton.

File layout: ``{"Loop": "wrap" | "none", "Frames": [[dt, root_pos(3), root_quat(4), joints...], ...]}`` with
quaternions **w, x, y, z**, Y up, and the humanoid3d joint layout (44 values a frame):

====================  ======  ==========================================
DeepMimic joint       values  canonical body
====================  ======  ==========================================
root position         3       pelvis joint position (root_pos)
root rotation         4       pelvis (body 0, world rotation)
chest                 4       spine1, spine2, spine3 (``q^(1/3)`` each)
neck                  4       neck (head keeps the identity)
right_hip             4       right_hip
right_knee            1       right_knee (hinge, DeepMimic stores flexion as negative radians)
right_ankle           4       right_ankle (right_toe keeps the identity)
right_shoulder        4       right_shoulder (right_collar keeps the identity)
right_elbow           1       right_elbow (hinge, flexion positive)
left_hip ... left_elbow       the same for the left side
====================  ======  ==========================================

Looping clips are straight-line loops: the cycle map accumulates the root's translation only
(``cycle_yaw = 0``; in the walk the last frame's pelvis yaw differs from the first by 6.9° of gait-phase
mismatch, which is not a turn). The wrists are fixed joints in humanoid3d: ours keep the identity.

Axes: DeepMimic is Y up, facing +X, with its right side along +Z; ours is Z up, facing +X, left +Y.
The fixed rotation ``C = R_x(+90°)`` takes DeepMimic axes to ours (``v_ours = C v_dm``); every rotation
(root and local: DeepMimic's body frames are world-aligned at rest, as ours) is conjugated, ``C q C⁻¹``.
DeepMimic's rest pose has the arms hanging down, ours is a T-pose: the arm bodies get the rest correction
of :func:`_common.rest_corrections` (a ±90° rotation about +X), so that world bone directions match.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from shapeverse_warp import maths as rm
from shapeverse_warp.body import skeleton
from shapeverse_warp.errors import as_given
from shapeverse_warp.motion import _common
from shapeverse_warp.motion.clip import MotionClip

MAX_JSON_INTEGER = 10**300
"""Largest integer accepted in a DeepMimic file (any motion value is far smaller; a larger one does not convert
to a float)."""
FRAME_LENGTH = 44
"""Values per humanoid3d frame: dt, root position (3), root rotation (4) and the joints."""

# (name, first value index in a frame, value count, canonical body). Value index 0 is dt.
LAYOUT = (
    ("root_position", 1, 3, "pelvis"),
    ("root_rotation", 4, 4, "pelvis"),
    ("chest", 8, 4, "spine1"),
    ("neck", 12, 4, "neck"),
    ("right_hip", 16, 4, "right_hip"),
    ("right_knee", 20, 1, "right_knee"),
    ("right_ankle", 21, 4, "right_ankle"),
    ("right_shoulder", 25, 4, "right_shoulder"),
    ("right_elbow", 29, 1, "right_elbow"),
    ("left_hip", 30, 4, "left_hip"),
    ("left_knee", 34, 1, "left_knee"),
    ("left_ankle", 35, 4, "left_ankle"),
    ("left_shoulder", 39, 4, "left_shoulder"),
    ("left_elbow", 43, 1, "left_elbow"),
)

# humanoid3d joint offsets in the parent frame [m], DeepMimic axes (Y up, right +Z). pybullet_data's
# humanoid/humanoid.urdf stores them 4x larger (pybullet loads it with globalScaling 0.25); these are the
# URDF values times 0.25.
HUMANOID3D_OFFSETS = {
    "chest": (0.0, 0.236151, 0.0),
    "neck": (0.0, 0.223894, 0.0),
    "right_hip": (0.0, 0.0, 0.084887),
    "right_knee": (0.0, -0.421546, 0.0),
    "right_ankle": (0.0, -0.40987, 0.0),
    "right_shoulder": (-0.02405, 0.2435, 0.18311),
    "right_elbow": (0.0, -0.274788, 0.0),
    "right_wrist": (0.0, -0.258947, 0.0),
    "left_hip": (0.0, 0.0, -0.084887),
    "left_knee": (0.0, -0.421546, 0.0),
    "left_ankle": (0.0, -0.40987, 0.0),
    "left_shoulder": (-0.02405, 0.2435, -0.18311),
    "left_elbow": (0.0, -0.274788, 0.0),
    "left_wrist": (0.0, -0.258947, 0.0),
}
LEG_LENGTH = 0.421546 + 0.40987
"""Thigh + shank of humanoid3d [m] (hip-knee plus knee-ankle), 0.831 m."""

DM_TO_OURS = rm.quat_from_axis_angle(np.array([1.0, 0.0, 0.0]), np.pi / 2.0)
"""``C``: rotation taking DeepMimic axes (Y up, right +Z) to ours (Z up, left +Y)."""

_HINGE_AXIS_DM = np.array([0.0, 0.0, 1.0])


def dm_vector_to_ours(v):
    """Vectors in DeepMimic axes to ours: (x, y, z) -> (x, -z, y)."""
    v = np.asarray(v, dtype=np.float64)
    return np.stack([v[..., 0], -v[..., 2], v[..., 1]], axis=-1)


def source_rest_directions() -> np.ndarray:
    """Bone directions of humanoid3d's rest pose for each canonical body, in our axes, shape (B, 3)."""
    dirs = skeleton.rest_directions().astype(np.float64)
    for side in ("left", "right"):
        down = dm_vector_to_ours(HUMANOID3D_OFFSETS[f"{side}_elbow"])
        for part in ("shoulder", "elbow", "wrist"):
            dirs[skeleton.body_index(f"{side}_{part}")] = down / np.linalg.norm(down)
    return dirs


REST_CORRECTIONS = _common.rest_corrections(source_rest_directions())


def _wxyz_to_xyzw(q):
    return np.concatenate([q[..., 1:], q[..., :1]], axis=-1)


def _xyzw_to_wxyz(q):
    return np.concatenate([q[..., 3:], q[..., :3]], axis=-1)


def _hinge_axis_ours(body: int) -> np.ndarray:
    """DeepMimic's hinge axis (+Z) for a canonical body after axis change and rest correction."""
    axis = dm_vector_to_ours(_HINGE_AXIS_DM)
    return rm.quat_rotate(rm.quat_conj(REST_CORRECTIONS[body]), axis)


def _parse(path, text: str) -> tuple[bool, np.ndarray]:
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise _common.fail(path, f"line {exc.lineno}", f"not valid JSON ({exc.msg}); truncated file?") from None
    except ValueError:  # an integer beyond Python's digit limit for int() (4300 digits)
        import sys

        raise _common.fail(path, "content", f"a number of more than {sys.get_int_max_str_digits()} digits cannot be "
                                            "read (a broken number?)") from None
    if not isinstance(data, dict):
        raise _common.fail(path, "top level", "expected a JSON object with 'Loop' and 'Frames'")
    if "Frames" not in data:
        raise _common.fail(path, "Frames", "missing key")
    loop_value = data.get("Loop", "wrap")
    if loop_value not in ("wrap", "none", "mirror"):
        raise _common.fail(path, "Loop", f"expected 'wrap' or 'none', got {loop_value!r}")
    frames = data["Frames"]
    if not isinstance(frames, list) or len(frames) == 0:
        raise _common.fail(path, "Frames", "zero frames")
    for i, frame in enumerate(frames):
        if not isinstance(frame, list):
            raise _common.fail(path, f"Frames[{i}]", f"expected a list of numbers, got {type(frame).__name__}")
        if len(frame) != FRAME_LENGTH:
            raise _common.fail(path, f"Frames[{i}]", f"expected {FRAME_LENGTH} values (humanoid3d layout), "
                                                    f"got {len(frame)}")
        for j, value in enumerate(frame):
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise _common.fail(path, f"Frames[{i}][{j}]", f"non-numeric value {value!r}")
            if isinstance(value, int) and abs(value) > MAX_JSON_INTEGER:
                # float() of it overflows (a 400-digit integer: "int too large to convert to float").
                raise _common.fail(path, f"Frames[{i}][{j}]", f"{as_given(value)} is too large for any motion "
                                                              "value (a broken number?)")
    values = np.asarray(frames, dtype=np.float64)
    _common.check_finite(path, "Frames", values)
    return loop_value != "none", values


def load_deepmimic(path, text: str | None = None, name: str | None = None) -> MotionClip:
    """Read a humanoid3d DeepMimic motion file onto the canonical skeleton.

    Frames with non-uniform ``dt`` are resampled at the mean rate. Raises
    :class:`~shapeverse_warp.errors.MotionFormatError` naming the file and field for bad input.
    """
    path = Path(path)
    text = _common.read_text(path) if text is None else text.lstrip("\ufeff")
    loop, values = _parse(path, text)
    frame_count = len(values)
    dt = values[:, 0]
    if frame_count > 1 and np.any(dt[:-1] <= 0.0):
        i = int(np.flatnonzero(dt[:-1] <= 0.0)[0])
        raise _common.fail(path, f"Frames[{i}][0]", f"frame duration dt must be positive, got {dt[i]}")
    limits = [(c, _common.MAX_ROOT_M, "m") for c in (1, 2, 3)] + \
        [(c, _common.MAX_ANGLE_RAD, "rad") for c in (20, 29, 34, 43)]  # root position, hinge angles
    for column, limit, unit in limits:
        bad = np.flatnonzero(np.abs(values[:, column]) > limit)
        if len(bad):
            raise _common.fail(path, f"Frames[{bad[0]}][{column}]", f"value {as_given(float(values[bad[0], column]))} "
                                                                    f"{unit} is beyond ±{limit:g} {unit}")
    quats = {}
    for joint, start, count, _ in LAYOUT:
        if count == 4:
            field = f"Frames[:][{start}:{start + 4}] ({joint})"
            quats[joint] = _common.check_unit_quats(path, field, _wxyz_to_xyzw(values[:, start:start + 4]))
    rot = np.zeros((frame_count, skeleton.BODY_COUNT, 4))
    rot[..., 3] = 1.0
    c = DM_TO_OURS
    for joint, start, count, body in LAYOUT:
        if joint == "root_position":
            continue
        b = skeleton.body_index(body)
        if count == 4:
            q = _common.conjugate(quats[joint], c)
        else:
            axis = np.broadcast_to(dm_vector_to_ours(_HINGE_AXIS_DM), (frame_count, 3))
            q = rm.quat_from_axis_angle(axis, values[:, start])
        if joint == "chest":
            third = rm.quat_slerp(np.broadcast_to([0.0, 0.0, 0.0, 1.0], q.shape), q, np.full(frame_count, 1 / 3))
            for spine in ("spine1", "spine2", "spine3"):
                rot[:, skeleton.body_index(spine)] = third
        else:
            rot[:, b] = q
    rot = _common.apply_rest_corrections(rot, REST_CORRECTIONS)
    root = dm_vector_to_ours(values[:, 1:4])
    if frame_count > 1 and np.ptp(dt[:-1]) > 1.0e-6:
        times = np.concatenate([[0.0], np.cumsum(dt[:-1])])
        fps = _common.check_fps(path, "Frames[:][0] (dt)", (frame_count - 1) / times[-1])
        root, rot = _common.resample_uniform(times, root, rot, fps)
    else:
        fps = _common.check_fps(path, "Frames[0][0] (dt)", 1.0 / dt[0]) if dt[0] > 0 else 30.0
    return _common.converted_clip(
        path, name, fps, rot, root, loop,
        source_leg_length=LEG_LENGTH,
        cycle_yaw=0.0,
        source_format="deepmimic",
        mapped_joints=[j for j, *_ in LAYOUT],
        dropped_joints=["right_wrist (fixed)", "left_wrist (fixed)"],
        metadata={"file": path.name, "rig": "deepmimic humanoid3d (positional)", "unit": "m", "up": "y",
                  "up_found_by": "convention", "forward": "x", "forward_found_by": "convention"},
    )


def write_deepmimic(clip: MotionClip, path) -> None:
    """Write a clip as a humanoid3d DeepMimic file (atomic).

    The inverse of :func:`load_deepmimic` for what humanoid3d can represent: spine1–3 are multiplied into
    the chest, collars into the shoulders, hinges keep their twist about DeepMimic's hinge axis; heads,
    toes and wrists are dropped.
    """
    from shapeverse_warp.atomic import atomic_output

    rot = clip.joint_rot.copy()
    idx = skeleton.body_index
    for side in ("left", "right"):
        rot[:, idx(f"{side}_shoulder")] = rm.quat_mul(rot[:, idx(f"{side}_collar")], rot[:, idx(f"{side}_shoulder")])
    chest = rm.quat_mul(rm.quat_mul(rot[:, idx("spine1")], rot[:, idx("spine2")]), rot[:, idx("spine3")])
    # Parents of the mapped bodies after folding: no rest correction on collars/spine, so undo per body.
    raw = _common.undo_rest_corrections(rot, REST_CORRECTIONS)
    c_inv = rm.quat_conj(DM_TO_OURS)
    frame_count = clip.frame_count
    values = np.zeros((frame_count, FRAME_LENGTH))
    values[:, 0] = 1.0 / clip.fps
    if clip.loop:
        values[-1, 0] = 0.0
    root = clip.root_pos
    values[:, 1:4] = np.stack([root[:, 0], root[:, 2], -root[:, 1]], axis=-1)
    for joint, start, count, body in LAYOUT:
        if joint == "root_position":
            continue
        b = idx(body)
        if count == 4:
            q = chest if joint == "chest" else raw[:, b]
            values[:, start:start + 4] = _xyzw_to_wxyz(rm.quat_canonical(_common.conjugate(q, c_inv)))
        else:
            values[:, start] = rm.quat_twist_angle(clip.joint_rot[:, b], _hinge_axis_ours(b))
    doc = {"Loop": "wrap" if clip.loop else "none", "Frames": [[round(float(v), 9) for v in f] for f in values]}
    with atomic_output(path) as tmp:
        tmp.write_text(json.dumps(doc, indent=1) + "\n")
