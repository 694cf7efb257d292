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
  more than 20° (:data:`REST_TOLERANCE_DEG`; thigh and shank: 12°, :data:`LEG_REST_TOLERANCE_DEG`; closer bones
  are the T-pose: ``Δ_b = 1``). Bones within 150° turn
  by the shortest arc; beyond that (anti-parallel), first by 180° about the rig's side axis (up for arm
  bones), so no axis is arbitrary. A body without a bone in the file takes its parent's correction.
  Body ``b``'s world rotation is ``C G_j E_b`` (``G_j``: the file joint's global rotation, ``C``: file
  axes -> ours). Finally each ankle gets a constant pitch that makes its foot flat in stance
  (:func:`shapeverse_warp.motion.orient.flatten_stance_feet`).
"""

from __future__ import annotations

import re
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from shapeverse_warp import maths as rm
from shapeverse_warp.body import skeleton
from shapeverse_warp.errors import MotionFormatError, as_given
from shapeverse_warp.motion import _common, orient, rigs
from shapeverse_warp.motion.clip import MotionClip

_AXES = {"X": np.array([1.0, 0.0, 0.0]), "Y": np.array([0.0, 1.0, 0.0]), "Z": np.array([0.0, 0.0, 1.0])}
_CHANNELS = {"Xposition", "Yposition", "Zposition", "Xrotation", "Yrotation", "Zrotation"}
_KEYWORDS = {"JOINT", "End", "}", "{", "OFFSET", "CHANNELS", "ROOT", "MOTION", "Site"}
"""Tokens of the hierarchy that end a joint's channel list: one of them where a channel name is due means the
CHANNELS count is larger than the names listed."""
ANTIPARALLEL_DEG = 150.0
"""Rest bones further than this from our T-pose direction turn by 180° about a fixed axis first."""
REST_TOLERANCE_DEG = 20.0
"""Rest bones within this angle of our T-pose direction (in the rig's rest frame) count as the T-pose:
bone geometry differs between rigs (a neck leaning forward, knees in front of the hip-ankle line); only a
different rest pose (A-pose, arms down, feet along the shins) is corrected."""
LEG_REST_TOLERANCE_DEG = 12.0
"""The same for the thigh and the shank (hip and knee bodies). CMU's legs rest splayed 20° outward (thigh and
shank at 19.98° from vertical in the cgspeed BVH conversions), just inside the general tolerance: taken as the
T-pose, every retargeted thigh came out 20° adducted (the feet crossed under the pelvis and the stance foot
left the ground early). Leg bone geometry stays well below 12° (our bodies' thighs and shanks lie within 8°
of the T-pose directions: the knee ahead of the hip–ankle line, the fitted legs' splay)."""
MAX_ANGLE_DEG = float(np.degrees(_common.MAX_ANGLE_RAD))
JOINT_MAP_HINT = ("pass a joint map {file joint: canonical body} as a JSON/YAML file (--joint-map FILE; "
                  "motion.joint_map in config)")
_LIST_LIMIT = 40


@dataclass
class _Joint:
    name: str
    parent: int
    offset: np.ndarray
    channels: list[str] = field(default_factory=list)
    channel_start: int = 0
    end_offset: np.ndarray | None = None
    children: list[int] = field(default_factory=list)


def _names(names: list[str]) -> str:
    shown = ", ".join(names[:_LIST_LIMIT])
    return shown + (f", ... ({len(names) - _LIST_LIMIT} more)" if len(names) > _LIST_LIMIT else "")


def _parse_hierarchy(path: Path, text: str):
    """Joints (parents before children) and the channel count, parsed with an explicit stack."""
    tokens = [(tok, line_no) for line_no, line in enumerate(text.splitlines(), start=1) for tok in line.split()]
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

    def number(what, limit=None):
        tok, line = take()
        try:
            value = float(tok)
        except ValueError:
            raise _common.fail(path, f"line {line}", f"{what}: non-numeric value {tok!r}") from None
        if not np.isfinite(value):
            raise _common.fail(path, f"line {line}", f"{what}: value {tok!r} is not finite")
        if limit is not None and abs(value) > limit:
            raise _common.fail(path, f"line {line}", f"{what}: {tok} is beyond ±{limit:g} file units; no rig is "
                                                     "that large in any unit (a broken OFFSET?)")
        return value

    def offset(what):
        return np.array([number(what, _common.MAX_OFFSET_UNITS) for _ in range(3)])

    take("HIERARCHY")
    take("ROOT")
    joints: list[_Joint] = []
    channel_count = 0
    stack: list[int] = []  # open joints
    parent = -1
    while True:
        name, line = take()
        if name == "{":
            raise _common.fail(path, f"line {line}", "joint without a name")
        take("{")
        take("OFFSET")
        joint = _Joint(name, parent, offset(f"{name} OFFSET"))
        index = len(joints)
        joints.append(joint)
        if parent >= 0:
            joints[parent].children.append(index)
        stack.append(index)
        tok, line = take()
        if tok == "CHANNELS":
            count_tok, line = take()
            if not count_tok.isdigit() or int(count_tok) not in (0, 1, 2, 3, 6):
                raise _common.fail(path, f"line {line}", f"joint {name!r}: bad channel count {count_tok!r}")
            count = int(count_tok)
            for _ in range(count):
                ch, line = take()
                if ch not in _CHANNELS:
                    if ch in _KEYWORDS:
                        listed = " ".join(joint.channels) or "none"
                        raise _common.fail(path, f"line {line}", f"joint {name!r}: CHANNELS {count} but "
                                                                 f"{len(joint.channels)} channel names ({listed}) "
                                                                 f"before {ch!r}; give {count} names or the "
                                                                 "right count")
                    raise _common.fail(path, f"line {line}", f"joint {name!r}: unknown channel name {ch!r}")
                if ch in joint.channels:
                    raise _common.fail(path, f"line {line}", f"joint {name!r}: channel {ch} given twice (CHANNELS "
                                                             f"{count} {' '.join(joint.channels + [ch])}); each "
                                                             "axis takes at most one rotation and one position "
                                                             "channel")
                joint.channels.append(ch)
            joint.channel_start = channel_count
            channel_count += len(joint.channels)
            tok, line = take()
        # Inside the open joint: End Site blocks, closing braces, or the next JOINT.
        while True:
            current = joints[stack[-1]]
            if tok == "JOINT":
                parent = stack[-1]
                break
            if tok == "End":
                take("Site")
                take("{")
                take("OFFSET")
                current.end_offset = offset(f"{current.name} End Site OFFSET")
                take("}")
            elif tok == "}":
                stack.pop()
                if not stack:
                    return joints, channel_count
            else:
                raise _common.fail(path, f"line {line}", f"unexpected {tok!r} in joint {current.name!r}")
            tok, line = take()


_MOTION = re.compile(r"^[ \t]*MOTION\b", re.MULTILINE)
_HEADER = re.compile(r"\s*Frames:\s*(\S+)\s+Frame\s+Time:\s*(\S+)[^\n]*\n?")


def _scan_error(path: Path, data: str, first_line: int, channel_count: int):
    """The first non-numeric token of the frame block (slow path, only on error)."""
    index = 0
    for line_no, line in enumerate(data.splitlines(), start=first_line):
        for tok in line.split():
            try:
                float(tok)
            except ValueError:
                f, c = divmod(index, channel_count)
                return _common.fail(path, f"line {line_no}", f"frame {f} channel {c}: non-numeric value {tok!r}")
            index += 1
    return _common.fail(path, "frames", "unreadable frame data")


def _parse(path: Path, text: str):
    """(joints, frame time [s], values (F, C)) of a BVH text."""
    match = _MOTION.search(text)
    hierarchy = text[: match.start()] if match else text
    joints, channel_count = _parse_hierarchy(path, hierarchy)
    if match is None:
        raise _common.fail(path, "MOTION", "missing section after the hierarchy; truncated file?")
    header = _HEADER.match(text, match.end())
    line = text.count("\n", 0, match.start()) + 2
    if header is None:
        raise _common.fail(path, f"line {line}", "expected 'Frames: N' and 'Frame Time: T' after MOTION")
    frames_tok, time_tok = header.group(1), header.group(2)
    if not frames_tok.isdigit():
        raise _common.fail(path, f"line {line}", f"Frames: non-numeric value {frames_tok!r}")
    frame_count = int(frames_tok)
    if frame_count == 0:
        raise _common.fail(path, "Frames", "zero frames")
    try:
        frame_time = float(time_tok)
    except ValueError:
        raise _common.fail(path, f"line {line + 1}", f"Frame Time: non-numeric value {time_tok!r}") from None
    if not (np.isfinite(frame_time) and frame_time > 0.0):
        raise _common.fail(path, "Frame Time", f"must be positive, got {time_tok}")
    _common.check_fps(path, "Frame Time", 1.0 / frame_time, given=f"{time_tok} s")
    data = text[header.end():]
    first_line = text.count("\n", 0, header.end()) + 1
    # Every value takes at least two bytes (a digit and a separator): a header may not claim more.
    if frame_count * max(channel_count, 1) > len(data) // 2 + 1:
        raise _common.fail(path, "Frames", f"{frame_count} frames of {channel_count} channels cannot fit in the "
                                           f"{len(data)} bytes after the header; truncated file or wrong count?")
    if channel_count == 0:
        values = np.zeros((frame_count, 0))
        if data.split():
            raise _common.fail(path, f"line {first_line}", "values after the header but the joints have no channels")
    else:
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                flat = np.fromstring(data, dtype=np.float64, sep=" ")
        except ValueError:
            raise _scan_error(path, data, first_line, channel_count) from None
        expected = frame_count * channel_count
        if flat.size < expected:
            f, c = divmod(flat.size, channel_count)
            raise _common.fail(path, f"frame {f}", f"expected {channel_count} values, file ends after {c}; "
                                                  "truncated file?")
        if flat.size > expected:
            raise _common.fail(path, "frames", f"{flat.size - expected} values after the last frame (the header "
                                               f"says {frame_count} frames of {channel_count} channels)")
        values = flat.reshape(frame_count, channel_count)
        del flat
    _common.check_finite(path, "frames", values)
    return joints, frame_time, values


def normalize_newlines(text: str) -> str:
    """CR LF (Windows) and lone CR (classic Mac OS) line ends as LF, so that line numbers in messages and the
    ``MOTION`` / ``Frames:`` lines are found alike whatever the file's line ends (a CR-only file has no LF at
    all). Copies the text only when it holds a CR."""
    if "\r" not in text:
        return text
    return text.replace("\r\n", "\n").replace("\r", "\n")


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


CHAINS = (("hip", "knee", "ankle"), ("shoulder", "elbow", "wrist"))
"""Limb chains whose file joints must keep the skeleton's order (each below the one before it in the file's
hierarchy); the leg's must also run downward at rest."""


def check_chains(path, joints, rest, mapping, rig=None) -> None:
    """The joint map's limbs are chains of the file: each side's knee joint lies below (is a descendant of) its
    hip joint and the ankle below the knee, the same for shoulder, elbow and wrist; at rest the knee is below
    the hip and the ankle below the knee (along the hips-to-ankles direction). A map that swaps a leg's joints
    (thigh and shin) is refused naming both, instead of a retarget with a 150° knee and a foot in the air.

    Raises:
        MotionFormatError: naming the map entries (``joint_map[...]``) at fault.
    """
    idx = skeleton.body_index
    where = f"{rig}" if rig else "joint map"

    def ancestors(j):
        seen = set()
        while j >= 0:
            j = joints[j].parent
            seen.add(j)
        return seen

    def label(body):
        return f"{body} {joints[mapping[idx(body)]].name!r}"

    for chain in CHAINS:
        for side in ("left", "right"):
            bodies = [f"{side}_{part}" for part in chain if idx(f"{side}_{part}") in mapping]
            for upper, lower in zip(bodies, bodies[1:]):
                if mapping[idx(upper)] not in ancestors(mapping[idx(lower)]):
                    raise _common.fail(path, f"joint map ({where})",
                                       f"{label(lower)} is not below {label(upper)} in the file's hierarchy; a "
                                       f"limb runs {' -> '.join(chain)} from the body outwards (swapped joints?)")
    hips = 0.5 * (rest[mapping[idx("left_hip")]] + rest[mapping[idx("right_hip")]])
    ankles = 0.5 * (rest[mapping[idx("left_ankle")]] + rest[mapping[idx("right_ankle")]])
    up = hips - ankles
    if np.linalg.norm(up) < 1e-12:
        return  # the leg-length check names the coincident joints
    up = up / np.linalg.norm(up)
    for side in ("left", "right"):
        chain = [f"{side}_{part}" for part in ("hip", "knee", "ankle")]
        for upper, lower in zip(chain, chain[1:]):
            drop = float((rest[mapping[idx(upper)]] - rest[mapping[idx(lower)]]) @ up)
            if drop <= 0.0:
                raise _common.fail(path, f"joint map ({where})",
                                   f"at rest {label(lower)} is not below {label(upper)} (the legs run hip -> "
                                   "knee -> ankle downward at rest; swapped joints or a broken OFFSET?)")


def _unit_vector(path, v, what):
    n = np.linalg.norm(v)
    if n < 1e-9:
        raise _common.fail(path, "HIERARCHY", what)
    return v / n


def _rest_frame(path, joints, rest, mapping):
    """Rotation (quaternion) of the rig's rest frame: ours-body axes -> file axes (legs down, hips left)."""
    idx = skeleton.body_index
    j = {name: mapping[idx(name)] for name in rigs.REQUIRED_BODIES}
    hips = 0.5 * (rest[j["left_hip"]] + rest[j["right_hip"]])
    ankles = 0.5 * (rest[j["left_ankle"]] + rest[j["right_ankle"]])
    up = _unit_vector(path, hips - ankles, "the hips and ankles coincide at rest: the legs have no length")
    left = None
    for part in ("hip", "knee", "ankle"):
        a, b = j[f"left_{part}"], j[f"right_{part}"]
        d = rest[a] - rest[b]
        d = d - up * (d @ up)
        if np.linalg.norm(d) > 1e-3 * np.linalg.norm(hips - ankles):
            left = d / np.linalg.norm(d)
            break
    if left is None:
        raise _common.fail(path, "HIERARCHY", f"{joints[j['left_hip']].name} and {joints[j['right_hip']].name} "
                                              "(and the knees and ankles) have the same rest position: left and "
                                              "right cannot be told apart; the rig's OFFSETs are broken")
    # Rigs rest with their legs along an axis (the hip-ankle line leans a few degrees with the knee's
    # geometry): a frame within REST_TOLERANCE_DEG of an axis-aligned one is that one.
    snap_up, snap_left = orient.parse_axis(orient.axis_name(up)), orient.parse_axis(orient.axis_name(left))
    if abs(snap_up @ snap_left) < 0.5 and min(up @ snap_up, left @ snap_left) > np.cos(np.radians(REST_TOLERANCE_DEG)):
        up, left = snap_up, snap_left
    forward = np.cross(left, up)
    return rm.quat_from_matrix(np.stack([forward, left, up], axis=1))


def _bone(joints, rest, mapping, b):
    """The file's rest bone of canonical body ``b`` (file units, file axes), or None."""
    j = mapping[b]
    child = {"spine3": "neck", "left_ankle": "left_toe", "right_ankle": "right_toe", "pelvis": None}.get(
        skeleton.BODY_NAMES[b], "")
    if child == "":
        kids = skeleton.children(b)
        child = skeleton.BODY_NAMES[kids[0]] if len(kids) == 1 else None
    if child is not None and skeleton.body_index(child) in mapping:
        bone = rest[mapping[skeleton.body_index(child)]] - rest[j]
    elif skeleton.BODY_NAMES[b] == "pelvis" or (child is not None and skeleton.children(b)):
        return None  # the mapped child is missing: its position is unknown
    elif len(joints[j].children) == 1:
        bone = joints[joints[j].children[0]].offset
    elif joints[j].end_offset is not None:
        bone = joints[j].end_offset
    else:
        return None
    return bone if np.linalg.norm(bone) > 1e-9 else None


def _nominal_bone_directions() -> np.ndarray:
    """Our T-pose bone direction per body; the ankle's points at the toe joint (forward and down)."""
    dirs = skeleton.rest_directions().astype(np.float64)
    for side in ("left", "right"):
        toe = orient.NOMINAL_OFFSETS[skeleton.body_index(f"{side}_toe")]
        dirs[skeleton.body_index(f"{side}_ankle")] = toe / np.linalg.norm(toe)
    return dirs


def rest_corrections(joints, rest, mapping, frame) -> np.ndarray:
    """``E_b`` (B, 4), ours-body axes -> the file joint's rest frame (see the module docstring)."""
    dirs = _nominal_bone_directions()
    out = np.zeros((skeleton.BODY_COUNT, 4))
    for b, spec in enumerate(skeleton.SKELETON):
        if b == 0:
            out[b] = frame
            continue
        inherited = out[spec.parent]
        if b not in mapping:
            out[b] = inherited
            continue
        bone = _bone(joints, rest, mapping, b)
        if bone is None:
            out[b] = inherited
            continue
        r = bone / np.linalg.norm(bone)
        a = rm.quat_rotate(frame, dirs[b])
        pre = np.array([0.0, 0.0, 0.0, 1.0])
        angle = np.degrees(np.arccos(np.clip(a @ r, -1.0, 1.0)))
        leg = skeleton.BODY_NAMES[b].endswith(("_hip", "_knee"))
        if angle <= (LEG_REST_TOLERANCE_DEG if leg else REST_TOLERANCE_DEG):
            out[b] = frame
            continue
        if angle > ANTIPARALLEL_DEG:
            side = np.array([0.0, 1.0, 0.0]) if abs(dirs[b][1]) < 0.9 else np.array([0.0, 0.0, 1.0])
            pre = rm.quat_from_axis_angle(rm.quat_rotate(frame, side), np.pi)
            a = rm.quat_rotate(pre, a)
        out[b] = rm.quat_mul(rm.quat_mul(_common.minimal_rotation(a, r), pre), frame)
    return out


POSE_HINGES = {"hip": ("hip", "knee", "ankle", "knee"), "knee": ("hip", "knee", "ankle", "knee"),
               "shoulder": ("shoulder", "elbow", "wrist", "elbow"), "elbow": ("shoulder", "elbow", "wrist", "elbow")}
"""Bodies whose twist comes from a hinge the motion bends: part -> (upper, middle, lower joint, hinge body)."""
MIN_HINGE_BEND = 0.1
"""Mean sine of the bend below which a hinge's axis is not taken from the motion (a limb held straight)."""


def rest_stands(rest, mapping) -> bool:
    """Whether the file's OFFSET pose (all rotations zero) is a standing pose: the trunk (root -> the highest
    mapped spine, neck or head joint) points along the legs' up (mid-hips - mid-ankles). LAFAN1's OFFSET
    pose is a straight line along +X, the legs folded onto the trunk: no body frame can come from it."""
    idx = skeleton.body_index
    hips = 0.5 * (rest[mapping[idx("left_hip")]] + rest[mapping[idx("right_hip")]])
    ankles = 0.5 * (rest[mapping[idx("left_ankle")]] + rest[mapping[idx("right_ankle")]])
    for name in ("head", "neck", "spine3", "spine2", "spine1"):
        if idx(name) in mapping:
            trunk = rest[mapping[idx(name)]] - rest[mapping[0]]
            if np.linalg.norm(trunk) > 1e-9:
                return float(trunk @ (hips - ankles)) > 0.0
    return True


def _two_vector(a, b, u, v) -> np.ndarray:
    """The rotation taking ``a`` exactly onto ``u`` and ``b`` (its part normal to ``a``) onto ``v``'s part
    normal to ``u`` (unit quaternion)."""
    def basis(x, y):
        x = x / np.linalg.norm(x)
        y = y - (y @ x) * x
        y = y / np.linalg.norm(y)
        return np.stack([x, y, np.cross(x, y)], axis=1)

    return rm.quat_from_matrix(basis(u, v) @ basis(a, b).T)


def _mean_quat(q: np.ndarray) -> np.ndarray:
    """Chordal mean of unit quaternions (F, 4) (signs aligned with the first)."""
    q = np.where((q @ q[0] < 0.0)[:, None], -q, q)
    m = q.sum(axis=0)
    return m / np.linalg.norm(m)


def pose_corrections(joints, mapping, glob, pos, leg, path="<bvh>") -> np.ndarray:
    """``E_b`` (B, 4) for rigs whose OFFSET pose is no pose (:func:`rest_stands` false), from the motion.

    Every mapped body's bone (joint -> mapped child, else its only child or End Site), seen in the file
    joint's local frame, becomes our T-pose bone direction: the segment lies along the actor's. The twist
    about it comes from the motion: thighs and shanks take the knee's hinge (the normal of the hip, knee and
    ankle joints' plane, bending forward; upper arms and forearms the elbow's), the pelvis its right hip ->
    left hip line (our +Y) and its spine (root -> the first trunk joint away from it: our +Z), and every
    other body the twist that makes its mean local rotation twist-free (a body without a bone: its mean
    local rotation the identity).

    Args:
        glob: {file joint: global rotations (F, 4)} of the mapped joints and their ancestors.
        pos: {file joint: positions (F, 3)} [file units], the same joints.
        leg: leg length [file units].
        path: the file, named in errors.

    Raises:
        MotionFormatError: the hips coincide in every frame (left and right cannot be told apart).
    """
    idx = skeleton.body_index
    dirs = _nominal_bone_directions()
    axes = skeleton.joint_axes().astype(np.float64)
    out = np.zeros((skeleton.BODY_COUNT, 4))
    owner = np.zeros(skeleton.BODY_COUNT, dtype=int)  # the file joint whose rotation drives each body

    def local(j, v):
        """Vectors (F, 3) in joint j's local frame, summed over the frames."""
        return rm.quat_rotate_inv(glob[j], v).sum(axis=0)

    root = mapping[0]
    left = local(root, pos[mapping[idx("left_hip")]] - pos[mapping[idx("right_hip")]])
    if np.linalg.norm(left) < 1e-3 * leg * len(pos[root]):
        raise _common.fail(path, "HIERARCHY", f"{joints[mapping[idx('left_hip')]].name} and "
                                              f"{joints[mapping[idx('right_hip')]].name} are at the same place in "
                                              "every frame: left and right cannot be told apart")
    up = None
    for name in ("spine1", "spine2", "spine3", "neck", "head"):  # the first trunk joint away from the root
        if idx(name) in mapping:
            v = local(root, pos[mapping[idx(name)]] - pos[root])
            if np.linalg.norm(v) > 0.05 * leg * len(pos[root]):
                up = v
                break
    if up is None:  # no trunk joint: the legs' up
        ankles = pos[mapping[idx("left_ankle")]] + pos[mapping[idx("right_ankle")]]
        up = local(root, 2.0 * pos[root] - ankles)
    out[0] = _two_vector(np.array([0.0, 1.0, 0.0]), dirs[0], left, up)
    owner[0] = root
    for b, spec in enumerate(skeleton.SKELETON):
        if b == 0:
            continue
        p = spec.parent
        if b not in mapping:
            out[b], owner[b] = out[p], owner[p]
            continue
        j = mapping[b]
        owner[b] = j
        relative = rm.quat_mul(rm.quat_conj(glob[owner[p]]), glob[j])  # (F, 4): file joint j in its driver's
        guess = rm.quat_mul(rm.quat_conj(_mean_quat(relative)), out[p])  # mean local rotation: identity
        bone = _pose_bone(joints, mapping, glob, pos, b, leg)
        if bone is None:
            out[b] = guess
            continue
        name = skeleton.BODY_NAMES[b]
        side, _, part = name.partition("_")
        hinge = None
        if part in POSE_HINGES:
            upper, middle, lower = (mapping.get(idx(f"{side}_{k}")) for k in POSE_HINGES[part][:3])
            hinge_body = idx(f"{side}_{POSE_HINGES[part][3]}")
            if None not in (upper, middle, lower):
                a, c = pos[middle] - pos[upper], pos[lower] - pos[middle]
                n = np.cross(a, c)
                scale = np.sum(np.linalg.norm(a, axis=-1) * np.linalg.norm(c, axis=-1))
                v = local(j, n)
                if np.linalg.norm(v) > MIN_HINGE_BEND * scale:
                    hinge = (axes[hinge_body], v)
        if hinge is not None:
            out[b] = _two_vector(dirs[b], hinge[0], bone, hinge[1])
            continue
        fixed = rm.quat_mul(_common.minimal_rotation(rm.quat_rotate(guess, dirs[b]), bone), guess)
        q = rm.quat_mul(rm.quat_mul(rm.quat_conj(out[p])[None], relative), fixed[None])  # our local rotation
        twist = rm.quat_twist_angle(q, dirs[b])
        tau = -np.arctan2(np.sin(twist).mean(), np.cos(twist).mean())
        out[b] = rm.quat_mul(fixed, rm.quat_from_axis_angle(dirs[b], tau))
    return out


def _pose_bone(joints, mapping, glob, pos, b, leg):
    """Body ``b``'s bone in its file joint's local frame from the motion (mean over frames), or None (no
    bone, or one shorter than 1 % of the leg: a joint at its child's place)."""
    j = mapping[b]
    child = {"spine3": "neck", "left_ankle": "left_toe", "right_ankle": "right_toe"}.get(skeleton.BODY_NAMES[b], "")
    if child == "":
        kids = skeleton.children(b)
        child = skeleton.BODY_NAMES[kids[0]] if len(kids) == 1 else None
    if child is not None and skeleton.body_index(child) in mapping:
        bone = rm.quat_rotate_inv(glob[j], pos[mapping[skeleton.body_index(child)]] - pos[j]).mean(axis=0)
    elif len(joints[j].children) == 1:
        bone = joints[joints[j].children[0]].offset
    elif joints[j].end_offset is not None:
        bone = joints[j].end_offset
    else:
        return None
    return bone if np.linalg.norm(bone) > 0.01 * leg else None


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
    joints, frame_time, values = _parse(path, text)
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
        frame = _rest_frame(path, joints, rest, mapping)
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
    _common.check_clip_arrays(path, rot, root)
    total = rm.quat_mul(how["rotation"], to_ours)
    for b in mapping:
        source[:, b] = rm.quat_rotate(total, source[:, b].astype(np.float64)) * scale
    # The file axes that ended up as our up and forward, for `motion info`.
    axes = orient.describe_axes(rm.quat_mul(how["rotation"], to_ours))
    mapped = set(mapping.values())
    return MotionClip(
        name=name or path.stem,
        fps=fps,
        joint_rot=rot,
        root_pos=root,
        loop=False,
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
    from shapeverse_warp.atomic import atomic_output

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

