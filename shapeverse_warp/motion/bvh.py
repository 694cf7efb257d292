"""BVH motions to and from the canonical skeleton.

Reading: any Euler channel order per joint (the local rotation is the product of the listed rotation
channels in order, ``R = R_1 R_2 R_3``), per-joint channel counts (position channels are read for the root
only), ``End Site`` blocks, and a unit ``scale`` (metres per file unit; default: centimetres when the legs
are longer than 3 units, else metres).

Joint map: each canonical body is looked up by name (case-insensitive, ``mixamorig:``-style prefixes
stripped) in :data:`NAME_CANDIDATES`, which covers SMPL-named skeletons (``left_hip``...) and CMU/Mixamo
style ones (``Hips``, ``LeftUpLeg``, ``LeftLeg``, ``LeftFoot``, ``LeftToeBase``, ``Spine``, ``LeftArm``...).
``name_map`` ({BVH joint: canonical body}) overrides it. Unmapped BVH joints are folded into the mapped
joints below them: canonical rotations come from BVH *global* rotations, so an unmapped joint's rotation is
carried by its mapped descendants. Canonical bodies the file lacks keep the identity.

Axes: the up axis is the BVH axis closest to the rest spine direction (pelvis -> head), left is the
left-minus-right hip direction; ``v_ours = M v_bvh`` with ``M``'s rows (forward, left, up). Rest pose: the
BVH OFFSET pose is not our T-pose (arms may hang down or form an A-pose): each canonical body whose BVH
bone (joint -> mapped child) is more than 20° from our rest direction gets the rest correction
``A_b`` of :func:`_common.rest_corrections`. Feet keep no correction (both conventions point them forward).
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from shapeverse_warp.body import skeleton
from shapeverse_warp.kernels.reference import math as rm
from shapeverse_warp.motion import _common
from shapeverse_warp.motion.clip import MotionClip

CORRECTION_THRESHOLD_DEG = 20.0
_AXES = {"X": np.array([1.0, 0.0, 0.0]), "Y": np.array([0.0, 1.0, 0.0]), "Z": np.array([0.0, 0.0, 1.0])}
_CHANNELS = {"Xposition", "Yposition", "Zposition", "Xrotation", "Yrotation", "Zrotation"}

NAME_CANDIDATES: dict[str, tuple[str, ...]] = {
    "pelvis": ("pelvis", "hips", "hip", "root"),
    "left_hip": ("left_hip", "leftupleg", "lhipjoint_child", "lfemur", "leftthigh", "l_hip"),
    "left_knee": ("left_knee", "leftleg", "ltibia", "leftshin", "l_knee"),
    "left_ankle": ("left_ankle", "leftfoot", "lfoot", "l_ankle"),
    "left_toe": ("left_toe", "left_foot", "lefttoebase", "lefttoe", "ltoes", "l_toe"),
    "right_hip": ("right_hip", "rightupleg", "rfemur", "rightthigh", "r_hip"),
    "right_knee": ("right_knee", "rightleg", "rtibia", "rightshin", "r_knee"),
    "right_ankle": ("right_ankle", "rightfoot", "rfoot", "r_ankle"),
    "right_toe": ("right_toe", "right_foot", "righttoebase", "righttoe", "rtoes", "r_toe"),
    "spine1": ("spine1", "spine", "lowerback", "abdomen"),
    "spine2": ("spine2", "spine1", "upperback", "chest"),
    "spine3": ("spine3", "spine2", "thorax", "chest2", "upperchest"),
    "neck": ("neck", "lowerneck", "neck1"),
    "head": ("head", "upperneck"),
    "left_collar": ("left_collar", "leftshoulder", "lclavicle", "leftcollar", "l_collar"),
    "left_shoulder": ("left_shoulder", "leftarm", "lhumerus", "leftuparm", "l_shoulder"),
    "left_elbow": ("left_elbow", "leftforearm", "lradius", "leftlowarm", "l_elbow"),
    "left_wrist": ("left_wrist", "lefthand", "lwrist", "lhand", "l_wrist"),
    "right_collar": ("right_collar", "rightshoulder", "rclavicle", "rightcollar", "r_collar"),
    "right_shoulder": ("right_shoulder", "rightarm", "rhumerus", "rightuparm", "r_shoulder"),
    "right_elbow": ("right_elbow", "rightforearm", "rradius", "rightlowarm", "r_elbow"),
    "right_wrist": ("right_wrist", "righthand", "rwrist", "rhand", "r_wrist"),
}
"""Canonical body -> BVH joint names (lower case, prefix stripped), first match wins."""


@dataclass
class _Joint:
    name: str
    parent: int
    offset: np.ndarray
    channels: list[str] = field(default_factory=list)
    channel_start: int = 0
    end_offset: np.ndarray | None = None


def _normalize_name(name: str) -> str:
    return re.sub(r"^.*[:|]", "", name).lower()


def _parse(path: Path, text: str):
    tokens = []
    for line_no, line in enumerate(text.splitlines(), start=1):
        for tok in line.split():
            tokens.append((tok, line_no))
    pos = 0

    def take(expect=None):
        nonlocal pos
        if pos >= len(tokens):
            raise _common.fail(path, "end of file", f"expected {expect or 'more data'}; truncated file?")
        tok, line = tokens[pos]
        pos += 1
        if expect is not None and tok != expect:
            raise _common.fail(path, f"line {line}", f"expected {expect!r}, got {tok!r}")
        return tok, line

    def number(what):
        tok, line = take()
        try:
            return float(tok)
        except ValueError:
            raise _common.fail(path, f"line {line}", f"{what}: non-numeric value {tok!r}") from None

    take("HIERARCHY")
    joints: list[_Joint] = []
    channel_count = 0

    def parse_joint(parent):
        nonlocal channel_count
        name, _ = take()
        take("{")
        take("OFFSET")
        offset = np.array([number(f"{name} OFFSET") for _ in range(3)])
        joint = _Joint(name, parent, offset)
        index = len(joints)
        joints.append(joint)
        tok, line = take()
        if tok == "CHANNELS":
            count_tok, line = take()
            if not count_tok.isdigit() or int(count_tok) not in (0, 1, 2, 3, 6):
                raise _common.fail(path, f"line {line}", f"joint {name!r}: bad channel count {count_tok!r}")
            for _ in range(int(count_tok)):
                ch, line = take()
                if ch not in _CHANNELS:
                    raise _common.fail(path, f"line {line}", f"joint {name!r}: unknown channel name {ch!r}")
                joint.channels.append(ch)
            joint.channel_start = channel_count
            channel_count += len(joint.channels)
            tok, line = take()
        while tok != "}":
            if tok == "JOINT":
                parse_joint(index)
            elif tok == "End":
                take("Site")
                take("{")
                take("OFFSET")
                joint.end_offset = np.array([number(f"{name} End Site OFFSET") for _ in range(3)])
                take("}")
            else:
                raise _common.fail(path, f"line {line}", f"unexpected {tok!r} in joint {name!r}")
            tok, line = take()

    take("ROOT")
    parse_joint(-1)
    take("MOTION")
    take("Frames:")
    frames_tok, line = take()
    if not frames_tok.isdigit():
        raise _common.fail(path, f"line {line}", f"Frames: non-numeric value {frames_tok!r}")
    frame_count = int(frames_tok)
    if frame_count == 0:
        raise _common.fail(path, "Frames", "zero frames")
    take("Frame")
    take("Time:")
    frame_time = number("Frame Time")
    if not frame_time > 0.0:
        raise _common.fail(path, "Frame Time", f"must be positive, got {frame_time}")
    values = np.empty((frame_count, channel_count))
    for f in range(frame_count):
        for c in range(channel_count):
            if pos >= len(tokens):
                raise _common.fail(path, f"frame {f}", f"expected {channel_count} values, file ends after {c}; "
                                                      "truncated file?")
            values[f, c] = number(f"frame {f} channel {c}")
    if pos != len(tokens):
        raise _common.fail(path, f"line {tokens[pos][1]}", f"{len(tokens) - pos} values after the last frame "
                                                           f"(each frame has {channel_count} channels)")
    _common.check_finite(path, "frames", values)
    return joints, frame_time, values


def _euler_quat(order: str, angles_deg: np.ndarray) -> np.ndarray:
    """Product ``R_1 R_2 R_3`` of rotations about the axes in ``order`` (e.g. "ZXY"), angles (F, 3) [deg]."""
    q = np.zeros((angles_deg.shape[0], 4))
    q[:, 3] = 1.0
    for k, axis in enumerate(order):
        q = rm.quat_mul(q, rm.quat_from_axis_angle(np.broadcast_to(_AXES[axis], (len(q), 3)),
                                                   np.radians(angles_deg[:, k])))
    return q


def _map_names(path, joints, name_map):
    by_name = {_normalize_name(j.name): i for i, j in enumerate(joints)}
    mapping: dict[int, int] = {}
    used = set()
    if name_map:
        for bvh_name, body in name_map.items():
            if body not in skeleton.BODY_NAMES:
                raise _common.fail(path, f"name_map[{bvh_name!r}]", f"unknown canonical body {body!r}")
            key = _normalize_name(bvh_name)
            if key not in by_name:
                raise _common.fail(path, f"name_map[{bvh_name!r}]", "unknown joint name in the file")
            mapping[skeleton.body_index(body)] = by_name[key]
            used.add(by_name[key])
    for b, body in enumerate(skeleton.BODY_NAMES):
        if b in mapping:
            continue
        for cand in NAME_CANDIDATES[body]:
            j = by_name.get(cand)
            if j is not None and j not in used:
                mapping[b] = j
                used.add(j)
                break
    required = ["pelvis", "left_hip", "left_knee", "left_ankle", "right_hip", "right_knee", "right_ankle"]
    missing = [n for n in required if skeleton.body_index(n) not in mapping]
    if missing:
        names = ", ".join(j.name for j in joints)
        raise _common.fail(path, "HIERARCHY", f"unknown joint names: no joint found for {', '.join(missing)} "
                                              f"(joints: {names}); pass name_map")
    if mapping[0] != 0:
        raise _common.fail(path, "ROOT", f"the root joint {joints[0].name!r} must map to the pelvis")
    return mapping


def load_bvh(path, scale: float | None = None, name_map: dict[str, str] | None = None,
             name: str | None = None) -> MotionClip:
    """Read a BVH file onto the canonical skeleton (see the module docstring)."""
    path = Path(path)
    try:
        text = path.read_text()
    except UnicodeDecodeError:
        raise _common.fail(path, "content", "not a text file") from None
    joints, frame_time, values = _parse(path, text)
    frame_count = len(values)
    mapping = _map_names(path, joints, name_map)

    rest = np.zeros((len(joints), 3))
    glob = np.zeros((frame_count, len(joints), 4))
    root_pos = np.tile(joints[0].offset, (frame_count, 1))
    for i, j in enumerate(joints):
        rest[i] = j.offset if j.parent < 0 else rest[j.parent] + j.offset
        rot_channels = [c for c in j.channels if c.endswith("rotation")]
        angles = np.stack([values[:, j.channel_start + j.channels.index(c)] for c in rot_channels], -1) \
            if rot_channels else np.zeros((frame_count, 0))
        local = _euler_quat("".join(c[0] for c in rot_channels), angles)
        glob[:, i] = local if j.parent < 0 else rm.quat_mul(glob[:, j.parent], local)
        if j.parent < 0:
            for k, axis in enumerate("XYZ"):
                if f"{axis}position" in j.channels:
                    root_pos[:, k] = values[:, j.channel_start + j.channels.index(f"{axis}position")]

    # Axes from the rest pose: up along the spine, left from the hips.
    idx = skeleton.body_index
    top = mapping.get(idx("head"), mapping.get(idx("neck"), mapping.get(idx("spine3"), mapping.get(idx("spine1")))))
    if top is None:
        raise _common.fail(path, "HIERARCHY", "no spine, neck or head joint to find the up axis")
    up_raw = rest[top] - rest[0]
    up = np.zeros(3)
    up[np.argmax(np.abs(up_raw))] = np.sign(up_raw[np.argmax(np.abs(up_raw))])
    left = rest[mapping[idx("left_hip")]] - rest[mapping[idx("right_hip")]]
    left = left - up * np.dot(left, up)
    left /= np.linalg.norm(left)
    axes = np.stack([np.cross(left, up), left, up])  # rows: forward, left, up in BVH coordinates
    to_ours = rm.quat_from_matrix(axes)

    leg = 0.5 * sum(np.linalg.norm(rest[mapping[idx(f"{s}_{a}")]] - rest[mapping[idx(f"{s}_{b}")]])
                    for s in ("left", "right") for a, b in (("hip", "knee"), ("knee", "ankle")))
    if scale is None:
        scale = 0.01 if leg > 3.0 else 1.0

    # Rest bone directions per canonical body (joint -> first mapped canonical child), in our axes.
    source_dirs = skeleton.rest_directions().astype(np.float64)
    for b in range(skeleton.BODY_COUNT):
        if b not in mapping or skeleton.SKELETON[b].name.endswith(("ankle", "toe")) or b == 0:
            continue
        kids = [c for c in skeleton.children(b) if c in mapping]
        if len(kids) == 1:
            bone = rest[mapping[kids[0]]] - rest[mapping[b]]
        elif not kids and joints[mapping[b]].end_offset is not None:
            bone = joints[mapping[b]].end_offset
        else:
            continue
        d = rm.quat_rotate(to_ours, bone)
        if np.linalg.norm(d) < 1e-9:
            continue
        d /= np.linalg.norm(d)
        angle = np.degrees(np.arccos(np.clip(np.dot(d, source_dirs[b]), -1.0, 1.0)))
        if angle > CORRECTION_THRESHOLD_DEG:
            source_dirs[b] = d
    corrections = _common.rest_corrections(source_dirs)

    # Global rotations in our axes, rest-corrected; missing bodies follow their parent.
    g = np.zeros((frame_count, skeleton.BODY_COUNT, 4))
    rot = np.zeros_like(g)
    for b, spec in enumerate(skeleton.SKELETON):
        if b in mapping:
            g[:, b] = rm.quat_mul(_common.conjugate(glob[:, mapping[b]], to_ours), corrections[b])
        else:
            g[:, b] = g[:, spec.parent]
        rot[:, b] = g[:, b] if spec.parent < 0 else rm.quat_mul(rm.quat_conj(g[:, spec.parent]), g[:, b])
    root = rm.quat_rotate(to_ours, root_pos) * scale
    mapped = {mapping[b] for b in mapping}
    return MotionClip(
        name=name or path.stem,
        fps=1.0 / frame_time,
        joint_rot=rot,
        root_pos=root,
        loop=False,
        source_leg_length=float(leg * scale),
        source_format="bvh",
        mapped_joints=[joints[mapping[b]].name for b in sorted(mapping)],
        dropped_joints=[j.name for i, j in enumerate(joints) if i not in mapped],
        metadata={"file": path.name, "scale_m_per_unit": scale},
    )


def _euler_zxy_deg(q: np.ndarray) -> np.ndarray:
    """Angles (F, 3) [deg] with ``R = R_z(a) R_x(b) R_y(c)``."""
    m = rm.quat_to_matrix(q)
    b = np.arcsin(np.clip(m[:, 2, 1], -1.0, 1.0))
    c = np.arctan2(-m[:, 2, 0], m[:, 2, 2])
    a = np.arctan2(-m[:, 0, 1], m[:, 1, 1])
    return np.degrees(np.stack([a, b, c], -1))


def write_bvh(clip: MotionClip, path, joint_offset: np.ndarray, units_per_m: float = 100.0,
              rest_directions: np.ndarray | None = None) -> None:
    """Write a clip as BVH on the canonical skeleton (SMPL body names, ZXY channels, Z up), atomic.

    Args:
        joint_offset: joint offsets of the character [m], shape (B, 3) (e.g. ``BodyBatch.joint_offset[i]``).
        units_per_m: file units per metre (100: centimetres).
        rest_directions: optional bone directions of the file's rest pose (B, 3); offsets of every body's
            children are turned from our T-pose directions onto them and the rotations compensated, so the
            file's OFFSET pose differs from the T-pose (e.g. arms down) while the motion is the same.
    """
    from shapeverse_warp.io.atomic import atomic_output

    rot = clip.joint_rot
    corr = None
    offsets = np.asarray(joint_offset, dtype=np.float64).copy()
    if rest_directions is not None:
        corr = _common.rest_corrections(np.asarray(rest_directions, dtype=np.float64))
        rot = _common.undo_rest_corrections(rot, corr)
        for b, spec in enumerate(skeleton.SKELETON):
            if spec.parent >= 0:
                # At the file's rest pose our parent body is turned by its correction A_p: its children's
                # joints sit at A_p offset (bone frames are world-aligned at rest in BVH).
                offsets[b] = rm.quat_rotate(corr[spec.parent], offsets[b])
    lines = ["HIERARCHY"]

    def emit(b, depth):
        pad = "  " * depth
        spec = skeleton.SKELETON[b]
        head = "ROOT" if spec.parent < 0 else "JOINT"
        off = offsets[b] * units_per_m if spec.parent >= 0 else clip.root_pos[0] * 0.0
        lines.append(f"{pad}{head} {spec.name}")
        lines.append(f"{pad}{{")
        lines.append(f"{pad}  OFFSET {off[0]:.6f} {off[1]:.6f} {off[2]:.6f}")
        if spec.parent < 0:
            lines.append(f"{pad}  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation")
        else:
            lines.append(f"{pad}  CHANNELS 3 Zrotation Xrotation Yrotation")
        kids = skeleton.children(b)
        for c in kids:
            emit(c, depth + 1)
        if not kids:
            end = skeleton.rest_directions()[b] * 0.05 * units_per_m
            if rest_directions is not None:
                end = rm.quat_rotate(corr[b], end)
            lines.append(f"{pad}  End Site")
            lines.append(f"{pad}  {{")
            lines.append(f"{pad}    OFFSET {end[0]:.6f} {end[1]:.6f} {end[2]:.6f}")
            lines.append(f"{pad}  }}")
        lines.append(f"{pad}}}")

    emit(0, 0)
    order = []

    def walk(b):
        order.append(b)
        for c in skeleton.children(b):
            walk(c)

    walk(0)
    lines += ["MOTION", f"Frames: {clip.frame_count}", f"Frame Time: {1.0 / clip.fps:.12g}"]
    columns = []
    for b in order:
        if b == 0:
            columns.append(clip.root_pos * units_per_m)
        columns.append(_euler_zxy_deg(rot[:, b]))
    table = np.concatenate(columns, axis=1)
    lines += [" ".join(f"{v:.6f}" for v in row) for row in table]
    with atomic_output(path) as tmp:
        tmp.write_text("\n".join(lines) + "\n")

