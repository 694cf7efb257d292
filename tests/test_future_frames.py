"""Future reference frames in the observation (``env.future_frames``): the kernel against its NumPy twin, the
default layout unchanged, each appended block equal to the twin's next-frame block for a reference evaluated
on its own at t + k·dt (after steps, a masked reset, a time-out and across the clip's wrap), the observation
size, the validation of the setting, and a warm start from a checkpoint of the smaller observation."""

from pathlib import Path

import numpy as np
import pytest
import torch
import warp as wp
from hydra import compose, initialize_config_dir

from shapeverse_warp.body import skeleton
from shapeverse_warp.config import register, run_settings
from shapeverse_warp.env.factory import make_env
from shapeverse_warp.env.imitation_env import EnvConfig
from shapeverse_warp.errors import ConfigError
from shapeverse_warp.kernels import observation as kobs
from shapeverse_warp.kernels.twins import observation as robs
from shapeverse_warp.kernels.twins.math import quat_from_rotvec, quat_mul
from shapeverse_warp.rl.runner import OnPolicyRunner, load_policy, resolve_checkpoint
from shapeverse_warp.validation import RULES, validate_config

CONF = Path(__file__).resolve().parents[1] / "conf"
B = skeleton.BODY_COUNT
SHAPE = 2 * B
BASE = robs.observation_size(B, SHAPE)  # 510
BLOCK = robs.reference_block_size(B)  # 199
FUTURE = [2, 4]
# Fixed start phases: env 0 starts near the end of the clip, so t + k·dt crosses the loop's wrap.
PHASES = [0.97, 0.5, 0.2]
MAX_EPISODE = 6
f32 = np.float32


def _unit_quats(rng, shape):
    q = rng.normal(size=(*shape, 4))
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def v3(x):
    return wp.array(np.asarray(x, f32), dtype=wp.vec3, device="cpu")


def q4(x):
    return wp.array(np.asarray(x, f32), dtype=wp.quat, device="cpu")


def test_future_reference_kernel_matches_twin_and_the_next_frame_block(rng):
    """The kernel writes exactly its block's columns, equal to the twin and bit for bit to the next-frame block
    that ``observation_kernel`` writes from the same inputs (one shared code path)."""
    n = 4
    body_pos = rng.normal(scale=0.5, size=(n, B, 3)) + [0.0, 0.0, 1.0]
    body_quat = _unit_quats(rng, (n, B))
    local_q = _unit_quats(rng, (n, B))
    ref_pos = body_pos + rng.normal(scale=0.05, size=body_pos.shape)
    ref_quat = quat_mul(quat_from_rotvec(rng.normal(scale=0.1, size=(n, B, 3))), body_quat)
    ref_local_q = _unit_quats(rng, (n, B))
    column = 3
    out = wp.array(np.full((n, column + BLOCK + 2), np.nan, f32), dtype=float, device="cpu")
    every = wp.ones(n, dtype=int, device="cpu")
    wp.launch(kobs.future_reference_kernel, dim=n, inputs=[column, every, v3(body_pos), q4(body_quat), q4(local_q),
                                                           v3(ref_pos), q4(ref_quat), q4(ref_local_q)],
              outputs=[out], device="cpu")
    got = out.numpy()
    assert np.isnan(got[:, :column]).all() and np.isnan(got[:, column + BLOCK:]).all()
    want = robs.future_reference(body_pos, body_quat, local_q, ref_pos, ref_quat, ref_local_q)
    np.testing.assert_allclose(got[:, column:column + BLOCK], want, rtol=1e-4, atol=2e-5)

    obs = wp.zeros((n, BASE), dtype=float, device="cpu")
    zeros = v3(np.zeros((n, B, 3)))
    wp.launch(kobs.observation_kernel, dim=n, inputs=[
        wp.zeros((n, SHAPE), dtype=float, device="cpu"), every, wp.full(n, 1.0, dtype=float, device="cpu"),
        v3(body_pos), q4(body_quat), zeros, zeros, q4(local_q), zeros, v3(ref_pos), q4(ref_quat), q4(ref_local_q),
        wp.zeros(n, dtype=float, device="cpu")],
        outputs=[obs], device="cpu")
    np.testing.assert_array_equal(obs.numpy()[:, BASE - BLOCK:], got[:, column:column + BLOCK])


def _run(future_frames):
    """A scripted episode on 3 envs (θ observed): reset, 2 steps, a displaced root that ends env 1 alone (it
    resets), 3 steps that time out envs 0 and 2 (env 1 runs on). Returns the env and one record per observation.

    ``env.timing=similar``: the clip plays at its own clock (ρ = 1), so the future frames lie at t + k·dt (with
    the default free timing the last action would set ρ, and they would lie at t + k·ρ·dt), and the action
    size is the shipped walk_theta's (51: it was trained with ``physiology=similar``, its index entry says so),
    which the warm-start test initializes into this env."""
    env = make_env(["base", "large_2"], "walk", EnvConfig(num_envs=3, seed=5, random_start=False,
                                                          max_episode_length=MAX_EPISODE, observe_theta=True,
                                                          future_frames=list(future_frames), timing="similar"),
                   device="cpu")
    env.set_start_phases(PHASES)
    sim = env.sim
    records = []

    def record(time_before=None, dones=None):
        rec = {name: getattr(env.character, name).numpy().copy() for name in
               ("body_pos", "body_quat", "body_lin_vel", "body_ang_vel", "local_q", "local_ang_vel")}
        rec.update({name: getattr(env, name).numpy().copy() for name in
                    ("final_body_pos", "final_body_quat", "final_local_q", "ref_time")})
        rec.update(_theta=env.reward.theta.numpy().copy(), _shape_state=env.observation.shape_state.numpy().copy())
        rec.update(obs=env.obs.numpy().copy(), final_obs=env.final_obs.numpy().copy(), time_before=time_before,
                   dones=None if dones is None else dones.numpy().astype(int).tolist())
        records.append(rec)

    env.reset()
    record()
    generator = torch.Generator().manual_seed(0)
    for step in range(2 + 1 + 3):
        if step == 2:
            q = env.state.joint_q.numpy()
            q[1 * sim.coord_count + 0] += 1.0  # world 1's root 1 m off its reference: a tracking failure
            env.state.joint_q.assign(q)
        time_before = env.ref_time.numpy().copy()
        _, _, dones, _ = env.step(0.3 * torch.randn(3, env.num_actions, generator=generator))
        record(time_before, dones)
    return env, records


@pytest.fixture(scope="module")
def runs():
    return {"off": _run([]), "on": _run(FUTURE)}


def _reference(env, times):
    """Reference of each env at its clip time, evaluated on its own (host helper, one env at a time)."""
    parts = [env.reference.evaluate_times([times[e]], body=e) for e in range(env.num_envs)]
    return {key: np.stack([p[key][0] for p in parts]) for key in ("body_pos", "body_quat", "joint_q")}


def _twin_observation(env, rec, times):
    """The twin's observation (without θ) of ``rec``'s state for a reference at ``times``."""
    ref = _reference(env, times)
    return robs.observation(rec["_shape_state"], env.clip_duration, rec["body_pos"], rec["body_quat"],
                          rec["body_lin_vel"], rec["body_ang_vel"], rec["local_q"], rec["local_ang_vel"],
                          ref["body_pos"], ref["body_quat"], ref["joint_q"], rec["ref_time"])


def _at(env, time, k):
    return (np.asarray(time, f32) + f32(k * env.frame_dt)).astype(f32)


def test_scenario_did_what_it_is_meant_to(runs):
    _, records = runs["on"]
    assert records[3]["dones"] == [0, 1, 0]  # masked reset of env 1
    assert records[4]["ref_time"][1] < records[2]["ref_time"][1]  # at its start phase again
    assert records[6]["dones"] == [1, 0, 1]  # time-outs of envs 0 and 2
    assert not any(any(r["dones"]) for i, r in enumerate(records[1:], start=1) if i not in (3, 6))
    assert records[0]["ref_time"][0] + 4 * 1.0 / 60.0 > 1.2666  # env 0 crosses the clip's end


def test_off_by_default_the_observation_is_unchanged(runs):
    """future_frames = [] (the default): 510 + θ floats, the twin's observation; with future frames on, the
    same columns bit for bit."""
    assert EnvConfig().future_frames == []
    env, off = runs["off"]
    _, on = runs["on"]
    assert env.num_obs == BASE + 1
    for rec, rec_on in zip(off, on, strict=True):
        assert rec["obs"].shape == (3, BASE + 1)
        want = _twin_observation(env, rec, _at(env, rec["ref_time"], 1))
        np.testing.assert_allclose(rec["obs"][:, :BASE], want, rtol=1e-4, atol=2e-5)
        np.testing.assert_array_equal(rec["obs"][:, BASE], rec["_theta"])
        np.testing.assert_array_equal(rec_on["obs"][:, :BASE + 1], rec["obs"])
        np.testing.assert_array_equal(rec_on["final_obs"][:, :BASE + 1], rec["final_obs"])


def test_observation_size_grows_by_one_block_per_future_frame(runs):
    env, records = runs["on"]
    assert env.num_obs == BASE + 1 + len(FUTURE) * BLOCK == 909
    assert records[0]["obs"].shape == records[0]["final_obs"].shape == (3, env.num_obs)
    assert env.observation.future_columns == (BASE + 1, BASE + 1 + BLOCK)
    # The named column map tiles the row: base blocks, θ, then each future frame's reference blocks.
    columns = env.observation.columns
    assert columns["phase"] == slice(BASE - BLOCK - 2, BASE - BLOCK) and columns["theta"] == slice(BASE, BASE + 1)
    assert columns["future2/ref_root_height"] == slice(BASE + 1, BASE + 2)
    assert columns["future4/ref_bodies"].stop == env.num_obs


def test_each_future_block_is_the_next_frame_block_of_the_reference_at_t_plus_k_dt(runs):
    """After a reset, after steps, after a masked reset of one env (its block from its new clip time) and after
    time-outs; final observations from the state and time reached before the resets."""
    env, records = runs["on"]
    for i, rec in enumerate(records):
        blocks = {}
        for k, column in zip(FUTURE, env.observation.future_columns, strict=True):
            want = _twin_observation(env, rec, _at(env, rec["ref_time"], k))[:, BASE - BLOCK:]
            blocks[k] = rec["obs"][:, column:column + BLOCK]
            np.testing.assert_allclose(blocks[k], want, rtol=1e-4, atol=2e-5, err_msg=f"record {i}, k = {k}")
        # Two frames apart (≈ 3 cm of walking) the blocks differ far beyond the tolerance: the test has power.
        assert np.abs(blocks[2] - blocks[4]).max() > 1e-2
        if rec["time_before"] is None:
            continue
        # Final observation: the state reached and its clip time, before any reset.
        final_time = (rec["time_before"].astype(f32) + f32(env.frame_dt)).astype(f32)
        state = dict(rec, body_pos=rec["final_body_pos"], body_quat=rec["final_body_quat"],
                     local_q=rec["final_local_q"])
        for k, column in zip(FUTURE, env.observation.future_columns, strict=True):
            want = _twin_observation(env, state, _at(env, final_time, k))[:, BASE - BLOCK:]
            np.testing.assert_allclose(rec["final_obs"][:, column:column + BLOCK], want, rtol=1e-4, atol=2e-5,
                                       err_msg=f"record {i}, final, k = {k}")
        running = [e for e in range(3) if not rec["dones"][e]]
        np.testing.assert_array_equal(rec["final_obs"][running], rec["obs"][running])


def test_warm_start_from_the_smaller_observation_acts_like_the_checkpoint(runs):
    """The shipped θ-conditioned policy (511 inputs, θ last) initialized into the env with future frames: the
    new columns come after θ with zero input weights, so its actions equal the checkpoint's on the observation
    of the same episode without future frames."""
    env, records = runs["on"]
    _, records_off = runs["off"]
    path = resolve_checkpoint("pretrained:walk_theta")
    policy, _, meta = load_policy(path, device="cpu")
    assert meta["num_obs"] == BASE + 1
    runner = OnPolicyRunner(env, meta["ppo_cfg"], log_dir=None, seed=0, progress_bar=False)
    assert runner.initialize(path) == path
    obs = torch.as_tensor(np.concatenate([r["obs"] for r in records]))
    assert obs[:, BASE + 1:].abs().max() > 0.1  # the new columns are there and not zero
    with torch.no_grad():
        got = runner.actor_critic.act_inference(runner.normalizer(obs))
    torch.testing.assert_close(got, policy(torch.as_tensor(np.concatenate([r["obs"] for r in records_off]))))


def _compose(overrides):
    register()
    with initialize_config_dir(config_dir=str(CONF), version_base=None):
        return compose(config_name="config", overrides=overrides)


@pytest.mark.parametrize("value", ["[1]", "[4,2]", "[2,2]", "[2,121]", "[2,3,4,5,6,7,8,9,10]", "[0]"])
def test_validation_refuses_bad_future_frames(value):
    cfg = _compose(["train.device=cpu", f"env.future_frames={value}"])
    with pytest.raises(ConfigError, match=r"env\.future_frames"):
        validate_config(cfg)


@pytest.mark.parametrize("value", [["a"], [True], [2.5], "4", [3, 2]])
def test_future_frames_rule_and_env_refuse_non_integers(value):
    with pytest.raises(ConfigError, match=r"env\.future_frames"):
        RULES["env"]["future_frames"]("env.future_frames", value)
    with pytest.raises(ConfigError, match=r"env\.future_frames"):
        make_env(["base"], "walk", EnvConfig(num_envs=1, future_frames=value), device="cpu")


def test_valid_future_frames_compose_and_reach_the_env_settings():
    cfg = _compose(["train.device=cpu", "env.future_frames=[2,4,30]"])
    validate_config(cfg)
    assert run_settings(cfg).env.future_frames == [2, 4, 30]
    validate_config(_compose(["train.device=cpu"]))
