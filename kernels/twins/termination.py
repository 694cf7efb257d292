"""NumPy twin of :mod:`shapeverse_warp.kernels.termination` (float64).

Quaternions are x, y, z, w. Shapes: N envs, B bodies.
"""

import numpy as np

from shapeverse_warp.kernels.twins.math import quat_rotate

CAUSE_NONE, CAUSE_FALL, CAUSE_CONTACT, CAUSE_TRACKING, CAUSE_TIME_OUT, CAUSE_INVALID = range(6)


def capsule_lowest_z(p, q, center, axis, half_length, radius):
    """Lowest z [m] of capsules at body position ``p`` (..., 3) and rotation ``q`` (..., 4)."""
    c = p + quat_rotate(q, center)
    a = quat_rotate(q, axis)
    return c[..., 2] - np.abs(a[..., 2]) * half_length - radius


def termination(standing_height, pelvis_fraction, head_fraction, head_index, contact_height, is_foot, capsule_center,
                capsule_axis, capsule_half_length, capsule_radius, tracking_threshold, max_episode_length,
                velocity_bound, enable_early_termination, body_pos, body_quat, body_lin_vel, body_ang_vel,
                ref_body_pos, episode_length):
    """Twin of ``termination_kernel``: returns (done, time_out, cause), each (N,) int."""
    body_pos = np.asarray(body_pos, dtype=np.float64)
    env_count = body_pos.shape[0]
    rows = np.arange(env_count) % capsule_radius.shape[0]
    with np.errstate(invalid="ignore", over="ignore"):
        finite = np.isfinite(body_pos).all(axis=(1, 2)) & np.isfinite(body_lin_vel).all(axis=(1, 2)) & \
            np.isfinite(body_ang_vel).all(axis=(1, 2))
        fast = (np.linalg.norm(body_lin_vel, axis=-1) > velocity_bound).any(axis=1) | \
            (np.linalg.norm(body_ang_vel, axis=-1) > 4.0 * velocity_bound).any(axis=1)
        invalid = ~finite | fast
        low = capsule_lowest_z(body_pos, body_quat, capsule_center[rows], capsule_axis[rows],
                               capsule_half_length[rows], capsule_radius[rows])
        non_foot = np.asarray(is_foot) == 0
        contact = ((low < contact_height) & non_foot[None]).any(axis=1)
        mean_err = np.linalg.norm(ref_body_pos - body_pos, axis=-1).mean(axis=1)
        height = np.asarray(standing_height)[rows]
        fall = (body_pos[:, 0, 2] < pelvis_fraction * height) | (body_pos[:, head_index, 2] < head_fraction * height)
    cause = np.full(env_count, CAUSE_NONE)
    if enable_early_termination:
        cause = np.where(mean_err > tracking_threshold, CAUSE_TRACKING, cause)
        cause = np.where(contact, CAUSE_CONTACT, cause)
        cause = np.where(fall, CAUSE_FALL, cause)
    cause = np.where(invalid, CAUSE_INVALID, cause)
    time_out = (cause == CAUSE_NONE) & (np.asarray(episode_length) >= max_episode_length)
    cause = np.where(time_out, CAUSE_TIME_OUT, cause)
    return (cause != CAUSE_NONE).astype(np.int32), time_out.astype(np.int32), cause.astype(np.int32)


def sanitize_invalid(cause, terms, reward, final_obs):
    """Twin of ``sanitize_invalid_kernel``: returns (terms, reward, final_obs) with invalid envs zeroed."""
    invalid = np.asarray(cause) == CAUSE_INVALID
    terms, reward, final_obs = (np.array(a, dtype=np.float64) for a in (terms, reward, final_obs))
    terms[invalid] = 0.0
    reward[invalid] = 0.0
    final_obs[invalid] = 0.0
    return terms, reward, final_obs
