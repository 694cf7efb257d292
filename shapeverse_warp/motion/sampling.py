"""Clip time model on the host (production): sampling between frames and the cycle map of looping clips.

The retargeting kernel (:mod:`shapeverse_warp.kernels.retarget`) implements the same model on the device,
and the tests check it against a NumPy twin (``retarget.py`` among the kernels' twins). This
module is the package's host version (vectorised over sample times). The cycle map (:func:`cycle_parameters`,
:func:`cycle_transform`) has this one host implementation, which the twin uses as well, so the kernel test
checks it; the sampling between frames is written apart from the twin's per-sample loop.

* A clip of ``F`` frames at ``fps`` lasts ``T = (F - 1) / fps``.
* Looping clips: ``k = floor(t / T)`` whole cycles have passed; the phase ``t - k T`` is sampled between
  frames (slerp for rotations, lerp for the root), then the cycle map ``M(x) = R_z(ψ) (x - p0) + pL``
  (ground plane; ``M(q) = R_z(ψ) q`` for the root rotation) is applied ``k`` times (``k < 0``: the inverse).
* Non-looping clips clamp ``t`` to ``[0, T]``.

Quaternions x, y, z, w.
"""

from __future__ import annotations

import numpy as np

from shapeverse_warp import maths

_Z = np.array([0.0, 0.0, 1.0])


def cycle_parameters(root_pos, root_rot, cycle_yaw=None):
    """Cycle map of a looping clip: (heading change ψ [rad] in [-π, π), first root p0 (3,), last root pL (3,)).

    ``cycle_yaw`` None: the root's heading change from the first frame to the last.
    """
    if cycle_yaw is None:
        psi = float(maths.heading_angle(root_rot[-1]) - maths.heading_angle(root_rot[0]))
    else:
        psi = float(cycle_yaw)
    psi = (psi + np.pi) % (2.0 * np.pi) - np.pi
    return psi, np.asarray(root_pos[0], dtype=np.float64), np.asarray(root_pos[-1], dtype=np.float64)


def cycle_transform(k, psi, p0, pl):
    """``M^k`` as (yaw [rad], ground-plane offset (3,)), ``M^k(x) = R_z(yaw) x + offset``; ``k < 0`` the inverse.

    Composed step by step (``|k|`` steps) as the kernel does, exact for any heading change. The one host
    implementation of the cycle map: the kernel's NumPy twin uses it too, and the kernel test checks it.
    """
    k = int(k)
    flat = np.array([1.0, 1.0, 0.0])
    step, src, dst = (psi, p0 * flat, pl * flat) if k >= 0 else (-psi, pl * flat, p0 * flat)
    turn = maths.quat_from_axis_angle(_Z, step)
    offset = np.zeros(3)
    for _ in range(abs(k)):
        offset = maths.quat_rotate(turn, offset - src) + dst
    return step * abs(k), offset


def sample_clip(joint_rot, root_pos, fps, loop, times, cycle_yaw=None):
    """A clip at arbitrary times: (root_pos (S, 3) [m], joint_rot (S, B, 4)), the root rotation (body 0)
    including the cycle yaw.

    Args:
        joint_rot: local rotations (F, B, 4), body 0 the root's world rotation; root_pos: (F, 3) [m].
        fps: frame rate [Hz]; loop: whether the clip loops; times: sample times [s], (S,).
        cycle_yaw: heading change per cycle [rad] (see :func:`cycle_parameters`).
    """
    joint_rot = np.asarray(joint_rot, dtype=np.float64)
    root_pos = np.asarray(root_pos, dtype=np.float64)
    times = np.atleast_1d(np.asarray(times, dtype=np.float64))
    frame_count = joint_rot.shape[0]
    duration = (frame_count - 1) / fps
    if frame_count < 2 or duration <= 0.0:
        return (np.repeat(root_pos[:1], len(times), axis=0),
                np.repeat(joint_rot[:1], len(times), axis=0))
    if loop:
        cycles = np.floor(times / duration).astype(np.int64)
        phase = times - cycles * duration
    else:
        cycles = np.zeros(len(times), dtype=np.int64)
        phase = np.clip(times, 0.0, duration)
    f = phase * fps
    i0 = np.minimum(np.floor(f).astype(np.int64), frame_count - 2)
    w = np.clip(f - i0, 0.0, 1.0)
    rot = maths.quat_slerp(joint_rot[i0], joint_rot[i0 + 1], np.repeat(w[:, None], joint_rot.shape[1], 1))
    pos = (1.0 - w)[:, None] * root_pos[i0] + w[:, None] * root_pos[i0 + 1]
    if np.any(cycles != 0):
        psi, p0, pl = cycle_parameters(root_pos, joint_rot[:, 0], cycle_yaw)
        maps = {int(k): cycle_transform(k, psi, p0, pl) for k in np.unique(cycles)}
        yaw = np.array([maps[int(k)][0] for k in cycles])
        offset = np.stack([maps[int(k)][1] for k in cycles])
        turn = maths.quat_from_axis_angle(_Z, yaw)
        moved = cycles != 0
        pos = np.where(moved[:, None], maths.quat_rotate(turn, pos) + offset, pos)
        rot[:, 0] = np.where(moved[:, None], maths.quat_mul(turn, rot[:, 0]), rot[:, 0])
    return pos, rot
