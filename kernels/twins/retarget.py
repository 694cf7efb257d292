"""NumPy twin of :mod:`shapeverse_warp.kernels.retarget`: clip sampling and per-body reference FK.

A test oracle only: production samples clips with :mod:`shapeverse_warp.motion.sampling`, written apart
from this file except for the cycle map (``cycle_parameters``, ``cycle_transform``), which has one host
implementation, there, checked here against the kernel. Quaternions are x, y, z, w. Shapes: ``F`` clip
frames, ``B`` bodies, ``N`` environments.

Clip time model (the kernel implements exactly the same):

* A clip of ``F`` frames at ``fps`` has duration ``T = (F - 1) / fps``.
* Looping clips: ``k = floor(t / T)`` whole cycles have passed, the phase ``t - k T`` is sampled between
  frames (slerp for rotations, lerp for the root position), then the cycle map is applied ``k`` times. The
  cycle map ``M`` takes the first frame's root onto the last frame's: ``M(x) = R(ψ) (x - p0) + pL`` in the
  ground plane and ``M(q) = R_z(ψ) q`` for the root rotation, with ``p0``, ``pL`` the first and last root
  positions and ``ψ`` the heading change over the cycle. ``k`` may be negative (inverse map).
* Non-looping clips clamp ``t`` to ``[0, T]``.
"""

from __future__ import annotations

import numpy as np

from shapeverse_warp.kernels.twins import math as rm
from shapeverse_warp.motion.sampling import cycle_parameters, cycle_transform

__all__ = ["cycle_parameters", "cycle_transform", "sample_clip"]


def sample_clip(joint_rot, root_pos, fps, loop, times, cycle_yaw=None):
    """Sample a clip at arbitrary times.

    Args:
        joint_rot: local joint rotations (x, y, z, w), body 0 = root rotation in the world, shape (F, B, 4).
        root_pos: root (pelvis joint) positions [m], shape (F, 3).
        fps: frame rate [Hz].
        loop: whether the clip loops (root drift accumulates over cycles).
        times: sample times [s], shape (S,).
        cycle_yaw: heading change per cycle [rad] (see :func:`cycle_parameters`).

    Returns:
        (root_pos (S, 3) [m], joint_rot (S, B, 4)) with the root rotation (body 0) including cycle yaw.
    """
    joint_rot = np.asarray(joint_rot, dtype=np.float64)
    root_pos = np.asarray(root_pos, dtype=np.float64)
    times = np.atleast_1d(np.asarray(times, dtype=np.float64))
    frame_count = joint_rot.shape[0]
    duration = (frame_count - 1) / fps
    psi, p0, pl = cycle_parameters(root_pos, joint_rot[:, 0], cycle_yaw)
    out_pos = np.empty((len(times), 3))
    out_rot = np.empty((len(times),) + joint_rot.shape[1:])
    for s, t in enumerate(times):
        k = 0
        if frame_count < 2 or duration <= 0.0:
            out_pos[s] = root_pos[0]
            out_rot[s] = joint_rot[0]
            continue
        if loop:
            k = int(np.floor(t / duration))
            phase = t - k * duration
        else:
            phase = min(max(t, 0.0), duration)
        f = phase * fps
        i0 = min(int(np.floor(f)), frame_count - 2)
        w = min(max(f - i0, 0.0), 1.0)
        rot = rm.quat_slerp(joint_rot[i0], joint_rot[i0 + 1], np.full(joint_rot.shape[1], w))
        pos = (1.0 - w) * root_pos[i0] + w * root_pos[i0 + 1]
        if k != 0:
            yaw, offset = cycle_transform(k, psi, p0, pl)
            qz = rm.quat_from_axis_angle(np.array([0.0, 0.0, 1.0]), yaw)
            pos = rm.quat_rotate(qz, pos) + offset
            rot[0] = rm.quat_mul(qz, rot[0])
        out_pos[s] = pos
        out_rot[s] = rot
    return out_pos, out_rot


def forward_kinematics(parents, joint_offset, root_pos, joint_rot):
    """World body positions and rotations from local rotations.

    Args:
        parents: parent index per body, shape (B,), -1 for the root.
        joint_offset: joint position in the parent frame at rest [m], shape (B, 3).
        root_pos: root position [m], shape (3,).
        joint_rot: local rotations (x, y, z, w), body 0 in the world, shape (B, 4).

    Returns:
        (body_pos (B, 3) [m], body_quat (B, 4)).
    """
    body_count = len(parents)
    pos = np.zeros((body_count, 3))
    quat = np.zeros((body_count, 4))
    for b in range(body_count):
        p = parents[b]
        if p < 0:
            pos[b] = root_pos
            quat[b] = joint_rot[b]
        else:
            pos[b] = pos[p] + rm.quat_rotate(quat[p], joint_offset[b])
            quat[b] = rm.quat_mul(quat[p], joint_rot[b])
    return pos, quat


def lowest_point(body_pos, body_quat, capsule_center, capsule_axis, capsule_half_length, capsule_radius):
    """Lowest z [m] of a character's capsules; inputs (B, 3), (B, 4), (B, 3), (B, 3), (B,), (B,)."""
    center = body_pos + rm.quat_rotate(body_quat, capsule_center)
    axis = rm.quat_rotate(body_quat, capsule_axis)
    reach = np.abs(axis[:, 2]) * capsule_half_length + capsule_radius
    return float(np.min(center[:, 2] - reach))


def root_height_offsets(clip_joint_rot, clip_root_pos, parents, joint_offset, capsule_center, capsule_axis,
                        capsule_half_length, capsule_radius, leg_scale):
    """Per-body root height offset [m], shape (Nb,): makes the lowest capsule point over the clip z = 0.

    Every frame of the clip is posed (no cycle map) with the root at ``leg_scale * clip_root_pos``.
    Body arrays have a leading (Nb,) axis; ``leg_scale`` is (Nb,).
    """
    body_total = joint_offset.shape[0]
    out = np.zeros(body_total)
    for i in range(body_total):
        lowest = np.inf
        for f in range(clip_joint_rot.shape[0]):
            pos, quat = forward_kinematics(parents, joint_offset[i], leg_scale[i] * clip_root_pos[f],
                                           clip_joint_rot[f])
            lowest = min(lowest, lowest_point(pos, quat, capsule_center[i], capsule_axis[i],
                                              capsule_half_length[i], capsule_radius[i]))
        out[i] = -lowest
    return out


def evaluate_reference(clip_joint_rot, clip_root_pos, fps, loop, cycle_yaw, parents, joint_offset, leg_scale,
                       root_height_offset, times, table_index=None, env_mask=None, out=None):
    """Twin of ``evaluate_reference_kernel``: reference state of every env at its clip time.

    Args:
        clip_joint_rot: (F, B, 4), or (T, F, B, 4) clip tables; clip_root_pos: (F, 3) or (T, F, 3) [m];
        fps [Hz]; loop: bool; cycle_yaw: heading change per cycle [rad].
        parents: (B,); joint_offset: (Nb, B, 3) [m].
        leg_scale: (Nb,) root translation scale; root_height_offset: (Nb,) [m].
        times: clip time per env [s], (N,). Env ``e`` uses body ``e % Nb``.
        table_index: (Nb,) table of each body (default: table 0).
        env_mask: (N,) ints; when given, only envs with a nonzero entry are written, the others keep the
            values of ``out``.
        out: previous state (a dict as returned), updated in place; default zeros.

    Returns:
        dict of body_pos (N, B, 3), body_quat (N, B, 4), body_lin_vel (N, B, 3) [m/s],
        body_ang_vel (N, B, 3) [rad/s], joint_q (N, B, 4), joint_ang_vel (N, B, 3) [rad/s].
    """
    times = np.asarray(times, dtype=np.float64)
    tables_rot = np.asarray(clip_joint_rot, dtype=np.float64)
    tables_root = np.asarray(clip_root_pos, dtype=np.float64)
    if tables_rot.ndim == 3:
        tables_rot, tables_root = tables_rot[None], tables_root[None]
    env_count = len(times)
    body_count = len(parents)
    body_total = joint_offset.shape[0]
    table_index = np.zeros(body_total, dtype=int) if table_index is None else np.asarray(table_index)
    duration = (tables_rot.shape[1] - 1) / fps
    half = 0.5 / fps
    if out is None:
        out = {
            "body_pos": np.zeros((env_count, body_count, 3)),
            "body_quat": np.zeros((env_count, body_count, 4)),
            "body_lin_vel": np.zeros((env_count, body_count, 3)),
            "body_ang_vel": np.zeros((env_count, body_count, 3)),
            "joint_q": np.zeros((env_count, body_count, 4)),
            "joint_ang_vel": np.zeros((env_count, body_count, 3)),
        }
    for e, t in enumerate(times):
        if env_mask is not None and not env_mask[e]:
            continue
        i = e % body_total
        clip_joint_rot, clip_root_pos = tables_rot[table_index[i]], tables_root[table_index[i]]
        t_lo, t_hi = t - half, t + half
        if not loop:
            t_lo, t_hi = min(max(t_lo, 0.0), duration), min(max(t_hi, 0.0), duration)
        dt = t_hi - t_lo
        (root, rot), (root_lo, rot_lo), (root_hi, rot_hi) = (
            (r[0][0], r[1][0]) for r in (sample_clip(clip_joint_rot, clip_root_pos, fps, loop, [x], cycle_yaw)
                                         for x in (t, t_lo, t_hi))
        )
        scale = leg_scale[i]
        lift = np.array([0.0, 0.0, root_height_offset[i]])
        pos, quat = forward_kinematics(parents, joint_offset[i], scale * root + lift, rot)
        lin = np.zeros((body_count, 3))
        ang = np.zeros((body_count, 3))
        rel = np.zeros((body_count, 3))
        if dt > 0.0:
            rel = rm.angular_velocity(rot_lo, rot_hi, dt)
        for b in range(body_count):
            p = parents[b]
            if p < 0:
                lin[b] = scale * (root_hi - root_lo) / dt if dt > 0.0 else 0.0
                ang[b] = rel[b]
            else:
                arm = rm.quat_rotate(quat[p], joint_offset[i, b])
                ang[b] = ang[p] + rm.quat_rotate(quat[p], rel[b])
                lin[b] = lin[p] + np.cross(ang[p], arm)
        out["body_pos"][e] = pos
        out["body_quat"][e] = quat
        out["body_lin_vel"][e] = lin
        out["body_ang_vel"][e] = ang
        out["joint_q"][e] = rot
        out["joint_ang_vel"][e] = rel
    return out


def evaluate_library(clips, parents, joint_offset, times, env_clip=None, env_mask=None, out=None):
    """Twin of ``evaluate_reference_kernel`` for a motion library: env ``e`` samples clip ``env_clip[e]``
    (default clip 0) with that clip's own tables (unpadded), frame rate, looping and body parameters.

    Args:
        clips: one dict per clip with the arguments of :func:`evaluate_reference` for it: ``joint_rot``,
            ``root_pos``, ``fps``, ``loop``, ``cycle_yaw``, ``leg_scale`` (Nb,), ``root_height_offset`` (Nb,)
            and ``table_index`` (Nb,).
        parents, joint_offset, times, env_mask, out: as for :func:`evaluate_reference`.
        env_clip: (N,) clip per env.
    """
    times = np.asarray(times, dtype=np.float64)
    env_clip = np.zeros(len(times), dtype=int) if env_clip is None else np.asarray(env_clip)
    for c, clip in enumerate(clips):
        mask = (env_clip == c) & (True if env_mask is None else np.asarray(env_mask) != 0)
        if not mask.any():
            continue
        out = evaluate_reference(clip["joint_rot"], clip["root_pos"], clip["fps"], clip["loop"], clip["cycle_yaw"],
                                 parents, joint_offset, clip["leg_scale"], clip["root_height_offset"], times,
                                 table_index=clip["table_index"], env_mask=mask.astype(np.int32), out=out)
    return out
