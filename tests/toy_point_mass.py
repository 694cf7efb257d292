"""A 1-D point mass that must reach a target: the toy task the PPO learner is tested on.

One thread per env. State: position x [m], velocity v [m/s], target position [m], episode step counter.
Action: a force command a, clipped to [−1, 1] and scaled by ``force_limit`` [N]. Dynamics, semi-implicit
Euler with time step h [s], mass m [kg] and linear damping c [1/s]:

    v' = v + h (F / m − c v),   x' = x + h v'.

Reward of the step: exp(−|x' − target| / reward_scale) in (0, 1]. The episode ends when |x'| exceeds
``position_limit`` (termination) or after ``episode_length`` steps (time-out); ended envs are reset to
``reset_position`` / ``reset_target`` (sampled by the caller) with v = 0, in the same launch.
Observation row: (x, v, target).
"""

import warp as wp

wp.set_module_options({"enable_backward": False})

OBS_SIZE = 3


@wp.func
def point_mass_velocity(velocity: float, force: float, mass: float, damping: float, time_step: float):
    """Semi-implicit Euler velocity update [m/s]."""
    return velocity + time_step * (force / mass - damping * velocity)


@wp.func
def point_mass_reward(position: float, target: float, reward_scale: float):
    """exp(−|x − target| / scale), in (0, 1]."""
    return wp.exp(-wp.abs(position - target) / reward_scale)


@wp.func
def write_point_mass_obs(env: int, position: float, velocity: float, target: float,
                         obs_out: wp.array2d(dtype=float)):
    obs_out[env, 0] = position
    obs_out[env, 1] = velocity
    obs_out[env, 2] = target


@wp.kernel
def toy_point_mass_step(
    # Model:
    time_step: float,
    mass: float,
    damping: float,
    force_limit: float,
    position_limit: float,
    reward_scale: float,
    episode_length: int,
    # State in:
    position: wp.array(dtype=float),
    velocity: wp.array(dtype=float),
    target: wp.array(dtype=float),
    episode_step: wp.array(dtype=int),
    action: wp.array(dtype=float),
    reset_position: wp.array(dtype=float),
    reset_target: wp.array(dtype=float),
    # Out:
    position_out: wp.array(dtype=float),
    velocity_out: wp.array(dtype=float),
    target_out: wp.array(dtype=float),
    episode_step_out: wp.array(dtype=int),
    obs_out: wp.array2d(dtype=float),
    final_obs_out: wp.array2d(dtype=float),
    reward_out: wp.array(dtype=float),
    done_out: wp.array(dtype=wp.bool),
    time_out_out: wp.array(dtype=wp.bool),
):
    env = wp.tid()
    force = wp.clamp(action[env], -1.0, 1.0) * force_limit
    new_velocity = point_mass_velocity(velocity[env], force, mass, damping, time_step)
    new_position = position[env] + time_step * new_velocity
    new_step = episode_step[env] + 1
    goal = target[env]

    reward_out[env] = point_mass_reward(new_position, goal, reward_scale)
    write_point_mass_obs(env, new_position, new_velocity, goal, final_obs_out)

    terminated = wp.abs(new_position) > position_limit
    timed_out = (new_step >= episode_length) and (not terminated)
    done = terminated or timed_out
    done_out[env] = done
    time_out_out[env] = timed_out
    if done:
        new_position = reset_position[env]
        new_velocity = 0.0
        goal = reset_target[env]
        new_step = 0
    position_out[env] = new_position
    velocity_out[env] = new_velocity
    target_out[env] = goal
    episode_step_out[env] = new_step
    write_point_mass_obs(env, new_position, new_velocity, goal, obs_out)


@wp.kernel
def toy_point_mass_reset(
    # State in:
    reset_position: wp.array(dtype=float),
    reset_target: wp.array(dtype=float),
    # Out:
    position_out: wp.array(dtype=float),
    velocity_out: wp.array(dtype=float),
    target_out: wp.array(dtype=float),
    episode_step_out: wp.array(dtype=int),
    obs_out: wp.array2d(dtype=float),
):
    env = wp.tid()
    position_out[env] = reset_position[env]
    velocity_out[env] = 0.0
    target_out[env] = reset_target[env]
    episode_step_out[env] = 0
    write_point_mass_obs(env, reset_position[env], 0.0, reset_target[env], obs_out)
