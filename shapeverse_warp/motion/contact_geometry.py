"""Host geometry and per-frame signal filters of the ground-contact cleanup (:mod:`shapeverse_warp.motion.contact`):
forward kinematics, capsule segments and their lowest points, hysteresis labels, runs, fades and (looped)
smoothing. NumPy float64.
"""

from __future__ import annotations

import numpy as np

from shapeverse_warp import maths as rm
from shapeverse_warp.body import skeleton

Z_AXIS = np.array([0.0, 0.0, 1.0])
X_AXIS = np.array([1.0, 0.0, 0.0])


def axis_angle(axis, angle):
    """Quaternions of rotations by ``angle`` [rad] (...) about unit ``axis`` (..., 3), broadcast."""
    angle = np.asarray(angle, dtype=np.float64)[..., None]
    axis = np.asarray(axis, dtype=np.float64)
    xyz = axis * np.sin(0.5 * angle)
    return np.concatenate([xyz, np.broadcast_to(np.cos(0.5 * angle), xyz.shape[:-1] + (1,))], -1)


# --- geometry --------------------------------------------------------------------------------------------

def forward_kinematics(joint_offset, root_pos, joint_rot):
    """Batched FK: offsets (U, B, 3), root (U, F, 3), local rotations (U, F, B, 4) -> (pos, quat) (U, F, B, ·)."""
    u, f, b = joint_rot.shape[:3]
    pos = np.zeros((u, f, b, 3))
    quat = np.zeros((u, f, b, 4))
    for k, p in enumerate(skeleton.BODY_PARENTS):
        if p < 0:
            pos[:, :, k] = root_pos
            quat[:, :, k] = joint_rot[:, :, k]
        else:
            pos[:, :, k] = pos[:, :, p] + rm.quat_rotate(quat[:, :, p], joint_offset[:, None, k])
            quat[:, :, k] = rm.quat_mul(quat[:, :, p], joint_rot[:, :, k])
    return pos, quat


def capsule_segment(pos, quat, center, axis, half):
    """World end points of capsules: body pos (..., 3), quat (..., 4), body-frame centre/axis/half-length."""
    c = pos + rm.quat_rotate(quat, center)
    a = rm.quat_rotate(quat, axis) * half[..., None]
    return c - a, c + a


def capsule_low(pos, quat, center, axis, half, radius):
    """Lowest z of capsules (same shapes as :func:`capsule_segment`)."""
    c = pos + rm.quat_rotate(quat, center)
    a = rm.quat_rotate(quat, axis)
    return c[..., 2] - np.abs(a[..., 2]) * half - radius


def segment_distance(p0, p1, q0, q1):
    """Distance between segments p0-p1 and q0-q1 (..., 3): the one definition, in ``shapeverse_warp.geometry``."""
    from shapeverse_warp.geometry import segment_distance as shared

    return shared(p0, p1, q0, q1)


# --- labels over time ------------------------------------------------------------------------------------

def hysteresis(enter, stay):
    """Boolean state per frame (..., F): on where ``enter``, kept while ``stay``."""
    out = np.zeros(enter.shape, dtype=bool)
    state = np.zeros(enter.shape[:-1], dtype=bool)
    for f in range(enter.shape[-1]):
        state = np.where(state, stay[..., f], enter[..., f])
        out[..., f] = state
    return out


def runs_of(mask):
    """(start, stop) of the True runs of a 1-D mask."""
    padded = np.concatenate([[False], mask, [False]])
    edges = np.flatnonzero(np.diff(padded.astype(np.int8)))
    return list(zip(edges[::2], edges[1::2]))


def drop_short(mask, min_frames):
    out = mask.copy()
    for row in np.ndindex(mask.shape[:-1]):
        for a, b in runs_of(mask[row]):
            if b - a < min_frames:
                out[row][a:b] = False
    return out


def fade_out(values, mask, frames):
    """``values`` (..., F, C) kept where ``mask`` (..., F), faded linearly to 0 over ``frames`` frames on
    both sides of every run, zero elsewhere (two neighbouring fades are summed, at most full weight)."""
    out = np.zeros_like(values)
    total = np.zeros(values.shape[:-1])
    n = values.shape[-2]
    for row in np.ndindex(mask.shape[:-1]):
        for a, b in runs_of(mask[row]):
            out[row][a:b] = values[row][a:b]
            total[row][a:b] = 1.0
            for k in range(1, frames + 1):
                w = 1.0 - k / (frames + 1)
                for frame, edge in ((a - k, a), (b - 1 + k, b - 1)):
                    if 0 <= frame < n and not mask[row][frame]:
                        out[row][frame] += w * values[row][edge]
                        total[row][frame] += w
    scale = np.where(total > 1.0, total, 1.0)
    return out / scale[..., None]


def smooth_series(x, frames, loop_period=None):
    """Moving average over ±frames along the last axis (periodic with ``loop_period`` frames)."""
    if frames <= 0:
        return x
    kernel = np.ones(2 * frames + 1) / (2 * frames + 1)
    return _filter(x, frames, loop_period, lambda w: np.tensordot(w, kernel, axes=([-1], [0])))


def max_filter(x, frames, loop_period=None):
    if frames <= 0:
        return x
    return _filter(x, frames, loop_period, lambda w: w.max(axis=-1))


def _filter(x, frames, loop_period, reduce):
    if loop_period is not None:
        body = x[..., :loop_period]
        ext = np.concatenate([body[..., -frames:], body, body[..., :frames]], axis=-1)
    else:
        ext = np.concatenate([np.repeat(x[..., :1], frames, -1), x, np.repeat(x[..., -1:], frames, -1)], -1)
    windows = np.lib.stride_tricks.sliding_window_view(ext, 2 * frames + 1, axis=-1)
    out = reduce(windows)
    if loop_period is not None:
        out = np.concatenate([out, out[..., :x.shape[-1] - loop_period]], axis=-1)
    return out


def unroll(x, loop, period):
    """Three cycles (previous, this, next) of a per-frame array (U, F, ...) for a looping clip."""
    if not loop:
        return x
    return np.concatenate([x[:, :period]] * 3, axis=1)


def point_speed(x, fps, dims=2):
    """Central-difference speed of positions (U, F, 3) -> (U, F): on the ground plane (``dims=2``) or 3-D."""
    if x.shape[1] < 2:
        return np.zeros(x.shape[:2])
    return np.linalg.norm(np.gradient(x[..., :dims], axis=1) * fps, axis=-1)


def speed_into(x, fps):
    """Ground-plane speed into each frame (backward difference; the first frame's forward) (U, F, 3) -> (U, F)."""
    if x.shape[1] < 2:
        return np.zeros(x.shape[:2])
    step = np.diff(x[..., :2], axis=1)
    return np.linalg.norm(np.concatenate([step[:, :1], step], axis=1) * fps, axis=-1)


def middle_cycle(x, loop, period):
    """The middle cycle of an unrolled per-frame array, the wrap frame appended."""
    if not loop:
        return x
    mid = x[:, period:2 * period]
    return np.concatenate([mid, mid[:, :1]], axis=1)
