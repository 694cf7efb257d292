"""NumPy twin of :mod:`shapeverse_warp.kernels.reset` (float64), with Warp's counter-based generator.

Where a kernel leaves some elements untouched (envs that are not done), the twin starts from copies of the
arrays passed in. Shapes: N envs.
"""

import numpy as np


def _rand_pcg(state):
    state = np.asarray(state, dtype=np.uint64) & 0xFFFFFFFF
    b = (state * 747796405 + 2891336453) & 0xFFFFFFFF
    c = (((b >> ((b >> 28) + 4)) ^ b) * 277803737) & 0xFFFFFFFF
    return (c >> 22) ^ c


def rand_init(seed, offset):
    """Warp's ``wp.rand_init(seed, offset)`` (PCG hash, Jarzynski & Olano 2020) on uint32."""
    offset = np.asarray(offset, dtype=np.int64) & 0xFFFFFFFF
    return _rand_pcg((np.uint64(seed & 0xFFFFFFFF) + _rand_pcg(offset)) & 0xFFFFFFFF)


def randf(state):
    """Warp's ``wp.randf``: returns (value in [0, 1), new state)."""
    state = _rand_pcg(state)
    return (state >> 8).astype(np.float64) * (1.0 / 16777216.0), state


CLIP_STREAM = 104729


def reset_phase(seed, clip_duration, clip_cumulative, random_start, start_phase, fixed_clip, done, step_counter,
                ref_time, episode_length, env_clip, env_duration):
    """Twin of ``reset_phase_kernel``: returns (ref_time, episode_length, env_clip, env_duration); envs not
    done keep theirs. ``clip_duration`` and ``clip_cumulative`` (C,) per clip; ``fixed_clip`` (N,), -1: drawn."""
    done = np.asarray(done)
    env_count = done.shape[0]
    ref_time = np.array(ref_time, dtype=np.float64)
    episode_length = np.array(episode_length)
    env_clip = np.array(env_clip)
    env_duration = np.array(env_duration, dtype=np.float64)
    clip_duration = np.asarray(clip_duration, dtype=np.float64)
    cumulative = np.asarray(clip_cumulative, dtype=np.float32)
    env = np.arange(env_count, dtype=np.int64)
    stream = env + int(step_counter[0]) * env_count
    clip = np.asarray(fixed_clip).astype(np.int64).copy()
    if len(cumulative) > 1:
        u, _ = randf(rand_init(seed + CLIP_STREAM, stream))
        drawn = np.array([int(np.sum(x >= cumulative[:-1])) for x in np.asarray(u, dtype=np.float32)])
        clip = np.where(clip < 0, drawn, clip)
    else:
        clip = np.where(clip < 0, 0, clip)
    duration = clip_duration[clip]
    if random_start:
        value, _ = randf(rand_init(seed, stream))
        t = value * duration
    else:
        t = np.asarray(start_phase, dtype=np.float64) * duration
    mask = done != 0
    ref_time[mask] = t[mask]
    episode_length[mask] = 0
    env_clip[mask] = clip[mask]
    env_duration[mask] = duration[mask]
    return ref_time, episode_length, env_clip, env_duration


THETA_STREAM = 7919


def reset_theta(seed, sample_probability, shape_theta, done, step_counter, theta):
    """Twin of ``reset_theta_kernel``: returns θ per env; envs not done keep theirs."""
    done = np.asarray(done)
    env_count = done.shape[0]
    theta = np.array(theta, dtype=np.float64)
    new = np.asarray(shape_theta, dtype=np.float64).copy()
    if sample_probability > 0.0:
        env = np.arange(env_count, dtype=np.int64)
        state = rand_init(seed + THETA_STREAM, env + int(step_counter[0]) * env_count)
        coin, state = randf(state)
        draw, _ = randf(state)
        new = np.where(coin < sample_probability, draw, new)
    mask = done != 0
    theta[mask] = new[mask]
    return theta


def count_step(counter):
    """Twin of ``count_step_kernel``."""
    return np.asarray(counter) + 1


def reset_rate(done, rate):
    """Twin of ``reset_rate_kernel``: returns the rates (N,)."""
    return np.where(np.asarray(done) != 0, 1.0, np.asarray(rate, dtype=np.float64))


def root_from_reference(ref_body_pos, ref_body_lin_vel):
    """Twin of ``root_from_reference_kernel``: returns (root_pos (N, 3), root_vel (N, 3))."""
    return np.array(ref_body_pos[:, 0], dtype=np.float64), np.array(ref_body_lin_vel[:, 0], dtype=np.float64)
