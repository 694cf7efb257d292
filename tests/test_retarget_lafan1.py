"""Retargeting of rigs whose bones point along arbitrary local axes: LAFAN1's conventions.

LAFAN1 (Ubisoft La Forge, CC BY-NC-ND 4.0; no file of it is held here) is Y up, in centimetres, at 30 fps;
its joints are named Hips, LeftUpLeg, LeftLeg, LeftFoot, LeftToe, Spine, Spine1, Spine2, Neck, Head,
LeftShoulder (clavicle), LeftArm, LeftForeArm, LeftHand (and Right...). Every bone lies along its joint's
local +X (each child OFFSET is (length, ~0, ~0)), the hips' local +Z points to the left hip, the legs' to
the right, and the Hips -> Spine OFFSET leans back; End Sites are zero. With every rotation zero the
skeleton is a straight line along +X, the legs folded onto the trunk: its OFFSET pose is no human pose, so
a body's frame cannot come from it. Root channels: Xposition Yposition Zposition Zrotation Yrotation
Xrotation; joints: Zrotation Yrotation Xrotation.

The files here are written in those conventions by the test itself from two sources:

* ``cmu_run`` / ``cmu_walk``: real motion capture, the CMU run (tests/data/cmu/35_17) and walk
  (shapeverse_warp/motion/data/walk_mocap.bvh, CMU 35_01): each LAFAN1 joint's world rotation is the CMU
  joint's turned by a constant so that its local +X lies along the bone;
* ``gen_walk`` / ``gen_turn``: the acceptance test's generated walk and 95° turn (planted feet).

The oracle is a forward kinematics of the written file (scipy), independent of the package. Checked on
the five presets with the default ground-contact cleanup (on for files):

* the pelvis frame upright (its +Z against world up) and its left the actor's (left hip - right hip);
* every limb and trunk segment (thigh, shank, foot, upper arm, forearm, pelvis -> neck) along the
  source's, and the leg bodies' lateral axes along the source's knee hinge (not turned about the vertical);
* knee and hip angles (joint lines, the acceptance test's :func:`leg_angles`) within 3° of the source's.
"""

from __future__ import annotations

import pathlib
import warnings

import numpy as np
import pytest
from figure8 import INCH, write_figure8, write_figure8_run
from scipy.spatial.transform import Rotation as R
from test_retarget_acceptance import FILE_AXES, ROLES, foot_lows, leg_angles, motion_globals

from shapeverse_warp.body import select, skeleton
from shapeverse_warp.errors import MotionFormatError
from shapeverse_warp.motion import load_motion
from shapeverse_warp.motion.retarget import ReferenceMotion

REPO = pathlib.Path(__file__).resolve().parents[1]
CMU_FILES = {"cmu_run": REPO / "tests" / "data" / "cmu" / "35_17_run_30fps.bvh",
             "cmu_walk": REPO / "shapeverse_warp" / "motion" / "data" / "walk_mocap.bvh"}
CMU_UNIT = 0.056444
PRESETS = ["small_1", "small_2", "base", "large_1", "large_2"]

# LAFAN1 joints: (name, parent name, role).
_SIDE = [("{S}UpLeg", "Hips", "{s}_hip"), ("{S}Leg", "{S}UpLeg", "{s}_knee"), ("{S}Foot", "{S}Leg", "{s}_ankle"),
         ("{S}Toe", "{S}Foot", "{s}_toe")]
_ARM = [("{S}Shoulder", "Spine2", "{s}_collar"), ("{S}Arm", "{S}Shoulder", "{s}_shoulder"),
        ("{S}ForeArm", "{S}Arm", "{s}_elbow"), ("{S}Hand", "{S}ForeArm", "{s}_wrist")]


def _side(rows, side):
    word = side.capitalize()
    return [(n.format(S=word), p.format(S=word), r.format(s=side)) for n, p, r in rows]


LAFAN_JOINTS = ([("Hips", None, "pelvis")] + _side(_SIDE, "left") + _side(_SIDE, "right")
                + [("Spine", "Hips", "spine1"), ("Spine1", "Spine", "spine2"), ("Spine2", "Spine1", "spine3"),
                   ("Neck", "Spine2", "neck"), ("Head", "Neck", "head")]
                + _side(_ARM, "left") + _side(_ARM, "right"))
ROLE_NAME = {role: name for name, _, role in LAFAN_JOINTS}
# CMU (MotionBuilder release) joint per LAFAN1 role; each bone runs to the next mapped joint.
CMU_NAMES = {"pelvis": "Hips", "spine1": "LowerBack", "spine2": "Spine", "spine3": "Spine1", "neck": "Neck1",
             "head": "Head"}
for _s, _w in (("left", "Left"), ("right", "Right")):
    CMU_NAMES.update({f"{_s}_hip": f"{_w}UpLeg", f"{_s}_knee": f"{_w}Leg", f"{_s}_ankle": f"{_w}Foot",
                      f"{_s}_toe": f"{_w}ToeBase", f"{_s}_collar": f"{_w}Shoulder", f"{_s}_shoulder": f"{_w}Arm",
                      f"{_s}_elbow": f"{_w}ForeArm", f"{_s}_wrist": f"{_w}Hand"})
BONE_CHILD = {"pelvis": "spine2", "spine1": "spine2", "spine2": "spine3", "spine3": "neck", "neck": "head",
              "left_hip": "left_knee", "left_knee": "left_ankle", "left_ankle": "left_toe",
              "right_hip": "right_knee", "right_knee": "right_ankle", "right_ankle": "right_toe",
              "left_collar": "left_shoulder", "left_shoulder": "left_elbow", "left_elbow": "left_wrist",
              "right_collar": "right_shoulder", "right_shoulder": "right_elbow", "right_elbow": "right_wrist"}
"""The LAFAN1 joint each role's local +X points at (the pelvis: its Spine1, past the zero-length Spine of the
CMU source)."""


# --- an independent BVH reader and forward kinematics (scipy) -------------------------------------------

def read_bvh(path):
    """{names, parents, offsets (J, 3), ends {j: (3,)}, orders, root_channels, values (F, C), frame_time}."""
    tokens = path.read_text().split()
    names, parents, offsets, orders, ends, stack, i = [], [], [], [], {}, [], 0
    while tokens[i] != "MOTION":
        if tokens[i] in ("ROOT", "JOINT"):
            names.append(tokens[i + 1])
            parents.append(stack[-1] if stack else -1)
            stack.append(len(names) - 1)
            offsets.append(np.array(tokens[i + 4:i + 7], float))
            count = int(tokens[i + 8])
            channels = tokens[i + 9:i + 9 + count]
            orders.append(channels)
            i += 9 + count
        elif tokens[i] == "End":
            ends[stack[-1]] = np.array(tokens[i + 4:i + 7], float)
            stack.append(None)
            i += 7
        elif tokens[i] == "}":
            stack.pop()
            i += 1
        else:
            i += 1
    frames = int(tokens[i + 2])
    values = np.array(tokens[i + 6:], float).reshape(frames, -1)
    return {"names": names, "parents": parents, "offsets": np.array(offsets), "ends": ends, "channels": orders,
            "values": values, "frame_time": float(tokens[i + 5])}


def fk(bvh):
    """World rotations [R per joint (F)] and positions [(F, 3) per joint] in file axes and units."""
    column, glob, pos = 0, [], []
    for j, channels in enumerate(bvh["channels"]):
        block = bvh["values"][:, column:column + len(channels)]
        column += len(channels)
        rot = [c for c in channels if c.endswith("rotation")]
        angles = np.stack([block[:, channels.index(c)] for c in rot], -1)
        local = R.from_euler("".join(c[0] for c in rot), angles, degrees=True)
        p = bvh["parents"][j]
        if p < 0:
            glob.append(local)
            pos.append(np.stack([block[:, channels.index(f"{a}position")] for a in "XYZ"], -1))
        else:
            glob.append(glob[p] * local)
            pos.append(pos[p] + glob[p].apply(bvh["offsets"][j]))
    return glob, pos


def rest_positions(bvh):
    out = np.zeros_like(bvh["offsets"])
    for j, p in enumerate(bvh["parents"]):
        out[j] = bvh["offsets"][j] if p < 0 else out[p] + bvh["offsets"][j]
    return out


# --- the LAFAN1-convention writer ------------------------------------------------------------------------

def _axes(x, z):
    """Rotation whose columns are x and the part of z normal to it, completed right-handed (local -> world)."""
    x = x / np.linalg.norm(x)
    z = z - (z @ x) * x
    z = z / np.linalg.norm(z)
    return R.from_matrix(np.stack([x, np.cross(z, x), z], axis=1))


def _secondary(role, up, left):
    """Each role's local +Z (before it is made normal to the bone): trunk left, legs and feet right, the left
    arm down and the right arm up (LAFAN1's hips and legs; the arms' axes are arbitrary)."""
    if role in ("pelvis", "spine1", "spine2", "spine3", "neck", "head"):
        return left
    if role.startswith(("left_hip", "left_knee", "left_ankle", "left_toe", "right_hip", "right_knee",
                        "right_ankle", "right_toe")):
        return -left
    return -up if role.startswith("left") else up


def write_lafan1(path, world, offsets, root, fps):
    """A LAFAN1-convention file: ``world`` {role: R (F)} file-axes rotations whose local +X is the bone,
    ``offsets`` {role: (3,)} child OFFSET in the parent's local frame [cm], ``root`` (F, 3) [cm]."""
    lines = ["HIERARCHY"]
    order = []

    def emit(name, depth):
        pad = "\t" * depth
        role = next(r for n, _, r in LAFAN_JOINTS if n == name)
        order.append(role)
        is_root = depth == 0
        off = root[0] if is_root else offsets[role]
        lines.append(f"{pad}{'ROOT' if is_root else 'JOINT'} {name}")
        lines.append(pad + "{")
        lines.append(pad + "\tOFFSET " + " ".join(f"{v:.6f}" for v in off))
        lines.append(pad + ("\tCHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation" if is_root
                            else "\tCHANNELS 3 Zrotation Yrotation Xrotation"))
        kids = [n for n, p, _ in LAFAN_JOINTS if p == name]
        for kid in kids:
            emit(kid, depth + 1)
        if not kids:  # LAFAN1's End Sites are zero
            lines.extend([pad + "\tEnd Site", pad + "\t{", pad + "\t\tOFFSET 0.000000 0.000000 0.000000", pad + "\t}"])
        lines.append(pad + "}")

    emit("Hips", 0)
    parent_role = {r: next((rr for n, _, rr in LAFAN_JOINTS if n == p), None) for _, p, r in LAFAN_JOINTS}
    columns = [root]
    for role in order:
        p = parent_role[role]
        local = world[role] if p is None else world[p].inv() * world[role]
        with warnings.catch_warnings():  # gimbal lock: scipy picks one of the equal angle triples
            warnings.simplefilter("ignore", UserWarning)
            columns.append(local.as_euler("ZYX", degrees=True))
    table = np.concatenate(columns, axis=1)
    lines += ["MOTION", f"Frames: {len(root)}", f"Frame Time: {1.0 / fps:.6f}"]
    lines += [" ".join(f"{v:.6f}" for v in row) for row in table]
    path.write_text("\n".join(lines) + "\n")
    return path


def lafan1_from_cmu(path, source):
    """The CMU file ``source`` in LAFAN1's conventions (Y up kept, CMU units -> cm)."""
    bvh = read_bvh(source)
    glob, _ = fk(bvh)
    rest = rest_positions(bvh)
    index = {n: j for j, n in enumerate(bvh["names"])}
    up, left = np.array([0.0, 1.0, 0.0]), np.array([1.0, 0.0, 0.0])  # CMU: Y up, the actor's left +X
    turn, offsets = {}, {}
    for role, cmu in CMU_NAMES.items():
        j = index[cmu]
        if role in BONE_CHILD:
            bone = rest[index[CMU_NAMES[BONE_CHILD[role]]]] - rest[j]
        elif role.endswith("toe") or role == "head":
            bone = bvh["ends"][j]
        else:  # the hand: along the forearm
            bone = rest[j] - rest[index[CMU_NAMES[role.replace("wrist", "elbow")]]]
        turn[role] = _axes(bone, _secondary(role, up, left))  # LAFAN1 local -> CMU local (world at rest)
    scale = CMU_UNIT / 0.01
    for _name, parent, role in LAFAN_JOINTS:
        if parent is not None:
            p = next(r for n, _, r in LAFAN_JOINTS if n == parent)
            offsets[role] = turn[p].inv().apply(rest[index[CMU_NAMES[role]]] - rest[index[CMU_NAMES[p]]]) * scale
    world = {role: glob[index[cmu]] * turn[role] for role, cmu in CMU_NAMES.items()}
    root = bvh["values"][:, :3] * scale
    return write_lafan1(path, world, offsets, root, round(1.0 / bvh["frame_time"]))


def lafan1_generated(path, name, fps=30):
    """The acceptance test's generated motion ``name`` in LAFAN1's conventions (ours -> Y up, m -> cm)."""
    pelvis, glob = motion_globals(name, fps)
    to_file = FILE_AXES["y-up"]
    up, left = np.array([0.0, 0.0, 1.0]), np.array([0.0, 1.0, 0.0])
    ends = {"head": (0.0, 0.0, 0.15)}
    turn = {}
    for role in ROLE_NAME:
        if role in BONE_CHILD:
            bone = np.array(ROLES[BONE_CHILD[role]][1], float)
            if role == "pelvis":
                bone = bone + np.array(ROLES["spine1"][1])
        elif role in ends:
            bone = np.array(ends[role])
        else:
            bone = np.array(ROLES[role][2] or ROLES[role][1], float)
        turn[role] = _axes(bone, _secondary(role, up, left))  # LAFAN1 local -> our body frame
    offsets = {}
    parent_role = {r: next((rr for n, _, rr in LAFAN_JOINTS if n == p), None) for _, p, r in LAFAN_JOINTS}
    for role, p in parent_role.items():
        if p is not None:
            off = np.array(ROLES[role][1], float)
            offsets[role] = turn[p].inv().apply(off) * 100.0
    world = {role: to_file * glob[role] * turn[role] for role in ROLE_NAME}
    return write_lafan1(path, world, offsets, to_file.apply(pelvis) * 100.0, fps)


SOURCES = {"cmu_run": lambda p: lafan1_from_cmu(p, CMU_FILES["cmu_run"]),
           "cmu_walk": lambda p: lafan1_from_cmu(p, CMU_FILES["cmu_walk"]),
           "gen_walk": lambda p: lafan1_generated(p, "walk"),
           "gen_turn": lambda p: lafan1_generated(p, "turn")}


# --- measures --------------------------------------------------------------------------------------------

def source_pose(path):
    """Joint positions {role: (F, 3)} [m] in our axes (Y up -> Z up, facing kept) from the written file."""
    bvh = read_bvh(path)
    _, pos = fk(bvh)
    to_ours = FILE_AXES["y-up"].inv()
    return {role: to_ours.apply(pos[bvh["names"].index(name)]) * 0.01 for role, name in ROLE_NAME.items()}


def _unit(v):
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-12)


def _angle(a, b):
    return np.degrees(np.arccos(np.clip(np.sum(_unit(a) * _unit(b), -1), -1.0, 1.0)))


SEGMENTS = {"thigh": ("hip", "knee"), "shank": ("knee", "ankle"), "foot": ("ankle", "toe"),
            "upper_arm": ("shoulder", "elbow"), "forearm": ("elbow", "wrist")}


def _yaw_align(src, body):
    """The source turned about +Z so that its travel (or facing) matches the body's (the loader turns a clip
    to travel along +X; the file's own heading is arbitrary). A path that comes back near its start (under
    30 % of its length from it: a figure-8) is turned onto the body's pelvis path instead (least squares)."""
    path = np.linalg.norm(np.diff(src["pelvis"][:, :2], axis=0), axis=-1).sum()
    if np.linalg.norm(src["pelvis"][-1, :2] - src["pelvis"][0, :2]) < 0.3 * path:
        a = src["pelvis"][:, :2] - src["pelvis"][:, :2].mean(0)
        b = body["pelvis"][:, :2] - body["pelvis"][:, :2].mean(0)
        yaw = np.arctan2(np.sum(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]), np.sum(a * b))
        turn = R.from_euler("z", yaw)
        return {k: turn.apply(v) for k, v in src.items()}

    def heading(pos):
        travel = pos["pelvis"][-1] - pos["pelvis"][0]
        lateral = (pos["left_hip"] - pos["right_hip"]).mean(0)
        d = travel if np.linalg.norm(travel[:2]) > 0.3 else np.cross(lateral, [0.0, 0.0, 1.0])
        return np.arctan2(d[1], d[0])
    turn = R.from_euler("z", heading(body) - heading(src))
    return {k: turn.apply(v) for k, v in src.items()}


def _runs(mask):
    edges = np.flatnonzero(np.diff(np.concatenate([[0], mask.astype(np.int8), [0]])))
    return list(zip(edges[::2], edges[1::2]))


def feet_measures(src, pos, joint_q, lows, scale, fps):
    """Per side: the body's knee hinge angle at its lowest [deg]; per stance of the source (toe joint within
    2 cm of its floor, ankle or toe joint lowest above theirs, and slower than 0.5 m/s, at least 3 frames) the
    largest ground-plane distance of the toe joint from where the stance began, the body's and the source's
    (scaled by the leg ratio) [m]; and the largest |height| of the body's lowest foot point on the frames where
    the source's foot is on the ground (within 1 cm) [m]."""
    out = {}
    for side in ("left", "right"):
        knee = skeleton.body_index(f"{side}_knee")
        axis = skeleton.joint_axes()[knee]
        hinge = np.degrees(2 * np.arctan2(np.sum(joint_q[:, knee, :3] * axis, -1), joint_q[:, knee, 3]))
        joints = np.stack([src[f"{side}_ankle"][:, 2], src[f"{side}_toe"][:, 2]], -1)
        height = (joints - joints.min(axis=0)).min(axis=-1)
        toe_src, toe_body = src[f"{side}_toe"][:, :2], pos[f"{side}_toe"][:, :2]
        speed = np.r_[0.0, np.linalg.norm(np.diff(toe_src, axis=0), axis=-1) * fps]
        slides = [(float(np.linalg.norm(toe_body[a:b] - toe_body[a], axis=-1).max()),
                   float(np.linalg.norm(toe_src[a:b] - toe_src[a], axis=-1).max() * scale))
                  for a, b in _runs((height < 0.02) & (speed < 0.5)) if b - a >= 3]
        ground = height < 0.01
        out[side] = {"knee_min_deg": float(hinge.min()), "slides_m": slides,
                     "on_ground_max_m": float(np.abs(lows[side][ground]).max()) if ground.any() else 0.0}
    return out


def measure(path, bodies, ground_contact="on", src=None):
    src = source_pose(path) if src is None else src
    clip = load_motion(path, ground_contact=ground_contact)
    ref = ReferenceMotion(clip, bodies, "cpu")
    src_angles = leg_angles(src)
    rows = []
    for i in range(bodies.count):
        out = ref.evaluate_clip(i)
        pos = {name: out["body_pos"][:, k] for k, name in enumerate(skeleton.BODY_NAMES)}
        quat = out["body_quat"]
        aligned = _yaw_align(src, pos)
        frame = R.from_quat(quat[:, 0])
        row = {"body": bodies.names[i], "frames": len(out["times"]), "report": ref.contact_report(i)}
        row["pelvis_up"] = frame.apply([0.0, 0.0, 1.0])[:, 2]
        row["pelvis_left"] = np.sum(frame.apply([0.0, 1.0, 0.0])
                                    * _unit(aligned["left_hip"] - aligned["right_hip"]), -1)
        seg = {}
        for side in ("left", "right"):
            for key, (a, b) in SEGMENTS.items():
                seg[f"{side}_{key}"] = _angle(pos[f"{side}_{b}"] - pos[f"{side}_{a}"],
                                              aligned[f"{side}_{b}"] - aligned[f"{side}_{a}"])
            hinge = np.cross(aligned[f"{side}_knee"] - aligned[f"{side}_hip"],
                             aligned[f"{side}_ankle"] - aligned[f"{side}_knee"])
            weight = np.linalg.norm(np.cross(_unit(aligned[f"{side}_knee"] - aligned[f"{side}_hip"]),
                                             _unit(aligned[f"{side}_ankle"] - aligned[f"{side}_knee"])), axis=-1)
            for part in ("hip", "knee", "ankle"):
                lateral = R.from_quat(quat[:, skeleton.body_index(f"{side}_{part}")]).apply([0.0, 1.0, 0.0])
                dots = np.sum(lateral * _unit(hinge), -1)
                row[f"{side}_{part}_lateral"] = float(np.sum(dots * weight) / np.sum(weight))
        mid_hips = 0.5 * (pos["left_hip"] + pos["right_hip"])
        src_mid = 0.5 * (aligned["left_hip"] + aligned["right_hip"])
        seg["trunk"] = _angle(pos["neck"] - mid_hips, aligned["neck"] - src_mid)
        row["segments"] = {k: float(v.mean()) for k, v in seg.items()}
        row["feet"] = feet_measures(aligned, pos, out["joint_q"], foot_lows(bodies, i, out), float(ref.leg_scale[i]),
                                    clip.fps)
        angles = leg_angles(pos)
        for key in src_angles:
            err = np.abs(angles[key] - src_angles[key])
            row[key] = (float(err.mean()), float(err.max()))
        rows.append(row)
    return rows


@pytest.fixture(scope="module")
def bodies():
    return select.resolve_bodies(PRESETS)


@pytest.mark.parametrize("source", sorted(SOURCES))
def test_lafan1_conventions_upright_and_the_actors_joints(tmp_path, bodies, source):
    path = SOURCES[source](tmp_path / f"{source}.bvh")
    for row in measure(path, bodies):
        who = (source, row["body"])
        assert row["pelvis_up"].mean() > 0.95 and row["pelvis_up"].min() > 0.85, (who, row["pelvis_up"].min())
        assert row["pelvis_left"].mean() > 0.95, (who, row["pelvis_left"].mean())
        for side in ("left", "right"):
            for part in ("hip", "knee", "ankle"):
                assert row[f"{side}_{part}_lateral"] > 0.9, (who, side, part, row[f"{side}_{part}_lateral"])
        for key, limit in (("thigh", 8.0), ("shank", 8.0), ("upper_arm", 12.0), ("forearm", 12.0), ("foot", 20.0)):
            for side in ("left", "right"):
                assert row["segments"][f"{side}_{key}"] < limit, (who, side, key, row["segments"])
        assert row["segments"]["trunk"] < 10.0, (who, row["segments"])
        for key in ("left_knee", "right_knee", "left_hip", "right_hip"):
            assert row[key][0] < 3.0, (who, key, row[key])


def cmu_pose(path, unit=CMU_UNIT):
    """Joint positions {role: (F, 3)} [m] in our axes of a CMU (MotionBuilder release) file in ``unit`` [m]."""
    bvh = read_bvh(path)
    _, pos = fk(bvh)
    to_ours = FILE_AXES["y-up"].inv()
    return {role: to_ours.apply(pos[bvh["names"].index(name)]) * unit for role, name in CMU_NAMES.items()}


CLEANUP_CASES = sorted(SOURCES) + ["cmu_walk_original", "figure8_walk", "figure8_run"]


@pytest.mark.parametrize("source", CLEANUP_CASES)
def test_cleanup_keeps_knees_forward_and_planted_feet_planted(tmp_path, bodies, source):
    """With the default cleanup, on the five presets: no knee bent backwards (hinge never below -2°), a
    planted toe slides at most 5 cm over a stance of the source's and at most 1 cm more than the actor's
    toe over any stance of that foot (the turn's stance toe slid 2.1 cm where the actor's slides 0.6 cm at most,
    the leg unable to reach the planted spot at push-off: now 0.0 cm), and where the source's foot is on the
    ground the body's foot is within 2 cm of it (measured: 1.6 cm at worst; the CMU walk's right foot on small_2
    was 2.2 cm up in the first frame, pushing off a stance that began before the file); the pelvis upright and
    knee and hip within 3° of the source's on average. ``figure8_walk``: the CMU walk bent onto a figure-8 in
    inches (tests/figure8.py)."""
    if source == "cmu_walk_original":
        path, src = CMU_FILES["cmu_walk"], cmu_pose(CMU_FILES["cmu_walk"])
    elif source == "figure8_walk":
        path = write_figure8(tmp_path / "figure8_walk.bvh")
        src = cmu_pose(path, INCH)
    elif source == "figure8_run":
        path = write_figure8_run(tmp_path / "figure8_run.bvh")
        src = cmu_pose(path, INCH)
    else:
        path = SOURCES[source](tmp_path / f"{source}.bvh")
        src = None
    for row in measure(path, bodies, src=src):
        assert row["pelvis_up"].min() > 0.85, (source, row["body"], row["pelvis_up"].min())
        for key in ("left_knee", "right_knee", "left_hip", "right_hip"):
            assert row[key][0] < 3.0, (source, row["body"], key, row[key])
        for side, feet in row["feet"].items():
            who = (source, row["body"], side)
            assert feet["knee_min_deg"] >= -2.0, (who, feet["knee_min_deg"])
            assert feet["slides_m"], who
            body_slide = max(body for body, _ in feet["slides_m"])
            actor_slide = max(actor for _, actor in feet["slides_m"])
            assert body_slide <= 0.05, (who, feet["slides_m"])
            assert body_slide <= actor_slide + 0.01, (who, feet["slides_m"])
            assert feet["on_ground_max_m"] <= 0.02, (who, feet["on_ground_max_m"])
        check_report_against_source(source, row)


def check_report_against_source(source, row):
    """The cleanup's change report (``report["source"]``, what ``motion retarget`` prints and writes) gives the
    knee and hip errors this test measures with its own forward kinematics of the file (within 0.5°), and the
    same planted-toe travel and ground offset (within 2 mm)."""
    report = row["report"]["source"]
    assert report["from"] == "file", (source, report["from"])
    for key in ("left_knee", "right_knee", "left_hip", "right_hip"):
        got = report["joint_angle_error_deg"][key]
        assert abs(got["mean"] - row[key][0]) <= 0.5, (source, key, got, row[key])
        assert abs(got["max"] - row[key][1]) <= 0.5, (source, key, got, row[key])
    for side, feet in row["feet"].items():
        got = report["feet"][side]
        assert got["stances"] == len(feet["slides_m"]), (source, side, got, feet["slides_m"])
        assert abs(got["body_slide_max_m"] - max(b for b, _ in feet["slides_m"])) <= 0.002, (source, side, got)
        assert abs(got["actor_slide_max_m"] - max(a for _, a in feet["slides_m"])) <= 0.002, (source, side, got)
        assert abs(got["ground_offset_max_m"] - feet["on_ground_max_m"]) <= 0.002, (source, side, got)
        assert abs(got["knee_hinge_min_deg"] - feet["knee_min_deg"]) <= 0.5, (source, side, got)


def test_lafan1_hips_at_one_place_is_refused_naming_the_file(tmp_path):
    path = SOURCES["gen_walk"](tmp_path / "hips.bvh")
    text = path.read_text().split("\n")
    for i, line in enumerate(text):  # both UpLeg OFFSETs set to zero: the hips coincide
        if line.strip() in ("JOINT LeftUpLeg", "JOINT RightUpLeg"):
            text[i + 2] = text[i + 2].split("OFFSET")[0] + "OFFSET 0.000000 0.000000 0.000000"
    path.write_text("\n".join(text))
    with pytest.raises(MotionFormatError, match=r"hips\.bvh: HIERARCHY: LeftUpLeg and RightUpLeg are at the same "
                                                r"place in every frame"):
        load_motion(path)
