"""Retargeting acceptance: what the actor did survives the ground-contact cleanup.

Each source file is generated here: a walk, a crouch (knees to ~120°), a jump (flight phase) and a turn
(90° along an arc), in each built-in rig's joint names, in Y-up and Z-up files, in cm, m, inch and CMU
units, at 30-120 fps, with rest poses that are not the canonical T-pose (an A-pose, a rest lying along +X
with the feet along the shins). The motions are physically consistent: the stance feet are planted (the
legs are solved in the generator by two-bone IK onto footprints), so a faithful retargeting has nothing to
rewrite but the body's proportions.

The oracle is a forward kinematics of the written file (its own OFFSETs and Euler channels, through scipy),
independent of the package. Against it, on the small_1 / base / large_2 bodies:

* knee angle (the angle between the hip->knee and knee->ankle joint lines) and hip (the hip->knee line's
  pitch from straight down about the hips' axis; the pelvis orientation is the source's) within 3° on
  average and 10° in any frame (measured: at most 1.9° on average, 7.8° in the worst frame, a heel strike);
* each foot's height above the ground (its lowest point: the body's from its capsules, the source's from
  the sole the generator put under its ankle and toe joints, scaled by the leg ratio) within 2 cm of the
  source's in every frame (measured: 1.6 cm at worst for the walk, 0 for the crouch, 2.0 cm for the jump
  (1.1 cm but for the lafan1 and deepmimic rigs), 2.0 cm for the turn, where a swing foot passes 2 cm
  lower than the actor's): stance feet on the ground, crouching feet not lifted, the jump's flight in the
  air;
* no knee hyperextended past its limit.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation as R

from shapeverse_warp.body import select, skeleton
from shapeverse_warp.motion import load_motion
from shapeverse_warp.motion.retarget import ReferenceMotion

PRESETS = ["small_1", "base", "large_2"]
THIGH, SHANK = 0.42, 0.41
ANKLE_TO_TOE = np.array([0.13, 0.0, -0.06])
ANKLE_SOLE, TOE_SOLE = 0.08, 0.02
"""Source foot: with the foot flat (world-aligned) the ankle joint is 8 cm and the toe joint 2 cm above
the sole; the sole is the ground on stance frames."""

# Source skeleton in our axes (Z up, X forward, Y left), T-pose: role -> (parent, offset [m], End Site).
ROLES = {
    "pelvis": (None, (0.0, 0.0, 0.0), None),
    "left_hip": ("pelvis", (0.0, 0.09, -0.06), None),
    "left_knee": ("left_hip", (0.0, 0.0, -THIGH), None),
    "left_ankle": ("left_knee", (0.0, 0.0, -SHANK), None),
    "left_toe": ("left_ankle", tuple(ANKLE_TO_TOE), (0.05, 0.0, 0.0)),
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
def _flip(v):
    return None if v is None else (v[0], -v[1], v[2])


for _role, (_parent, _off, _end) in list(ROLES.items()):
    if _role.startswith("left_"):
        ROLES["right_" + _role[5:]] = (_parent.replace("left_", "right_"), _flip(_off), _flip(_end))


def _sided(names, **parts):
    out = dict(names)
    for side, word in (("left", "Left"), ("right", "Right")):
        for part, pattern in parts.items():
            out[f"{side}_{part}"] = pattern.format(S=word, s=word[0])
    return out


_ARM = dict(collar="{S}Shoulder", shoulder="{S}Arm", elbow="{S}ForeArm", wrist="{S}Hand")
RIGS = {
    "cmu-motionbuilder": _sided({"pelvis": "Hips", "spine1": "LowerBack", "spine2": "Spine", "spine3": "Spine1",
                                 "neck": "Neck", "head": "Head"}, hip="{S}UpLeg", knee="{S}Leg",
                                ankle="{S}Foot", toe="{S}ToeBase", **_ARM),
    "cmu-3dsmax": _sided({"pelvis": "Hips", "spine1": "LowerBack", "spine2": "Spine", "spine3": "Spine1",
                          "neck": "Neck", "head": "Head"}, hip="{S}Hip", knee="{S}Knee", ankle="{S}Ankle",
                         toe="{S}Toe", collar="{S}Collar", shoulder="{S}Shoulder", elbow="{S}Elbow",
                         wrist="{S}Wrist"),
    "lafan1": _sided({"pelvis": "Hips", "spine1": "Spine", "spine2": "Spine1", "spine3": "Spine2", "neck": "Neck",
                      "head": "Head"}, hip="{S}UpLeg", knee="{S}Leg", ankle="{S}Foot", toe="{S}Toe", **_ARM),
    "mixamo": _sided({"pelvis": "mixamorig:Hips", "spine1": "mixamorig:Spine", "spine2": "mixamorig:Spine1",
                      "spine3": "mixamorig:Spine2", "neck": "mixamorig:Neck", "head": "mixamorig:Head"},
                     hip="mixamorig:{S}UpLeg", knee="mixamorig:{S}Leg", ankle="mixamorig:{S}Foot",
                     toe="mixamorig:{S}ToeBase", collar="mixamorig:{S}Shoulder", shoulder="mixamorig:{S}Arm",
                     elbow="mixamorig:{S}ForeArm", wrist="mixamorig:{S}Hand"),
    "smpl": _sided({"pelvis": "Pelvis", "spine1": "Spine1", "spine2": "Spine2", "spine3": "Spine3", "neck": "Neck",
                    "head": "Head"}, hip="{s}_Hip", knee="{s}_Knee", ankle="{s}_Ankle", toe="{s}_Foot",
                   collar="{s}_Collar", shoulder="{s}_Shoulder", elbow="{s}_Elbow", wrist="{s}_Wrist"),
    "deepmimic": {k: v.lower() for k, v in _sided({"pelvis": "root", "spine1": "chest", "neck": "neck"},
                                                  hip="{S}_hip", knee="{S}_knee", ankle="{S}_ankle",
                                                  shoulder="{S}_shoulder", elbow="{S}_elbow",
                                                  wrist="{S}_wrist").items()},
}
# File conventions per rig: (file axes, metres per unit, rest pose).
CONVENTIONS = {
    "cmu-motionbuilder": ("y-up", 0.056444, "tpose"),
    "cmu-3dsmax": ("y-up-x", 0.01, "tpose"),
    "lafan1": ("y-up", 0.01, "lying"),
    "mixamo": ("y-up", 0.0254, "apose"),
    "smpl": ("z-up", 1.0, "tpose"),
    "deepmimic": ("y-up", 1.0, "tpose"),
}
MOTION_FPS = {"walk": 30, "crouch": 120, "jump": 60, "turn": 50}
# ours -> file axes
FILE_AXES = {"y-up": R.from_matrix([[0, 1, 0], [0, 0, 1], [1, 0, 0]]),
             "y-up-x": R.from_matrix([[-1, 0, 0], [0, 0, 1], [0, 1, 0]]),
             "z-up": R.from_matrix([[0, -1, 0], [1, 0, 0], [0, 0, 1]])}


# --- motions: pelvis and foot poses per frame, legs solved by two-bone IK ---------------------------------

def _smoothstep(x):
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def _moving_min_smooth(z, frames):
    """A curve never above ``z``: a running minimum over ±frames, then a running mean over ±frames."""
    pad = np.pad(z, frames, mode="edge")
    low = np.array([pad[i:i + 2 * frames + 1].min() for i in range(len(z))])
    pad = np.pad(low, frames, mode="edge")
    return np.array([pad[i:i + 2 * frames + 1].mean() for i in range(len(z))])


def _gait(t, path, *, period=1.1, stance=0.62, lift=0.07, step_width=0.1, heel_off=25.0):
    """Foot poses of a walk along ``path(s) -> (xy (n, 2), heading (n,))`` at arc length ``s = v t``.

    Returns the pelvis arc length per frame and per side: toe joint position (F, 3), foot yaw and pitch (F,)."""
    speed = 1.0
    s_pelvis = speed * t
    stride = speed * period
    feet = {}
    for side, sign, shift in (("left", 1.0, 0.0), ("right", -1.0, 0.5)):
        phase = t / period + shift
        cycle = np.floor(phase)
        u = phase - cycle
        # Footprint n is where the toe rests during stance n; the pelvis passes over it mid-stance.
        s_print = (cycle + stance / 2 - shift) * stride + 0.12
        swing = u >= stance
        w = _smoothstep((u - stance) / (1 - stance))
        s_toe = np.where(swing, s_print + w * stride, s_print)
        xy, heading = path(s_toe)
        normal = np.column_stack([-np.sin(heading), np.cos(heading)])
        toe = np.column_stack([xy + sign * step_width * normal, np.full(len(t), TOE_SOLE)])
        # Heel off over the last 35 % of stance (the foot rolls over the toe joint), lowered in swing.
        pitch = np.where(swing, heel_off * (1 - _smoothstep((u - stance) / (0.6 * (1 - stance)))),
                         heel_off * _smoothstep((u - (stance - 0.35)) / 0.35))
        toe[:, 2] += np.where(swing, lift * np.sin(np.pi * w) ** 1.5, 0.0)
        feet[side] = (toe, heading, np.radians(pitch))
    return s_pelvis, feet


def _straight(s):
    s = np.asarray(s, dtype=float)
    return np.column_stack([s, np.zeros_like(s)]), np.zeros_like(s)


def _arc(radius):
    def path(s):
        s = np.asarray(s, dtype=float)
        a = s / radius
        return np.column_stack([radius * np.sin(a), radius * (1 - np.cos(a))]), a
    return path


def motion(name, fps):
    """(pelvis position (F, 3), pelvis rotation, per-side (ankle position, foot rotation, toe dorsiflexion),
    upper-body lean [deg] (F,)) in our axes, metres."""
    if name in ("walk", "turn"):
        duration = 3.3
        t = np.arange(int(round(duration * fps)) + 1) / fps
        path = _straight if name == "walk" else _arc(2.0)  # the turn: 1.65 m of a 2 m circle, ~95°
        s, feet = _gait(t, path)
        xy, heading = path(s)
        height = np.full(len(t), 0.95) + 0.012 * np.cos(4 * np.pi * t / 1.1)
        pelvis_rot = R.from_euler("zyx", np.column_stack([heading + 0.06 * np.sin(2 * np.pi * t / 1.1),
                                                          np.full(len(t), 0.07), 0.03 * np.sin(2 * np.pi * t / 1.1)]))
        lean = np.full(len(t), 4.0)
        pelvis = np.column_stack([xy, height])
    elif name == "crouch":
        duration = 3.0
        t = np.arange(int(round(duration * fps)) + 1) / fps
        depth = _smoothstep(t / 1.2) * (1 - _smoothstep((t - 1.8) / 1.2))
        feet = {}
        for side, sign in (("left", 1.0), ("right", -1.0)):
            toe = np.column_stack([np.full(len(t), 0.14), np.full(len(t), sign * 0.11), np.full(len(t), TOE_SOLE)])
            feet[side] = (toe, np.full(len(t), sign * 0.12), np.zeros(len(t)))
        pelvis = np.column_stack([-0.05 - 0.17 * depth, np.zeros(len(t)), 0.88 - 0.43 * depth])
        pelvis_rot = R.from_euler("zyx", np.column_stack([np.zeros(len(t)), 0.05 + 0.75 * depth, np.zeros(len(t))]))
        lean = -25.0 * depth
    elif name == "ball_squat":
        # A squat on the ball of the foot: heels up (toes planted, the toe segment flat), knees deeply bent.
        duration = 3.0
        t = np.arange(int(round(duration * fps)) + 1) / fps
        depth = _smoothstep(t / 1.2) * (1 - _smoothstep((t - 1.8) / 1.2))
        feet = {}
        for side, sign in (("left", 1.0), ("right", -1.0)):
            toe = np.column_stack([np.full(len(t), 0.14), np.full(len(t), sign * 0.11), np.full(len(t), TOE_SOLE)])
            feet[side] = (toe, np.full(len(t), sign * 0.12), np.radians(45.0 * depth))
        pelvis = np.column_stack([0.0 - 0.10 * depth, np.zeros(len(t)), 0.90 - 0.54 * depth])
        pelvis_rot = R.from_euler("zyx", np.column_stack([np.zeros(len(t)), 0.05 + 0.35 * depth, np.zeros(len(t))]))
        lean = -10.0 * depth
    elif name == "jump":
        duration = 2.2
        t = np.arange(int(round(duration * fps)) + 1) / fps
        g = 9.81
        take_off, flight, distance = 0.9, 0.36, 0.45
        land = take_off + flight
        z_off = 0.90
        v_up = g * flight / 2
        air = (t > take_off) & (t < land)
        tau = t - take_off
        ballistic = z_off + v_up * tau - 0.5 * g * tau ** 2
        crouch = _smoothstep(t / 0.6) * (1 - _smoothstep((t - 0.6) / 0.3))  # down, then push off
        absorb = _smoothstep((t - land) / 0.15) * (1 - _smoothstep((t - land - 0.25) / 0.6))
        ground_z = 0.87 - 0.25 * crouch + 0.05 * _smoothstep((t - 0.6) / 0.3) * (t < land) - 0.22 * absorb
        x = -0.02 + distance * _smoothstep((t - take_off + 0.15) / (flight + 0.3))
        pelvis = np.column_stack([x, np.zeros(len(t)), np.where(air, ballistic, ground_z)])
        pitch = 0.05 + 0.45 * crouch + 0.35 * absorb
        pelvis_rot = R.from_euler("zyx", np.column_stack([np.zeros(len(t)), pitch, np.zeros(len(t))]))
        lean = -15.0 * (crouch + absorb)
        feet = {}
        w = _smoothstep((t - take_off) / flight)
        for side, sign in (("left", 1.0), ("right", -1.0)):
            toe_x = 0.12 + distance * w
            toe_z = TOE_SOLE + 0.16 * np.sin(np.pi * np.clip((t - take_off) / flight, 0, 1)) ** 1.2
            heel = 35.0 * _smoothstep((t - take_off + 0.12) / 0.12) * (1 - _smoothstep((t - take_off) / (0.8 * flight)))
            toe = np.column_stack([toe_x, np.full(len(t), sign * 0.11), toe_z])
            feet[side] = (toe, np.full(len(t), sign * 0.05), np.radians(heel))
    else:
        raise ValueError(name)
    out = {}
    for side, (toe, yaw, pitch) in feet.items():
        foot = R.from_euler("zy", np.column_stack([yaw, pitch]))  # yaw, then heel up (toes down)
        ankle = toe - foot.apply(ANKLE_TO_TOE)
        out[side] = (ankle, foot, pitch)  # the toe segment stays level: dorsiflexed by the heel-off pitch
    # The pelvis never higher than both legs reach (98.5 % of their length), smoothly.
    hips = {side: pelvis + pelvis_rot.apply(ROLES[f"{side}_hip"][1]) for side in out}
    limit = np.full(len(pelvis), np.inf)
    for side, (ankle, _, _) in out.items():
        d = ankle - hips[side]
        reach = 0.985 * (THIGH + SHANK)
        top = ankle[:, 2] + np.sqrt(np.maximum(reach ** 2 - np.sum(d[:, :2] ** 2, 1), 0))
        limit = np.minimum(limit, pelvis[:, 2] + top - hips[side][:, 2])
    pelvis = pelvis.copy()
    pelvis[:, 2] = np.minimum(pelvis[:, 2], _moving_min_smooth(limit, max(1, fps // 20)))
    return pelvis, pelvis_rot, out, lean


def _leg(hip, ankle, foot_rot):
    """Thigh world rotation and knee angle putting the ankle at ``ankle``, knee axis the foot's lateral."""
    d = ankle - hip
    dist = np.linalg.norm(d, axis=1)
    assert dist.max() < THIGH + SHANK - 1e-4, dist.max()
    cos = (dist ** 2 - THIGH ** 2 - SHANK ** 2) / (2 * THIGH * SHANK)
    knee = np.arccos(np.clip(cos, -1, 1))
    local = np.column_stack([-SHANK * np.sin(knee), np.zeros_like(knee), -THIGH - SHANK * np.cos(knee)])
    e1 = local / np.linalg.norm(local, axis=1, keepdims=True)
    e2 = np.tile([0.0, 1.0, 0.0], (len(d), 1))
    f1 = d / dist[:, None]
    lateral = foot_rot.apply([0.0, 1.0, 0.0])
    f2 = lateral - np.sum(lateral * f1, 1, keepdims=True) * f1
    f2 /= np.linalg.norm(f2, axis=1, keepdims=True)
    src = np.stack([e1, e2, np.cross(e1, e2)], -1)
    dst = np.stack([f1, f2, np.cross(f1, f2)], -1)
    return R.from_matrix(dst @ np.transpose(src, (0, 2, 1))), knee


def motion_globals(name, fps):
    """World rotation of every role (ours axes, T-pose rest) and the pelvis position, per frame."""
    pelvis, pelvis_rot, feet, lean = motion(name, fps)
    frames = len(pelvis)
    t = np.arange(frames) / fps
    glob = {"pelvis": pelvis_rot}
    for side in ("left", "right"):
        ankle, foot, toe_up = feet[side]
        hip = pelvis + pelvis_rot.apply(ROLES[f"{side}_hip"][1])
        thigh, knee = _leg(hip, ankle, foot)
        glob[f"{side}_hip"] = thigh
        glob[f"{side}_knee"] = thigh * R.from_rotvec(np.outer(knee, [0.0, 1.0, 0.0]))
        glob[f"{side}_ankle"] = foot
        glob[f"{side}_toe"] = foot * R.from_rotvec(np.outer(toe_up, [0.0, -1.0, 0.0]))
    heading = R.from_euler("z", pelvis_rot.as_euler("ZYX")[:, 0][:, None])
    trunk = heading * R.from_rotvec(np.outer(np.radians(lean), [0.0, 1.0, 0.0]) * -1.0)
    # Spine: the pelvis tilt undone over the three segments, plus the lean; a little sway.
    rel = pelvis_rot.inv() * trunk
    step = R.from_rotvec(rel.as_rotvec() / 3)
    sway = R.from_rotvec(np.outer(0.04 * np.sin(2 * np.pi * t), [0.0, 0.0, 1.0]))
    glob["spine1"] = pelvis_rot * step
    glob["spine2"] = glob["spine1"] * step * sway
    glob["spine3"] = glob["spine2"] * step
    glob["neck"] = glob["spine3"] * R.from_rotvec(np.tile([0.0, 0.05, 0.0], (frames, 1)))
    glob["head"] = glob["neck"]
    for side, sign in (("left", 1.0), ("right", -1.0)):
        glob[f"{side}_collar"] = glob["spine3"]
        swing = R.from_rotvec(np.outer(0.3 * np.sin(2 * np.pi * t / 1.1 + (0 if sign > 0 else np.pi)), [0, 1, 0]))
        glob[f"{side}_shoulder"] = glob["spine3"] * swing * R.from_rotvec(np.tile([sign * 1.25, 0.0, 0.0], (frames, 1)))
        glob[f"{side}_elbow"] = glob[f"{side}_shoulder"] * R.from_rotvec(np.tile([0.0, 0.0, -sign * 0.5], (frames, 1)))
        glob[f"{side}_wrist"] = glob[f"{side}_elbow"]
    return pelvis, glob


# --- BVH writer and the oracle ---------------------------------------------------------------------------

def _rig_joints(rig):
    """[(name, parent index, role, offset (ours, m), End Site or None)] parent-first."""
    names = RIGS[rig]
    joints, index = [], {}
    for role in skeleton.BODY_NAMES:
        if role not in names:
            continue
        parent = ROLES[role][0]
        offset = np.zeros(3)
        r = role
        while parent is not None and parent not in names:  # offsets of roles the rig lacks add up
            offset += ROLES[r][1]
            r, parent = parent, ROLES[parent][0]
        offset = offset + np.array(ROLES[r][1])
        end = ROLES[role][2]
        if rig == "deepmimic" and role.endswith("ankle"):
            end = tuple(ANKLE_TO_TOE)
        if rig == "deepmimic" and role == "neck":
            end = (0.0, 0.0, 0.25)
        index[role] = len(joints)
        joints.append((names[role], -1 if parent is None else index[parent], role, offset, end))
    return joints


def write_bvh(path, rig, name, fps=None):
    """The motion ``name`` written in ``rig``'s names and conventions; returns (path, metres per unit, F)."""
    axes, unit, rest = CONVENTIONS[rig]
    fps = fps or MOTION_FPS[name]
    pelvis, glob = motion_globals(name, fps)
    joints = _rig_joints(rig)
    F = FILE_AXES[axes]
    lying = F * R.from_rotvec([0.0, np.pi / 2, 0.0]) * F.inv() if rest == "lying" else R.identity()
    rests = []
    for _, _, role, _, _ in joints:
        q = lying
        if rest == "lying" and role.endswith(("ankle", "toe")):
            q = lying * F * R.from_rotvec([0.0, np.radians(64.0), 0.0]) * F.inv()
        if rest == "apose" and role.endswith(("shoulder", "elbow", "wrist")):
            q = F * R.from_rotvec([np.radians(45.0 if role.startswith("left") else -45.0), 0.0, 0.0]) * F.inv()
        rests.append(q)
    file_glob = [F * glob[role] * F.inv() * rests[i].inv() for i, (_, _, role, _, _) in enumerate(joints)]
    file_loc = [g if p < 0 else file_glob[p].inv() * g for g, (_, p, _, _, _) in zip(file_glob, joints)]
    offsets = [(rests[p] if p >= 0 else R.identity()).apply(F.apply(off)) / unit for _, p, _, off, _ in joints]
    ends = [None if e is None else rests[i].apply(F.apply(e)) / unit for i, (*_, e) in enumerate(joints)]
    lines, order = ["HIERARCHY"], []

    def emit(i, depth):
        pad = "  " * depth
        order.append(i)
        lines.append(f"{pad}{'ROOT' if i == 0 else 'JOINT'} {joints[i][0]}")
        lines.append(pad + "{")
        lines.append(pad + "  OFFSET " + " ".join(f"{v:.6f}" for v in offsets[i]))
        lines.append(pad + ("  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation" if i == 0
                            else "  CHANNELS 3 Zrotation Xrotation Yrotation"))
        for k, j in enumerate(joints):
            if j[1] == i:
                emit(k, depth + 1)
        if ends[i] is not None:
            lines.extend([pad + "  End Site", pad + "  {",
                          pad + "    OFFSET " + " ".join(f"{v:.6f}" for v in ends[i]), pad + "  }"])
        lines.append(pad + "}")

    emit(0, 0)
    frames = len(pelvis)
    lines += ["MOTION", f"Frames: {frames}", f"Frame Time: {1.0 / fps:.8f}"]
    root = F.apply(pelvis) / unit
    euler = {i: file_loc[i].as_euler("ZXY", degrees=True) for i in order}
    for f in range(frames):
        row = list(root[f]) + [v for i in order for v in euler[i][f]]
        lines.append(" ".join(f"{v:.6f}" for v in row))
    path.write_text("\n".join(lines) + "\n")
    return path, unit, frames


def oracle_fk(path, axes, unit):
    """Joint positions {name: (F, 3)} in our axes [m] and End Sites, from the file alone (scipy)."""
    tokens = path.read_text().split()
    names, parents, offsets, orders, ends = [], [], [], [], {}
    stack, i = [], 0
    while tokens[i] != "MOTION":
        if tokens[i] in ("ROOT", "JOINT"):
            names.append(tokens[i + 1])
            parents.append(stack[-1] if stack else -1)
            stack.append(len(names) - 1)
            offsets.append(np.array(tokens[i + 4:i + 7], float))
            count = int(tokens[i + 8])
            orders.append("".join(c[0] for c in tokens[i + 9:i + 9 + count] if c.endswith("rotation")))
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
    column, glob, pos = 3, {}, {}
    for j in range(len(names)):  # written depth-first: file order is channel order
        local = R.from_euler(orders[j], values[:, column:column + 3], degrees=True)
        column += 3
        p = parents[j]
        glob[j] = local if p < 0 else glob[p] * local
        pos[j] = values[:, :3] if p < 0 else pos[p] + glob[p].apply(offsets[j])
    to_ours = FILE_AXES[axes].inv()
    out = {names[j]: to_ours.apply(pos[j]) * unit for j in pos}
    end_pos = {names[j]: to_ours.apply(pos[j] + glob[j].apply(e)) * unit for j, e in ends.items()}
    return out, end_pos


# --- measures --------------------------------------------------------------------------------------------

def _signed(a, b, axis):
    """Signed angle [deg] from a to b (..., 3) about axis (..., 3)."""
    return np.degrees(np.arctan2(np.sum(np.cross(a, b) * axis, -1), np.sum(a * b, -1)))


def _unsigned(a, b):
    cos = np.sum(a * b, -1) / np.linalg.norm(a, axis=-1) / np.linalg.norm(b, axis=-1)
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


def leg_angles(pos):
    """Knee (hip->knee vs knee->ankle) and hip (the thigh's pitch: signed angle from straight down to the
    hip->knee line about the hips' right axis, flexion positive; the pelvis orientation is the source's,
    so this is the hip flexion plus the pelvis tilt) per side from joint positions {role: (F, 3)}."""
    lateral = pos["left_hip"] - pos["right_hip"]
    lateral /= np.linalg.norm(lateral, axis=-1, keepdims=True)
    down = np.broadcast_to([0.0, 0.0, -1.0], lateral.shape)
    out = {}
    for side in ("left", "right"):
        thigh = pos[f"{side}_knee"] - pos[f"{side}_hip"]
        out[f"{side}_knee"] = _unsigned(thigh, pos[f"{side}_ankle"] - pos[f"{side}_knee"])
        flat = thigh - np.sum(thigh * lateral, -1, keepdims=True) * lateral
        out[f"{side}_hip"] = _signed(down, flat, -lateral)
    return out


def source_measures(path, rig, axes, unit):
    pos, ends = oracle_fk(path, axes, unit)
    names = RIGS[rig]
    roles = {role: pos[n] for role, n in names.items()}
    if "neck" not in roles:
        raise AssertionError("rig without a neck")
    angles = leg_angles(roles)
    clearance = {}
    for side in ("left", "right"):
        ankle = roles[f"{side}_ankle"]
        toe = roles.get(f"{side}_toe", ends.get(names[f"{side}_ankle"]))
        clearance[side] = np.minimum(ankle[:, 2] - ANKLE_SOLE, toe[:, 2] - TOE_SOLE)
    # Rest: the T-pose the generator built the file from (straight legs, vertical trunk).
    rest = {role: np.zeros((1, 3)) for role in names}
    for role in skeleton.BODY_NAMES:
        if role in names and ROLES[role][0] is not None:
            parent = ROLES[role][0]
            chain = np.array(ROLES[role][1], dtype=float)
            while parent not in names:
                chain += ROLES[parent][1]
                parent = ROLES[parent][0]
            rest[role] = rest[parent] + chain
    return angles, leg_angles(rest), clearance


def _quat_rotate(q, v):
    vectors = np.array(np.broadcast_to(v, q.shape[:-1] + (3,))).reshape(-1, 3)
    return R.from_quat(q.reshape(-1, 4)).apply(vectors).reshape(q.shape[:-1] + (3,))


def foot_lows(bodies, i, out):
    """Per side, the lowest point of the ankle and toe capsules of body ``i`` per frame [m] (scipy rotations)."""
    clearance = {}
    for side in ("left", "right"):
        lows = []
        for part in ("ankle", "toe"):
            k = skeleton.body_index(f"{side}_{part}")
            q = out["body_quat"][:, k]
            c = out["body_pos"][:, k] + _quat_rotate(q, bodies.capsule_center[i, k])
            a = _quat_rotate(q, bodies.capsule_axis[i, k])
            lows.append(c[:, 2] - np.abs(a[:, 2]) * bodies.capsule_half_length[i, k] - bodies.capsule_radius[i, k])
        clearance[side] = np.minimum(*lows)
    return clearance


def body_measures(bodies, i, out):
    pos = {name: out["body_pos"][:, k] for k, name in enumerate(skeleton.BODY_NAMES)}
    angles = leg_angles(pos)
    clearance = foot_lows(bodies, i, out)
    rest = {}
    for k, name in enumerate(skeleton.BODY_NAMES):
        p = skeleton.BODY_PARENTS[k]
        rest[name] = np.zeros((1, 3)) if p < 0 else rest[skeleton.BODY_NAMES[p]] + bodies.joint_offset[i, k]
    return angles, leg_angles(rest), clearance


@pytest.fixture(scope="module")
def bodies():
    return select.resolve_bodies(PRESETS)


def retarget_errors(tmp_path, bodies, rig, name, ground_contact="on"):
    axes, _, _ = CONVENTIONS[rig]
    path, unit, frames = write_bvh(tmp_path / f"{rig}_{name}.bvh", rig, name)
    src_angles, src_rest, src_clear = source_measures(path, rig, axes, unit)
    clip = load_motion(path, ground_contact=ground_contact)
    ref = ReferenceMotion(clip, bodies, "cpu")
    results = []
    for i in range(bodies.count):
        out = ref.evaluate_clip(i)
        assert len(out["times"]) == frames
        angles, rest, clear = body_measures(bodies, i, out)
        row = {"body": bodies.names[i]}
        for key in src_angles:
            err = np.abs(angles[key] - src_angles[key])
            row[key] = (err.mean(), err.max())
        scale = float(ref.leg_scale[i])
        for side in ("left", "right"):
            diff = clear[side] - scale * src_clear[side]
            row[f"{side}_foot"] = (np.percentile(np.abs(diff), 95), np.abs(diff).max())
            knee = skeleton.body_index(f"{side}_knee")
            twist = 2 * np.arctan2(np.sum(out["joint_q"][:, knee, :3] * skeleton.joint_axes()[knee], -1),
                                   out["joint_q"][:, knee, 3])
            row[f"{side}_knee_min_deg"] = np.degrees(twist.min())
        results.append(row)
    return results


CASES = [(rig, name) for rig in RIGS for name in ("walk", "crouch", "jump", "turn")]


@pytest.mark.parametrize("rig,name", CASES, ids=[f"{r}-{n}" for r, n in CASES])
def test_retarget_keeps_the_actor(tmp_path, bodies, rig, name):
    lo = skeleton.SKELETON[skeleton.body_index("left_knee")].limit_deg[0]
    for row in retarget_errors(tmp_path, bodies, rig, name):
        for key in ("left_knee", "right_knee", "left_hip", "right_hip"):
            mean, worst = row[key]
            assert mean < 3.0 and worst < 10.0, (row["body"], key, mean, worst)
        for side in ("left", "right"):
            p95, worst = row[f"{side}_foot"]
            assert worst < 0.020, (row["body"], side, p95, worst)
            assert row[f"{side}_knee_min_deg"] >= lo - 1e-3, (row["body"], side, row[f"{side}_knee_min_deg"])
