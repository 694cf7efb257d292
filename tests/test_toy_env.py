"""The toy point-mass kernel against its NumPy twin, and the VecEnv wrapper around it."""

import numpy as np
import pytest
import torch
import toy_point_mass as kernels
import toy_point_mass_reference as reference
import warp as wp
from toy_env import ToyPointMassEnv

from shapeverse_warp.rl.vec_env import VecEnv

MODEL = {"time_step": 0.05, "mass": 1.3, "damping": 0.4, "force_limit": 4.0, "position_limit": 2.0,
         "reward_scale": 0.25, "episode_length": 10}


def _poisoned(shape, dtype=float):
    if dtype is wp.bool:
        # No NaN for booleans: poison with the value most outputs are not, and check both below.
        return wp.array(np.ones(shape, dtype=bool), dtype=wp.bool)
    if dtype is int:
        return wp.array(np.full(shape, -12345, dtype=np.int32), dtype=int)
    return wp.array(np.full(shape, np.nan, dtype=np.float32), dtype=float)


def test_step_kernel_matches_twin(device, rng):
    env_count = 64
    position = rng.uniform(-2.1, 2.1, env_count).astype(np.float32)
    velocity = rng.uniform(-3.0, 3.0, env_count).astype(np.float32)
    target = rng.uniform(-1.0, 1.0, env_count).astype(np.float32)
    # Steps near the limit so some envs time out; actions beyond [-1, 1] exercise the clip.
    episode_step = rng.integers(0, MODEL["episode_length"], env_count).astype(np.int32)
    action = rng.uniform(-2.0, 2.0, env_count).astype(np.float32)
    reset_position = rng.uniform(-1.0, 1.0, env_count).astype(np.float32)
    reset_target = rng.uniform(-1.0, 1.0, env_count).astype(np.float32)
    # A few envs just past the position limit and moving outward: they terminate this step.
    side = np.sign(rng.uniform(-1.0, 1.0, 6)).astype(np.float32)
    position[:6] = side * rng.uniform(2.01, 2.2, 6)
    velocity[:6] = side * rng.uniform(0.5, 2.0, 6)

    outputs = {"position_out": _poisoned(env_count), "velocity_out": _poisoned(env_count),
               "target_out": _poisoned(env_count), "episode_step_out": _poisoned(env_count, int),
               "obs_out": wp.array(np.full((env_count, 3), np.nan, np.float32), dtype=float),
               "final_obs_out": wp.array(np.full((env_count, 3), np.nan, np.float32), dtype=float),
               "reward_out": _poisoned(env_count), "done_out": _poisoned(env_count, wp.bool),
               "time_out_out": _poisoned(env_count, wp.bool)}
    inputs = [wp.array(a, dtype=float) for a in (position, velocity, target)]
    inputs += [wp.array(episode_step, dtype=int)]
    inputs += [wp.array(a, dtype=float) for a in (action, reset_position, reset_target)]
    wp.launch(kernels.toy_point_mass_step, dim=env_count, inputs=[*MODEL.values(), *inputs],
              outputs=list(outputs.values()))
    expected = reference.toy_point_mass_step(*MODEL.values(), position, velocity, target, episode_step, action,
                                             reset_position, reset_target)
    assert expected["done_out"].any() and (~expected["done_out"]).any()
    assert expected["time_out_out"].any() and (expected["done_out"] & ~expected["time_out_out"]).any()
    for name, array in outputs.items():
        got = array.numpy()
        if got.dtype == bool:
            np.testing.assert_array_equal(got, expected[name], err_msg=name)
        else:
            np.testing.assert_allclose(got, expected[name], rtol=1e-5, atol=1e-6, err_msg=name)


def test_reset_kernel_matches_twin(device, rng):
    env_count = 16
    reset_position = rng.uniform(-1.0, 1.0, env_count).astype(np.float32)
    reset_target = rng.uniform(-1.0, 1.0, env_count).astype(np.float32)
    outputs = {"position_out": _poisoned(env_count), "velocity_out": _poisoned(env_count),
               "target_out": _poisoned(env_count), "episode_step_out": _poisoned(env_count, int),
               "obs_out": wp.array(np.full((env_count, 3), np.nan, np.float32), dtype=float)}
    wp.launch(kernels.toy_point_mass_reset, dim=env_count,
              inputs=[wp.array(reset_position, dtype=float), wp.array(reset_target, dtype=float)],
              outputs=list(outputs.values()))
    expected = reference.toy_point_mass_reset(reset_position, reset_target)
    for name, array in outputs.items():
        np.testing.assert_allclose(array.numpy(), expected[name], rtol=1e-6, err_msg=name)


def test_env_is_zero_copy_and_auto_resets(device):
    env = ToyPointMassEnv(8, device=device, seed=4, max_episode_length=5)
    assert isinstance(env, VecEnv)
    obs = env.reset()
    assert obs.shape == (8, 3) and obs.dtype == torch.float32
    assert obs.data_ptr() == env._obs.ptr  # a view of the Warp array, not a copy
    for _step in range(5):
        obs, rewards, dones, extras = env.step(torch.full((8, 1), 0.3, device=env.device))
        assert rewards.shape == (8,) and dones.dtype == torch.bool
    # Episode length 5 with a gentle push from |x| <= 1: every env times out on the 5th step.
    assert dones.all() and extras["time_outs"].all()
    # After the done, obs are fresh episodes (v = 0) while final_obs hold the state reached (v != 0).
    assert torch.all(obs[:, 1] == 0.0) and torch.all(extras["final_obs"][:, 1] != 0.0)
    assert set(extras["log"]) == {"reward/position", "termination/out_of_bounds", "termination/time_out"}
    assert float(extras["log"]["termination/time_out"]) == 1.0


def test_env_state_dict_round_trip(device):
    env = ToyPointMassEnv(6, device=device, seed=7)
    env.reset()
    actions = torch.linspace(-1.0, 1.0, 6, device=env.device).reshape(6, 1)
    for _ in range(3):
        env.step(actions)
    state = env.state_dict()
    expected = [env.step(actions)[0].clone() for _ in range(4)]
    other = ToyPointMassEnv(6, device=device, seed=99)
    other.reset()
    other.load_state_dict(state)
    got = [other.step(actions)[0].clone() for _ in range(4)]
    for a, b in zip(expected, got):
        torch.testing.assert_close(a, b, rtol=0, atol=0)
    with pytest.raises(ValueError, match="num_envs"):
        ToyPointMassEnv(5, device=device).load_state_dict(state)
