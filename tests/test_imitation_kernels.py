"""Imitation-task kernels (observation, reward, termination, reset, timing, action): each against its NumPy
twin on fresh random inputs (outputs poisoned with NaN before launch), the reward terms against hand-computed
numbers, and every termination cause from a constructed state."""

import math

import numpy as np
import pytest
import warp as wp
from layouts import layout_struct

from shapeverse_warp.body import skeleton
from shapeverse_warp.body.select import resolve_bodies
from shapeverse_warp.env.imitation_env import REWARD_TERMS, RewardConfig, theta_of
from shapeverse_warp.kernels import action as kact
from shapeverse_warp.kernels import observation as kobs
from shapeverse_warp.kernels import pd as kpd
from shapeverse_warp.kernels import reset as kreset
from shapeverse_warp.kernels import reward as krew
from shapeverse_warp.kernels import termination as kterm
from shapeverse_warp.kernels import timing as ktime
from shapeverse_warp.kernels.structs import filled
from shapeverse_warp.kernels.twins import action as ract
from shapeverse_warp.kernels.twins import observation as robs
from shapeverse_warp.kernels.twins import pd as rpd
from shapeverse_warp.kernels.twins import reset as rreset
from shapeverse_warp.kernels.twins import reward as rrew
from shapeverse_warp.kernels.twins import termination as rterm
from shapeverse_warp.kernels.twins import timing as rtime
from shapeverse_warp.kernels.twins.math import quat_from_axis_angle, quat_from_rotvec, quat_mul

B = skeleton.BODY_COUNT
f32 = np.float32


def _unit_quats(rng, shape):
    q = rng.normal(size=(*shape, 4))
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def _near(rng, q, scale):
    """Unit quaternions a random rotation of about ``scale`` rad away from ``q``."""
    return quat_mul(quat_from_rotvec(rng.normal(scale=scale, size=q.shape[:-1] + (3,))), q)


def _v3(x):
    return wp.array(np.asarray(x, dtype=f32), dtype=wp.vec3)


def _q(x):
    return wp.array(np.asarray(x, dtype=f32), dtype=wp.quat)


def _f(x):
    return wp.array(np.asarray(x, dtype=f32), dtype=float)


def _i(x):
    return wp.array(np.asarray(x, dtype=np.int32), dtype=int)


def _poison(shape, dtype=float):
    if dtype is int:
        return wp.array(np.full(shape, -7, np.int32), dtype=int)
    width = {wp.vec3: 3, wp.quat: 4}.get(dtype)
    full = shape if width is None else (*np.atleast_1d(shape), width)
    return wp.array(np.full(full, np.nan, f32), dtype=dtype)


def _launch_reward(dim, weights, scales, energy_k, theta, subtree_mass, body_mass, body_com, end_effectors,
                   effort_mode, effort_k, torque_limit, joint_weight, feet_mode, lateral_freedom, timing_scale, rate,
                   state, outputs, effort_per_metre=False, timing_theta=False, stride=None):
    """``reward_kernel`` with its ``RewardModel`` built from the named parameters; ``state``: the character
    and reference arrays of its State-in group, in order."""
    model = filled(krew.RewardModel, **dict(zip(krew.IMITATION_WEIGHTS, weights, strict=True)),
                   **dict(zip(krew.IMITATION_SCALES, scales, strict=True)), energy_k=energy_k, effort_mode=effort_mode,
                   effort_k=effort_k, feet_mode=feet_mode, lateral_freedom=lateral_freedom, timing_scale=timing_scale,
                   effort_per_metre=effort_per_metre, timing_theta=timing_theta, subtree_mass=subtree_mass,
                   body_mass=body_mass, body_com=body_com, end_effectors=end_effectors, torque_limit=torque_limit,
                   joint_weight=joint_weight)
    stride = wp.array(np.ones(rate.shape[0], f32), dtype=float) if stride is None else stride
    wp.launch(krew.reward_kernel, dim=dim, inputs=[model, theta, rate, stride, *state], outputs=outputs)


def _random_state(rng, env_count):
    """A random simulated state and a reference near it (so every reward term is far from 0 and 1)."""
    ref_quat = _unit_quats(rng, (env_count, B))
    ref_pos = rng.normal(scale=0.5, size=(env_count, B, 3)) + [0.0, 0.0, 1.0]
    ref_ang_vel = rng.normal(scale=2.0, size=(env_count, B, 3))
    ref_local_ang_vel = rng.normal(scale=2.0, size=(env_count, B, 3))
    shift = rng.normal(scale=0.06, size=(env_count, 1, 3))  # moves the COM as well as every body
    return dict(
        body_pos=ref_pos + shift + rng.normal(scale=0.02, size=ref_pos.shape),
        body_quat=_near(rng, ref_quat, 0.08),
        body_lin_vel=rng.normal(scale=2.0, size=(env_count, B, 3)),
        body_ang_vel=ref_ang_vel + rng.normal(scale=0.25, size=ref_ang_vel.shape),
        local_q=_unit_quats(rng, (env_count, B)),
        local_ang_vel=ref_local_ang_vel + rng.normal(scale=0.25, size=ref_ang_vel.shape),
        ref_body_pos=ref_pos,
        ref_body_quat=ref_quat,
        ref_body_ang_vel=ref_ang_vel,
        ref_local_q=_unit_quats(rng, (env_count, B)),
        ref_local_ang_vel=ref_local_ang_vel,
        torque=rng.normal(scale=40.0, size=(env_count, B, 3)),
    )


def test_observation_kernel_matches_twin(device, rng):
    env_count, shape_size = 5, 2 * B
    s = _random_state(rng, env_count)
    shape_state = rng.normal(size=(env_count, shape_size))
    ref_time = rng.uniform(0.0, 4.0, size=env_count)
    duration = rng.uniform(0.6, 1.4, size=env_count)  # each env's clip cycle [s]
    size = kobs.observation_size(B, shape_size)
    assert size == robs.observation_size(B, shape_size) == 510
    obs = _poison((env_count, size))
    wp.launch(kobs.observation_kernel, dim=env_count, inputs=[
        _f(shape_state), _i(np.ones(env_count)), _f(duration), _v3(s["body_pos"]), _q(s["body_quat"]),
        _v3(s["body_lin_vel"]),
        _v3(s["body_ang_vel"]), _q(s["local_q"]), _v3(s["local_ang_vel"]), _v3(s["ref_body_pos"]),
        _q(s["ref_body_quat"]), _q(s["ref_local_q"]), _f(ref_time)], outputs=[obs])
    want = robs.observation(shape_state, duration, s["body_pos"], s["body_quat"], s["body_lin_vel"], s["body_ang_vel"],
                          s["local_q"], s["local_ang_vel"], s["ref_body_pos"], s["ref_body_quat"], s["ref_local_q"],
                          ref_time)
    got = obs.numpy()
    assert np.isfinite(got).all()
    np.testing.assert_allclose(got, want, rtol=1e-4, atol=2e-5)


def test_observation_kernels_write_only_masked_envs(device, rng):
    """With a partial mask the observation, θ and future-frame kernels write the masked rows (equal to the
    twin's) and leave every other row as it was (poisoned)."""
    env_count, shape_size = 6, 2 * B
    s = _random_state(rng, env_count)
    shape_state = rng.normal(size=(env_count, shape_size))
    ref_time = rng.uniform(0.0, 4.0, size=env_count)
    duration = rng.uniform(0.6, 1.4, size=env_count)
    mask = np.array([1, 0, 0, 1, 1, 0])
    base = kobs.observation_size(B, shape_size)
    block = kobs.reference_block_size(B)
    obs = _poison((env_count, base + 1 + block))
    wp.launch(kobs.observation_kernel, dim=env_count, inputs=[
        _f(shape_state), _i(mask), _f(duration), _v3(s["body_pos"]), _q(s["body_quat"]), _v3(s["body_lin_vel"]),
        _v3(s["body_ang_vel"]), _q(s["local_q"]), _v3(s["local_ang_vel"]), _v3(s["ref_body_pos"]),
        _q(s["ref_body_quat"]), _q(s["ref_local_q"]), _f(ref_time)], outputs=[obs])
    theta = rng.uniform(size=env_count)
    wp.launch(kobs.theta_observation_kernel, dim=env_count, inputs=[base, _i(mask), _f(theta)], outputs=[obs])
    future_pos = s["ref_body_pos"] + rng.normal(scale=0.1, size=s["ref_body_pos"].shape)
    future_quat = _near(rng, s["ref_body_quat"], 0.1)
    future_local = _near(rng, s["ref_local_q"], 0.1)
    wp.launch(kobs.future_reference_kernel, dim=env_count, inputs=[
        base + 1, _i(mask), _v3(s["body_pos"]), _q(s["body_quat"]), _q(s["local_q"]), _v3(future_pos),
        _q(future_quat), _q(future_local)], outputs=[obs])
    want = np.concatenate([
        robs.observation(shape_state, duration, s["body_pos"], s["body_quat"], s["body_lin_vel"], s["body_ang_vel"],
                         s["local_q"], s["local_ang_vel"], s["ref_body_pos"], s["ref_body_quat"], s["ref_local_q"],
                         ref_time),
        theta[:, None],
        robs.future_reference(s["body_pos"], s["body_quat"], s["local_q"], future_pos, future_quat, future_local)],
        axis=1)
    got = obs.numpy()
    on = mask != 0
    np.testing.assert_allclose(got[on], want[on], rtol=1e-4, atol=2e-5)
    assert np.isnan(got[~on]).all()
    # The named blocks tile the row in order.
    columns = kobs.block_columns(kobs.observation_blocks(B, shape_size))
    assert columns["root_height"] == slice(0, 1) and columns["ref_bodies"].stop == base
    np.testing.assert_allclose(got[on][:, columns["shape"]], shape_state[on], rtol=1e-6)


def test_observation_heading_frame_is_yaw_invariant(device, rng):
    """Rotating the whole scene (state and reference) about +Z leaves the observation unchanged."""
    env_count = 2
    s = _random_state(rng, env_count)
    shape_state = rng.normal(size=(1, 2 * B))  # one row shared by every env
    yaw = quat_from_axis_angle(np.array([0.0, 0.0, 1.0]), 1.1)
    from shapeverse_warp.kernels.twins.math import quat_rotate
    turned = dict(s)
    for key in ("body_pos", "body_lin_vel", "body_ang_vel", "ref_body_pos"):
        turned[key] = quat_rotate(yaw, s[key])
    for key in ("body_quat", "ref_body_quat"):
        turned[key] = quat_mul(yaw, s[key])
    # Local rotations are frame-free except the root entries (body 0 holds world rotations).
    out = []
    for state in (s, turned):
        obs = _poison((env_count, kobs.observation_size(B, 2 * B)))
        wp.launch(kobs.observation_kernel, dim=env_count, inputs=[
            _f(shape_state), _i([1, 1]), _f([1.0, 1.0]), _v3(state["body_pos"]), _q(state["body_quat"]),
            _v3(state["body_lin_vel"]),
            _v3(state["body_ang_vel"]), _q(state["local_q"]), _v3(state["local_ang_vel"]),
            _v3(state["ref_body_pos"]), _q(state["ref_body_quat"]), _q(state["ref_local_q"]),
            _f([0.3, 0.7])], outputs=[obs])
        out.append(obs.numpy())
    np.testing.assert_allclose(out[0], out[1], atol=3e-5)


def _reward_inputs(rng, env_count):
    s = _random_state(rng, env_count)
    mass = rng.uniform(1.0, 12.0, size=(env_count, B))
    return s, dict(
        weights=np.array([0.65, 0.1, 0.15, 0.1]),
        scales=np.array([2.0, 0.1, 40.0, 10.0]),
        energy_k=1.0e-8,
        theta=rng.uniform(0.0, 0.5, size=env_count),
        subtree_mass=mass * rng.uniform(1.0, 5.0, size=(env_count, B)),
        body_mass=mass,
        body_com=rng.normal(scale=0.1, size=(env_count, B, 3)),
        end_effectors=np.array([skeleton.body_index(n) for n in skeleton.END_EFFECTORS]),
    )


def _physiology_inputs(rng, env_count, mode):
    """The reward kernel's physiology inputs: ``similar`` (the paper's forms, ρ = 1), ``muscle``, or ``shape``
    (muscle with the effort per metre and the timing cost scaled by 1 − θ)."""
    limit = rng.uniform(50.0, 400.0, size=(env_count, B))
    limit[:, 0] = 0.0  # the root has no limit and no weight in the effort
    on = mode in ("muscle", "shape")
    return {"effort_mode": int(on), "effort_k": 3.0, "torque_limit": limit,
            "joint_weight": rng.uniform(0.1, 1.0, size=B), "feet_mode": int(on), "lateral_freedom": 0.08,
            "timing_scale": 4.7 if on else 0.0,
            "rate": rng.uniform(0.75, 1.15, size=env_count) if on else np.ones(env_count),
            # The stride pace's stride ratio (per metre: effort / (ρ s)).
            "stride": rng.uniform(0.8, 1.1, size=env_count) if mode == "shape" else np.ones(env_count),
            "effort_per_metre": mode == "shape", "timing_theta": mode == "shape"}


@pytest.mark.parametrize("mode", ["similar", "muscle", "shape"])
def test_reward_kernel_matches_twin(device, rng, mode):
    env_count = 6
    s, m = _reward_inputs(rng, env_count)
    p = _physiology_inputs(rng, env_count, mode)
    # Reference joint rotations a few degrees from the simulated ones, so r_p is not saturated.
    from shapeverse_warp.kernels.twins.math import quat_from_rotvec, quat_mul
    s["ref_local_q"] = quat_mul(quat_from_rotvec(rng.normal(scale=0.05, size=(env_count, B, 3))), s["local_q"])
    terms = _poison((env_count, len(REWARD_TERMS)))
    reward = _poison(env_count)
    _launch_reward(
        env_count, m["weights"], m["scales"], m["energy_k"], _f(m["theta"]), _f(m["subtree_mass"]), _f(m["body_mass"]),
        _v3(m["body_com"]), _i(m["end_effectors"]), p["effort_mode"], p["effort_k"], _f(p["torque_limit"]),
        _f(p["joint_weight"]), p["feet_mode"], p["lateral_freedom"], p["timing_scale"], _f(p["rate"]),
        [_v3(s["body_pos"]), _q(s["body_quat"]), _v3(s["body_ang_vel"]),
         _q(s["local_q"]), _v3(s["local_ang_vel"]), _v3(s["torque"]), _v3(s["ref_body_pos"]), _q(s["ref_body_quat"]),
         _v3(s["ref_body_ang_vel"]), _q(s["ref_local_q"]), _v3(s["ref_local_ang_vel"])], outputs=[terms, reward],
        effort_per_metre=p["effort_per_metre"], timing_theta=p["timing_theta"], stride=_f(p["stride"]))
    want_terms, want_reward = rrew.reward(**m, **{k: s[k] for k in (
        "body_pos", "body_quat", "body_ang_vel", "local_q", "local_ang_vel", "torque", "ref_body_pos",
        "ref_body_quat", "ref_body_ang_vel", "ref_local_q", "ref_local_ang_vel")}, physiology=p)
    got = terms.numpy()
    assert np.isfinite(got).all()
    # The inputs put every exponential term well inside (0, 1): the comparison is not between saturated values.
    assert (want_terms[:, :6] > 1e-3).all() and (want_terms[:, :6] < 0.999).all()
    if mode == "shape":
        muscle, _ = rrew.reward(**m, **{k: s[k] for k in (
            "body_pos", "body_quat", "body_ang_vel", "local_q", "local_ang_vel", "torque", "ref_body_pos",
            "ref_body_quat", "ref_body_ang_vel", "ref_local_q", "ref_local_ang_vel")},
            physiology={**p, "effort_per_metre": False, "timing_theta": False})
        # Per metre: effort / (ρ s) (ρ s ≠ 1 everywhere here), and a timing cost relaxed by 1 − θ (θ > 0 here).
        assert (np.abs(muscle[:, 5] - want_terms[:, 5]) > 1e-4).all()
        assert (want_terms[:, 8] >= muscle[:, 8]).all() and (want_terms[:, 8] > muscle[:, 8] + 1e-5).any()
    if mode == "muscle":
        assert (want_terms[:, 8] < 0.999).any()  # some rates away from 1 cost timing
        similar, _ = rrew.reward(**m, **{k: s[k] for k in (
            "body_pos", "body_quat", "body_ang_vel", "local_q", "local_ang_vel", "torque", "ref_body_pos",
            "ref_body_quat", "ref_body_ang_vel", "ref_local_q", "ref_local_ang_vel")})
        assert not np.allclose(similar[:, [2, 5]], want_terms[:, [2, 5]])  # the modes differ where they should
    np.testing.assert_allclose(got, want_terms, rtol=2e-4, atol=1e-6)
    np.testing.assert_allclose(reward.numpy(), want_reward, rtol=2e-4, atol=1e-6)


def test_reward_terms_hand_computed(device):
    """Three bodies (root 0, body 1 child of 0, body 2 an end effector), one env. Every number below is
    worked out by hand from the definitions in docs/REWARD.md.

    Pose: the reference turns body 1 by 0.5 rad about +x (its local and world rotation: its parent, the
    root, is not turned), everything else identical:
        Σ angle² = 0.25 -> r_p = exp(-2 · 0.25) = exp(-0.5) = 0.6065307.
    Velocity: root world ω̂ − ω = (1, 0, 0), body 1 local ω̂ − ω = (0, 3, 0), body 2 equal:
        Σ‖Δω‖² = 1 + 9 = 10 -> r_v = exp(-0.1 · 10) = exp(-1) = 0.3678794.
    End effector (body 2): p̂ − p = (0.1, 0, 0): ‖·‖² = 0.01 -> r_e = exp(-40 · 0.01) = exp(-0.4) = 0.6703200.
    COM: masses 10, 5, 5 (total 20); body COMs at the frame origin except body 1's at (0, 0, -0.2) in its
        frame. Reference differences: root frame +0.05 y (mass 10) -> 0.025 y; body 2 +0.1 x (mass 5) ->
        0.025 x; body 1's COM turned 0.5 rad about x: (0, 0.2 sin 0.5, 0.2 - 0.2 cos 0.5) =
        (0, 0.0958851, 0.0244835), mass 5 -> (0, 0.0239713, 0.0061209).
        ĉ − c = (0.025, 0.0489713, 0.0061209), ‖·‖² = 0.000625 + 0.0023982 + 0.0000375 = 0.0030607
        -> r_c = exp(-10 · 0.0030607) = 0.9698567.
    R_i = 0.65 · 0.6065307 + 0.1 · 0.3678794 + 0.15 · 0.6703200 + 0.1 · 0.9698567
        = 0.3942450 + 0.0367879 + 0.1005480 + 0.0969857 = 0.6285666.
    Energy: m_J = (20, 10, 5); τ_1 = (10, 0, 0), τ_2 = (0, 4, 0) [N m]; the root's (999, 1, 1) is not a
        joint torque and is ignored: Σ‖m_J τ_J‖² = 100² + 20² = 10400; with k = ln 2 / 10400,
        R_e = exp(-ln 2) = 0.5.
    θ = 0.3: R = 0.7 · 0.6285666 + 0.3 · 0.5 = 0.4399966 + 0.15 = 0.5899966.
    """
    x_half = quat_from_axis_angle(np.array([1.0, 0.0, 0.0]), 0.5)
    ident = np.array([0.0, 0.0, 0.0, 1.0])
    body_pos = np.array([[[0.0, 0.0, 1.0], [0.0, 0.1, 0.5], [0.3, 0.1, 0.1]]])
    ref_pos = body_pos + np.array([[[0.0, 0.05, 0.0], [0.0, 0.0, 0.0], [0.1, 0.0, 0.0]]])
    body_quat = np.tile(ident, (1, 3, 1))
    ref_quat = np.stack([[ident, x_half, ident]])
    zeros = np.zeros((1, 3, 3))
    ref_root_w = np.array([[[1.0, 0.0, 0.0], [7.0, 7.0, 7.0], [7.0, 7.0, 7.0]]])  # only the root entry counts
    ref_local_w = np.array([[[5.0, 5.0, 5.0], [0.0, 3.0, 0.0], [0.0, 0.0, 0.0]]])  # root entry ignored
    torque = np.array([[[999.0, 1.0, 1.0], [10.0, 0.0, 0.0], [0.0, 4.0, 0.0]]])
    com = np.array([[[0.0, 0.0, 0.0], [0.0, 0.0, -0.2], [0.0, 0.0, 0.0]]])
    energy_k = math.log(2.0) / 10400.0
    terms = _poison((1, len(REWARD_TERMS)))
    reward = _poison(1)
    _launch_reward(
        1, [0.65, 0.1, 0.15, 0.1], [2.0, 0.1, 40.0, 10.0], energy_k, _f([0.3]), _f([[20.0, 10.0, 5.0]]),
        _f([[10.0, 5.0, 5.0]]), _v3(com), _i([2]), 0, 0.0, _f([[0.0, 1.0, 1.0]]), _f([0.0, 1.0, 1.0]), 0, 0.0,
        0.0, _f([1.0]), [_v3(body_pos), _q(body_quat), _v3(zeros), _q(body_quat),
                         _v3(zeros), _v3(torque), _v3(ref_pos), _q(ref_quat), _v3(ref_root_w), _q(ref_quat),
                         _v3(ref_local_w)],
        outputs=[terms, reward])
    got = terms.numpy()[0]
    expect = [0.6065307, 0.3678794, 0.6703200, 0.9698567, 0.6285666, 0.5, 0.3, 0.5899966, 1.0]
    np.testing.assert_allclose(got, expect, rtol=2e-5)
    assert reward.numpy()[0] == pytest.approx(0.5899966, rel=2e-5)


def test_reward_physiology_terms_hand_computed(device):
    """The muscle forms on the three-body env above (pose, velocity and COM unchanged: same inputs).

    Root heading turned 90° about z (the character faces +y); body 2 (the end effector) 0.1 m behind the
    reference along world x, which is the character's lateral axis (heading frame y = −world x after the
    −90° turn: d_world = (0.1, 0, 0) -> d_heading = (0, −0.1, 0)); the roots coincide, so d relative to the
    root equals d. θ = 0.5, lateral_freedom 0.08: free 0.04 m, |d_y| 0.1 -> 0.06:
        ‖d‖² = 0.0036 -> r_e = exp(-40 · 0.0036) = exp(-0.144) = 0.8658856.
    Timing: ρ = 0.85, timing_scale 4.7: exp(-4.7 · 0.0225) = exp(-0.10575) = 0.8996513.
    R_i = (0.65 · 0.6065307 + 0.1 · 0.3678794 + 0.15 · 0.8658856 + 0.1 · 0.9698567) · 0.8996513
        = (0.3942450 + 0.0367879 + 0.1298828 + 0.0969857) · 0.8996513 = 0.6579014 · 0.8996513 = 0.5918819.
    Effort: limits (0, 20, 8), weights (0, 1, 3); τ_1 = (10, 0, 0) -> (0.5)² = 0.25; τ_2 = (0, 4, 0)
        -> (0.5)² = 0.25: E = (1 · 0.25 + 3 · 0.25) / 4 = 0.25; k = 2 ln 2 -> R_e = exp(-0.5 ln 2) = 0.7071068.
    R = 0.5 · 0.5918819 + 0.5 · 0.7071068 = 0.6494944.
    """
    ident = np.array([0.0, 0.0, 0.0, 1.0])
    turn = quat_from_axis_angle(np.array([0.0, 0.0, 1.0]), 0.5 * math.pi)
    x_half = quat_from_axis_angle(np.array([1.0, 0.0, 0.0]), 0.5)
    body_pos = np.array([[[0.0, 0.0, 1.0], [0.0, 0.1, 0.5], [0.3, 0.1, 0.1]]])
    ref_pos = body_pos + np.array([[[0.0, 0.05, 0.0], [0.0, 0.0, 0.0], [0.1, 0.0, 0.0]]])
    # The root's world rotation counts in the pose error: the reference root turns with the simulated one.
    body_quat = np.stack([[turn, ident, ident]])
    ref_quat = np.stack([[turn, x_half, ident]])
    local_q = np.stack([[turn, ident, ident]])
    ref_local_q = np.stack([[turn, x_half, ident]])
    zeros = np.zeros((1, 3, 3))
    ref_root_w = np.array([[[1.0, 0.0, 0.0], [7.0, 7.0, 7.0], [7.0, 7.0, 7.0]]])
    ref_local_w = np.array([[[5.0, 5.0, 5.0], [0.0, 3.0, 0.0], [0.0, 0.0, 0.0]]])
    torque = np.array([[[999.0, 1.0, 1.0], [10.0, 0.0, 0.0], [0.0, 4.0, 0.0]]])
    com = np.array([[[0.0, 0.0, 0.0], [0.0, 0.0, -0.2], [0.0, 0.0, 0.0]]])
    # The root's COM offset is zero, so turning the root leaves the COM terms as in the test above; the reference
    # root's +0.05 y moves both the root and (relative to it) nothing else: the end-effector error stays
    # relative to the root only after subtracting the root difference, (0, 0.05, 0): d_world = (0.1, -0.05, 0).
    # To keep d = (0.1, 0, 0) the reference end effector moves by the same +0.05 y.
    ref_pos[0, 2] += [0.0, 0.05, 0.0]
    terms = _poison((1, len(REWARD_TERMS)))
    reward = _poison(1)
    def launch(**flags):
        _launch_reward(
            1, [0.65, 0.1, 0.15, 0.1], [2.0, 0.1, 40.0, 10.0], 1.0, _f([0.5]), _f([[20.0, 10.0, 5.0]]),
            _f([[10.0, 5.0, 5.0]]), _v3(com), _i([2]), 1, 2.0 * math.log(2.0), _f([[0.0, 20.0, 8.0]]),
            _f([0.0, 1.0, 3.0]), 1, 0.08, 4.7, _f([0.85]),
            [_v3(body_pos), _q(body_quat), _v3(zeros), _q(local_q), _v3(zeros), _v3(torque), _v3(ref_pos),
             _q(ref_quat), _v3(ref_root_w), _q(ref_local_q), _v3(ref_local_w)],
            outputs=[terms, reward], **flags)

    launch()
    got = terms.numpy()[0]
    # COM: the end effector's extra +0.05 y (mass 5 of 20) adds 0.0125 to ĉ − c in y:
    # (0.025, 0.0614713, 0.0061209), ‖·‖² = 0.000625 + 0.0037787 + 0.0000375 = 0.0044412 -> exp(-0.044412)
    r_com = math.exp(-10.0 * (0.025**2 + 0.0614713**2 + 0.0061209**2))
    r_i = (0.65 * 0.6065307 + 0.1 * 0.3678794 + 0.15 * 0.8658856 + 0.1 * r_com) * 0.8996513
    expect = [0.6065307, 0.3678794, 0.8658856, r_com, r_i, 0.7071068, 0.5, 0.5 * r_i + 0.5 * 0.7071068, 0.8996513]
    np.testing.assert_allclose(got, expect, rtol=5e-5)
    assert reward.numpy()[0] == pytest.approx(0.5 * r_i + 0.5 * 0.7071068, rel=5e-5)

    # The same env with the effort per metre and the timing cost relaxed by θ (``reward.effort_per: metre``,
    # ``reward.timing_theta``): timing exp(-4.7 · (1 − 0.5) · 0.0225) = exp(-0.052875) = 0.9484986; effort
    # 0.25 / ρ = 0.25 / 0.85 = 0.2941176 -> R_e = exp(-2 ln 2 · 0.2941176) = 2^-0.5882353 = 0.6651560.
    launch(effort_per_metre=True, timing_theta=True)
    got = terms.numpy()[0]
    r_i = r_i / 0.8996513 * 0.9484986
    expect = [0.6065307, 0.3678794, 0.8658856, r_com, r_i, 0.6651560, 0.5, 0.5 * r_i + 0.5 * 0.6651560, 0.9484986]
    np.testing.assert_allclose(got, expect, rtol=5e-5)


def test_theta_need_mapping():
    """The need θ: girth above the base body's plus the weighted strength deficit, times the scale, capped;
    thin or strong bodies get 0 whatever their distance."""
    cfg = RewardConfig(theta_mode="need", theta_scale=0.1, theta_max=0.5, theta_strength_scale=4.0)
    base = np.array([0.0, -0.143])
    betas = np.array([[0.0, -0.143], [-1.0, -1.239], [0.429, 2.230], [1.733, 2.108], [0.0, 9.0]])
    strength = np.array([1.0, 1.012, 0.702, 0.759, 0.5])
    # girth: 0, 0, 2.373, 2.251, 9.143; deficit: 0, 0, 0.298, 0.241, 0.5
    # θ: 0, 0, 0.1·(2.373 + 1.192) = 0.3565, 0.1·(2.251 + 0.964) = 0.3215, min(0.5, 0.1·11.143) = 0.5
    np.testing.assert_allclose(theta_of(betas, base, cfg, strength), [0.0, 0.0, 0.3565, 0.3215, 0.5], rtol=1e-5)
    with pytest.raises(ValueError, match="relative strength"):
        theta_of(betas, base, cfg)


def test_theta_mapping():
    """θ = min(θ_max, scale · ‖β − β_base‖): 0 at the base body, growing with the distance, capped."""
    cfg = RewardConfig(theta_scale=0.1, theta_max=0.5, theta_mode="similar")
    base = np.array([0.0, -0.143])
    betas = np.array([[0.0, -0.143], [1.2, 1.457], [-1.0, -1.239], [30.0, 0.0]])
    # distances: 0, 2 (1.2-1.6-2), sqrt(1 + 1.096²) = sqrt(2.201216) = 1.483650, ~30
    # -> θ: 0, 0.2, 0.1483650, capped at 0.5
    np.testing.assert_allclose(theta_of(betas, base, cfg), [0.0, 0.2, 0.1483650, 0.5], rtol=1e-5)


# ------------------------------------------------------------------ termination


def _termination_model(bodies):
    return dict(
        standing_height=bodies.height(),
        is_foot=np.array([int(n in skeleton.FOOT_BODIES) for n in skeleton.BODY_NAMES]),
        capsule_center=bodies.capsule_center, capsule_axis=bodies.capsule_axis,
        capsule_half_length=bodies.capsule_half_length, capsule_radius=bodies.capsule_radius,
    )


def _launch_termination(model, state, pelvis_fraction=0.3, head_fraction=0.5, contact_height=0.005,
                        tracking=0.25, max_len=300, velocity_bound=50.0, early=1):
    env_count = state["body_pos"].shape[0]
    outs = [_poison(env_count, int) for _ in range(3)]
    params = filled(
        kterm.TerminationModel, standing_height=_f(model["standing_height"]), pelvis_fraction=pelvis_fraction,
        head_fraction=head_fraction, head_index=skeleton.body_index("head"), contact_height=contact_height,
        is_foot=_i(model["is_foot"]), capsule_center=_v3(model["capsule_center"]),
        capsule_axis=_v3(model["capsule_axis"]), capsule_half_length=_f(model["capsule_half_length"]),
        capsule_radius=_f(model["capsule_radius"]), tracking_threshold=tracking, max_episode_length=max_len,
        velocity_bound=velocity_bound, enable_early_termination=early)
    wp.launch(kterm.termination_kernel, dim=env_count, inputs=[
        params, _v3(state["body_pos"]), _q(state["body_quat"]), _v3(state["body_lin_vel"]), _v3(state["body_ang_vel"]),
        _v3(state["ref_body_pos"]), _i(state["episode_length"])], outputs=outs)
    want = rterm.termination(
        model["standing_height"], pelvis_fraction, head_fraction, skeleton.body_index("head"), contact_height,
        model["is_foot"], model["capsule_center"], model["capsule_axis"], model["capsule_half_length"],
        model["capsule_radius"], tracking, max_len, velocity_bound, early, state["body_pos"], state["body_quat"],
        state["body_lin_vel"], state["body_ang_vel"], state["ref_body_pos"], state["episode_length"])
    got = tuple(o.numpy() for o in outs)
    for g, w in zip(got, want):
        np.testing.assert_array_equal(g, w)
    return got


def test_termination_kernel_matches_twin(device, rng):
    """Random near-standing states, perturbed so that every cause occurs somewhere."""
    bodies = resolve_bodies(["base", "large_2"])
    env_count = 24
    rest = bodies.rest_positions()
    row = np.arange(env_count) % 2
    pos = rest[row] + rng.normal(scale=0.02, size=(env_count, B, 3))
    pos[:, :, 2] -= rng.uniform(0.0, 0.7, size=(env_count, 1)) * (rng.uniform(size=(env_count, 1)) < 0.3)
    quat = _near(rng, np.tile([0.0, 0.0, 0.0, 1.0], (env_count, B, 1)), 0.3)
    ref = pos + rng.normal(scale=0.3, size=(env_count, 1, 3)) * (rng.uniform(size=(env_count, 1, 1)) < 0.3)
    lin = rng.normal(scale=1.0, size=(env_count, B, 3))
    lin[rng.uniform(size=env_count) < 0.15, 3] = [80.0, 0.0, 0.0]
    ang = rng.normal(scale=2.0, size=(env_count, B, 3))
    ang[[2, 9], 5, 1] = np.nan
    model = _termination_model(bodies)
    state = dict(body_pos=pos, body_quat=quat, body_lin_vel=lin, body_ang_vel=ang, ref_body_pos=ref,
                 episode_length=rng.integers(280, 320, size=env_count))
    for early in (1, 0):
        done, time_out, cause = _launch_termination(model, state, early=early)
        if early:
            assert set(cause.tolist()) >= {rterm.CAUSE_NONE, rterm.CAUSE_FALL, rterm.CAUSE_TRACKING,
                                           rterm.CAUSE_TIME_OUT, rterm.CAUSE_INVALID}
        else:
            assert set(cause.tolist()) <= {rterm.CAUSE_NONE, rterm.CAUSE_TIME_OUT, rterm.CAUSE_INVALID}


def test_each_termination_cause_from_a_constructed_state(device):
    """Base body standing in its rest T-pose; one env per cause."""
    bodies = resolve_bodies(["base"])
    rest = bodies.rest_positions()[0]
    height = float(bodies.height()[0])
    wrist = skeleton.body_index("left_wrist")
    cases = {}
    cases["standing"] = dict(pos=rest.copy())
    cases["fall"] = dict(pos=rest - [0.0, 0.0, rest[0, 2] - 0.2 * height])  # pelvis at 0.2 h < 0.3 h
    hand = rest.copy()
    hand[wrist] = [rest[wrist, 0], rest[wrist, 1], 0.0]  # hand capsule through the ground, 1.4 m drop
    cases["contact"] = dict(pos=hand)
    cases["tracking"] = dict(pos=rest.copy(), ref=rest + [0.3, 0.0, 0.0])  # mean error 0.3 m > 0.25 m
    cases["time_out"] = dict(pos=rest.copy(), length=300)
    cases["nan"] = dict(pos=rest.copy(), nan=True)
    cases["fast"] = dict(pos=rest.copy(), speed=60.0)  # 60 m/s > 50 m/s bound
    cases["fast_spin"] = dict(pos=rest.copy(), spin=250.0)  # 250 rad/s > 4 · 50 rad/s
    cases["fall_and_time_out"] = dict(pos=cases["fall"]["pos"], length=300)  # a failure, not a time-out
    names = list(cases)
    n = len(names)
    pos = np.stack([cases[k]["pos"] for k in names])
    ref = np.stack([cases[k].get("ref", cases[k]["pos"]) for k in names])
    lin = np.full((n, B, 3), 0.1)
    ang = np.full((n, B, 3), 0.2)
    lin[names.index("nan"), 7, 2] = np.nan
    lin[names.index("fast"), 3, 0] = 60.0
    ang[names.index("fast_spin"), 12, 2] = 250.0
    length = np.array([cases[k].get("length", 40) for k in names])
    quat = np.tile([0.0, 0.0, 0.0, 1.0], (n, B, 1))
    state = dict(body_pos=pos, body_quat=quat, body_lin_vel=lin, body_ang_vel=ang, ref_body_pos=ref,
                 episode_length=length)
    model = _termination_model(bodies)
    done, time_out, cause = _launch_termination(model, state)
    expect = {"standing": 0, "fall": 1, "contact": 2, "tracking": 3, "time_out": 4, "nan": 5, "fast": 5,
              "fast_spin": 5, "fall_and_time_out": 1}
    assert dict(zip(names, cause.tolist())) == expect
    assert dict(zip(names, time_out.tolist())) == {k: int(v == 4) for k, v in expect.items()}
    assert dict(zip(names, done.tolist())) == {k: int(v != 0) for k, v in expect.items()}
    # Without early termination only the time limit and invalid states end episodes.
    _, _, cause = _launch_termination(model, state, early=0)
    assert dict(zip(names, cause.tolist())) == {k: (v if v in (4, 5) else (4 if k == "fall_and_time_out" else 0))
                                               for k, v in expect.items()}


# ------------------------------------------------------------------ bookkeeping kernels


def test_time_and_reset_kernels_match_twins(device, rng):
    env_count = 9
    time_in = rng.uniform(0.0, 3.0, size=env_count)
    length = rng.integers(0, 200, size=env_count)
    t_out, len_out = _poison(env_count), _i(length)
    rate = rng.uniform(0.7, 1.15, size=env_count)
    wp.launch(ktime.advance_time_kernel, dim=env_count, inputs=[1.0 / 60.0, _f(rate), _f(time_in)],
              outputs=[t_out, len_out])
    want_t, want_len = rtime.advance_time(1.0 / 60.0, time_in, length, rate)
    np.testing.assert_allclose(t_out.numpy(), want_t, rtol=1e-6)
    np.testing.assert_array_equal(len_out.numpy(), want_len)

    off = _poison(env_count)
    wp.launch(ktime.offset_time_kernel, dim=env_count, inputs=[0.25, _f(rate), _f(time_in)], outputs=[off])
    np.testing.assert_allclose(off.numpy(), rtime.offset_time(0.25, time_in, rate), rtol=1e-6)
    assert not np.allclose(off.numpy(), rtime.offset_time(0.25, time_in))

    actions = rng.uniform(-2.0, 2.0, size=(env_count, 4))
    rate_out = _poison(env_count)
    wp.launch(ktime.rate_from_action_kernel, dim=env_count, inputs=[3, 0.3, 0.7, 1.15, 1.0, _f(actions)],
              outputs=[rate_out])
    # ρ = clamp(1 + 0.3 · clip(a, ±1), 0.7, 1.15): a = 2 -> 1.15 (capped), a = -2 -> 0.7, a = 0.5 -> 1.15
    np.testing.assert_allclose(rate_out.numpy(), rtime.rate_from_action(3, 0.3, 0.7, 1.15, 1.0, actions), rtol=1e-6)
    assert set(np.round(rtime.rate_from_action(0, 0.3, 0.7, 1.15, 1.0, np.array([[2.0], [-2.0], [0.5]])), 6)) == {
        1.15, 0.7}

    done_mask = np.array([1, 0, 1, 0, 0, 1, 0, 1, 1], dtype=np.int32)
    rate_io = _f(rate)
    wp.launch(kreset.reset_rate_kernel, dim=env_count, inputs=[_i(done_mask)], outputs=[rate_io])
    np.testing.assert_allclose(rate_io.numpy(), rreset.reset_rate(done_mask, rate), rtol=1e-6)
    assert not np.allclose(rate_io.numpy(), rate)  # the done envs moved to 1

    velocities = [rng.normal(size=(env_count, B, 3)) for _ in range(3)]
    arrays = [_v3(v) for v in velocities]
    wp.launch(ktime.scale_reference_velocity_kernel, dim=(env_count, B), inputs=[_f(rate), _i(done_mask)],
              outputs=arrays)
    for got, want in zip(arrays, rtime.scale_reference_velocity(rate, done_mask, *velocities), strict=True):
        np.testing.assert_allclose(got.numpy(), want, rtol=1e-5, atol=1e-6)
    # Masked-out envs keep their velocities; masked ones are ρ times theirs.
    np.testing.assert_allclose(arrays[2].numpy()[1], velocities[2][1], rtol=1e-6)
    np.testing.assert_allclose(arrays[2].numpy()[0], rate[0] * velocities[2][0], rtol=1e-5)

    counter = _i([41])
    wp.launch(kreset.count_step_kernel, dim=1, inputs=[counter])
    np.testing.assert_array_equal(counter.numpy(), rreset.count_step([41]))

    done = (rng.uniform(size=env_count) < 0.5).astype(np.int32)
    done[:2] = [1, 0]
    phase = rng.uniform(0.0, 1.0, size=env_count)
    one = ([1.2667], [1.0])  # a library of one clip: (durations, cumulative probabilities)
    clip_in = rng.integers(0, 3, size=env_count)
    dur_in = rng.uniform(0.5, 2.0, size=env_count)
    for random_start in (1, 0):
        ref_time, ep_len, clip_out, dur_out = _f(time_in), _i(length), _i(clip_in), _f(dur_in)
        wp.launch(kreset.reset_phase_kernel, dim=env_count,
                  inputs=[17, _f(one[0]), _f(one[1]), random_start, _f(phase), _i(np.full(env_count, -1)),
                          _i(done), _i([42])], outputs=[ref_time, ep_len, clip_out, dur_out])
        want_t, want_len, want_clip, want_dur = rreset.reset_phase(17, *one, random_start, phase,
                                                                   np.full(env_count, -1), done, [42], time_in,
                                                                   length, clip_in, dur_in)
        np.testing.assert_allclose(ref_time.numpy(), want_t, rtol=1e-6, atol=1e-7)
        np.testing.assert_array_equal(ep_len.numpy(), want_len)
        np.testing.assert_array_equal(clip_out.numpy(), want_clip)
        np.testing.assert_allclose(dur_out.numpy(), want_dur, rtol=1e-6)
        kept = done == 0
        np.testing.assert_allclose(ref_time.numpy()[kept], time_in[kept], rtol=1e-6)
        assert (clip_out.numpy()[~kept] == 0).all() and np.allclose(dur_out.numpy()[~kept], 1.2667)
        if random_start:
            assert ((want_t[~kept] >= 0.0) & (want_t[~kept] < 1.2667)).all()
        else:  # the fixed phase, by hand
            np.testing.assert_allclose(ref_time.numpy()[~kept], phase[~kept] * 1.2667, rtol=1e-6)


def test_reset_phase_draws_clips_by_weight(device, rng):
    """A library of three clips with probabilities 0.2 / 0.5 / 0.3: every env reset draws its clip with
    those frequencies (unless its clip is fixed), starts at a phase of that clip's cycle, and the kernel
    agrees with the twin env by env."""
    env_count = 6000
    durations = np.array([1.2667, 0.7, 2.1])
    cumulative = np.cumsum([0.2, 0.5, 0.3])
    fixed = np.full(env_count, -1)
    fixed[:500] = 2
    done = np.ones(env_count, dtype=np.int32)
    done[500:1000] = 0
    zeros_f, zeros_i = np.zeros(env_count), np.zeros(env_count, dtype=np.int64)
    outs = [_f(zeros_f), _i(zeros_i), _i(np.full(env_count, 7)), _f(zeros_f)]
    wp.launch(kreset.reset_phase_kernel, dim=env_count,
              inputs=[5, _f(durations), _f(cumulative), 1, _f(zeros_f), _i(fixed), _i(done), _i([3])], outputs=outs)
    want = rreset.reset_phase(5, durations, cumulative, 1, zeros_f, fixed, done, [3], zeros_f, zeros_i,
                          np.full(env_count, 7), zeros_f)
    got = [a.numpy() for a in outs]
    np.testing.assert_allclose(got[0], want[0], rtol=1e-6, atol=1e-7)
    np.testing.assert_array_equal(got[2], want[2])
    np.testing.assert_allclose(got[3], want[3], rtol=1e-6)
    clip = got[2]
    assert (clip[:500] == 2).all() and (clip[500:1000] == 7).all()  # fixed clips; envs not done untouched
    drawn = clip[1000:]
    freq = np.bincount(drawn, minlength=3) / len(drawn)
    np.testing.assert_allclose(freq, [0.2, 0.5, 0.3], atol=0.025)
    np.testing.assert_allclose(got[3][1000:], durations[drawn], rtol=1e-6)
    assert (got[0][1000:] < durations[drawn]).all() and (got[0][1000:] >= 0).all()
    # The phase draws are independent of the clip draws: each clip's phases spread over its whole cycle.
    for c in range(3):
        phase = got[0][1000:][drawn == c] / durations[c]
        assert abs(phase.mean() - 0.5) < 0.05


def test_action_and_target_kernels_match_twins(device, rng):
    env_count = 4
    types = skeleton.joint_types()
    action_body, action_component = [], []
    for b, t in enumerate(types):
        if t == skeleton.JOINT_SPHERICAL:
            action_body += [b, b, b]
            action_component += [0, 1, 2]
        elif t == skeleton.JOINT_REVOLUTE:
            action_body.append(b)
            action_component.append(0)
    actions = rng.normal(scale=1.5, size=(env_count, len(action_body)))  # some beyond the clip
    out = _poison((env_count, B), wp.vec3)
    wp.launch(kact.scatter_action_kernel, dim=env_count, inputs=[_i(action_body), _i(action_component), 0.5, 1.0,
                                                               _f(actions)], outputs=[out])
    want = ract.scatter_action(action_body, action_component, 0.5, 1.0, actions, B)
    np.testing.assert_allclose(out.numpy(), want, rtol=1e-6)
    assert np.abs(out.numpy()).max() == pytest.approx(0.5)
    # A trailing clip-rate column (free timing) is not a joint offset: the same offsets, nothing read past
    # the action table.
    with_rate = np.concatenate([actions, np.full((env_count, 1), 0.7)], axis=1)
    out_rate = _poison((env_count, B), wp.vec3)
    wp.launch(kact.scatter_action_kernel, dim=env_count, inputs=[_i(action_body), _i(action_component), 0.5, 1.0,
                                                               _f(with_rate)], outputs=[out_rate])
    np.testing.assert_allclose(out_rate.numpy(), want, rtol=1e-6)

    ref_q = _unit_quats(rng, (env_count, B))
    axes = skeleton.joint_axes()
    ref_w = rng.normal(size=(env_count, B, 3))
    tq, ta, tv = _poison((env_count, B), wp.quat), _poison((env_count, B)), _poison((env_count, B), wp.vec3)
    wp.launch(kpd.reference_targets_kernel, dim=(env_count, B), inputs=[layout_struct(types, axes=axes), _q(ref_q),
                                                                    _v3(ref_w)], outputs=[tq, ta, tv])
    want_q, want_a, want_v = rpd.reference_targets(types, axes, ref_q, ref_w)
    np.testing.assert_allclose(tq.numpy(), want_q, rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(ta.numpy(), want_a, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(tv.numpy(), want_v, rtol=1e-5, atol=1e-6)

    pos = rng.normal(size=(env_count, B, 3))
    vel = rng.normal(size=(env_count, B, 3))
    rp, rv = _poison(env_count, wp.vec3), _poison(env_count, wp.vec3)
    wp.launch(kreset.root_from_reference_kernel, dim=env_count, inputs=[_v3(pos), _v3(vel)], outputs=[rp, rv])
    want_p, want_v = rreset.root_from_reference(pos, vel)
    np.testing.assert_allclose(rp.numpy(), want_p, rtol=1e-6)
    np.testing.assert_allclose(rv.numpy(), want_v, rtol=1e-6)


def test_capsule_lowest_point_twin_closed_form():
    """A capsule along body +z, centre 0.2 m up the body axis, half-length 0.1 m, radius 0.05 m, body frame at
    z = 1 m. Tipped 90° about x, the axis lies along -y and the centre at z = 1: lowest z = 1 − 0.05 = 0.95.
    Upright: lowest z = 1 + 0.2 − 0.1 − 0.05 = 1.05."""
    q = quat_from_axis_angle(np.array([1.0, 0.0, 0.0]), np.pi / 2)
    z = rterm.capsule_lowest_z(np.array([0.0, 0.0, 1.0]), q, np.array([0.0, 0.0, 0.2]), np.array([0.0, 0.0, 1.0]),
                            0.1, 0.05)
    assert z == pytest.approx(0.95)
    z_up = rterm.capsule_lowest_z(np.array([0.0, 0.0, 1.0]), np.array([0.0, 0.0, 0.0, 1.0]), np.array([0.0, 0.0, 0.2]),
                               np.array([0.0, 0.0, 1.0]), 0.1, 0.05)
    assert z_up == pytest.approx(1.0 + 0.2 - 0.1 - 0.05)


def test_sanitize_invalid_kernel_matches_twin(device, rng):
    env_count = 5
    cause = np.array([0, 5, 3, 5, 4])
    terms = rng.uniform(size=(env_count, 8))
    terms[1, 2] = np.nan
    reward = rng.uniform(size=env_count)
    reward[3] = np.nan
    final_obs = rng.normal(size=(env_count, 7))
    final_obs[1, :] = np.nan
    t, r, o = _f(terms), _f(reward), _f(final_obs)
    wp.launch(kterm.sanitize_invalid_kernel, dim=env_count, inputs=[_i(cause)], outputs=[t, r, o])
    want = rterm.sanitize_invalid(cause, terms, reward, final_obs)
    for got, w in zip((t.numpy(), r.numpy(), o.numpy()), want):
        assert np.isfinite(got).all()
        np.testing.assert_allclose(got, w, rtol=1e-6)
    np.testing.assert_allclose(r.numpy()[[0, 2, 4]], reward[[0, 2, 4]], rtol=1e-6)  # valid envs untouched


def test_theta_reset_and_observation_kernels_match_twins(device, rng):
    env_count = 4096
    shape_theta = rng.uniform(0.0, 0.6, size=env_count)
    before = rng.uniform(0.0, 1.0, size=env_count)
    done = (rng.uniform(size=env_count) < 0.5).astype(np.int32)
    with wp.ScopedDevice(device):
        for probability in (0.0, 0.5, 1.0):
            theta = _f(before)
            wp.launch(kreset.reset_theta_kernel, dim=env_count,
                      inputs=[3, probability, _f(shape_theta), _i(done), _i([9])], outputs=[theta])
            want = rreset.reset_theta(3, probability, shape_theta, done, [9], before)
            np.testing.assert_allclose(theta.numpy(), want, rtol=1e-6, atol=1e-7)
            got = theta.numpy()
            kept, reset = done == 0, done != 0
            np.testing.assert_allclose(got[kept], before[kept], rtol=1e-6)
            sampled = np.abs(got[reset] - shape_theta[reset]) > 1e-6
            # Independent expectations: the shape θ without sampling, uniform draws with it.
            if probability == 0.0:
                assert not sampled.any()
            else:
                assert abs(sampled.mean() - probability) < 0.05
                assert (got[reset][sampled] >= 0.0).all() and (got[reset][sampled] < 1.0).all()
                if probability == 1.0:
                    assert abs(got[reset].mean() - 0.5) < 0.03
        obs_in = rng.normal(size=(8, 5))
        obs = wp.array(obs_in, dtype=float)
        wp.launch(kobs.theta_observation_kernel, dim=8, inputs=[4, _i(np.ones(8)), _f(before[:8])], outputs=[obs])
        np.testing.assert_allclose(obs.numpy(), robs.theta_observation(before[:8], 4, obs_in), rtol=1e-6)
        np.testing.assert_allclose(obs.numpy()[:, 4], before[:8], rtol=1e-6)
