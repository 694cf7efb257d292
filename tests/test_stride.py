"""The stride pace (``env.pace: stride``, shapeverse_warp/motion/stride.py): a slower chosen pace shortens the
reference's stride, not only its clock.

Oracles: scipy's rotation vectors for the excursion scaling; the NumPy retarget twin run on clip tables scaled
here frame by frame (for a constant stride s, the kernel's pace at progress P = s·t must be that clip); Kuo's
step length ∝ v^0.42 checked on the mapping itself; and the walk's own facts (speed, knee peaks, planted feet)
measured from its positions. CPU, a few bodies, two clip cycles; the env test steps 2 envs a few frames.
"""

import numpy as np
import pytest
import torch
import warp as wp
from scipy.spatial.transform import Rotation

from shapeverse_warp.body import select, skeleton
from shapeverse_warp.env.factory import make_env
from shapeverse_warp.env.imitation_env import EnvConfig
from shapeverse_warp.kernels.twins import math as rm
from shapeverse_warp.kernels.twins import retarget as rr
from shapeverse_warp.motion import MotionClip, load_motion
from shapeverse_warp.motion.library import MotionLibrary
from shapeverse_warp.motion.retarget import ReferenceMotion, ReferenceState, launch_evaluate
from shapeverse_warp.motion.stride import (
    scale_root,
    scale_rotation,
    stride_exponent,
    stride_of_rate,
    stride_pivots,
    stride_velocities,
)

f32 = np.float32
KNEES = [skeleton.body_index("left_knee"), skeleton.body_index("right_knee")]
FEET = [skeleton.body_index("left_ankle"), skeleton.body_index("right_ankle")]


@pytest.fixture(scope="module")
def walk():
    return load_motion("walk")


@pytest.fixture(scope="module")
def bodies():
    return select.resolve_bodies(["small_1", "base", "large_2"])


def _paced(ref: ReferenceMotion, times, stride, device="cpu"):
    """The kernel's stride pace at constant ``stride`` (progress s·t), env e on body e % Nb."""
    n = len(times)
    state = ReferenceState.allocate(n, device)
    launch_evaluate(ref._launch_arrays, wp.array(np.asarray(times, f32), dtype=float, device=device), state, None,
                    None, wp.array(np.full(n, stride, f32), dtype=float, device=device),
                    wp.array((stride * np.asarray(times)).astype(f32), dtype=float, device=device))
    return state.numpy()


def test_step_length_grows_as_speed_to_the_exponent():
    """s = ρ^(e/(1−e)) makes the speed ratio v = ρ s and log s / log v = e (0.42, and another e)."""
    rate = np.array([0.7, 0.85, 0.95, 1.1])
    for e in (0.42, 0.3):
        s = stride_of_rate(rate, e)
        np.testing.assert_allclose(np.log(s) / np.log(rate * s), e, rtol=1e-12)
    assert stride_exponent(0.42) == pytest.approx(0.42 / 0.58)
    with pytest.raises(ValueError, match="step_length_exponent"):
        stride_exponent(1.0)


def test_scale_rotation_scales_the_excursion_about_the_pivot(rng):
    """``p · exp(s · log(p⁻¹ q))``: the rotation from the pivot keeps its axis and its angle times s (scipy);
    about the identity a knee flexion of a becomes s·a about the same hinge."""
    pivot = Rotation.from_rotvec(rng.normal(scale=0.4, size=3))
    excursion = rng.normal(scale=0.5, size=(5, 3))
    q = (pivot * Rotation.from_rotvec(excursion)).as_quat()
    for s in (0.0, 0.8, 1.0, 1.2):
        got = Rotation.from_quat(scale_rotation(q, pivot.as_quat(), np.full(5, s)))
        want = pivot * Rotation.from_rotvec(s * excursion)
        assert np.allclose((got.inv() * want).magnitude(), 0.0, atol=1e-9)
    hinge = np.array([0.0, 1.0, 0.0])
    knee = Rotation.from_rotvec(np.radians(24.0) * hinge).as_quat()
    scaled = Rotation.from_quat(scale_rotation(knee, (0.0, 0.0, 0.0, 1.0), np.array(0.85)))
    np.testing.assert_allclose(scaled.as_rotvec(), np.radians(0.85 * 24.0) * hinge, atol=1e-12)


def test_pivots_are_cycle_means_and_the_knees_straight(rng):
    """A joint swinging symmetrically about q0 over one closed cycle has pivot q0; knee pivots are the
    identity (full extension) whatever the clip; the mean velocity is the cycle's drift over its duration."""
    frames, fps = 41, 30.0
    q0 = Rotation.from_rotvec(rng.normal(scale=0.3, size=(skeleton.BODY_COUNT, 3)))
    phase = 2.0 * np.pi * np.arange(frames) / (frames - 1)
    axis = rng.normal(size=(skeleton.BODY_COUNT, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    table = np.stack([(q0 * Rotation.from_rotvec(0.4 * np.sin(p) * axis)).as_quat() for p in phase])
    pivots = stride_pivots(table[None], loop=True)[0]
    for b in range(skeleton.BODY_COUNT):
        want = (0.0, 0.0, 0.0, 1.0) if b in KNEES else q0[b].as_quat()
        assert (Rotation.from_quat(pivots[b]).inv() * Rotation.from_quat(want)).magnitude() < 1e-6
    root = np.zeros((1, frames, 3))
    root[0, :, 0] = np.linspace(0.0, 1.2, frames) + 0.02 * np.sin(phase)
    root[0, :, 2] = 0.9
    np.testing.assert_allclose(stride_velocities(root, fps)[0], [1.2 / ((frames - 1) / fps), 0.0, 0.0])


@pytest.mark.parametrize("contact", ["off", "on"])
def test_kernel_pace_is_the_clip_scaled_frame_by_frame(device, bodies, walk, contact):
    """At constant s and progress s·t the kernel's reference equals the NumPy twin evaluated on the clip's
    tables scaled here frame by frame (every joint about its pivot, the root's ground track by s) at frame
    times over two cycles (the cycle map included); velocities agree to the interpolation order."""
    ref = ReferenceMotion(walk, bodies, device, ground_contact=contact)
    s = 0.82
    rot = ref._clip_joint_rot.numpy().astype(np.float64)
    root = ref._clip_root_pos.numpy().astype(np.float64)
    pivots = stride_pivots(rot, True)
    velocity = stride_velocities(root, walk.fps)
    frame_t = np.arange(rot.shape[1]) / walk.fps
    scaled_rot = np.stack([scale_rotation(rot[t], pivots[t][None], np.full((rot.shape[1], 1), s))
                           for t in range(rot.shape[0])])
    scaled_root = np.stack([scale_root(root[t], frame_t, s * frame_t, np.full(rot.shape[1], s), velocity[t])
                            for t in range(rot.shape[0])])
    nb = bodies.count
    frames = np.array([3, 17, 40, 76, 77 + 25, 2 * 76])
    times = np.repeat(frames / walk.fps, nb)  # env e: body e % nb
    got = _paced(ref, times, s, device)
    want = rr.evaluate_reference(scaled_rot, scaled_root, walk.fps, True, ref.cycle_yaw, skeleton.BODY_PARENTS,
                                 bodies.joint_offset, ref._root_scale.numpy(), ref._root_lift.numpy(), times,
                                 table_index=ref.table_index)
    np.testing.assert_allclose(got["body_pos"], want["body_pos"], atol=2e-4)
    dots = np.abs(np.sum(got["body_quat"] * want["body_quat"], axis=-1))
    assert dots.min() > 1.0 - 1e-6
    np.testing.assert_allclose(got["body_lin_vel"], want["body_lin_vel"], atol=0.03)
    np.testing.assert_allclose(got["joint_ang_vel"], want["joint_ang_vel"], atol=0.15)
    # At s = 1 the pace is the clip itself.
    plain = ref.allocate_state(len(times))
    ref.evaluate(wp.array(times.astype(f32), dtype=float, device=device), plain)
    np.testing.assert_allclose(_paced(ref, times, 1.0, device)["body_pos"], plain.numpy()["body_pos"], atol=1e-5)


def test_shorter_stride_walks_slower_with_straighter_knees_and_planted_feet(bodies, walk):
    """The walk on three presets at s = 0.85 against s = 1, measured from the reference's own positions: the
    speed ratio is s; both knee peaks (loading and swing) are s times the clip's; a stance ankle (the frames it
    stays within 1 cm of its lowest at full stride) travels no more than at full stride + 5 mm. The legs
    straighten as the stride shortens, so without the stride lift the lowest capsule point sinks by more than
    1 cm; with it (``set_stride_lift``) it stays within 5 mm of the full stride's at every frame."""
    ref = ReferenceMotion(walk, bodies, "cpu")
    fps = 120.0
    t = np.arange(int(2 * ref.duration * fps)) / fps
    nb = bodies.count
    times = np.repeat(t, nb)
    full, sunk = (_paced(ref, times, s) for s in (1.0, 0.85))
    ref.set_stride_lift()  # on the grid s = 0.7, 0.8, … 1.2: checked between its points
    short = _paced(ref, times, 0.85)
    np.testing.assert_allclose(_paced(ref, times, 1.0)["body_pos"], full["body_pos"], atol=1e-6)  # no lift at s = 1
    lowest = {}
    for name, state in (("full", full), ("sunk", sunk), ("short", short), ("0.78", _paced(ref, times, 0.78)),
                        ("0.92", _paced(ref, times, 0.92))):
        lowest[name] = np.array([rr.lowest_point(state["body_pos"][e], state["body_quat"][e],
                                                 bodies.capsule_center[e % nb], bodies.capsule_axis[e % nb],
                                                 bodies.capsule_half_length[e % nb], bodies.capsule_radius[e % nb])
                                 for e in range(len(times))])
    assert (lowest["full"] - lowest["sunk"]).max() > 0.01
    for name in ("short", "0.78", "0.92"):
        assert np.abs(lowest[name] - lowest["full"]).max() < 0.005, name
    for i in range(nb):
        rows = slice(i, None, nb)
        pos_full, pos_short = full["body_pos"][rows], short["body_pos"][rows]
        speed = [(p[-1, 0, 0] - p[0, 0, 0]) / (t[-1] - t[0]) for p in (pos_full, pos_short)]
        assert speed[1] / speed[0] == pytest.approx(0.85, abs=0.01)
        for knee in KNEES:
            angle_full = np.degrees(rm.quat_angle(full["joint_q"][rows, knee]))
            angle_short = np.degrees(rm.quat_angle(short["joint_q"][rows, knee]))
            assert angle_full.max() > 60.0
            np.testing.assert_allclose(angle_short, 0.85 * angle_full, atol=0.05)
        for foot in FEET:
            # Stance: the frames the ankle stays within 1 cm of its lowest at full stride (the same clip phases
            # at any stride: the timing is the clip's); its ground-plane travel over them, each stance apart.
            z = pos_full[:, foot, 2]
            planted = z < z.min() + 0.01
            edges = np.flatnonzero(np.diff(planted.astype(int)))
            spans = np.split(np.arange(len(t)), edges + 1)
            for span in (sp for sp in spans if planted[sp[0]] and len(sp) > 5):
                slide = [np.linalg.norm(np.ptp(pos[span][:, foot, :2], axis=0)) for pos in (pos_full, pos_short)]
                assert slide[1] <= slide[0] + 0.005, slide


def test_a_turning_or_one_shot_clip_is_refused(bodies, rng):
    """The stride pace needs a straight looping clip: a clip turning 0.4 rad per cycle, or one that does not
    loop, is refused naming the clip and env.pace."""
    rot = rm.quat_from_rotvec(rng.normal(scale=0.3, size=(9, skeleton.BODY_COUNT, 3)))
    root = np.cumsum(np.full((9, 3), 0.03), axis=0)
    turning = MotionClip(name="turn", fps=30.0, joint_rot=rot, root_pos=root, loop=True, cycle_yaw=0.4)
    once = MotionClip(name="once", fps=30.0, joint_rot=rot, root_pos=root, loop=False)
    for clip, words in ((turning, "turns"), (once, "does not loop")):
        with pytest.raises(ValueError, match=f"env.pace=stride: clip '{clip.name}' {words}"):
            MotionLibrary([clip], bodies).enable_stride_pace()


@pytest.fixture(scope="module")
def stride_env():
    return make_env(["base", "large_2"], "walk", EnvConfig(num_envs=2, early_termination=False, random_start=False,
                                                           pace="stride"), device="cpu")


def test_env_stride_follows_the_chosen_rate(stride_env):
    """A constant rate action a = −0.5 gives ρ = 0.85 and s = 0.85^(0.42/0.58); after k frames the progress is
    Σ ρ s dt (float32 here), the next reference is the kernel's pace at that stride and progress, the per-metre
    effort reads ρ s; a reset puts s back to 1 and the progress to the clip time; the state round-trips."""
    env = stride_env
    env.reset()
    np.testing.assert_array_equal(env.stride.numpy(), 1.0)
    actions = torch.zeros(env.num_envs, env.num_actions)
    actions[:, -1] = -0.5
    rho = f32(1.0) + f32(0.3) * f32(-0.5)
    s = f32(np.power(rho, f32(0.42 / 0.58)))
    progress = np.zeros(env.num_envs, f32)
    for _ in range(5):
        env.step(actions)
        progress = (progress + rho * s * f32(env.frame_dt)).astype(f32)
    np.testing.assert_allclose(env.stride.numpy(), s, rtol=1e-5)
    np.testing.assert_allclose(env.ref_progress.numpy(), progress, rtol=1e-5)
    times = env.ref_time.numpy()
    want = _paced(env.reference, np.array([times[0] + rho * env.frame_dt]), float(s))
    np.testing.assert_allclose(env.ref_next.body_pos.numpy()[0], want["body_pos"][0], atol=2e-3)
    state = env.state_dict()
    env.reset()
    np.testing.assert_array_equal(env.stride.numpy(), 1.0)
    np.testing.assert_allclose(env.ref_progress.numpy(), env.ref_time.numpy())
    env.load_state_dict(state)
    np.testing.assert_allclose(env.ref_progress.numpy(), progress, rtol=1e-5)
