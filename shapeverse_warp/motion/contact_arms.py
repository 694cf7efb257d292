"""The arms of the ground-contact cleanup (:mod:`shapeverse_warp.motion.contact`, step 7): each shoulder turned
outward by the smallest angle on a 1 degree grid that clears the trunk and leg capsules.
"""

from __future__ import annotations

import numpy as np

from shapeverse_warp import maths as rm
from shapeverse_warp.body import skeleton
from shapeverse_warp.motion.contact_geometry import (
    X_AXIS,
    axis_angle,
    capsule_segment,
    max_filter,
    segment_distance,
    smooth_series,
)

ARM_BODIES = {side: tuple(skeleton.body_index(f"{side}_{p}") for p in ("shoulder", "elbow", "wrist"))
              for side in ("left", "right")}
ARM_OBSTACLES = ("pelvis", "spine1", "spine2", "left_hip", "right_hip", "left_knee", "right_knee")
"""Capsules the arm capsules must stay out of; forearm and hand also avoid ``spine3`` (the chest, which the
upper arm meets at the shoulder by construction)."""


def arm_pairs():
    """(arm body, obstacle body) pairs the arm cleanup keeps apart."""
    pairs = []
    chest = skeleton.body_index("spine3")
    for side in ("left", "right"):
        shoulder, elbow, wrist = ARM_BODIES[side]
        for arm in (shoulder, elbow, wrist):
            for name in ARM_OBSTACLES:
                pairs.append((arm, skeleton.body_index(name)))
        pairs += [(elbow, chest), (wrist, chest)]
    return pairs


ARM_CHUNK = 4096
"""Frames (times bodies) whose arm clearance is searched at once: memory stays bounded on long files."""
ARM_BLOCK = 8
"""Grid angles tried at once where the arm is not yet clear."""


def _arm_clear(rot, pos, quat, off, center, axis, half, radius, s, side, forward, uu, ff, angles):
    """Whether the arm of ``side`` turned outward by each of ``angles`` [rad] (K,) clears every obstacle by
    ``arm_clearance``, for the (body, frame) items ``uu``, ``ff`` (n,): (n, K) booleans."""
    shoulder, elbow, wrist = ARM_BODIES[side]
    sign = 1.0 if side == "left" else -1.0
    turn = axis_angle(forward[uu, ff][:, None], sign * angles[None, :])  # (n, K, 4)
    q_s = rm.quat_mul(turn, quat[uu, ff, shoulder][:, None])
    q_e = rm.quat_mul(q_s, rot[uu, ff, elbow][:, None])
    q_w = rm.quat_mul(q_e, rot[uu, ff, wrist][:, None])
    p_s = np.broadcast_to(pos[uu, ff, shoulder][:, None], q_s.shape[:-1] + (3,))
    p_e = p_s + rm.quat_rotate(q_s, off[uu, elbow][:, None])
    p_w = p_e + rm.quat_rotate(q_e, off[uu, wrist][:, None])
    posed = {shoulder: (p_s, q_s), elbow: (p_e, q_e), wrist: (p_w, q_w)}

    def seg(k, p, q):
        return capsule_segment(p, q, center[uu, k][:, None], axis[uu, k][:, None], half[uu, k][:, None])

    obstacles = {}
    clear = np.ones(q_s.shape[:-1], dtype=bool)
    for arm, obstacle in arm_pairs():
        if arm not in posed:
            continue
        if obstacle not in obstacles:
            obstacles[obstacle] = seg(obstacle, pos[uu, ff, obstacle][:, None], quat[uu, ff, obstacle][:, None])
        a0, a1 = seg(arm, *posed[arm])
        b0, b1 = obstacles[obstacle]
        gap = segment_distance(a0, a1, b0, b1) - radius[uu, arm][:, None] - radius[uu, obstacle][:, None]
        clear &= gap >= s.arm_clearance
    return clear


def _arm_need(rot, pos, quat, off, center, axis, half, radius, s, side, forward, grid):
    """The smallest grid angle [rad] (U, F) that clears the arm of ``side`` (the last where none does):
    the unturned arm is tried first and the grid searched only where it is not clear, in chunks of
    :data:`ARM_CHUNK` items, so time and memory grow linearly with the frames."""
    u, frames = rot.shape[:2]
    uu, ff = np.repeat(np.arange(u), frames), np.tile(np.arange(frames), u)
    need = np.zeros(u * frames)
    args = (rot, pos, quat, off, center, axis, half, radius, s, side, forward)
    for lo in range(0, len(uu), ARM_CHUNK):
        todo = np.arange(lo, min(lo + ARM_CHUNK, len(uu)))
        need[todo] = grid[-1]
        # The grid in blocks (the unturned arm, then 8 angles at a time), each tried only where no smaller
        # angle cleared: the first clear angle, as a search of the whole grid would find it.
        for start in [0, *range(1, len(grid), ARM_BLOCK)]:
            if not len(todo):
                break
            angles = grid[start:1] if start == 0 else grid[start:start + ARM_BLOCK]
            clear = _arm_clear(*args, uu[todo], ff[todo], angles)
            found = clear.any(-1)
            need[todo[found]] = angles[clear[found].argmax(-1)]
            todo = todo[~found]
    return need.reshape(u, frames)


def arms_out_of_body(rot, pos, quat, off, center, axis, half, radius, s, smooth, loop, period):
    u, frames = rot.shape[:2]
    out = np.zeros((u, frames, 2))
    grid = np.radians(np.arange(0.0, s.arm_max_deg + 0.5, 1.0))
    forward = rm.quat_rotate(rm.heading_quat(quat[:, :, 0]), X_AXIS)  # (U, F, 3)

    for j, side in enumerate(("left", "right")):
        shoulder, elbow, wrist = ARM_BODIES[side]
        sign = 1.0 if side == "left" else -1.0
        need = _arm_need(rot, pos, quat, off, center, axis, half, radius, s, side, forward, grid)
        angle = smooth_series(max_filter(need, smooth, period if loop else None), smooth, period if loop else None)
        angle = np.maximum(angle, need)
        out[..., j] = np.degrees(angle)
        turn = axis_angle(forward, sign * angle)
        collar = skeleton.BODY_PARENTS[shoulder]
        q_new = rm.quat_mul(turn, quat[:, :, shoulder])
        rot[:, :, shoulder] = np.where((angle > 0.0)[..., None],
                                       rm.quat_normalize(rm.quat_mul(rm.quat_conj(quat[:, :, collar]), q_new)),
                                       rot[:, :, shoulder])
    return out
