"""NumPy twin of :mod:`shapeverse_warp.kernels.timing` (float64). Shapes: N envs, B bodies."""

import numpy as np


def advance_time(frame_dt, time_in, episode_length, rate=None):
    """Twin of ``advance_time_kernel``: returns (time, episode_length)."""
    rate = 1.0 if rate is None else np.asarray(rate, dtype=np.float64)
    return np.asarray(time_in, dtype=np.float64) + rate * frame_dt, np.asarray(episode_length) + 1


def offset_time(offset, time_in, rate=None):
    """Twin of ``offset_time_kernel``."""
    rate = 1.0 if rate is None else np.asarray(rate, dtype=np.float64)
    return np.asarray(time_in, dtype=np.float64) + rate * offset


def rate_from_action(column, rate_scale, rate_min, rate_max, action_clip, actions):
    """Twin of ``rate_from_action_kernel``."""
    a = np.clip(np.asarray(actions, dtype=np.float64)[:, column], -action_clip, action_clip)
    return np.clip(1.0 + rate_scale * a, rate_min, rate_max)


def scale_reference_velocity(rate, mask, body_lin_vel, body_ang_vel, joint_ang_vel):
    """Twin of ``scale_reference_velocity_kernel``: returns the three velocity arrays (N, B, 3)."""
    factor = np.where(np.asarray(mask) != 0, np.asarray(rate, dtype=np.float64), 1.0)[:, None, None]
    return tuple(factor * np.asarray(v, dtype=np.float64) for v in (body_lin_vel, body_ang_vel, joint_ang_vel))


def stride_from_rate(exponent, rate):
    """Twin of ``stride_from_rate_kernel``."""
    return np.power(np.maximum(np.asarray(rate, dtype=np.float64), 1e-6), exponent)


def offset_progress(offset, rate, stride, progress_in):
    """Twin of ``offset_progress_kernel``."""
    return np.asarray(progress_in, dtype=np.float64) + np.asarray(rate) * np.asarray(stride) * offset


def reset_progress(done, ref_time, stride, progress):
    """Twin of ``reset_progress_kernel``: returns (stride, progress)."""
    done = np.asarray(done) != 0
    return (np.where(done, 1.0, np.asarray(stride, dtype=np.float64)),
            np.where(done, np.asarray(ref_time, dtype=np.float64), np.asarray(progress, dtype=np.float64)))
