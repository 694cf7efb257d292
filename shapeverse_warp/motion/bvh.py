"""BVH motions to and from the canonical skeleton.

Reading (:func:`load_bvh`):

* Text: UTF-8 (a byte-order mark is accepted); LF, CR LF and CR-only line ends read alike. The hierarchy
  is parsed without recursion (any depth); the frame block is parsed in one pass into a preallocated array
  whose size the header may claim only if the file is large enough to hold it (every value takes at least two bytes).
* Channels: any Euler order per joint (the local rotation is the product of the listed rotation channels
  in order, ``R = R_1 R_2 R_3``), per-joint channel counts (0/1/2/3/6; position channels are read for the
  root), ``End Site`` blocks.
* Joint map: the built-in rig (:mod:`shapeverse_warp.motion.rigs`) that maps the most canonical bodies by
  name, or a user map (``joint_map``: dict or JSON/YAML file ``{file joint: body}``) whose entries override
  it. Unmapped file joints fold into the mapped joints below them (canonical rotations come from the
  file's *global* rotations); canonical bodies the file lacks keep the identity.
* Units: ``unit`` (``m``, ``cm``, ``mm``, ``inch``, ``cmu`` or metres per unit); default: detected from the
  leg length (:func:`shapeverse_warp.motion.orient.detect_unit`).
* Axes: the file is read as Y up (the BVH convention), then :func:`shapeverse_warp.motion.orient.orient`
  finds up and forward from the motion; ``up`` / ``forward`` (file axes: ``"y"``, ``"-z"`` ...) override.
* Rest pose: the file's OFFSET pose need not be our T-pose, nor upright. The rig's rest frame ``R`` comes
  from its legs (hips -> ankles is down) and hips (left - right); each mapped body gets the rest correction
  ``E_b = Δ_b R`` where ``Δ_b`` turns our T-pose bone direction (seen in the rig frame) onto the file's
  rest bone (joint -> mapped child, else its only child joint, else its End Site) when the two differ by
  more than 20° (:data:`~shapeverse_warp.motion.bvh_rest.REST_TOLERANCE_DEG`; thigh and shank: 12°,
  :data:`~shapeverse_warp.motion.bvh_rest.LEG_REST_TOLERANCE_DEG`; closer bones
  are the T-pose: ``Δ_b = 1``). Bones within 150° turn
  by the shortest arc; beyond that (anti-parallel), first by 180° about the rig's side axis (up for arm
  bones), so no axis is arbitrary. A body without a bone in the file takes its parent's correction.
  Body ``b``'s world rotation is ``C G_j E_b`` (``G_j``: the file joint's global rotation, ``C``: file
  axes -> ours). Finally each ankle gets a constant pitch that makes its foot flat in stance
  (:func:`shapeverse_warp.motion.orient.flatten_stance_feet`).

The rooms: :mod:`~shapeverse_warp.motion.bvh_text` (the file's text), :mod:`~shapeverse_warp.motion.bvh_rest`
(rest and pose corrections), this module (joint map, axes, units: :func:`load_bvh`) and
:mod:`~shapeverse_warp.motion.bvh_write` (:func:`~shapeverse_warp.motion.bvh_write.write_bvh`).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from shapeverse_warp import maths as rm
from shapeverse_warp.body import skeleton
from shapeverse_warp.errors import MotionFormatError, as_given
from shapeverse_warp.motion import _common, orient, rigs
from shapeverse_warp.motion.bvh_rest import check_chains, pose_corrections, rest_corrections, rest_frame, rest_stands
from shapeverse_warp.motion.bvh_text import normalize_newlines, parse_text
from shapeverse_warp.motion.clip import MotionClip

_AXES = {"X": np.array([1.0, 0.0, 0.0]), "Y": np.array([0.0, 1.0, 0.0]), "Z": np.array([0.0, 0.0, 1.0])}
MAX_ANGLE_DEG = float(np.degrees(_common.MAX_ANGLE_RAD))
JOINT_MAP_HINT = ("pass a joint map {file joint: canonical body} as a JSON/YAML file (--joint-map FILE; "
                  "motion.joint_map in config)")
_LIST_LIMIT = 40


def _names(names: list[str]) -> str:
    shown = ", ".join(names[:_LIST_LIMIT])
    return shown + (f", ... ({len(names) - _LIST_LIMIT} more)" if len(names) > _LIST_LIMIT else "")


def _euler_quat(order: str, angles_deg: np.ndarray) -> np.ndarray:
    """Product ``R_1 R_2 R_3`` of rotations about the axes in ``order`` (e.g. "ZXY"), angles (F, 3) [deg]."""
    q = np.zeros((angles_deg.shape[0], 4))
    q[:, 3] = 1.0
    for k, axis in enumerate(order):
        q = rm.quat_mul(q, rm.quat_from_axis_angle(np.broadcast_to(_AXES[axis], (len(q), 3)),
                                                   np.radians(angles_deg[:, k])))
    return q


def _map_names(path, joints, joint_map, map_label="joint_map"):
    """({body index: joint index}, rig name, {joint index: True} of joints a user map dropped)."""
    names = [j.name for j in joints]
    by_name = {}
    for i, n in enumerate(names):
        by_name.setdefault(rigs.normalize_name(n), i)
    mapping: dict[int, int] = {}
    ignored: set[int] = set()
    label = None
    if joint_map:
        try:
            user, label = rigs.load_joint_map(joint_map, map_label)
        except MotionFormatError as exc:
            raise MotionFormatError(f"{path}: {exc}") from None
        for file_name, body in user.items():
            key = rigs.normalize_name(file_name)
            if key not in by_name:
                raise _common.fail(path, f"{label}[{file_name!r}]", f"unknown joint name in the file (joints: "
                                                                    f"{_names(names)})")
            if body is None:
                ignored.add(by_name[key])
            else:
                mapping[skeleton.body_index(body)] = by_name[key]
    rest_bodies = tuple(b for b in skeleton.BODY_NAMES if skeleton.body_index(b) not in mapping)
    rig, found = rigs.detect_rig(names, exclude=set(mapping.values()) | ignored, bodies=rest_bodies)
    mapping.update(found)
    if label is not None:
        rig = f"{rig} + {label}" if rig and found else label
    missing = [n for n in rigs.REQUIRED_BODIES if skeleton.body_index(n) not in mapping]
    if missing:
        raise _common.fail(path, "HIERARCHY", f"unknown joint names: no joint found for {', '.join(missing)} "
                                              f"(joints: {_names(names)}; built-in rigs: {', '.join(rigs.RIGS)}); "
                                              f"{JOINT_MAP_HINT}")
    if mapping[0] != 0:
        raise _common.fail(path, "ROOT", f"the root joint {joints[0].name!r} must map to the pelvis, not "
                                         f"{joints[mapping[0]].name!r}")
    return mapping, rig, ignored


def _file_axes(up, forward, frame) -> np.ndarray:
    """Rotation file axes -> ours before the motion is looked at: the given axes, else Y up (BVH's
    convention) and the rest pose's facing snapped to an axis across it."""
    up = np.array([0.0, 1.0, 0.0]) if up is None else up
    if forward is None:
        facing = rm.quat_rotate(frame, np.array([1.0, 0.0, 0.0]))
        facing = facing - up * (facing @ up)
        facing[np.argmax(np.abs(up))] = 0.0
        if np.linalg.norm(facing) < 1e-6:
            facing = np.roll(np.abs(up), 1)
        forward = orient.parse_axis(orient.axis_name(facing))
    forward = forward - up * (forward @ up)
    if np.linalg.norm(forward) < 1e-6:
        raise ValueError("forward: the forward axis is the up axis")
    forward = forward / np.linalg.norm(forward)
    left = np.cross(up, forward)
    return rm.quat_from_matrix(np.stack([forward, left, up]))


def _option_axis(path, value, field):
    if value is None:
        return None
    try:
        return orient.parse_axis(value, field)
    except ValueError as exc:
        raise _common.fail(path, field, str(exc).split(": ", 1)[1]) from None


def load_bvh(path, scale: float | None = None, name_map: dict[str, str] | None = None, name: str | None = None,
             unit=None, joint_map=None, up=None, forward=None) -> MotionClip:
    """Read a BVH file onto the canonical skeleton (see the module docstring).

    Args:
        unit: ``m``, ``cm``, ``mm``, ``inch``, ``cmu`` or metres per file unit; None: detected.
        scale: metres per file unit (older spelling of ``unit``).
        joint_map: {file joint: canonical body} dict, or a JSON/YAML file holding one (``name_map``: the
            older spelling).
        up, forward: file axes (``"y"``, ``"-z"`` ...) that are up and forward; None: detected.

    Raises:
        MotionFormatError: naming the file, the field and what to pass.
    """
    path = Path(path)
    text = normalize_newlines(_common.read_text(path))
    joints, frame_time, values = parse_text(path, text)
    del text
    frame_count = len(values)
    up_axis = _option_axis(path, up, "up")
    forward_axis = _option_axis(path, forward, "forward")
    mapping, rig, ignored = _map_names(path, joints, joint_map if joint_map is not None else name_map,
                                       "joint_map" if joint_map is not None else "name_map")
    idx = skeleton.body_index

    rest = np.zeros((len(joints), 3))
    for i, j in enumerate(joints):
        rest[i] = j.offset if j.parent < 0 else rest[j.parent] + j.offset
    leg = 0.0
    for s in ("left", "right"):
        for a, b in (("hip", "knee"), ("knee", "ankle")):
            length = np.linalg.norm(rest[mapping[idx(f"{s}_{b}")]] - rest[mapping[idx(f"{s}_{a}")]])
            if length < 1e-9:
                raise _common.fail(path, "HIERARCHY", f"{joints[mapping[idx(f'{s}_{b}')]].name} sits at "
                                                      f"{joints[mapping[idx(f'{s}_{a}')]].name}'s rest position: "
                                                      "the leg has no length")
            leg += 0.5 * length
    check_chains(path, joints, rest, mapping, rig)
    unit_name = None
    if unit is None and scale is not None:
        unit = scale
    if unit is None:
        try:
            unit_name, scale = orient.detect_unit(leg, cmu_rig=bool(rig and rig.startswith("cmu")))
        except ValueError as exc:
            raise _common.fail(path, "unit", f"{exc}; pass the unit (--unit m|cm|mm|inch|<metres per unit>; "
                                             "motion.unit in config)") from None
    else:
        scale = _common.parse_unit(path, unit)
        unit_name = str(unit)
        _common.check_leg_length(path, "unit", leg * scale, f"{leg:g} units x {unit} m per unit; pass the file's "
                                                           "unit, or leave it out to detect it")
    # Every mapped rest joint within MAX_RIG_EXTENT_M of the root (a broken OFFSET far away distorts the rest
    # frame the axes and bone directions come from). Unmapped joints are not used (a long chain of extra
    # joints is still read).
    used = np.array(sorted(set(mapping.values())), dtype=int)
    extent = np.zeros(len(joints))
    extent[used] = np.abs(rest[used] - rest[0]).max(axis=1) * scale
    far = int(np.argmax(extent > _common.MAX_RIG_EXTENT_M))  # the first in hierarchy order: the broken OFFSET
    if extent[far] > _common.MAX_RIG_EXTENT_M:
        raise _common.fail(path, f"HIERARCHY: {joints[far].name} OFFSET",
                           f"the joint rests {float(extent[far]):.4g} m from the root ({unit_name} units); "
                           f"a rig spans at most {_common.MAX_RIG_EXTENT_M:g} m (a broken OFFSET?)")

    # Channel values: rotations within MAX_ANGLE_RAD, root positions within MAX_ROOT_M.
    for j in joints:
        for k, ch in enumerate(j.channels):
            column = values[:, j.channel_start + k]
            if ch.endswith("rotation"):
                limit, what = MAX_ANGLE_DEG, "deg"
            else:
                limit, what = _common.MAX_ROOT_M / scale, "units"
            bad = np.flatnonzero(np.abs(column) > limit)
            if len(bad):
                raise _common.fail(path, f"frames[{bad[0]}, {j.channel_start + k}]",
                                   f"{j.name} {ch} {as_given(float(column[bad[0]]))} {what} is beyond "
                                   f"±{limit:g} {what}")

    # Global rotations of the mapped joints and their ancestors only.
    needed = set()
    for j in mapping.values():
        while j >= 0 and j not in needed:
            needed.add(j)
            j = joints[j].parent
    glob: dict[int, np.ndarray] = {}
    for i in sorted(needed):
        j = joints[i]
        rot_channels = [c for c in j.channels if c.endswith("rotation")]
        angles = np.stack([values[:, j.channel_start + j.channels.index(c)] for c in rot_channels], -1) \
            if rot_channels else np.zeros((frame_count, 0))
        local = _euler_quat("".join(c[0] for c in rot_channels), angles)
        glob[i] = local if j.parent < 0 else rm.quat_mul(glob[j.parent], local)
    root_pos = np.tile(joints[0].offset, (frame_count, 1))
    for k, axis in enumerate("XYZ"):
        if f"{axis}position" in joints[0].channels:
            root_pos[:, k] = values[:, joints[0].channel_start + joints[0].channels.index(f"{axis}position")]
    del values

    # The file's own forward kinematics (its joints' positions, file axes and units): the rest alignment of a
    # rig without a standing rest pose reads it, and the clip keeps it for the change report.
    pos = {}
    for i in sorted(needed):
        p = joints[i].parent
        pos[i] = root_pos if p < 0 else pos[p] + rm.quat_rotate(glob[p], joints[i].offset)
    if rest_stands(rest, mapping):
        alignment = "rest pose"
        frame = rest_frame(path, joints, rest, mapping)
        corrections = rest_corrections(joints, rest, mapping, frame)
    else:
        alignment = "motion"
        corrections = pose_corrections(joints, mapping, glob, pos, leg, path)
        frame = rm.quat_mul(glob[0][0], corrections[0])  # the pelvis in the file's axes at frame 0
    source = np.full((frame_count, skeleton.BODY_COUNT, 3), np.nan, dtype=np.float32)
    for b, j in mapping.items():
        source[:, b] = pos[j]
    del pos
    try:
        to_ours = _file_axes(up_axis, forward_axis, frame)
    except ValueError as exc:
        raise _common.fail(path, "forward", str(exc).split(": ", 1)[1]) from None
    g = np.zeros((frame_count, skeleton.BODY_COUNT, 4))
    rot = np.zeros_like(g)
    for b, spec in enumerate(skeleton.SKELETON):
        if b in mapping:
            g[:, b] = rm.quat_mul(rm.quat_mul(np.broadcast_to(to_ours, (frame_count, 4)), glob[mapping[b]]),
                                  corrections[b])
        else:
            g[:, b] = g[:, spec.parent]
        rot[:, b] = g[:, b] if spec.parent < 0 else rm.quat_mul(rm.quat_conj(g[:, spec.parent]), g[:, b])
    del g, glob
    root = rm.quat_rotate(to_ours, root_pos) * scale
    leg_m = float(leg * scale)
    fps = _common.round_fps(1.0 / frame_time)
    try:
        rot, root, how = orient.orient(rot, root, fps, leg_m,
                                       up=None if up_axis is None else np.array([0.0, 0.0, 1.0]),
                                       forward=None if forward_axis is None else np.array([1.0, 0.0, 0.0]))
    except ValueError as exc:
        raise _common.fail(path, "forward", str(exc).split(": ", 1)[1]) from None
    rot, foot_pitch = orient.flatten_stance_feet(rot, root, fps, leg_m)
    total = rm.quat_mul(how["rotation"], to_ours)
    for b in mapping:
        source[:, b] = rm.quat_rotate(total, source[:, b].astype(np.float64)) * scale
    # The file axes that ended up as our up and forward, for `motion info`.
    axes = orient.describe_axes(rm.quat_mul(how["rotation"], to_ours))
    mapped = set(mapping.values())
    return _common.converted_clip(
        path, name, fps, rot, root, False,
        source_leg_length=leg_m,
        source_format="bvh",
        mapped_joints=[joints[mapping[b]].name for b in sorted(mapping)],
        dropped_joints=[j.name for i, j in enumerate(joints) if i not in mapped],
        metadata={"file": path.name, "scale_m_per_unit": scale, "unit": unit_name, "rig": rig,
                  "joint_map": {skeleton.BODY_NAMES[b]: joints[mapping[b]].name for b in sorted(mapping)},
                  "up": axes["up"], "up_found_by": how["up"], "forward": axes["forward"],
                  "forward_found_by": how["forward"], "foot_pitch_removed_deg": foot_pitch,
                  "rest_alignment": alignment},
        source_pos=source,
    )

