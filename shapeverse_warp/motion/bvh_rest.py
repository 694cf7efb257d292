"""Rest and pose corrections of a BVH rig (:mod:`shapeverse_warp.motion.bvh`): the rig's rest frame from its
legs and hips, each mapped body's rest correction ``E_b = Δ_b R`` (T-pose bone direction onto the file's
rest bone; :data:`REST_TOLERANCE_DEG`, :data:`LEG_REST_TOLERANCE_DEG`, :data:`ANTIPARALLEL_DEG`), the limb chain
checks, and the corrections of a rig that does not stand in its OFFSET pose.
"""

from __future__ import annotations

import numpy as np

from shapeverse_warp import maths as rm
from shapeverse_warp.body import skeleton
from shapeverse_warp.motion import _common, orient, rigs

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


def rest_frame(path, joints, rest, mapping):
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


def _bone_child(b):
    """The canonical body that body ``b``'s bone points at (spine3: the neck, an ankle: its toe, else the only
    child), or None (the pelvis, a hand, a body with several children)."""
    child = {"spine3": "neck", "left_ankle": "left_toe", "right_ankle": "right_toe"}.get(skeleton.BODY_NAMES[b], "")
    if child == "":
        kids = skeleton.children(b)
        child = skeleton.BODY_NAMES[kids[0]] if len(kids) == 1 else None
    return child


def _file_bone(joints, j):
    """File joint ``j``'s own bone (file units, its local frame): its only child's offset, else its end site's,
    else None."""
    if len(joints[j].children) == 1:
        return joints[joints[j].children[0]].offset
    return joints[j].end_offset


def _bone(joints, rest, mapping, b):
    """The file's rest bone of canonical body ``b`` (file units, file axes), or None."""
    j = mapping[b]
    child = _bone_child(b)
    if child is not None and skeleton.body_index(child) in mapping:
        bone = rest[mapping[skeleton.body_index(child)]] - rest[j]
    elif skeleton.BODY_NAMES[b] == "pelvis" or (child is not None and skeleton.children(b)):
        return None  # the mapped child is missing: its position is unknown
    else:
        bone = _file_bone(joints, j)
    return bone if bone is not None and np.linalg.norm(bone) > 1e-9 else None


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
    child = _bone_child(b)
    if child is not None and skeleton.body_index(child) in mapping:
        bone = rm.quat_rotate_inv(glob[j], pos[mapping[skeleton.body_index(child)]] - pos[j]).mean(axis=0)
    else:
        bone = _file_bone(joints, j)
    return bone if bone is not None and np.linalg.norm(bone) > 0.01 * leg else None
