"""What the ground-contact cleanup (:mod:`shapeverse_warp.motion.contact`) changed, per body: joint angles and stances
of the source against the cleaned reference (:func:`change_report`, :func:`source_comparison`).
"""

from __future__ import annotations

import numpy as np

from shapeverse_warp import maths as rm
from shapeverse_warp.body import skeleton
from shapeverse_warp.motion.contact_geometry import Z_AXIS, capsule_low, forward_kinematics, point_speed, runs_of


def source_positions(clip):
    """The source's joint positions (F, B, 3) [m] and what they come from: the file's own forward kinematics
    (``clip.source_pos``), else the clip's rotations on its straight rest skeleton."""
    if getattr(clip, "source_pos", None) is not None and clip.source_pos.shape[0] == clip.frame_count:
        return np.asarray(clip.source_pos, dtype=np.float64), "file"
    from shapeverse_warp.motion.orient import rest_skeleton_positions

    return rest_skeleton_positions(clip.joint_rot, clip.root_pos, clip.source_leg_length), "clip rotations"


def _unit(v):
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-12)


def joint_angles(pos) -> dict:
    """Joint-line angles [deg] per frame from joint positions (F, B, 3) (NaN where a joint is missing): per side
    ``knee`` (hip->knee vs knee->ankle), ``hip`` (the thigh's pitch: signed angle from straight down to the
    hip->knee line projected on the plane normal to the right->left hip line, about that line's negative,
    flexion positive; the pelvis tilt included), ``ankle`` (knee->ankle vs ankle->toe) and ``elbow``
    (shoulder->elbow vs elbow->wrist)."""
    def p(name):
        return pos[:, skeleton.body_index(name)]

    def between(a, b):
        return np.degrees(np.arccos(np.clip(np.sum(_unit(a) * _unit(b), -1), -1.0, 1.0)))

    lateral = _unit(p("left_hip") - p("right_hip"))
    out = {}
    for side in ("left", "right"):
        thigh = p(f"{side}_knee") - p(f"{side}_hip")
        out[f"{side}_knee"] = between(thigh, p(f"{side}_ankle") - p(f"{side}_knee"))
        flat = thigh - np.sum(thigh * lateral, -1, keepdims=True) * lateral
        down = np.broadcast_to(-Z_AXIS, flat.shape)
        out[f"{side}_hip"] = np.degrees(np.arctan2(np.sum(np.cross(down, flat) * -lateral, -1),
                                                   np.sum(down * flat, -1)))
        shank = p(f"{side}_ankle") - p(f"{side}_knee")
        out[f"{side}_ankle"] = between(shank, p(f"{side}_toe") - p(f"{side}_ankle"))
        upper = p(f"{side}_elbow") - p(f"{side}_shoulder")
        out[f"{side}_elbow"] = between(upper, p(f"{side}_wrist") - p(f"{side}_elbow"))
    return out


def source_stances(source_pos, side, fps):
    """(start, stop) frame runs where the source's foot is planted: its toe joint within 2 cm of its floor (the
    lowest of the ankle and toe joints above their own lowest heights over the clip) and slower than 0.5 m/s on
    the ground plane, at least 3 frames; and the foot's height above the ground per frame (F,) [m]."""
    ankle, toe = source_pos[:, skeleton.body_index(f"{side}_ankle")], source_pos[:, skeleton.body_index(f"{side}_toe")]
    joints = np.stack([ankle[:, 2], toe[:, 2]], -1)
    height = (joints - joints.min(axis=0)).min(axis=-1)
    speed = np.r_[0.0, np.linalg.norm(np.diff(toe[:, :2], axis=0), axis=-1) * fps]
    runs = [(int(a), int(b)) for a, b in runs_of((height < 0.02) & (speed < 0.5)) if b - a >= 3]
    return runs, height


def _stats(x):
    x = np.asarray(x, dtype=np.float64)
    x = x[np.isfinite(x)]
    return {"mean": round(float(x.mean()), 2), "max": round(float(x.max()), 2)} if len(x) else None


def source_comparison(source_pos, body_pos, body_knee_deg, foot_low, leg_scale, fps, kind="file") -> dict:
    """The retargeted body against the source's own forward kinematics (JSON-ready; see :func:`change_report`).

    ``source_pos`` (F, B, 3) [m] the source's joints (NaN: none), ``body_pos`` (F, B, 3) the body's joints,
    ``body_knee_deg`` {side: (F,)} the body's knee hinge angles, ``foot_low`` {side: (F,)} the lowest point of
    the body's foot capsules [m], ``leg_scale`` the body's leg length over the source's."""
    src, body = joint_angles(source_pos), joint_angles(body_pos)
    angles = {}
    for key in src:
        err = _stats(np.abs(body[key] - src[key]))
        if err is not None:
            angles[key] = {**err, "source_range": [round(float(np.nanmin(src[key])), 1),
                                                   round(float(np.nanmax(src[key])), 1)],
                           "body_range": [round(float(np.nanmin(body[key])), 1), round(float(np.nanmax(body[key])), 1)]}
    feet = {}
    for side in ("left", "right"):
        if np.isnan(source_pos[:, skeleton.body_index(f"{side}_toe")]).any() or \
                np.isnan(source_pos[:, skeleton.body_index(f"{side}_ankle")]).any():
            continue
        runs, height = source_stances(source_pos, side, fps)
        toe_src = source_pos[:, skeleton.body_index(f"{side}_toe"), :2]
        toe_body = body_pos[:, skeleton.body_index(f"{side}_toe"), :2]
        slides = [(float(np.linalg.norm(toe_body[a:b] - toe_body[a], axis=-1).max()),
                   float(np.linalg.norm(toe_src[a:b] - toe_src[a], axis=-1).max() * leg_scale)) for a, b in runs]
        on = height < 0.01
        low = foot_low[side]
        feet[side] = {
            "stances": len(runs),
            "body_slide_max_m": round(max(b for b, _ in slides), 4) if slides else None,
            "actor_slide_max_m": round(max(a for _, a in slides), 4) if slides else None,
            "slide_excess_max_m": round(max(b - a for b, a in slides), 4) if slides else None,
            "source_ground_frames": int(on.sum()),
            "ground_offset_max_m": round(float(np.abs(low[on]).max()), 4) if on.any() else None,
            "ground_offset_mean_m": round(float(low[on].mean()), 4) if on.any() else None,
            "height_offset_mean_m": round(float(np.abs(low - leg_scale * height).mean()), 4),
            "height_offset_max_m": round(float(np.abs(low - leg_scale * height).max()), 4),
            "knee_hinge_min_deg": round(float(body_knee_deg[side].min()), 2),
        }
    return {"from": kind, "joint_angle_error_deg": angles, "feet": feet}


def change_report(source_rot, source_root, joint_rot, root_pos, joint_offset, capsule_center, capsule_axis,
                  capsule_half_length, capsule_radius, ground, fps, source_pos=None, source_kind="file",
                  leg_scale=1.0) -> dict:
    """What the cleanup changed on one body, and where its feet are (JSON-ready).

    The source is the clip's pose on this body before the cleanup (``source_rot`` (F, B, 4), root
    ``source_root`` (F, 3), with the knee and hip rest corrections of :func:`unbend_knees`, which keep the
    source's joint lines); the result is ``joint_rot`` / ``root_pos``. Keys:

    * ``joint_change_deg``: per body with any change, ``{"max": .., "mean": ..}`` of the angle of
      (source local rotation)⁻¹ · (result local rotation) over the frames [deg];
    * ``changed_frames``: per such body, the fraction of frames where it changed by more than 1°;
    * ``pelvis_height_change_m``: max and mean |Δz| of the root [m];
    * ``feet``: per foot, ``ground_frames``, the lowest point's height on those frames (``max_height_m``,
      ``mean_height_m``), the lowest point anywhere (``min_height_m``, below 0 is penetration) and the toe
      joint's ground-plane speed on the ``touching_frames`` (lowest point within 5 mm of the ground:
      ``max_slide_m_s``, ``mean_slide_m_s``);
    * ``source`` (with ``source_pos`` (F, B, 3), the source's own joints [m], :func:`source_comparison`): the
      result against the source itself rather than against the clip's pose on this body: ``from`` (``file``: the
      file's own forward kinematics; ``clip rotations``: the clip's rotations on its straight rest skeleton, for
      formats without positions), ``joint_angle_error_deg`` per joint of :func:`joint_angles` (``mean``, ``max``
      of |body − source|, and both ranges), and per foot over the source's stances (:func:`source_stances`) the
      largest ground-plane travel of the toe joint from where each began, the body's and the actor's scaled by
      ``leg_scale`` (``body_slide_max_m``, ``actor_slide_max_m``, the largest difference ``slide_excess_max_m``),
      the body's lowest foot point on the frames the source's foot is on the ground (within 1 cm:
      ``ground_offset_max_m`` of its absolute value, ``ground_offset_mean_m``), its difference from the source's
      foot height scaled (``height_offset_mean_m``, ``height_offset_max_m``) and the knee hinge's lowest angle.
    """
    rel = rm.quat_mul(rm.quat_conj(source_rot), joint_rot)
    angle = np.degrees(2.0 * np.arctan2(np.linalg.norm(rel[..., :3], axis=-1), np.abs(rel[..., 3])))
    changes, frames_changed = {}, {}
    for b, name in enumerate(skeleton.BODY_NAMES):
        if b == 0 or angle[:, b].max() < 0.05:
            continue
        changes[name] = {"max": round(float(angle[:, b].max()), 2), "mean": round(float(angle[:, b].mean()), 2)}
        frames_changed[name] = round(float(np.mean(angle[:, b] > 1.0)), 3)
    dz = np.abs(root_pos[:, 2] - source_root[:, 2])
    pos, quat = forward_kinematics(joint_offset[None], root_pos[None], joint_rot[None])
    pos, quat = pos[0], quat[0]
    feet, lows_by_side = {}, {}
    for j, side in enumerate(("left", "right")):
        lows = []
        for part in ("ankle", "toe"):
            k = skeleton.body_index(f"{side}_{part}")
            lows.append(capsule_low(pos[:, k], quat[:, k], capsule_center[k], capsule_axis[k],
                                    capsule_half_length[k], capsule_radius[k]))
        low = np.minimum(*lows)
        lows_by_side[side] = low
        toe = pos[:, skeleton.body_index(f"{side}_toe")]
        speed = point_speed(toe[None], fps)[0]
        on = ground[:, j]
        touching = low <= 0.005
        feet[side] = {
            "ground_frames": int(on.sum()),
            "max_height_m": round(float(low[on].max()), 4) if on.any() else None,
            "mean_height_m": round(float(low[on].mean()), 4) if on.any() else None,
            "min_height_m": round(float(low.min()), 4),
            "touching_frames": int(touching.sum()),
            "max_slide_m_s": round(float(speed[touching].max()), 4) if touching.any() else None,
            "mean_slide_m_s": round(float(speed[touching].mean()), 4) if touching.any() else None,
        }
    out = {"joint_change_deg": changes, "changed_frames": frames_changed,
           "pelvis_height_change_m": {"max": round(float(dz.max()), 4), "mean": round(float(dz.mean()), 4)},
           "feet": feet}
    if source_pos is not None:
        knees = {side: np.degrees(rm.quat_twist_angle(joint_rot[:, skeleton.body_index(f"{side}_knee")],
                                                      skeleton.joint_axes()[skeleton.body_index(f"{side}_knee")]))
                 for side in ("left", "right")}
        out["source"] = source_comparison(source_pos, pos, knees, lows_by_side, leg_scale, fps, source_kind)
    return out
