"""Motion files in every convention: each built-in rig's names, Y-up and Z-up files, a rest pose lying along
+X with the feet along the shins, an A-pose, cm / inch / m / CMU units, a UTF-8 byte-order mark, user joint
maps. Each file is generated here from a synthetic walk; an FK oracle in this file (scipy rotations of the
written Euler angles and the written OFFSETs, nothing from the package) computes the source's knee, hip and
ankle angles, spine-segment tilts and travel, and the retargeted clip must match them within 2°.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation as R

from shapeverse_warp.body import select, skeleton
from shapeverse_warp.cli import main
from shapeverse_warp.errors import MotionFormatError
from shapeverse_warp.kernels.twins import math as rm
from shapeverse_warp.motion import load_motion

FPS = 60
FRAMES = 61  # one gait cycle of 1 s
SPEED = 1.2  # m/s

# Canonical role -> (parent role, offset in a Z-up, +X-facing T-pose [m], End Site offset or None).
ROLES = {
    "pelvis": (None, (0.0, 0.0, 0.0), None),
    "left_hip": ("pelvis", (0.0, 0.09, -0.06), None),
    "left_knee": ("left_hip", (0.0, 0.0, -0.42), None),
    "left_ankle": ("left_knee", (0.0, 0.0, -0.41), None),
    "left_toe": ("left_ankle", (0.13, 0.0, -0.06), (0.05, 0.0, 0.0)),
    "spine1": ("pelvis", (0.0, 0.0, 0.10), None),
    "spine2": ("spine1", (0.0, 0.0, 0.12), None),
    "spine3": ("spine2", (0.0, 0.0, 0.12), None),
    "neck": ("spine3", (0.0, 0.0, 0.20), None),
    "head": ("neck", (0.0, 0.0, 0.10), (0.0, 0.0, 0.15)),
    "left_collar": ("spine3", (0.0, 0.03, 0.16), None),
    "left_shoulder": ("left_collar", (0.0, 0.15, 0.0), None),
    "left_elbow": ("left_shoulder", (0.0, 0.28, 0.0), None),
    "left_wrist": ("left_elbow", (0.0, 0.25, 0.0), (0.0, 0.08, 0.0)),
}
for _body, (_parent, _off, _end) in list(ROLES.items()):
    if _body.startswith("left_"):
        mirror = lambda v: None if v is None else (v[0], -v[1], v[2])  # noqa: E731
        ROLES["right_" + _body[5:]] = (_parent.replace("left_", "right_"), mirror(_off), mirror(_end))

_LIMB = {"hip": "UpLeg", "knee": "Leg", "ankle": "Foot", "collar": "Shoulder", "shoulder": "Arm",
         "elbow": "ForeArm", "wrist": "Hand"}


def _sided(names: dict, **limbs) -> dict:
    out = dict(names)
    for side, word in (("left", "Left"), ("right", "Right")):
        for part, name in limbs.items():
            out[f"{side}_{part}"] = name.format(S=word, s=word[0])
    return out


RIG_NAMES = {
    "cmu-motionbuilder": _sided({"pelvis": "Hips", "spine1": "LowerBack", "spine2": "Spine", "spine3": "Spine1",
                                 "neck": "Neck", "head": "Head"},
                                **{p: "{S}" + n for p, n in _LIMB.items()}, toe="{S}ToeBase"),
    "cmu-3dsmax": _sided({"pelvis": "Hips", "spine1": "LowerBack", "spine2": "Spine", "spine3": "Spine1",
                          "neck": "Neck", "head": "Head"},
                         hip="{S}Hip", knee="{S}Knee", ankle="{S}Ankle", toe="{S}Toe", collar="{S}Collar",
                         shoulder="{S}Shoulder", elbow="{S}Elbow", wrist="{S}Wrist"),
    "lafan1": _sided({"pelvis": "Hips", "spine1": "Spine", "spine2": "Spine1", "spine3": "Spine2", "neck": "Neck",
                      "head": "Head"}, **{p: "{S}" + n for p, n in _LIMB.items()}, toe="{S}Toe"),
    "mixamo": _sided({"pelvis": "mixamorig:Hips", "spine1": "mixamorig:Spine", "spine2": "mixamorig:Spine1",
                      "spine3": "mixamorig:Spine2", "neck": "mixamorig:Neck", "head": "mixamorig:Head"},
                     **{p: "mixamorig:{S}" + n for p, n in _LIMB.items()}, toe="mixamorig:{S}ToeBase"),
    "smpl": _sided({"pelvis": "Pelvis", "spine1": "Spine1", "spine2": "Spine2", "spine3": "Spine3", "neck": "Neck",
                    "head": "Head"}, hip="{s}_Hip", knee="{s}_Knee", ankle="{s}_Ankle", toe="{s}_Foot",
                   collar="{s}_Collar", shoulder="{s}_Shoulder", elbow="{s}_Elbow", wrist="{s}_Wrist"),
    "deepmimic": _sided({"pelvis": "root", "spine1": "chest", "neck": "neck"},
                        hip="{S}_hip", knee="{S}_knee", ankle="{S}_ankle", shoulder="{S}_shoulder",
                        elbow="{S}_elbow", wrist="{S}_wrist"),
}
RIG_NAMES["deepmimic"] = {k: v.lower() for k, v in RIG_NAMES["deepmimic"].items()}
EXTRAS = {"cmu-motionbuilder": [("LHipJoint", "pelvis", "left_hip"), ("RHipJoint", "pelvis", "right_hip"),
                                ("Neck1", "neck", "head")],
          "cmu-3dsmax": [("LHipJoint", "pelvis", "left_hip"), ("RHipJoint", "pelvis", "right_hip")]}
"""Extra joints (name, parent role, child role) inserted with zero offset and a constant 5° rotation."""


def _rot(axis, deg):
    deg = np.asarray(deg, dtype=float)
    return R.from_rotvec(np.radians(deg)[..., None] * np.asarray(axis, dtype=float))


def walk_locals(t):
    """Local rotations (ours: Z up, X forward, Y left; T-pose rest) of the synthetic walk at times t."""
    phi = 2 * np.pi * t  # one cycle per second
    y, x, z = (0, 1, 0), (1, 0, 0), (0, 0, 1)
    loc = {"pelvis": _rot(y, 6 + 2 * np.sin(2 * phi)) * _rot(x, 3 * np.sin(phi))}
    for side, sign, shift in (("left", 1, 0.0), ("right", -1, np.pi)):
        p = phi + shift
        loc[f"{side}_hip"] = _rot(y, -(8 + 22 * np.sin(p))) * _rot(x, sign * 2.0)
        loc[f"{side}_knee"] = _rot(y, 12 + 25 * (1 + np.sin(p - 1.2)))
        loc[f"{side}_ankle"] = _rot(y, -5 + 12 * np.sin(p + 0.6))
        loc[f"{side}_toe"] = _rot((0, -1, 0), 8 + 8 * np.sin(p))
        loc[f"{side}_collar"] = _rot(x, sign * 4.0)
        loc[f"{side}_shoulder"] = _rot(y, 18 * np.sin(p)) * _rot(x, sign * 75.0)
        loc[f"{side}_elbow"] = _rot((0, 0, -sign), 25 + 10 * np.sin(p))
        loc[f"{side}_wrist"] = _rot(x, 0.0 * t)
    loc["spine1"] = _rot(y, 5 + 0 * t)
    loc["spine2"] = _rot(y, 4 * np.sin(phi)) * _rot(z, 5 * np.sin(phi))
    loc["spine3"] = _rot(y, -4 + 0 * t)
    loc["neck"] = _rot(y, -3 + 0 * t)
    loc["head"] = _rot(y, 2 + 0 * t)
    return loc


def make_rig(rig: str):
    """Joints [(name, parent index, role or None, offset (ours, m), end site)] in parent-first order."""
    names = RIG_NAMES[rig]
    extras = {child: (name, parent) for name, parent, child in EXTRAS.get(rig, [])}
    joints = []
    index = {}

    def parent_role(role):
        p = ROLES[role][0]
        while p is not None and p not in names:
            p = ROLES[p][0]
        return p

    for role in skeleton.BODY_NAMES:
        if role not in names:
            continue
        p = parent_role(role)
        offset = np.zeros(3)
        r = role
        while r != p:  # the offsets of skipped roles add up
            offset = offset + np.array(ROLES[r][1])
            r = ROLES[r][0]
        parent = -1 if p is None else index[p]
        if role in extras:
            joints.append((extras[role][0], parent, None, np.zeros(3), None))
            parent = len(joints) - 1
        end = ROLES[role][2]
        if rig == "deepmimic" and role.endswith("ankle"):
            end = (0.13, 0.0, -0.06)  # no toe joint: the foot's End Site
        if rig == "deepmimic" and role == "neck":
            end = (0.0, 0.0, 0.25)
        index[role] = len(joints)
        joints.append((names[role], parent, role, offset, None if end is None else np.array(end)))
    return joints


def source_locals(joints, loc, frames):
    """Per joint the local rotation on the rig: a role's is the product of the canonical locals from its
    parent's role (exclusive) down to it; an extra joint's a constant 5°."""
    out = []
    for _name, parent, role, _, _ in joints:
        if role is None:
            out.append(R.from_rotvec(np.tile([0.0, 0.0, np.radians(5.0)], (frames, 1))))
            continue
        stop = None
        p = parent
        while p >= 0 and joints[p][2] is None:
            p = joints[p][1]
        stop = None if p < 0 else joints[p][2]
        chain = []
        r = role
        while r != stop:
            chain.append(r)
            r = ROLES[r][0]
        q = R.identity(frames)
        for r in reversed(chain):
            q = q * loc.get(r, R.identity(frames))
        out.append(q)
    return out


def write_walk_bvh(path, rig, *, file_axes="y-up", unit=0.01, rest="tpose", bom=False, orders="ZXY",
                   speed=SPEED):
    """A synthetic walk as BVH. file_axes: "y-up" (travel +Z), "y-up-x" (travel -X) or "z-up" (travel +Y);
    rest: "tpose", "apose" (arms 45° down) or "lying" (whole rest turned so the spine points along +X,
    the feet along the shins)."""
    t = np.arange(FRAMES) / FPS
    joints = make_rig(rig)
    locs = source_locals(joints, walk_locals(t), FRAMES)
    # Globals and positions in ours axes, root at rest height; then lift so the lowest foot point touches.
    glob, pos = [], []
    for i, (_, parent, _role, offset, _) in enumerate(joints):
        g = locs[i] if parent < 0 else glob[parent] * locs[i]
        glob.append(g)
        pos.append(np.zeros((FRAMES, 3)) if parent < 0 else pos[parent] + glob[parent].apply(offset))
    roles = {j[2]: i for i, j in enumerate(joints)}
    lows = []
    for side in ("left", "right"):
        a = roles[f"{side}_ankle"]
        lows.append(pos[a][:, 2] - 0.08)
        if f"{side}_toe" in roles:
            lows.append(pos[roles[f"{side}_toe"]][:, 2] - 0.02)
    root = np.column_stack([speed * t, np.zeros(FRAMES), -np.min(lows, axis=0)])
    # File axes: F maps ours -> file.
    F = {"y-up": R.from_matrix([[0, 1, 0], [0, 0, 1], [1, 0, 0]]),     # ours x->file z, y->x, z->y
         "y-up-x": R.from_matrix([[-1, 0, 0], [0, 0, 1], [0, 1, 0]]),  # ours x->file -x, y->z, z->y
         "z-up": R.from_matrix([[0, -1, 0], [1, 0, 0], [0, 0, 1]])}[file_axes]  # ours x->file y
    # Rest variant: Q_j (file frame) maps the T-pose rest bone frame to the file's rest frame.
    q = []
    lying = F * _rot((0, 1, 0), 90.0) * F.inv() if rest == "lying" else R.identity()  # ours up -> ours forward
    for _name, _parent, role, _offset, _end in joints:
        qj = lying
        if rest == "lying" and role and role.endswith(("ankle", "toe")):
            qj = lying * F * _rot((0, 1, 0), 64.0) * F.inv()  # the foot along the shin
        if rest == "apose" and role and role.endswith(("shoulder", "elbow", "wrist")):
            qj = F * _rot((1, 0, 0), 45.0 if role.startswith("left") else -45.0) * F.inv()
        q.append(qj)
    file_glob = [F * g * F.inv() * q[i].inv() for i, g in enumerate(glob)]
    file_loc = [g if joints[i][1] < 0 else file_glob[joints[i][1]].inv() * g for i, g in enumerate(file_glob)]
    offsets = [(q[p] if p >= 0 else R.identity()).apply(F.apply(off)) / unit
               for (_, p, _, off, _) in joints]
    ends = [None if end is None else q[i].apply(F.apply(end)) / unit for i, (*_, end) in enumerate(joints)]
    root_file = F.apply(root) / unit
    lines = ["HIERARCHY"]
    kids = {i: [k for k, j in enumerate(joints) if j[1] == i] for i in range(len(joints))}
    order = []

    def emit(i, depth):
        pad = "  " * depth
        order.append(i)
        lines.append(f"{pad}{'ROOT' if i == 0 else 'JOINT'} {joints[i][0]}")
        lines.append(pad + "{")
        lines.append(pad + "  OFFSET " + " ".join(f"{v:.6f}" for v in offsets[i]))
        rot = " ".join(f"{a}rotation" for a in orders)
        lines.append(pad + ("  CHANNELS 6 Xposition Yposition Zposition " if i == 0 else "  CHANNELS 3 ") + rot)
        for k in kids[i]:
            emit(k, depth + 1)
        if ends[i] is not None:
            lines.extend([pad + "  End Site", pad + "  {", pad + "    OFFSET " + " ".join(f"{v:.6f}" for v in ends[i]),
                      pad + "  }"])
        lines.append(pad + "}")

    emit(0, 0)
    lines += ["MOTION", f"Frames: {FRAMES}", f"Frame Time: {1 / FPS:.6f}"]
    eulers = [file_loc[i].as_euler(orders, degrees=True) for i in range(len(joints))]
    for f in range(FRAMES):
        row = list(root_file[f])
        for i in order:
            row += list(eulers[i][f])
        lines.append(" ".join(f"{v:.6f}" for v in row))
    text = "\n".join(lines) + "\n"
    path.write_bytes((b"\xef\xbb\xbf" if bom else b"") + text.encode())
    return path


# --- the oracle: FK of what the file says -----------------------------------------------------------------

def parse_bvh_oracle(path):
    """(names, parents, offsets, end sites, root positions (F, 3), local rotations [R per joint]) of a BVH
    with 6 root channels and 3 rotation channels per joint, independent of the package."""
    tokens = path.read_bytes().decode("utf-8-sig").split()
    names, parents, offsets, orders, ends = [], [], [], [], {}
    stack, i = [], 0
    while tokens[i] != "MOTION":
        tok = tokens[i]
        if tok in ("ROOT", "JOINT"):
            names.append(tokens[i + 1])
            parents.append(stack[-1] if stack else -1)
            stack.append(len(names) - 1)
            offsets.append(np.array(tokens[i + 4:i + 7], float))
            count = int(tokens[i + 8])
            orders.append("".join(c[0] for c in tokens[i + 9:i + 9 + count] if c.endswith("rotation")))
            i += 9 + count
        elif tok == "End":
            ends[stack[-1]] = np.array(tokens[i + 4:i + 7], float)
            stack.append(None)
            i += 7
        elif tok == "}":
            stack.pop()
            i += 1
        else:
            i += 1
    frames = int(tokens[i + 2])
    values = np.array(tokens[i + 6:], float).reshape(frames, -1)
    locs, col = [None] * len(names), 3
    order = []

    def walk(j):
        order.append(j)
        for k in range(len(names)):
            if parents[k] == j:
                walk(k)

    walk(0)
    for j in order:
        locs[j] = R.from_euler(orders[j], values[:, col:col + 3], degrees=True)
        col += 3
    return names, parents, offsets, ends, values[:, :3], locs


def oracle_positions(path):
    names, parents, offsets, ends, root, locs = parse_bvh_oracle(path)
    glob, pos = [], []
    for j in range(len(names)):
        g = locs[j] if parents[j] < 0 else glob[parents[j]] * locs[j]
        glob.append(g)
        pos.append(root if parents[j] < 0 else pos[parents[j]] + glob[parents[j]].apply(offsets[j]))
    return {n: p for n, p in zip(names, pos)}, {n: g for n, g in zip(names, glob)}, ends, names


def _angle(a, b):
    cos = np.sum(a * b, -1) / np.linalg.norm(a, axis=-1) / np.linalg.norm(b, axis=-1)
    return np.degrees(np.arccos(np.clip(cos, -1, 1)))


def source_angles(path, rig, up):
    """Knee, hip (thigh vs trunk), ankle (shin vs foot, change from frame 0) per side, spine segment tilts,
    from the file's own FK; ``up`` the file's up axis (3,)."""
    pos, glob, ends, names = oracle_positions(path)
    n = RIG_NAMES[rig]
    out = {}
    top = n.get("spine3", n["spine1"])
    trunk = pos[n["neck"]] - pos[n["pelvis"]]
    for side in ("left", "right"):
        hip, knee, ankle = (pos[n[f"{side}_{p}"]] for p in ("hip", "knee", "ankle"))
        if f"{side}_toe" in n:
            toe = pos[n[f"{side}_toe"]]
        else:
            toe = ankle + glob[n[f"{side}_ankle"]].apply(ends[names.index(n[f"{side}_ankle"])])
        out[f"{side}_knee"] = _angle(knee - hip, ankle - knee)
        out[f"{side}_hip"] = _angle(knee - hip, -trunk)
        foot = _angle(ankle - knee, toe - ankle)
        out[f"{side}_ankle"] = foot - foot[0]
    segments = [("spine1", "spine2"), ("spine2", "spine3"), ("spine3", "neck")] if "spine3" in n else \
        [("spine1", "neck")]
    for a, b in segments:
        out[f"tilt_{a}"] = _angle(pos[n[b]] - pos[n[a]], up)
    out["trunk_tilt"] = _angle(pos[n["neck"]] - pos[top], up)
    return out


def retargeted_angles(clip, rig):
    """The same angles from the retargeted clip (hinges projected, as the simulation tracks it), with our
    T-pose bone directions and world up +Z."""
    c = clip.project_hinges()
    world = np.empty_like(c.joint_rot)
    for b, parent in enumerate(skeleton.BODY_PARENTS):
        world[:, b] = c.joint_rot[:, b] if parent < 0 else rm.quat_mul(world[:, parent], c.joint_rot[:, b])
    dirs = skeleton.rest_directions()
    bone = {name: rm.quat_rotate(world[:, b], dirs[b]) for b, name in enumerate(skeleton.BODY_NAMES)}
    up = np.array([0.0, 0.0, 1.0])
    # Our trunk: the same segments the source's pelvis -> neck line spans, with the source's lengths.
    names = RIG_NAMES[rig]
    spine = [b for b in ("spine1", "spine2", "spine3") if b in names]
    lengths = {"spine1": 0.12, "spine2": 0.12, "spine3": 0.20} if len(spine) == 3 else {"spine1": 0.44}
    trunk = 0.10 * rm.quat_rotate(world[:, 0], up) + sum(lengths[b] * bone[b] for b in spine)
    out = {}
    for side in ("left", "right"):
        out[f"{side}_knee"] = _angle(bone[f"{side}_hip"], bone[f"{side}_knee"])
        out[f"{side}_hip"] = _angle(bone[f"{side}_hip"], -trunk)
        foot = _angle(bone[f"{side}_knee"], rm.quat_rotate(world[:, skeleton.body_index(f"{side}_ankle")],
                                                           [1.0, 0.0, 0.0]))
        out[f"{side}_ankle"] = foot - foot[0]
    for b in spine:
        out[f"tilt_{b}"] = _angle(bone[b], up)
    out["trunk_tilt"] = _angle(bone[spine[-1]], up)
    return out


CASES = [
    # (rig, file axes, unit name, metres per unit, rest pose, BOM)
    ("cmu-motionbuilder", "y-up", "cmu", 0.056444, "tpose", False),
    ("cmu-3dsmax", "y-up-x", "cm", 0.01, "tpose", False),
    ("lafan1", "y-up", "cm", 0.01, "lying", False),
    ("mixamo", "y-up", "inch", 0.0254, "apose", True),
    ("smpl", "z-up", "m", 1.0, "tpose", False),
    ("deepmimic", "y-up", "m", 1.0, "tpose", False),
]
FILE_UP = {"y-up": np.array([0.0, 1.0, 0.0]), "y-up-x": np.array([0.0, 1.0, 0.0]), "z-up": np.array([0.0, 0.0, 1.0])}


@pytest.fixture(scope="module")
def base():
    return select.resolve_bodies(["base"])


@pytest.mark.parametrize("rig,axes,unit,factor,rest,bom", CASES, ids=[c[0] for c in CASES])
def test_walk_in_every_convention(tmp_path, base, rig, axes, unit, factor, rest, bom):
    path = write_walk_bvh(tmp_path / f"{rig}.bvh", rig, file_axes=axes, unit=factor, rest=rest, bom=bom)
    clip = load_motion(path)
    meta = clip.metadata
    assert meta["rig"] == rig and meta["unit"] == unit, meta
    assert clip.source_leg_length == pytest.approx(0.83, abs=0.01)
    assert meta["up"] == {"y-up": "y", "y-up-x": "y", "z-up": "z"}[axes]
    # The oracle's angles and the retargeted ones.
    want = source_angles(path, rig, FILE_UP[axes])
    got = retargeted_angles(clip, rig)
    for key in want:
        err = np.abs(got[key] - want[key]).max()
        assert err < 2.0, (key, err, want[key][:5], got[key][:5])
    # Travel along +X, facing +X.
    d = clip.root_pos[-1] - clip.root_pos[0]
    assert np.degrees(np.arctan2(abs(d[1]), d[0])) < 2.0 and abs(d[2]) < 0.02
    assert np.linalg.norm(d) / clip.duration == pytest.approx(SPEED, rel=0.02)
    # On a body: pelvis near standing height, a foot on the ground every frame.
    from shapeverse_warp.motion.retarget import ReferenceMotion

    ref = ReferenceMotion(clip, base, "cpu")
    out = ref.evaluate_clip(0)
    standing = _standing_pelvis_height(base)
    pelvis = out["body_pos"][:, 0, 2]
    # The ground-contact cleanup (on for files) puts the lowest foot on the ground every frame, so the pelvis
    # follows the source's own dip: the synthetic walk's pelvis spans 0.957-1.020 of its standing height
    # (bent knees); on the base body it spans 0.965-1.037 (every rig here, DeepMimic's without toes too).
    tolerance = 0.05
    assert np.all(np.abs(pelvis / standing - 1.0) < tolerance), (pelvis.min(), pelvis.max(), standing)
    low = _lowest_foot_point(base, out)
    assert abs(low.min()) < 0.01 and low.max() < 0.04, (low.min(), low.max())


def test_stance_foot_on_ground_every_frame(tmp_path, base):
    """With the per-body ground-contact cleanup (on for motion files), the lowest foot point is at the
    ground in every frame of a walk; without it (one constant lift per body) it floats up to 3.3 cm."""
    from shapeverse_warp.motion.retarget import ReferenceMotion

    clip = load_motion(write_walk_bvh(tmp_path / "w.bvh", "lafan1", rest="lying"))
    out = ReferenceMotion(clip, base, "cpu").evaluate_clip(0)
    assert np.abs(_lowest_foot_point(base, out)).max() < 0.01


def _capsule_low(bodies, out, index):
    centers = out["body_pos"][:, index] + rm.quat_rotate(out["body_quat"][:, index], bodies.capsule_center[0, index])
    axis = rm.quat_rotate(out["body_quat"][:, index], bodies.capsule_axis[0, index])
    reach = np.abs(axis[..., 2]) * bodies.capsule_half_length[0, index] + bodies.capsule_radius[0, index]
    return centers[..., 2] - reach


def _lowest_foot_point(bodies, out):
    feet = [skeleton.body_index(n) for n in skeleton.FOOT_BODIES]
    return _capsule_low(bodies, out, feet).min(axis=1)


def _standing_pelvis_height(bodies):
    """Pelvis height of the T-pose standing on the ground (lowest capsule point at z = 0)."""
    from shapeverse_warp.kernels.twins import retarget as rr

    rot = np.tile([0.0, 0.0, 0.0, 1.0], (skeleton.BODY_COUNT, 1))
    pos, quat = rr.forward_kinematics(skeleton.BODY_PARENTS, bodies.joint_offset[0], np.zeros(3), rot)
    return -rr.lowest_point(pos, quat, bodies.capsule_center[0], bodies.capsule_axis[0],
                            bodies.capsule_half_length[0], bodies.capsule_radius[0])


def test_overrides_and_unit_flags(tmp_path):
    """--up/--forward/--unit override detection: the same file read with the right values gives the same
    clip; a wrong unit scales the leg."""
    path = write_walk_bvh(tmp_path / "w.bvh", "cmu-3dsmax", file_axes="y-up-x", unit=0.01)
    auto = load_motion(path)
    given = load_motion(path, up="y", forward="-x", unit="cm")
    assert given.metadata["up_found_by"] == "given" and given.metadata["forward"] == "-x"
    np.testing.assert_allclose(given.root_pos, auto.root_pos, atol=2e-3)
    assert load_motion(path, unit="0.02").source_leg_length == pytest.approx(2 * auto.source_leg_length)
    with pytest.raises(MotionFormatError, match="w.bvh: up: 'w' is not an axis"):
        load_motion(path, up="w")
    with pytest.raises(MotionFormatError, match="w.bvh: unit: 'furlong'"):
        load_motion(path, unit="furlong")
    with pytest.raises(MotionFormatError, match="w.bvh: forward: the forward axis is the up axis"):
        load_motion(path, up="y", forward="y")


def test_user_joint_map_json_and_yaml(tmp_path, capsys):
    """Names no rig knows: the error says what to pass; a JSON or YAML map fixes it (partial maps are
    completed by the detected rig); motion info lists what mapped to what."""
    path = write_walk_bvh(tmp_path / "odd.bvh", "cmu-motionbuilder")
    text = path.read_text().replace("LeftLeg", "Shin_L").replace("RightLeg", "Shin_R")
    path.write_text(text)
    with pytest.raises(MotionFormatError) as info:
        load_motion(path)
    message = str(info.value)
    assert "odd.bvh" in message and "left_knee" in message and "--joint-map" in message and "\n" not in message
    json_map = tmp_path / "map.json"
    json_map.write_text(json.dumps({"Shin_L": "left_knee", "Shin_R": "right_knee"}))
    yaml_map = tmp_path / "map.yaml"
    yaml_map.write_text("Shin_L: left_knee\nShin_R: right_knee\nNeck1: null\n")
    a = load_motion(path, joint_map=json_map)
    b = load_motion({"clip": str(path), "joint_map": str(yaml_map), "unit": None})  # the config group's form
    np.testing.assert_allclose(a.joint_rot, b.joint_rot, atol=1e-12)
    assert a.metadata["joint_map"]["left_knee"] == "Shin_L" and a.metadata["joint_map"]["spine2"] == "Spine"
    assert main(["motion", "info", str(path), "--joint-map", str(json_map)]) == 0
    out = capsys.readouterr().out
    assert "Shin_L->left_knee" in out and "LowerBack->spine1" in out and "joints dropped" in out
    bad = tmp_path / "bad.yaml"
    bad.write_text("Shin_L: shin\n")
    with pytest.raises(MotionFormatError, match=r"bad.yaml\[.Shin_L.\]: unknown canonical body 'shin'"):
        load_motion(path, joint_map=bad)


def test_info_reports_units_speed_and_rounded_fps(tmp_path, capsys):
    """A CMU-unit figure-8 walk: leg ~0.83 m, speed along the path (not the net displacement), 120 Hz."""
    path = write_walk_bvh(tmp_path / "cmu.bvh", "cmu-motionbuilder", unit=0.056444)
    text = path.read_text().replace(f"Frame Time: {1 / FPS:.6f}", "Frame Time: 0.008333")
    path.write_text(text)
    out_json = tmp_path / "info.json"
    assert main(["motion", "info", str(path), "--json", str(out_json)]) == 0
    printed = capsys.readouterr().out
    doc = json.loads(out_json.read_text())
    assert doc["fps"] == 120.0 and "at 120 Hz" in printed
    assert doc["unit"] == "cmu" and doc["leg_length_m"] == pytest.approx(0.83, abs=0.01)
    # At 120 Hz the same frames last half as long: twice the speed.
    assert doc["mean_speed_m_s"] == pytest.approx(2 * SPEED, rel=0.03)


def test_figure_eight_speed_along_the_path(tmp_path):
    """A root going around a circle and back: net displacement ~0, the speed along the path is kept."""
    from shapeverse_warp.motion import MotionClip

    t = np.arange(601) / 60.0
    radius = 1.0
    root = np.column_stack([radius * np.sin(2 * np.pi * t / 5), radius * (1 - np.cos(2 * np.pi * t / 5)),
                            np.full_like(t, 0.9)])
    rot = np.tile([0.0, 0.0, 0.0, 1.0], (len(t), skeleton.BODY_COUNT, 1))
    clip = MotionClip("circle", 60.0, rot, root, loop=False)
    assert clip.mean_speed() < 0.01
    assert clip.path_speed() == pytest.approx(2 * np.pi * radius / 5, rel=0.03)
