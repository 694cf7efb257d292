"""Writing a :class:`~shapeverse_warp.motion.clip.MotionClip` as a BVH file on the canonical skeleton (the
counterpart of :func:`shapeverse_warp.motion.bvh.load_bvh`).
"""

from __future__ import annotations

import numpy as np

from shapeverse_warp import maths as rm
from shapeverse_warp.body import skeleton
from shapeverse_warp.motion import _common
from shapeverse_warp.motion.clip import MotionClip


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
