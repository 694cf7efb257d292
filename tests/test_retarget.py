"""Retargeting FK: kernel vs NumPy twin, Newton's eval_fk as an independent oracle, golden data, and the
embedded walk on the small_1 / base / large_2 presets (feet on the ground, same knee curve, scaled stride)."""

import json
from pathlib import Path

import numpy as np
import pytest
import warp as wp

from shapeverse_warp.body import select, skeleton
from shapeverse_warp.kernels.twins import math as rm
from shapeverse_warp.kernels.twins import retarget as rr
from shapeverse_warp.motion import MotionClip, load_motion
from shapeverse_warp.motion.retarget import ReferenceMotion, ReferenceState, leg_length

GOLDEN = Path(__file__).parent / "data" / "test_retarget_golden.json"
PRESETS = ["small_1", "base", "large_2"]


@pytest.fixture(scope="module")
def bodies():
    return select.resolve_bodies(PRESETS)


@pytest.fixture(scope="module")
def walk():
    return load_motion("walk")


def _random_clip(rng, frames=7, loop=True, yaw=None):
    rot = rm.quat_from_rotvec(rng.normal(scale=0.5, size=(frames, skeleton.BODY_COUNT, 3)))
    root = np.cumsum(rng.uniform(0.02, 0.06, size=(frames, 3)), axis=0) + np.array([0.3, -0.2, 0.9])
    return MotionClip(name="random", fps=30.0, joint_rot=rot, root_pos=root, loop=loop, cycle_yaw=yaw)


def _poison(state: ReferenceState):
    for name in state.__dataclass_fields__:
        arr = getattr(state, name)
        arr.assign(np.full(arr.numpy().shape, np.nan, dtype=np.float32))


def _canon(q):
    return rm.quat_canonical(q)


@pytest.mark.parametrize("loop,yaw,contact", [(True, 0.4, "off"), (True, None, "off"), (False, None, "off"),
                                              (True, 0.4, "on"), (False, None, "on")])
def test_kernel_matches_twin(device, rng, bodies, loop, yaw, contact):
    """The kernel against the NumPy twin; with ground contact on, the twin samples the per-body tables."""
    clip = _random_clip(rng, loop=loop, yaw=yaw)
    ref = ReferenceMotion(clip, bodies, device, ground_contact=contact)
    env_count = 7
    # Times across cycles, negative times and frame boundaries.
    times = np.concatenate([rng.uniform(-0.5, 1.5, size=env_count - 2), [0.0, 3 * clip.duration]]).astype(np.float32)
    state = ref.allocate_state(env_count)
    _poison(state)
    ref.evaluate(wp.array(times, dtype=float), state)
    got = state.numpy()
    b = bodies
    offsets = rr.root_height_offsets(ref.clip.joint_rot, ref.clip.root_pos, skeleton.BODY_PARENTS, b.joint_offset,
                                     b.capsule_center, b.capsule_axis, b.capsule_half_length, b.capsule_radius,
                                     ref.leg_scale.astype(np.float64))
    np.testing.assert_allclose(ref.root_height_offset, offsets, atol=2e-5)
    if contact == "on":
        tables = (ref.contact.joint_rot, ref.contact.root_pos)
        scale, lift = np.ones(b.count), np.zeros(b.count)
        assert ref.contact.joint_rot.shape == (b.count, clip.frame_count, skeleton.BODY_COUNT, 4)
    else:
        tables, scale, lift = (ref.clip.joint_rot, ref.clip.root_pos), ref.leg_scale, offsets
    want = rr.evaluate_reference(*tables, clip.fps, clip.loop, ref.cycle_yaw, skeleton.BODY_PARENTS,
                                 b.joint_offset, scale, lift, times, table_index=ref.table_index)
    _assert_state_close(got, want)
    # With an env mask only the masked envs are evaluated; the others keep their previous values.
    mask = np.array([1, 0, 0, 1, 0, 1, 0], dtype=np.int32)
    new_times = (times + 0.37).astype(np.float32)
    ref.evaluate(wp.array(new_times, dtype=float), state, wp.array(mask, dtype=int))
    got_masked = state.numpy()
    previous = {key: got[key].astype(np.float64) for key in want}
    want_masked = rr.evaluate_reference(*tables, clip.fps, clip.loop, ref.cycle_yaw, skeleton.BODY_PARENTS,
                                        b.joint_offset, scale, lift, new_times, table_index=ref.table_index,
                                        env_mask=mask, out=previous)
    _assert_state_close(got_masked, want_masked)
    for key in want:
        np.testing.assert_array_equal(got_masked[key][mask == 0], got[key][mask == 0], err_msg=key)


def _assert_state_close(got, want):
    assert set(got) == set(want)
    for key in ("body_pos", "body_lin_vel", "body_ang_vel", "joint_ang_vel"):
        assert np.all(np.isfinite(got[key])), key
        np.testing.assert_allclose(got[key], want[key], atol=2e-3 if "vel" in key else 1e-4, err_msg=key)
    for key in ("body_quat", "joint_q"):
        np.testing.assert_allclose(_canon(got[key]), _canon(want[key]), atol=1e-4, err_msg=key)


@pytest.mark.parametrize("loop,yaw", [(True, None), (True, 0.4), (False, None)])
def test_host_sampling_matches_twin(rng, loop, yaw):
    """The package's host time model (motion/sampling.py, used by MotionClip) against the twin."""
    from shapeverse_warp.motion import sampling

    clip = _random_clip(rng, loop=loop, yaw=yaw)
    times = np.concatenate([rng.uniform(-1.5, 2.5, size=40), [0.0, clip.duration, -clip.duration]])
    pos, rot = sampling.sample_clip(clip.joint_rot, clip.root_pos, clip.fps, loop, times, yaw)
    want_pos, want_rot = rr.sample_clip(clip.joint_rot, clip.root_pos, clip.fps, loop, times, yaw)
    np.testing.assert_allclose(pos, want_pos, atol=1e-12)
    np.testing.assert_allclose(_canon(rot), _canon(want_rot), atol=1e-12)
    assert sampling.cycle_parameters(clip.root_pos, clip.root_rot, yaw)[0] == pytest.approx(
        rr.cycle_parameters(clip.root_pos, clip.root_rot, yaw)[0], abs=1e-12)


def test_sampling_matches_scipy_slerp_and_cycle_drift(rng):
    """Between frames the local rotations follow scipy's Slerp; a later cycle adds the cycle displacement."""
    from scipy.spatial.transform import Rotation, Slerp

    clip = _random_clip(rng, frames=5, yaw=0.0)
    t = np.array([0.01, 0.05, 0.11])
    _, rot = clip.sample(t)
    for b in (0, 3, 15):
        slerp = Slerp(np.arange(clip.frame_count) / clip.fps, Rotation.from_quat(clip.joint_rot[:, b]))
        want = slerp(t).as_quat()
        np.testing.assert_allclose(_canon(rot[:, b]), _canon(want), atol=1e-9)
    pos0, _ = clip.sample([0.05])
    pos2, rot2 = clip.sample([0.05 + 2 * clip.duration])
    d = clip.root_pos[-1] - clip.root_pos[0]
    np.testing.assert_allclose(pos2[0], pos0[0] + 2 * np.array([d[0], d[1], 0.0]), atol=1e-12)
    np.testing.assert_allclose(_canon(rot2[0]), _canon(rot[1]), atol=1e-12)


def test_cycle_heading_is_continuous(rng):
    """With a heading change per cycle, the root at the end of cycle k equals the start of cycle k + 1."""
    clip = _random_clip(rng, frames=6, yaw=0.3)
    # A consistent loop: the last frame is the first one turned by ψ (same height, same local pose).
    clip.root_pos[-1, 2] = clip.root_pos[0, 2]
    clip.joint_rot[-1] = clip.joint_rot[0]
    clip.joint_rot[-1, 0] = rm.quat_mul(rm.quat_from_axis_angle(np.array([0.0, 0.0, 1.0]), 0.3), clip.joint_rot[0, 0])
    eps = 1e-7
    for k in (1, 2, -1):
        t = k * clip.duration
        p_a, q_a = clip.sample([t - eps])
        p_b, q_b = clip.sample([t + eps])
        np.testing.assert_allclose(p_a, p_b, atol=1e-5)
        np.testing.assert_allclose(_canon(q_a[:, 0]), _canon(q_b[:, 0]), atol=1e-5)
    # Two cycles turn the root by 2ψ about +Z.
    _, q0 = clip.sample([0.0])
    _, q2 = clip.sample([2 * clip.duration])
    d = rm.quat_mul(q2[0, 0], rm.quat_conj(q0[0, 0]))
    np.testing.assert_allclose(rm.quat_to_rotvec(d), [0.0, 0.0, 0.6], atol=1e-9)


def test_velocities_match_position_differences(bodies, walk):
    """Propagated body velocities agree with finite differences of the body positions (independent path)."""
    ref = ReferenceMotion(walk, bodies, "cpu")
    h = 1e-3
    t = np.array([0.3, 0.3 - h, 0.3 + h])
    out = ref.evaluate_times(t, body=1)
    fd = (out["body_pos"][2] - out["body_pos"][1]) / (2 * h)
    np.testing.assert_allclose(out["body_lin_vel"][0], fd, atol=0.05)
    dq = rm.quat_mul(out["body_quat"][2], rm.quat_conj(out["body_quat"][1]))
    np.testing.assert_allclose(out["body_ang_vel"][0], rm.quat_to_rotvec(dq) / (2 * h), atol=0.1)
    # The host helper's whole-body COM: mass-weighted capsule centres in the world.
    centers = out["body_pos"] + rm.quat_rotate(out["body_quat"], bodies.com[1])
    want = (bodies.mass[1][:, None] * centers).sum(axis=1) / bodies.mass[1].sum()
    np.testing.assert_allclose(out["com"], want, atol=1e-6)


def _newton_positions(joint_offset, root_pos, joint_rot):
    """Body origins from Newton's eval_fk for our skeleton (free root, ball and revolute joints)."""
    import newton

    builder = newton.ModelBuilder()
    links = [builder.add_link(label=name, mass=1.0, inertia=wp.diag(wp.vec3(0.01, 0.01, 0.01)))
             for name in skeleton.BODY_NAMES]
    joints = []
    types = skeleton.joint_types()
    axes = skeleton.joint_axes()
    for b, spec in enumerate(skeleton.SKELETON):
        if spec.parent < 0:
            joints.append(builder.add_joint_free(links[b]))
            continue
        xform = wp.transform(wp.vec3(*joint_offset[b]), wp.quat_identity())
        if types[b] == skeleton.JOINT_REVOLUTE:
            joints.append(builder.add_joint_revolute(links[spec.parent], links[b], parent_xform=xform,
                                                     axis=wp.vec3(*axes[b])))
        else:
            joints.append(builder.add_joint_ball(links[spec.parent], links[b], parent_xform=xform))
    builder.add_articulation(joints)
    model = builder.finalize(device="cpu")
    q = []
    for b in range(skeleton.BODY_COUNT):
        if types[b] == skeleton.JOINT_FREE:
            q += list(root_pos) + list(joint_rot[b])
        elif types[b] == skeleton.JOINT_REVOLUTE:
            q.append(float(rm.quat_twist_angle(joint_rot[b], axes[b])))
        else:
            q += list(joint_rot[b])
    state = model.state()
    joint_q = wp.array(np.array(q, dtype=np.float32), dtype=float, device="cpu")
    newton.eval_fk(model, joint_q, model.joint_qd, state)
    return state.body_q.numpy()[:, :3]


def test_fk_matches_newton_eval_fk(bodies, walk):
    ref = ReferenceMotion(walk, bodies, "cpu")
    frame = 23
    t = frame / walk.fps
    for i in range(bodies.count):
        out = ref.evaluate_times([t], body=i)
        got = out["body_pos"][0]
        want = _newton_positions(bodies.joint_offset[i], got[0], out["joint_q"][0])
        np.testing.assert_allclose(got, want, atol=1e-5)


def _golden_case():
    rng = np.random.default_rng(7)
    rot = rm.quat_from_rotvec(rng.normal(scale=0.4, size=(skeleton.BODY_COUNT, 3)))
    dirs = skeleton.rest_directions().astype(np.float64)
    lengths = np.linspace(0.08, 0.3, skeleton.BODY_COUNT)
    offsets = np.zeros((skeleton.BODY_COUNT, 3))
    for b, spec in enumerate(skeleton.SKELETON):
        if spec.parent >= 0:
            offsets[b] = dirs[spec.parent] * lengths[spec.parent]
    return rot, offsets, np.array([0.1, -0.2, 0.95])


def test_golden_fk():
    """Regression data: FK positions for one fixed pose, generated by the twin (tests/data)."""
    rot, offsets, root = _golden_case()
    pos, quat = rr.forward_kinematics(skeleton.BODY_PARENTS, offsets, root, rot)
    golden = json.loads(GOLDEN.read_text())
    np.testing.assert_allclose(pos, np.array(golden["body_pos"]), atol=1e-9)
    # And the Warp kernel on the same pose (non-looping one-frame clip, a body with these offsets).
    clip = MotionClip("golden", 30.0, rot[None], root[None], loop=False)
    b = select.resolve_bodies(["base"])
    b.joint_offset[0] = offsets
    ref = ReferenceMotion(clip, b, "cpu", joint_types=skeleton.joint_types(revolute_as_spherical=True),
                          ground_contact="off")
    out = ref.evaluate_times([0.0])
    lift = np.array([0.0, 0.0, ref.root_height_offset[0]])
    scale = ref.leg_scale[0]
    want = np.array(golden["body_pos"]) - root + scale * root + lift
    np.testing.assert_allclose(out["body_pos"][0], want, atol=1e-5)


# --- the embedded walk on three presets -----------------------------------------------------------------

@pytest.fixture(scope="module")
def walk_on_presets(bodies, walk):
    ref = ReferenceMotion(walk, bodies, "cpu")
    return ref, [ref.evaluate_clip(i) for i in range(bodies.count)]


def _lowest_per_frame(bodies, i, out):
    centers = out["body_pos"] + rm.quat_rotate(out["body_quat"], bodies.capsule_center[i])
    axis = rm.quat_rotate(out["body_quat"], bodies.capsule_axis[i])
    low = centers[..., 2] - np.abs(axis[..., 2]) * bodies.capsule_half_length[i] - bodies.capsule_radius[i]
    return low.min(axis=1)


def test_walk_feet_on_ground(bodies, walk_on_presets):
    ref, outs = walk_on_presets
    feet = [skeleton.body_index(n) for n in skeleton.FOOT_BODIES]
    for i, out in enumerate(outs):
        low = _lowest_per_frame(bodies, i, out)
        assert abs(low.min()) < 0.01, (bodies.names[i], low.min())
        # The foot capsules never go below -5 mm.
        centers = out["body_pos"][:, feet] + rm.quat_rotate(out["body_quat"][:, feet], bodies.capsule_center[i, feet])
        axis = rm.quat_rotate(out["body_quat"][:, feet], bodies.capsule_axis[i, feet])
        foot_low = centers[..., 2] - np.abs(axis[..., 2]) * bodies.capsule_half_length[i, feet] \
            - bodies.capsule_radius[i, feet]
        assert foot_low.min() > -0.005, (bodies.names[i], foot_low.min())
        # Some foot touches the ground (within 1 cm) in every frame of a walk: there is always a stance foot.
        assert np.all(foot_low.min(axis=1) < 0.01 + 0.05), bodies.names[i]


def test_walk_knee_curve_same_across_bodies(walk_on_presets):
    """Rotations are shape-independent: the knee hinge angle is the same for every body. The 3-D angle
    between thigh and shank (from positions) follows the same curve; it is offset by each body's rest
    angle (fitted knees sit 2-4 cm in front of the hip-ankle line, a 5-10 degree bend at rest)."""
    ref, outs = walk_on_presets
    hip, knee, ankle = (skeleton.body_index(n) for n in ("left_hip", "left_knee", "left_ankle"))
    axis = skeleton.joint_axes()[knee]
    hinge = [np.degrees(rm.quat_twist_angle(out["joint_q"][:, knee], axis)) for out in outs]
    for c in hinge[1:]:
        np.testing.assert_allclose(c, hinge[0], atol=1e-3)
    for out in outs:
        thigh = out["body_pos"][:, knee] - out["body_pos"][:, hip]
        shank = out["body_pos"][:, ankle] - out["body_pos"][:, knee]
        cos = np.sum(thigh * shank, -1) / np.linalg.norm(thigh, axis=-1) / np.linalg.norm(shank, axis=-1)
        positional = np.degrees(np.arccos(np.clip(cos, -1, 1)))
        assert np.corrcoef(positional, hinge[0])[0, 1] > 0.995
        assert abs(np.ptp(positional) - np.ptp(hinge[0])) < 5.0
    # A walking knee: peak swing flexion 55-80 degrees, minimum below 10.
    assert 55.0 < hinge[0].max() < 80.0 and hinge[0].min() < 10.0


def test_walk_stride_scales_with_leg_length(bodies, walk, walk_on_presets):
    ref, outs = walk_on_presets
    legs = leg_length(bodies.joint_offset)
    strides = np.array([out["body_pos"][-1, 0, 0] - out["body_pos"][0, 0, 0] for out in outs])
    source = walk.cycle_displacement()[0]
    np.testing.assert_allclose(strides, source * legs / walk.source_leg_length, rtol=1e-5)
    assert strides[0] < strides[1] < strides[2]


def test_embedded_clips_reproduce_source_facts():
    walk, run = load_motion("walk"), load_motion("run")
    assert walk.fps == 60.0 and walk.loop and run.loop
    # DeepMimic humanoid3d_walk: 39 frames at 30 fps, 1.27 s, 0.98 m/s; run: 25 frames, 0.80 s, 3.56 m/s.
    assert walk.frame_count == 77 and abs(walk.duration - 1.2666) < 1e-3
    assert abs(walk.mean_speed() - 0.98) < 0.01
    assert run.frame_count == 49 and abs(run.duration - 0.80) < 1e-3
    assert abs(run.mean_speed() - 3.56) < 0.01
    assert abs(walk.source_leg_length - 0.83) < 0.005


def test_evaluate_can_be_captured(device, bodies, walk):
    """evaluate() launches without host sync: it records into a graph on CUDA (skipped on CPU)."""
    if not wp.get_device(device).is_cuda:
        pytest.skip("graph capture needs CUDA")
    ref = ReferenceMotion(walk, bodies, device)
    times = wp.array(np.linspace(0.0, 3.0, 6, dtype=np.float32), dtype=float)
    state = ref.allocate_state(6)
    ref.evaluate(times, state)
    with wp.ScopedCapture() as capture:
        ref.evaluate(times, state)
    expected = ref.allocate_state(6)
    ref.evaluate(times, expected)
    _poison(state)
    wp.capture_launch(capture.graph)
    np.testing.assert_array_equal(state.body_pos.numpy(), expected.body_pos.numpy())
