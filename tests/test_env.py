"""ImitationEnv end to end on the real bodies and the embedded walk: reference state initialization, the
reward of a zero-action policy, terminations and masked resets through ``step``, zero-copy views, action
clipping, body resampling in place, and a long mixed-population run."""

import numpy as np
import pytest
import torch
import warp as wp

from shapeverse_warp.body import skeleton
from shapeverse_warp.env.factory import make_env, tile_bodies
from shapeverse_warp.env.imitation_env import REWARD_TERMS, TERMINATION_CAUSES, EnvConfig
from shapeverse_warp.kernels.twins.math import quat_from_axis_angle

PRESETS3 = ["base", "small_1", "large_2"]
_ENVS = {}


def _shared_env(device):
    """One 3-env population per device, built once (construction and graph capture take seconds on a CPU)."""
    if device not in _ENVS:
        _ENVS[device] = make_env(PRESETS3, "walk", EnvConfig(num_envs=3, seed=11), device=device)
    env = _ENVS[device]
    env.reset()
    return env


def _zeros(env):
    return torch.zeros(env.num_envs, env.num_actions, device=env.device)


def test_reference_initialized_zero_action_rewards(device):
    """Reset puts every body exactly on the reference; with zero actions (PD on the reference) r_p is ≈ 1
    on the first frame and decays as the uncontrolled body falls."""
    env = make_env(PRESETS3, "walk", EnvConfig(num_envs=3, seed=3, early_termination=False,
                                               max_episode_length=1000), device=device)
    env.reset()
    ref = env.reference
    times = env.ref_time.numpy()
    for e in range(env.num_envs):
        want = ref.evaluate_times([times[e]], body=e)
        np.testing.assert_allclose(env.character.body_pos.numpy()[e], want["body_pos"][0], atol=1e-4)
    pose, pelvis = [], []
    for _ in range(150):
        _, rewards, dones, extras = env.step(_zeros(env))
        assert torch.isfinite(rewards).all() and not dones.any()
        pose.append(env.terms_t[:, 0].cpu().numpy().copy())
        pelvis.append(env.character.body_pos.numpy()[:, 0, 2].copy())
    pose, pelvis = np.array(pose), np.array(pelvis)
    assert (pose[0] > 0.9).all(), pose[0]
    # Without a policy every body falls within 2.5 s (PD alone does not balance): the pelvis ends low and
    # the pose reward of the last half second is a fraction of the first frame's.
    assert (pelvis[-30:].mean(axis=0) < 0.6 * pelvis[0]).all(), pelvis[-30:].mean(axis=0) / pelvis[0]
    assert (pose[-30:].mean(axis=0) < 0.5 * pose[0]).all(), pose[-30:].mean(axis=0)
    assert (np.diff(pose[:10], axis=0) < 0.02).all()  # decays from the first frame on (no bounce back up)
    assert set(extras["log"]) == {f"reward/{t}" for t in REWARD_TERMS} | {f"termination/{c}" for c in
                                                                           TERMINATION_CAUSES}


def test_invalid_state_is_terminated_and_reset(device):
    """A NaN written into one world's joint velocities: that env ends with cause 5 (invalid, not a time-out),
    restarts on the reference at a new phase, and everything stays finite; the other envs continue."""
    env = _shared_env(device)
    for _ in range(3):
        env.step(_zeros(env))
    length_before = env.episode_length.numpy().copy()
    time_before = env.ref_time.numpy().copy()
    qd = env.state.joint_qd.numpy()
    qd[1 * env.sim.dof_count + 7] = np.nan  # world 1, a hip DOF
    env.state.joint_qd.assign(qd)
    obs, rewards, dones, extras = env.step(_zeros(env))
    cause = env.cause_t.cpu().numpy()
    assert cause.tolist() == [0, 5, 0]
    assert dones.cpu().tolist() == [False, True, False]
    assert not extras["time_outs"].any()
    assert float(extras["log"]["termination/invalid"]) == pytest.approx(1.0 / 3.0)
    assert torch.isfinite(obs).all() and torch.isfinite(rewards).all()
    assert torch.isfinite(extras["final_obs"]).all()
    assert float(rewards[1]) == 0.0
    assert all(np.isfinite(float(v)) for v in extras["log"].values())
    length = env.episode_length.numpy()
    np.testing.assert_array_equal(length, [length_before[0] + 1, 0, length_before[2] + 1])
    t = env.ref_time.numpy()
    np.testing.assert_allclose(t[[0, 2]], time_before[[0, 2]] + env.frame_dt, rtol=1e-5)
    assert abs(t[1] - (time_before[1] + env.frame_dt)) > 1e-3  # a new phase, not the continuation
    # The reset env is on the reference at its new time (reference state initialization).
    want = env.reference.evaluate_times([t[1]], body=1)
    np.testing.assert_allclose(env.character.body_pos.numpy()[1], want["body_pos"][0], atol=1e-4)
    for _ in range(3):
        obs, rewards, dones, _ = env.step(_zeros(env))
        assert torch.isfinite(obs).all() and torch.isfinite(rewards).all()
    assert np.isfinite(env.state.joint_qd.numpy()).all()
    assert env.cause_t[1] != 5


def test_fall_and_time_out_through_the_env(device):
    """World 2 (large_2, 1.88 m) laid flat on its back with the pelvis 0.4 m up (< 0.3 × 1.88 = 0.56 m):
    a fall. World 0 one frame short of the episode limit: a time-out (reported as time_out, not failure)."""
    env = _shared_env(device)
    env.step(_zeros(env))
    n, b = env.num_envs, skeleton.BODY_COUNT
    local_q = np.tile([0.0, 0.0, 0.0, 1.0], (n, b, 1))
    local_q[:, 0] = quat_from_axis_angle(np.array([0.0, 1.0, 0.0]), -np.pi / 2)  # facing up, head toward -x
    root = np.array([[0.0, 0.0, 0.4]] * n)
    mask = np.array([0, 0, 1], dtype=np.int32)
    dev = env.wp_device
    env.sim.set_state(env.state, env.control, wp.array(mask, dtype=int, device=dev),
                      wp.array(root, dtype=wp.vec3, device=dev), wp.zeros(n, dtype=wp.vec3, device=dev),
                      wp.array(local_q, dtype=wp.quat, device=dev), wp.zeros((n, b), dtype=wp.vec3, device=dev))
    length = env.episode_length.numpy()
    length[0] = env.max_episode_length - 1
    env.episode_length.assign(length)
    _, _, dones, extras = env.step(_zeros(env))
    assert env.cause_t.cpu().tolist() == [4, 0, 1]
    assert dones.cpu().tolist() == [True, False, True]
    assert extras["time_outs"].cpu().tolist() == [True, False, False]
    assert float(extras["log"]["termination/fall"]) == pytest.approx(1.0 / 3.0)
    assert float(extras["log"]["termination/time_out"]) == pytest.approx(1.0 / 3.0)
    assert env.episode_length.numpy()[[0, 2]].tolist() == [0, 0]
    assert env.character.body_pos.numpy()[2, 0, 2] > 0.7  # back on its feet (on the reference)


def test_views_are_zero_copy_and_actions_clip(device):
    env = _shared_env(device)
    obs = env.get_observations()
    assert obs.data_ptr() == env.obs.ptr
    assert env.rewards_t.data_ptr() == env.rewards.ptr
    assert env.done_t.data_ptr() == env.done.ptr
    gen = torch.Generator().manual_seed(0)
    direction = torch.rand(env.num_envs, env.num_actions, generator=gen).sign().to(env.device)
    direction[direction == 0] = 1.0
    offsets = {}
    for scale in (env.action_clip, 3.0 * env.action_clip, 0.5 * env.action_clip):
        obs, rewards, _, _ = env.step(direction * scale)
        assert obs.data_ptr() == env.obs.ptr and rewards.data_ptr() == env.rewards.ptr
        assert torch.isfinite(obs).all()
        offsets[scale] = env.control.action.numpy().copy()
    clip = env.action_clip
    np.testing.assert_array_equal(offsets[clip], offsets[3.0 * clip])
    assert np.abs(offsets[clip]).max() == pytest.approx(env.action_scale * clip)
    np.testing.assert_allclose(offsets[0.5 * clip], 0.5 * offsets[clip], rtol=1e-6)


def test_set_bodies_rewrites_solver_masses_in_place(device):
    env = _shared_env(device)
    before = env.sim.solver_body_mass()
    np.testing.assert_allclose(before.sum(axis=1), [70.0, 44.0, 125.0], atol=0.5)  # preset masses
    new = tile_bodies(["large_1", "small_2", "base"], env.num_envs)
    env.set_bodies(new)
    after = env.sim.solver_body_mass()
    np.testing.assert_allclose(after, new.mass, rtol=1e-5)
    np.testing.assert_allclose(after.sum(axis=1), [100.0, 52.0, 70.0], atol=0.5)
    # θ follows the new bodies: the base body now sits in env 2, large_1 (heavier and weaker for its weight)
    # in env 0. The default (``need``) θ counts only girth above the base body and a strength deficit, so
    # small_2 (thinner than base, BMI 18.0, stronger for its weight) has θ = 0 like the base body.
    assert env.theta_np[2] == 0.0 and env.theta_np[0] > 0 and env.theta_np[1] == 0.0
    times = env.ref_time.numpy()
    want = env.reference.evaluate_times([times[0]], body=0)
    np.testing.assert_allclose(env.character.body_pos.numpy()[0], want["body_pos"][0], atol=1e-4)
    gen = torch.Generator().manual_seed(1)
    for _ in range(5):
        actions = (torch.rand(env.num_envs, env.num_actions, generator=gen) * 0.2 - 0.1).to(env.device)
        obs, rewards, _, _ = env.step(actions)
        assert torch.isfinite(obs).all() and torch.isfinite(rewards).all()
    assert (env.character.body_pos.numpy()[:, 0, 2] > 0.5).all()
    env.set_bodies(tile_bodies(PRESETS3, env.num_envs))  # leave the shared env as built


def test_mixed_presets_1000_frames_without_nan():
    """The five presets, random small actions, 1000 frames on the CPU (about 15 s here): no NaN anywhere."""
    with wp.ScopedDevice("cpu"):
        env = make_env(["base", "small_1", "small_2", "large_1", "large_2"], "walk", EnvConfig(num_envs=5, seed=2),
                       device="cpu")
        env.reset()
        gen = torch.Generator().manual_seed(0)
        done_count = 0
        for _ in range(1000):
            actions = torch.rand(env.num_envs, env.num_actions, generator=gen) * 0.2 - 0.1
            obs, rewards, dones, extras = env.step(actions)
            done_count += int(dones.sum())
            assert torch.isfinite(obs).all() and torch.isfinite(rewards).all()
        assert np.isfinite(env.state.joint_q.numpy()).all()
        assert done_count > 0  # the episodes did end and restart along the way
        assert float(extras["log"]["termination/invalid"]) == 0.0


def test_post_reset_refresh_of_reset_envs_only_gives_the_full_observation():
    """The step reads back, evaluates the reference of and observes every env once and, after resets, the
    reset envs only: the state and the observation must equal those of a fresh read-back and evaluation of
    every env, while envs reset at different steps (large random actions make them fall one by one)."""
    env = make_env(["base", "large_2"], "walk", EnvConfig(num_envs=4, max_episode_length=1000), device="cpu")
    env.reset()
    generator = torch.Generator().manual_seed(0)
    partial = 0
    for _ in range(60):
        _, _, dones, _ = env.step(3.0 * torch.randn(4, env.num_actions, generator=generator))
        partial += int(0 < int(dones.sum()) < env.num_envs)
        got = env.obs.numpy().copy()
        # One full read-back, then the reset envs' only: the same state as a fresh read-back of every env.
        fresh = env.sim.character_state()
        env.sim.read_state(env.state, fresh)
        for name in fresh.ARRAYS:
            np.testing.assert_array_equal(getattr(env.character, name).numpy(), getattr(fresh, name).numpy())
        env._evaluate_next()  # every env
        full = wp.zeros_like(env.obs)
        env._launch_observation(full)
        np.testing.assert_array_equal(got, full.numpy())
    assert partial >= 2  # the case the mask exists for happened
