"""NumPy twin of ``tests/toy_point_mass.py`` (same maths, vectorized over envs)."""

import numpy as np


def toy_point_mass_step(time_step, mass, damping, force_limit, position_limit, reward_scale, episode_length,
                        position, velocity, target, episode_step, action, reset_position, reset_target):
    """One step of every env; arrays of shape (env_count,). Returns a dict of the kernel's outputs."""
    force = np.clip(action, -1.0, 1.0) * force_limit
    new_velocity = velocity + time_step * (force / mass - damping * velocity)
    new_position = position + time_step * new_velocity
    new_step = episode_step + 1
    reward = np.exp(-np.abs(new_position - target) / reward_scale)
    final_obs = np.stack([new_position, new_velocity, target], axis=1)
    terminated = np.abs(new_position) > position_limit
    time_out = (new_step >= episode_length) & ~terminated
    done = terminated | time_out
    position_out = np.where(done, reset_position, new_position)
    velocity_out = np.where(done, 0.0, new_velocity)
    target_out = np.where(done, reset_target, target)
    step_out = np.where(done, 0, new_step)
    return {
        "position_out": position_out, "velocity_out": velocity_out, "target_out": target_out,
        "episode_step_out": step_out, "obs_out": np.stack([position_out, velocity_out, target_out], axis=1),
        "final_obs_out": final_obs, "reward_out": reward, "done_out": done, "time_out_out": time_out,
    }


def toy_point_mass_reset(reset_position, reset_target):
    """Reset of every env; returns a dict of the reset kernel's outputs."""
    zeros = np.zeros_like(reset_position)
    return {
        "position_out": reset_position, "velocity_out": zeros, "target_out": reset_target,
        "episode_step_out": np.zeros(reset_position.shape, dtype=np.int32),
        "obs_out": np.stack([reset_position, zeros, reset_target], axis=1),
    }
