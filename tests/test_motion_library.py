"""Motion library: the one reference kernel for several clips against the NumPy twin (each clip sampled with
its own unpadded tables), a library of one against its ReferenceMotion, weights and bad input."""

import numpy as np
import pytest
import warp as wp

from shapeverse_warp.body import select, skeleton
from shapeverse_warp.kernels.twins import math as rm
from shapeverse_warp.kernels.twins import retarget as rr
from shapeverse_warp.motion import MotionClip, load_motion
from shapeverse_warp.motion.library import MotionLibrary, clip_weights
from shapeverse_warp.motion.retarget import ReferenceMotion


@pytest.fixture(scope="module")
def bodies():
    return select.resolve_bodies(["small_1", "large_2"])


def _clip(rng, name, frames, fps, loop, yaw=None):
    rot = rm.quat_from_rotvec(rng.normal(scale=0.4, size=(frames, skeleton.BODY_COUNT, 3)))
    root = np.cumsum(rng.uniform(0.02, 0.06, size=(frames, 3)), axis=0) + np.array([0.1, -0.3, 0.9])
    return MotionClip(name=name, fps=fps, joint_rot=rot, root_pos=root, loop=loop, cycle_yaw=yaw)


def _poison(state):
    for name in state.__dataclass_fields__:
        arr = getattr(state, name)
        arr.assign(np.full(arr.numpy().shape, np.nan, dtype=np.float32))


def _twin_clips(lib):
    """Each clip's own (unpadded) tables and parameters, as the twin takes them: the ground-contact tables
    hold world roots (scale 1, no lift)."""
    out = []
    n = lib.bodies.count
    for ref in lib.references:
        if ref.contact is not None:
            tables, scale, lift = (ref.contact.joint_rot, ref.contact.root_pos), np.ones(n), np.zeros(n)
        else:
            tables, scale, lift = (ref.clip.joint_rot, ref.clip.root_pos), ref.leg_scale, ref.root_height_offset
        out.append({"joint_rot": tables[0], "root_pos": tables[1], "fps": ref.clip.fps, "loop": ref.clip.loop,
                    "cycle_yaw": ref.cycle_yaw, "leg_scale": scale, "root_height_offset": lift,
                    "table_index": ref.table_index})
    return out


def _assert_close(got, want, rows):
    for key in ("body_pos", "body_lin_vel", "body_ang_vel", "joint_ang_vel"):
        assert np.all(np.isfinite(got[key][rows])), key
        np.testing.assert_allclose(got[key][rows], want[key][rows], atol=2e-3 if "vel" in key else 1e-4,
                                   err_msg=key)
    for key in ("body_quat", "joint_q"):
        np.testing.assert_allclose(rm.quat_canonical(got[key][rows]), rm.quat_canonical(want[key][rows]),
                                   atol=1e-4, err_msg=key)


@pytest.mark.parametrize("contact", ["off", "on"])
def test_library_kernel_matches_twin(device, rng, bodies, contact):
    """Three clips of different lengths, frame rates and looping, envs spread over clips and bodies: every
    env's state equals its own clip's twin evaluation (so the padding and per-clip parameters are right)."""
    clips = [_clip(rng, "a", 7, 30.0, True, 0.3), _clip(rng, "b", 12, 60.0, False), _clip(rng, "c", 5, 24.0, True)]
    lib = MotionLibrary(clips, bodies, weights=[1, 2, 1], device=device, ground_contact=contact)
    env_count = 12
    times = rng.uniform(-0.4, 1.6, size=env_count).astype(np.float32)
    env_clip = np.array([0, 1, 2, 2, 1, 0, 1, 1, 2, 0, 2, 1], dtype=np.int32)
    state = lib.allocate_state(env_count)
    _poison(state)
    lib.evaluate(wp.array(times, dtype=float), state, env_clip=wp.array(env_clip, dtype=int))
    got = state.numpy()
    want = rr.evaluate_library(_twin_clips(lib), skeleton.BODY_PARENTS, bodies.joint_offset, times, env_clip)
    _assert_close(got, want, slice(None))
    # A masked call writes only the masked envs, each from its clip; the others keep their rows.
    mask = (np.arange(env_count) % 3 == 0).astype(np.int32)
    env_clip2 = env_clip[::-1].copy()
    times2 = (times + 0.21).astype(np.float32)
    lib.evaluate(wp.array(times2, dtype=float), state, wp.array(mask, dtype=int), wp.array(env_clip2, dtype=int))
    got2 = state.numpy()
    want2 = rr.evaluate_library(_twin_clips(lib), skeleton.BODY_PARENTS, bodies.joint_offset, times2, env_clip2)
    _assert_close(got2, want2, mask == 1)
    for key in got:
        np.testing.assert_array_equal(got2[key][mask == 0], got[key][mask == 0], err_msg=key)


def test_library_of_one_is_its_reference(bodies):
    """A one-clip library and the clip's ReferenceMotion give the same state, bit for bit."""
    walk = load_motion("walk")
    lib = MotionLibrary([walk], bodies, device="cpu")
    ref = ReferenceMotion(walk, bodies, "cpu")
    times = wp.array(np.linspace(-0.3, 2.5, 6).astype(np.float32), dtype=float, device="cpu")
    a, b = lib.allocate_state(6), ref.allocate_state(6)
    lib.evaluate(times, a)
    ref.evaluate(times, b)
    for key, value in a.numpy().items():
        np.testing.assert_array_equal(value, b.numpy()[key], err_msg=key)


def test_walk_and_run_library(bodies):
    """The embedded walk and run in one library: each env follows its own clip (the run's root moves
    faster), durations per clip."""
    walk, run = load_motion("walk"), load_motion("run")
    lib = MotionLibrary([walk, run], bodies, device="cpu")
    assert lib.names == ["walk", "run"] and lib.index("run") == 1
    np.testing.assert_allclose(lib.durations, [ReferenceMotion(c, bodies, "cpu").duration for c in (walk, run)])
    dt = 0.1
    env_clip = wp.array(np.array([0, 0, 1, 1], dtype=np.int32), dtype=int, device="cpu")
    s0, s1 = lib.allocate_state(4), lib.allocate_state(4)
    lib.evaluate(wp.array(np.full(4, 0.2, np.float32), dtype=float, device="cpu"), s0, env_clip=env_clip)
    lib.evaluate(wp.array(np.full(4, 0.2 + dt, np.float32), dtype=float, device="cpu"), s1, env_clip=env_clip)
    speed = np.linalg.norm((s1.numpy()["body_pos"][:, 0, :2] - s0.numpy()["body_pos"][:, 0, :2]) / dt, axis=-1)
    assert speed[2:].min() > 1.5 * speed[:2].max()
    for e, ref in ((0, lib.references[0]), (3, lib.references[1])):
        want = ref.evaluate_times([0.2], body=e % bodies.count)
        np.testing.assert_allclose(s0.numpy()["body_pos"][e], want["body_pos"][0], atol=1e-5)


def test_clip_weights_and_bad_input(bodies):
    np.testing.assert_allclose(clip_weights([1, 3], 2), [0.25, 0.75])
    np.testing.assert_allclose(clip_weights(None, 4), [0.25] * 4)
    for bad, words in (([1], "1 weights for 2 clips"), ([1, -1], "non-negative"), ([0, 0], "not all zero"),
                       (["x", 1], "list of 2 numbers"), ([1, float("nan")], "finite")):
        with pytest.raises(ValueError, match="motion.weights") as info:
            clip_weights(bad, 2)
        assert words in str(info.value)
    walk = load_motion("walk")
    with pytest.raises(ValueError, match="'walk' appears more than once"):
        MotionLibrary([walk, walk], bodies, device="cpu")
    with pytest.raises(KeyError, match="not in the motion library"):
        MotionLibrary([walk], bodies, device="cpu").index("run")


def test_env_with_walk_and_run_tracks_each_envs_clip():
    """An env over the library [walk, run]: resets draw both clips, every env's reference is its own clip's
    retargeted state at its clip time (against each clip's ReferenceMotion on the host), fixed clips hold
    across resets, the phase observation uses each env's own cycle, and the env state round-trips."""
    import torch

    from shapeverse_warp.env.factory import make_env
    from shapeverse_warp.settings import EnvConfig

    motion = {"clip": "walk", "clips": ["walk", "run"], "weights": [1, 1]}
    env = make_env(["base", "large_2"], motion, EnvConfig(num_envs=16, seed=4), device="cpu")
    assert env.library.names == ["walk", "run"] and env.clip_duration is None
    with pytest.raises(AttributeError, match="use env.library.references"):
        _ = env.reference
    obs = env.reset()
    clip = env.env_clip.numpy()
    assert set(clip) == {0, 1}
    np.testing.assert_allclose(env.env_duration.numpy(), env.library.durations[clip], rtol=1e-6)
    times = env.ref_time.numpy()
    ref = env.ref_now.numpy()
    for e in range(env.num_envs):
        want = env.library.references[clip[e]].evaluate_times([times[e]], body=e % env.bodies.count)
        np.testing.assert_allclose(ref["body_pos"][e], want["body_pos"][0], atol=2e-5)
    # The phase features (sin, cos of 2π t / T) use each env's own clip cycle T.
    column = 1 + 6 + 3 + 3 + 21 * 6 + 21 * 3 + 21 * 3 + env.shape_size
    phase = 2 * np.pi * times / env.library.durations[clip]
    np.testing.assert_allclose(obs[:, column].numpy(), np.sin(phase), atol=2e-5)
    np.testing.assert_allclose(obs[:, column + 1].numpy(), np.cos(phase), atol=2e-5)
    # Fixed clips hold across resets; the state (clip per env included) round-trips.
    env.set_clips(["run"] * 8 + [0] * 8)
    env.reset()
    np.testing.assert_array_equal(env.env_clip.numpy(), [1] * 8 + [0] * 8)
    for _ in range(3):
        env.step(torch.zeros(env.num_envs, env.num_actions))
    state = env.state_dict()
    obs_before = env.obs_t.clone()
    env.set_clips(None)
    env.reset()
    env.load_state_dict(state)
    np.testing.assert_array_equal(env.env_clip.numpy(), [1] * 8 + [0] * 8)
    torch.testing.assert_close(env.obs_t, obs_before, atol=1e-5, rtol=1e-5)
    with pytest.raises(KeyError, match="'jump' is not in the motion library"):
        env.set_clips("jump")
