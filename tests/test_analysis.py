"""Gait and tracking metrics on synthetic trajectories with known answers (pure NumPy, no simulator).

The bodies are built by hand (joint offsets along ``skeleton.rest_directions()`` times plausible bone
lengths, one capsule along each bone); the walker places its feet on a known footstep schedule.
"""

import numpy as np
import pytest

from shapeverse_warp.analysis import foot_contact, gait, metrics
from shapeverse_warp.body.character import BodyBatch
from shapeverse_warp.body.skeleton import BODY_COUNT, BODY_NAMES, BODY_PARENTS, FOOT_BODIES, body_index, rest_directions
from shapeverse_warp.errors import AnalysisError
from shapeverse_warp.io.rollout import Rollout
from shapeverse_warp.kernels.twins.math import quat_rotate

# Bone length along the body's rest direction [m] and capsule radius [m], adult of ~1.75 m.
BONE = {
    "pelvis": (0.10, 0.12),
    "left_hip": (0.40, 0.07),
    "left_knee": (0.40, 0.05),
    "left_ankle": (0.14, 0.045),
    "left_toe": (0.05, 0.04),
    "spine1": (0.12, 0.11),
    "spine2": (0.12, 0.11),
    "spine3": (0.15, 0.11),
    "neck": (0.10, 0.05),
    "head": (0.18, 0.09),
    "left_collar": (0.12, 0.05),
    "left_shoulder": (0.28, 0.045),
    "left_elbow": (0.25, 0.04),
    "left_wrist": (0.08, 0.035),
}
FOOT_RADIUS = 0.045
HIP_OFFSET = (0.0, 0.09, -0.07)
COLLAR_OFFSET = (0.0, 0.07, 0.10)


def _bone(name):
    return BONE[name.replace("right_", "left_")]


def make_bodies(length_scale=(1.0,), girth_scale=None, names=None) -> BodyBatch:
    """A hand-built BodyBatch: capsules along the bones, mass = 1000 kg/m³ × capsule volume."""
    length_scale = np.asarray(length_scale, dtype=np.float64)
    girth_scale = np.ones_like(length_scale) if girth_scale is None else np.asarray(girth_scale, dtype=np.float64)
    n = length_scale.shape[0]
    dirs = rest_directions().astype(np.float64)
    lengths = np.array([_bone(name)[0] for name in BODY_NAMES])
    radii = np.array([_bone(name)[1] for name in BODY_NAMES])
    offset = np.zeros((n, BODY_COUNT, 3))
    for b, name in enumerate(BODY_NAMES):
        p = BODY_PARENTS[b]
        if p < 0:
            continue
        if name.endswith("_hip"):
            o = np.array(HIP_OFFSET)
        elif name.endswith("_collar"):
            o = np.array(COLLAR_OFFSET)
        else:
            o = dirs[p] * lengths[p]
        if name.startswith("right_") and name.endswith(("_hip", "_collar")):
            o = o * np.array([1.0, -1.0, 1.0])
        offset[:, b] = o[None] * length_scale[:, None]
    leg = lengths[body_index("left_hip")] + lengths[body_index("left_knee")] - HIP_OFFSET[2]
    offset[:, 0] = np.stack([np.zeros(n), np.zeros(n), length_scale * leg + FOOT_RADIUS * girth_scale], axis=1)
    half = np.maximum(0.5 * lengths[None] * length_scale[:, None] - radii[None] * girth_scale[:, None], 0.0)
    radius = radii[None] * girth_scale[:, None]
    center = 0.5 * dirs[None] * lengths[None, :, None] * length_scale[:, None, None]
    volume = np.pi * radius**2 * 2.0 * half + 4.0 / 3.0 * np.pi * radius**3
    mass = 1000.0 * volume
    inertia = np.tile(np.eye(3), (n, BODY_COUNT, 1, 1)) * (0.4 * mass * radius**2)[..., None, None]
    return BodyBatch(
        betas=np.stack([length_scale - 1.0, girth_scale - 1.0], axis=1),
        gender=["neutral"] * n,
        joint_offset=offset,
        capsule_center=center,
        capsule_axis=np.tile(dirs, (n, 1, 1)),
        capsule_half_length=half,
        capsule_radius=radius,
        mass=mass,
        com=center.copy(),
        inertia=inertia,
        names=list(names) if names else [f"body_{i}" for i in range(n)],
    )


def yaw_quat(angle):
    return np.array([0.0, 0.0, np.sin(angle / 2), np.cos(angle / 2)])


def knee_profile(phase, loading_peak=18.0, swing_peak=60.0):
    """Known knee curve [deg] over a cycle: 5° + a loading bump (0-15 %) + a swing bump centred at 70 %."""
    phase = np.asarray(phase, dtype=np.float64)
    bump = np.where(phase < 0.15, np.sin(np.pi * np.clip(phase, 0, 0.15) / 0.15), 0.0)
    return 5.0 + (loading_peak - 5.0) * bump + (swing_peak - 5.0) * np.exp(-(((phase - 0.7) / 0.08) ** 2))


def synthetic_walk(
    bodies,
    frames=330,
    fps=60.0,
    speed=1.2,
    stride_frames=60,
    stance_frames=36,
    step_width=0.20,
    bob=0.02,
    loading_peak=18.0,
    swing_peak=60.0,
    heading=0.0,
    with_contact=True,
    ik_legs=False,
):
    """A kinematic walker for every body: feet planted on a known footstep schedule, known knee curve.

    Left heel strikes at frames k·stride_frames, right ones half a stride later; a foot is in contact for
    ``stance_frames`` frames from its heel strike. The pelvis moves at ``speed`` along ``heading`` (yaw
    from +X) and bobs by ``bob`` · cos(4π phase). The left knee's joint_q follows :func:`knee_profile`;
    with ``ik_legs`` the knee bodies are instead placed by two-link IK between hip and ankle (bending
    forward), so the knee angle is only in the positions (joint_q is then None).
    """
    n = bodies.count
    t = np.arange(frames)
    stride_time = stride_frames / fps
    stride_length = speed * stride_time
    rest = bodies.rest_positions()
    pos = np.zeros((frames, n, BODY_COUNT, 3))
    contact = np.zeros((frames, n, 4), dtype=bool)
    pelvis_z = rest[:, 0, 2]
    phase_l = (t % stride_frames) / stride_frames
    local = np.zeros((frames, n, BODY_COUNT, 3))
    local[:, :, 0, 0] = speed * t[:, None] / fps
    local[:, :, 0, 2] = pelvis_z[None] + bob * np.cos(4 * np.pi * phase_l)[:, None]
    local[:, :, :, :] = local[:, :, :1, :] + (rest - rest[:, :1])[None]
    for s, (side, shift) in enumerate((("left", 0), ("right", stride_frames // 2))):
        frame = t - shift
        k = np.floor(frame / stride_frames)
        in_cycle = frame - k * stride_frames
        stance = in_cycle < stance_frames
        land_x = speed * (k * stride_frames + shift) / fps + 0.1  # foot lands 10 cm ahead of the pelvis
        swing = np.clip((in_cycle - stance_frames + 1) / (stride_frames - stance_frames + 1), 0.0, 1.0)
        x = np.where(stance, land_x, land_x + stride_length * (0.5 - 0.5 * np.cos(np.pi * swing)))
        z = np.where(stance, FOOT_RADIUS, FOOT_RADIUS + 0.1 * np.sin(np.pi * swing))
        y = step_width / 2 if side == "left" else -step_width / 2
        ankle, toe = body_index(f"{side}_ankle"), body_index(f"{side}_toe")
        local[:, :, ankle] = np.stack([x, np.full(frames, y), z], axis=1)[:, None]
        local[:, :, toe] = local[:, :, ankle] + (rest[:, toe] - rest[:, ankle])[None]
        contact[:, :, 2 * s] = stance[:, None]
        contact[:, :, 2 * s + 1] = stance[:, None]
    if ik_legs:
        feet = [body_index(name) for name in ("left_ankle", "left_toe", "right_ankle", "right_toe")]
        upper = np.setdiff1d(np.arange(BODY_COUNT), feet)
        local[:, :, upper, 2] -= 0.06  # crouch a little so the feet stay within reach
        for side in ("left", "right"):
            _place_knee(local, *(body_index(f"{side}_{j}") for j in ("hip", "knee", "ankle")), bodies)
    q = yaw_quat(heading)
    pos = quat_rotate(q, local)
    quat = np.tile(q, (frames, n, BODY_COUNT, 1))
    joint_q = np.zeros((frames, n, BODY_COUNT, 4))
    joint_q[..., 3] = 1.0
    kappa = np.radians(knee_profile(phase_l, loading_peak, swing_peak))
    joint_q[:, :, body_index("left_knee"), 1] = np.sin(kappa / 2)[:, None]
    joint_q[:, :, body_index("left_knee"), 3] = np.cos(kappa / 2)[:, None]
    return Rollout(
        fps=fps,
        bodies=bodies,
        body_pos=pos,
        body_quat=quat,
        joint_q=None if ik_legs else joint_q,
        foot_contact=contact if with_contact else None,
    )


def _place_knee(local, hip, knee, ankle, bodies):
    """Two-link IK in the sagittal (x-z) plane: knee in front of the hip-ankle line."""
    thigh = np.linalg.norm(bodies.joint_offset[:, knee], axis=-1)[None]
    shank = np.linalg.norm(bodies.joint_offset[:, ankle], axis=-1)[None]
    d_vec = local[:, :, ankle] - local[:, :, hip]
    d = np.linalg.norm(d_vec, axis=-1)
    if np.any(d >= thigh + shank):
        raise ValueError("synthetic walker: foot out of reach")
    u = d_vec / d[..., None]
    forward = np.array([1.0, 0.0, 0.0])
    n = forward - (u @ forward)[..., None] * u
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    alpha = np.arccos((thigh**2 + d**2 - shank**2) / (2 * thigh * d))
    local[:, :, knee] = local[:, :, hip] + thigh[..., None] * (
        np.cos(alpha)[..., None] * u + np.sin(alpha)[..., None] * n
    )


# ------------------------------------------------------------------------------------------------ events


def test_contact_events_known_frames():
    contact = np.zeros(180, dtype=bool)
    for start in (10, 70, 130):
        contact[start : start + 30] = True
    strikes, offs = foot_contact.contact_events(contact)
    np.testing.assert_array_equal(strikes, [10, 70, 130])
    np.testing.assert_array_equal(offs, [40, 100, 160])


def test_hysteresis_ignores_chatter_between_thresholds():
    # Foot on the ground (0 m), then noise between on (2 cm) and off (4 cm), lift-off at frame 30.
    height = np.zeros(50)
    height[10:30] = np.where(np.arange(20) % 2 == 0, 0.03, 0.01)
    height[30:] = 0.10
    flags = foot_contact.contact_from_height(height, 0.02, 0.04)
    assert flags[:30].all() and not flags[30:].any()
    # A contact ends after its last frame at or below on_height, even if off_height is crossed later.
    height[24:30] = 0.03  # frame 23 (1 cm) is the last one at or below on_height
    flags = foot_contact.contact_from_height(height, 0.02, 0.04)
    assert flags[:24].all() and not flags[24:].any()


def test_short_blips_removed():
    flags = np.zeros(40, dtype=bool)
    flags[5:20] = True
    flags[12] = False  # one-frame gap inside the stance
    flags[30] = True  # one-frame blip in the swing
    clean = foot_contact.remove_short_runs(flags, 3)
    expected = np.zeros(40, dtype=bool)
    expected[5:20] = True
    np.testing.assert_array_equal(clean, expected)


def test_gait_parameters_of_known_walker():
    bodies = make_bodies()
    # 60 frames per stride at 60 Hz: 1 s stride, 120 steps/min; stance 36/60 = 0.6; speed 1.2 m/s.
    result = gait.analyze_gait(synthetic_walk(bodies, speed=1.2, step_width=0.2), contact_rule="flags")
    assert result.contact_source == "contact"
    np.testing.assert_array_equal(result.heel_strikes["left"], [60, 120, 180, 240, 300])
    np.testing.assert_array_equal(result.heel_strikes["right"], [30, 90, 150, 210, 270])
    np.testing.assert_array_equal(result.toe_offs["left"], [36, 96, 156, 216, 276])
    assert result.cycles == [(60, 120), (120, 180), (180, 240), (240, 300)]
    s = result.summary
    assert s["stance_fraction"]["mean"] == pytest.approx(0.6)
    assert s["cadence"]["mean"] == pytest.approx(120.0)
    assert s["stride_time"]["mean"] == pytest.approx(1.0)
    assert s["speed"]["mean"] == pytest.approx(1.2)
    assert s["stride_length"]["mean"] == pytest.approx(1.2)
    assert s["step_length"]["mean"] == pytest.approx(0.6)
    assert s["step_width"]["mean"] == pytest.approx(0.2)
    assert s["step_width"]["sd"] == pytest.approx(0.0, abs=1e-12)


def test_gait_parameters_independent_of_heading():
    bodies = make_bodies()
    # Walking 35° off +X, 100 steps/min (72-frame stride), stance 48/72 = 2/3, step width 0.27 m.
    walk = synthetic_walk(
        bodies,
        speed=0.9,
        stride_frames=72,
        stance_frames=48,
        step_width=0.27,
        heading=np.radians(35.0),
        frames=400,
    )
    s = gait.analyze_gait(walk, contact_rule="flags").summary
    assert s["cadence"]["mean"] == pytest.approx(100.0)
    assert s["stance_fraction"]["mean"] == pytest.approx(2.0 / 3.0)
    assert s["speed"]["mean"] == pytest.approx(0.9)
    assert s["step_width"]["mean"] == pytest.approx(0.27)
    assert s["step_length"]["mean"] == pytest.approx(0.9 * 1.2 / 2)


@pytest.mark.parametrize("source", ["geometry", "height"])
def test_contacts_without_flags_match_contacts(source):
    bodies = make_bodies()
    if source == "height":  # foot capsules without a radius: no usable geometry, the joint-height fallback
        bodies.capsule_radius[:, [body_index(name) for name in FOOT_BODIES]] = 0.0
    with_flags = gait.analyze_gait(synthetic_walk(bodies, frames=320), contact_rule="flags")
    from_height = gait.analyze_gait(synthetic_walk(bodies, frames=320, with_contact=False))
    assert from_height.contact_source == source
    # The default rule ignores recorded flags: a rollout with them is judged like the clip without them.
    by_default = gait.analyze_gait(synthetic_walk(bodies, frames=320))
    assert by_default.contact_source == source
    for side in ("left", "right"):
        np.testing.assert_array_equal(by_default.contact[side], from_height.contact[side])
    # The walker's feet move rigidly (yaw only), so every foot point rises as the ankle does. Swing height
    # 0.1·sin(π k/25) is 1.25 cm (below on_height) on the first and last swing frames, where the foot's
    # forward speed (eased by a cosine) is below 0.35 m/s: heel strike one frame early, toe-off one frame
    # late, stance 38/60.
    for side in ("left", "right"):
        np.testing.assert_array_equal(from_height.heel_strikes[side], with_flags.heel_strikes[side] - 1)
        np.testing.assert_array_equal(from_height.toe_offs[side], with_flags.toe_offs[side] + 1)
    assert from_height.mean("stance_fraction") == pytest.approx(38 / 60)


def test_settling_and_termination_exclude_cycles():
    bodies = make_bodies(length_scale=(1.0, 1.0))
    walk = synthetic_walk(bodies)
    walk.done = np.zeros((walk.frame_count, 2), dtype=bool)
    walk.done[200, 1] = True
    assert gait.analyze_gait(walk, 0, skip_seconds=1.5, contact_rule="flags").cycles == [
        (120, 180), (180, 240), (240, 300)]
    assert gait.analyze_gait(walk, 1, contact_rule="flags").cycles == [(60, 120), (120, 180)]


# ------------------------------------------------------------------------------------- foot geometry

# A foot like the presets': ankle capsule centred 5 cm ahead of and 4 cm below the ankle joint along +X,
# half-length 7 cm, radius 4 cm (end-sphere centres at x = -2 and +12 cm, z = -4 cm); toe joint at
# (14, 0, -6) cm in the ankle frame, toe capsule centred 3 cm ahead of it, half-length 1 cm, radius 2 cm
# (end-sphere centres at x = 16 and 18 cm, z = -6 cm in the ankle frame).
ANKLE_CAPSULE = ((0.05, 0.0, -0.04), 0.07, 0.04)
TOE_JOINT = np.array([0.14, 0.0, -0.06])
TOE_CAPSULE = ((0.03, 0.0, 0.0), 0.01, 0.02)
# Pitches about +Y with sin = ∓0.28, cos = 0.96: R_y(φ) maps (x, z) to z' = -x sin φ + z cos φ.
TOE_UP = -np.arcsin(0.28)
TOE_DOWN = np.arcsin(0.28)
# Depth below the ankle joint of the bottoms of the four end spheres (heel, front of the foot, toe, toe tip):
#   flat:    0.04 + 0.04 = 0.08 for the two foot ends, 0.06 + 0.02 = 0.08 for the toe ends;
#   toe up:  heel 0.28·0.02 + 0.96·0.04 + 0.04 = 0.084, front -0.28·0.12 + 0.0384 + 0.04 = 0.0448,
#            toe -0.28·0.16 + 0.96·0.06 + 0.02 = 0.0328, tip -0.28·0.18 + 0.0576 + 0.02 = 0.0272;
#   toe down: heel -0.0056 + 0.0384 + 0.04 = 0.0728, front 0.0336 + 0.0384 + 0.04 = 0.112,
#            toe 0.0448 + 0.0576 + 0.02 = 0.1224, tip 0.0504 + 0.0576 + 0.02 = 0.128.
DEPTH = {0.0: (0.08, 0.08, 0.08, 0.08), TOE_UP: (0.084, 0.0448, 0.0328, 0.0272),
         TOE_DOWN: (0.0728, 0.112, 0.1224, 0.128)}


def _pitch_quat(angle):
    return np.array([0.0, np.sin(angle / 2), 0.0, np.cos(angle / 2)])


def _capsule_foot_bodies():
    bodies = make_bodies()
    for side in ("left", "right"):
        for part, (center, half, radius) in (("ankle", ANKLE_CAPSULE), ("toe", TOE_CAPSULE)):
            b = body_index(f"{side}_{part}")
            bodies.capsule_center[:, b] = center
            bodies.capsule_axis[:, b] = (1.0, 0.0, 0.0)
            bodies.capsule_half_length[:, b] = half
            bodies.capsule_radius[:, b] = radius
    return bodies


def _rocking_foot_rollout(left_float=0.013, right_float=-0.007):
    """60 frames at 60 Hz of a left foot that swings in toe up, lands on its heel, rocks flat, rolls onto
    its toe tip and lifts off, then swings and skims the floor; the right foot stands flat throughout.

    Left ankle joint per frame (x [m], pitch, depth of its heel bottom's target height h [m] above the
    floor; ankle z = h + depth of the pose's lowest sphere bottom), every foot lifted by ``left_float``:
      0-4   toe up, heel 10 cm up, x = 0.05 k (3 m/s)        5-9   toe up, heel 1.5 cm up, x = 0.05 k
      10    toe up, heel 1.0 cm, x = 0.46                    11    toe up, heel 0.5 cm, x = 0.46
      12-14 toe up, heel on the floor                        15-29 flat on the floor
      30-34 toe down, tip on the floor                       35-39 toe down, tip 0.75 cm higher each frame
      40-59 flat, 10 cm up, x = 0.46 + 0.05 (k - 39), except 45-49: 1.5 cm up (skimming at 3 m/s).
    """
    bodies = _capsule_foot_bodies()
    frames = 60
    rest = bodies.rest_positions()[0]
    pos = np.tile(rest, (frames, 1, 1)).astype(np.float64)
    quat = np.tile(np.array([0.0, 0.0, 0.0, 1.0]), (frames, BODY_COUNT, 1))
    pitch, x, lift = np.zeros(frames), np.full(frames, 0.46), np.zeros(frames)
    k = np.arange(frames)
    pitch[:15] = TOE_UP
    x[:10] = 0.05 * k[:10]
    lift[:5], lift[5:10], lift[10], lift[11] = 0.10, 0.015, 0.010, 0.005
    pitch[30:40] = TOE_DOWN
    lift[35:40] = 0.0075 * (k[35:40] - 34)
    x[40:] = 0.46 + 0.05 * (k[40:] - 39)
    lift[40:] = 0.10
    lift[45:50] = 0.015
    ankle, toe = body_index("left_ankle"), body_index("left_toe")
    for t in range(frames):
        q = _pitch_quat(pitch[t])
        depth = max(DEPTH[pitch[t]])
        pos[t, ankle] = (x[t], 0.1, lift[t] + depth + left_float)
        pos[t, toe] = pos[t, ankle] + quat_rotate(q, TOE_JOINT)
        quat[t, ankle] = quat[t, toe] = q
    r_ankle, r_toe = body_index("right_ankle"), body_index("right_toe")
    pos[:, r_ankle] = (0.3, -0.1, 0.08 + right_float)
    pos[:, r_toe] = pos[:, r_ankle] + TOE_JOINT
    return Rollout(fps=60.0, bodies=bodies, body_pos=pos[:, None], body_quat=quat[:, None])


def test_capsule_bottom_points_of_a_pitched_foot():
    ankle = np.array([0.4, 0.1, 0.2])
    for angle, (heel, front, toe, tip) in DEPTH.items():
        q = _pitch_quat(angle)
        foot = foot_contact.capsule_bottom_points(ankle, q, np.array(ANKLE_CAPSULE[0]), np.array([1.0, 0.0, 0.0]),
                                          ANKLE_CAPSULE[1], ANKLE_CAPSULE[2])
        toes = foot_contact.capsule_bottom_points(ankle + quat_rotate(q, TOE_JOINT), q, np.array(TOE_CAPSULE[0]),
                                          np.array([1.0, 0.0, 0.0]), TOE_CAPSULE[1], TOE_CAPSULE[2])
        np.testing.assert_allclose(foot[:, 2], 0.2 - np.array([heel, front]), atol=1e-12)
        np.testing.assert_allclose(toes[:, 2], 0.2 - np.array([toe, tip]), atol=1e-12)
    # Flat: the heel bottom is 2 cm behind and 8 cm below the ankle joint, the front end 12 cm ahead.
    flat = foot_contact.capsule_bottom_points(ankle, _pitch_quat(0.0), np.array(ANKLE_CAPSULE[0]),
                                      np.array([1.0, 0.0, 0.0]), ANKLE_CAPSULE[1], ANKLE_CAPSULE[2])
    np.testing.assert_allclose(flat, [[0.38, 0.1, 0.12], [0.52, 0.1, 0.12]], atol=1e-12)


def test_material_speed_of_a_spinning_and_sliding_body():
    # A body spinning about +Z at 6 rad/s, with a point 0.1 m from the axis: the central difference over
    # ±1/60 s is the chord 2·0.1·sin(0.1) over 2/60 s = 6 sin(0.1) = 0.599 m/s, everywhere on the circle.
    frames = 8
    angle = 6.0 * np.arange(frames) / 60.0
    quat = np.stack([np.zeros(frames), np.zeros(frames), np.sin(angle / 2), np.cos(angle / 2)], axis=1)
    pos = np.tile([1.0, 2.0, 0.5], (frames, 1))
    point = pos + quat_rotate(quat, np.array([0.1, 0.0, 0.0]))
    speed = foot_contact.material_speed(point, pos, quat, 60.0)
    np.testing.assert_allclose(speed[1:-1], 6.0 * np.sin(0.1), rtol=1e-9)
    # One-sided at the ends: chord 2·0.1·sin(0.05) over 1/60 s.
    np.testing.assert_allclose(speed[[0, -1]], 12.0 * np.sin(0.05), rtol=1e-9)
    # The body's own origin does not move. Sliding the body at 2 m/s along x adds (2, 0) to the point's
    # velocity, which at frame 3 (angle 0.3 rad) is 6 sin(0.1) (-sin 0.3, cos 0.3).
    np.testing.assert_allclose(foot_contact.material_speed(pos, pos, quat, 60.0), 0.0, atol=1e-12)
    slide = pos + np.outer(np.arange(frames) / 60.0, [2.0, 0.0, 0.0])
    spin_slide = foot_contact.material_speed(slide + (point - pos), slide, quat, 60.0)
    spin = 6.0 * np.sin(0.1)
    assert spin_slide[3] == pytest.approx(np.hypot(2.0 - spin * np.sin(0.3), spin * np.cos(0.3)), rel=1e-9)


def test_contacts_of_a_capsule_foot_rocking_heel_to_toe():
    rollout = _rocking_foot_rollout()
    contact, source = foot_contact.foot_stance(rollout)
    assert source == "geometry"
    # Each foot's floor is its own lowest point (the left floats 1.3 cm, the right sinks 0.7 cm).
    # Left heel bottom: 10 cm (0-4), 1.5 cm (5-9), 1.0, 0.5, 0 cm (10-14). Frames 5-9 are within 2 cm but
    # the foot moves at 3 m/s (translation only, pose unchanged); at frame 9 the central difference is
    # 30·|(0.06, -0.005)| = 1.81 m/s (still fast), at frame 10 30·|(0.01, -0.01)| = 0.42 m/s: the heel is
    # down at frame 10. Flat 15-29 (all bottoms at 0). Toe down 30-34: tip 0, toe 0.56 cm, front 1.6 cm.
    # Lift 35-39: tip 0.75, 1.5, 2.25, 3.0, 3.75 cm (toe end 1.31, 2.06, ...): its last frame within 2 cm
    # is 36, and the hysteresis (4 cm) holds until the swing at 10 cm: toe-off at 37. The skim at 45-49
    # (1.5 cm, 3 m/s; 3.9 m/s at its first and last frames, which also drop 8.5 cm) never slows: no contact.
    expected = np.zeros(60, dtype=bool)
    expected[10:37] = True
    np.testing.assert_array_equal(contact["left"], expected)
    np.testing.assert_array_equal(contact["right"], np.ones(60, dtype=bool))
    strikes, offs = foot_contact.contact_events(contact["left"])
    np.testing.assert_array_equal(strikes, [10])
    np.testing.assert_array_equal(offs, [37])
    # Without the speed condition the low swinging heel lands at frame 5 and the skim is a contact.
    height_only, _ = foot_contact.foot_stance(rollout, contact_speed=np.inf)
    expected[5:10] = expected[45:50] = True
    np.testing.assert_array_equal(height_only["left"], expected)
    # Without capsule geometry: the ankle and toe joint heights, each against its own minimum, no speed
    # condition. Ankle joint: 8 cm flat (its minimum), 8.4 + 1.5 = 9.9 cm in 5-9 (1.9 cm above: down),
    # 12.8 cm toe down. Toe joint: z' = -0.28·0.14 - 0.96·0.06 = -0.0968 toe down, 12.8 - 9.68 = 3.12 cm
    # against 8 - 6 = 2 cm flat (its minimum): 1.12 cm up at 30-34, then 1.87 cm at 35 and 2.62 cm at 36:
    # last frame down 35, toe-off 36. The skim (ankle 9.5 cm, 1.5 cm above) is a contact again.
    fallback = _rocking_foot_rollout()
    for side in ("left", "right"):
        fallback.bodies.capsule_radius[:, [body_index(f"{side}_ankle"), body_index(f"{side}_toe")]] = 0.0
    joints, source = foot_contact.foot_stance(fallback)
    assert source == "height"
    expected = np.zeros(60, dtype=bool)
    expected[5:36] = expected[45:50] = True
    np.testing.assert_array_equal(joints["left"], expected)


def test_foot_contacts_rejects_bad_input():
    with pytest.raises(AnalysisError, match="contact_speed must be > 0"):
        foot_contact.foot_stance(_rocking_foot_rollout(), contact_speed=0.0)
    rollout = _rocking_foot_rollout()
    rollout.bodies.capsule_radius[0, body_index("right_toe")] = np.nan
    with pytest.raises(AnalysisError, match="'capsule_radius' of body right_toe .* not finite"):
        foot_contact.foot_stance(rollout)
    rollout = _rocking_foot_rollout()
    rollout.bodies.capsule_axis[0, body_index("left_ankle")] = (2.0, 0.0, 0.0)
    with pytest.raises(AnalysisError, match="'capsule_axis' of body left_ankle .* unit vector, has length 2"):
        foot_contact.foot_stance(rollout)


# -------------------------------------------------------------------------------------------------- knee


def _leg_rollout(kappa_deg, thigh_deg, yaw=0.0):
    """Left leg: hip fixed, thigh pitched by thigh_deg about +Y, shank by thigh + knee flexion."""
    frames = kappa_deg.shape[0]
    bodies = make_bodies()
    rest = bodies.rest_positions()[0]
    pos = np.tile(rest, (frames, 1, 1)).astype(np.float64)

    def down(angle_deg):  # R_y(angle) applied to (0, 0, -1): backward for positive angles
        a = np.radians(angle_deg)
        return np.stack([-np.sin(a), np.zeros_like(a), -np.cos(a)], axis=1)

    hip, knee, ankle = (body_index(n) for n in ("left_hip", "left_knee", "left_ankle"))
    pos[:, knee] = pos[:, hip] + 0.4 * down(thigh_deg)
    pos[:, ankle] = pos[:, knee] + 0.4 * down(thigh_deg + kappa_deg)
    thigh_q = np.stack(
        [
            np.zeros(frames),
            np.sin(np.radians(thigh_deg) / 2),
            np.zeros(frames),
            np.cos(np.radians(thigh_deg) / 2),
        ],
        axis=1,
    )
    quat = np.tile(np.array([0.0, 0.0, 0.0, 1.0]), (frames, BODY_COUNT, 1))
    quat[:, hip] = thigh_q
    if yaw:
        qz = yaw_quat(yaw)
        pos = quat_rotate(qz, pos)
        # world = yaw ∘ local orientation
        x1, y1, z1, w1 = qz
        x2, y2, z2, w2 = np.moveaxis(quat, -1, 0)
        quat = np.stack(
            [
                w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
                w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
                w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
            ],
            axis=-1,
        )
    return Rollout(fps=60.0, bodies=bodies, body_pos=pos[:, None], body_quat=quat[:, None])


@pytest.mark.parametrize("yaw", [0.0, 2.1])
def test_knee_flexion_from_positions_sinusoid(yaw):
    t = np.arange(120)
    kappa = 25.0 + 35.0 * np.sin(2 * np.pi * t / 60.0)  # peaks 60° at frames 15, 75; -10° (hyperext.) at 45
    thigh = 20.0 * np.sin(2 * np.pi * t / 60.0 + 1.0)
    flex = gait.knee_flexion(_leg_rollout(kappa, thigh, yaw), 0, "left")
    np.testing.assert_allclose(flex, kappa, atol=1e-6)
    peaks = [i for i in range(1, 119) if flex[i] > flex[i - 1] and flex[i] > flex[i + 1]]
    assert peaks == [15, 75]
    assert flex[45] == pytest.approx(-10.0, abs=1e-6)


def test_knee_flexion_from_joint_q():
    walk = synthetic_walk(make_bodies())
    phase = (np.arange(walk.frame_count) % 60) / 60.0
    np.testing.assert_allclose(gait.knee_flexion(walk), knee_profile(phase), atol=1e-9)
    # Cycles from the walker's own flags, so that 0 % is exactly its phase 0 (the geometry finds the heel
    # strike one frame early, test_contacts_without_flags_match_contacts).
    result = gait.analyze_gait(walk, contact_rule="flags")
    # Loading peak: 18° at 7.5 % of the cycle; swing peak: 5 + 55·exp(0) = 60° at 70 %.
    assert result.mean("knee_loading_peak_deg") == pytest.approx(18.0, abs=0.3)
    assert result.mean("knee_swing_peak_deg") == pytest.approx(60.0, abs=0.3)
    assert result.mean("knee_swing_peak_pct") == pytest.approx(70.0, abs=1.0)
    assert result.mean("knee_heel_contact_deg") == pytest.approx(knee_profile(0.0), abs=1e-6)
    np.testing.assert_allclose(
        result.knee_curves, np.tile(knee_profile(np.linspace(0, 1, 101))[None], (4, 1)), atol=1.5
    )


def test_root_displacement_normalized_by_pelvis_height():
    bodies = make_bodies(length_scale=(0.8, 1.2))
    walk = synthetic_walk(bodies, bob=0.03)
    for n in range(2):
        result = gait.analyze_gait(walk, n, contact_rule="flags")  # cycles on the walker's own phase
        h = bodies.joint_offset[n, 0, 2]
        # bob·cos(4π phase): excursion 2·bob, divided by the standing pelvis height of that body.
        assert result.mean("root_excursion") == pytest.approx(0.06 / h, rel=1e-3)
        np.testing.assert_allclose(result.root_curves.mean(axis=1), 0.0, atol=1e-12)
        expected = 0.03 * np.cos(4 * np.pi * np.linspace(0, 1, 101)) / h
        np.testing.assert_allclose(
            result.root_curves[0] - result.root_curves[0].mean(), expected - expected.mean(), atol=2e-3 / h
        )


def test_knee_from_positions_matches_law_of_cosines():
    bodies = make_bodies(length_scale=(1.0, 1.15))
    walk = synthetic_walk(bodies, speed=0.6, ik_legs=True, heading=np.radians(-50.0), with_contact=False)
    assert walk.joint_q is None
    for n in range(2):
        pos = walk.body_pos[:, n]
        hip, knee, ankle = (body_index(f"left_{j}") for j in ("hip", "knee", "ankle"))
        l1, l2 = np.linalg.norm(bodies.joint_offset[n, [knee, ankle]], axis=-1)
        d = np.linalg.norm(pos[:, ankle] - pos[:, hip], axis=-1)
        expected = 180.0 - np.degrees(np.arccos((l1**2 + l2**2 - d**2) / (2 * l1 * l2)))
        flex = gait.knee_flexion(walk, n)
        np.testing.assert_allclose(flex, expected, atol=1e-6)
        assert flex.min() > 0.0 and flex.max() > 20.0
        result = gait.analyze_gait(walk, n)
        assert result.contact_source == "geometry" and result.cycle_count >= 3
        assert result.mean("cadence") == pytest.approx(120.0, abs=2.0)


def test_whole_body_com_known_masses():
    pos = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 1.0], [0.0, 2.0, 0.0]])
    quat = np.array([[0, 0, 0, 1.0], yaw_quat(np.pi / 2), [0, 0, 0, 1.0]])
    mass = np.array([1.0, 3.0, 0.0])
    com = np.array([[0.0, 0.0, 0.5], [0.2, 0.0, 0.0], [5.0, 5.0, 5.0]])
    # body 1's COM offset (0.2, 0, 0) yawed 90° -> (0, 0.2, 0); COM = (1·(0,0,1.5) + 3·(1,0.2,1)) / 4.
    np.testing.assert_allclose(gait.whole_body_com(pos, quat, mass, com), [0.75, 0.15, 1.125], atol=1e-12)


# --------------------------------------------------------------------------------------------- metrics


def test_mpjpe_constant_offset(rng):
    walk = synthetic_walk(make_bodies(length_scale=(1.0, 1.1)), frames=40)
    direction = rng.normal(size=3)
    walk.reference_pos = walk.body_pos + 0.1 * direction / np.linalg.norm(direction)
    np.testing.assert_allclose(metrics.mpjpe(walk), [100.0, 100.0])
    np.testing.assert_allclose(metrics.mpjpe(walk, root_relative=True), [0.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(metrics.end_effector_error(walk), [100.0, 100.0])


def test_end_effector_and_com_errors():
    walk = synthetic_walk(make_bodies(), frames=40)
    ref = walk.body_pos.copy()
    for name in ("left_wrist", "right_wrist"):
        ref[:, :, body_index(name), 2] += 0.2
    walk.reference_pos = ref
    walk.reference_quat = walk.body_quat.copy()
    # Two of four end effectors off by 200 mm; 2 of 22 bodies off by 200 mm for MPJPE.
    np.testing.assert_allclose(metrics.end_effector_error(walk), [100.0])
    np.testing.assert_allclose(metrics.mpjpe(walk), [2 * 200.0 / BODY_COUNT])
    m = walk.bodies.mass[0]
    wrists = [body_index("left_wrist"), body_index("right_wrist")]
    np.testing.assert_allclose(metrics.com_error(walk), [200.0 * m[wrists].sum() / m.sum()])


def test_success_and_frames_after_termination():
    walk = synthetic_walk(make_bodies(length_scale=(1.0, 1.0)), frames=30)
    walk.reference_pos = walk.body_pos + np.array([0.0, 0.05, 0.0])
    walk.reference_pos[11:, 1] += 5.0  # garbage after the fall of character 1
    walk.done = np.zeros((30, 2), dtype=bool)
    walk.done[10, 1] = True
    np.testing.assert_array_equal(metrics.success(walk), [1.0, 0.0])
    np.testing.assert_allclose(metrics.mpjpe(walk), [50.0, 50.0])
    clean = synthetic_walk(make_bodies(length_scale=(1.0, 1.0)), frames=30)
    np.testing.assert_allclose(metrics.success_rate([walk, clean]), [1.0, 0.5])


def test_effort_and_cost_of_transport():
    bodies = make_bodies()
    frames, fps, speed = 61, 60.0, 1.5
    walk = synthetic_walk(bodies, frames=frames, fps=fps, speed=speed)
    tau = np.zeros((frames, 1, BODY_COUNT, 3))
    omega = np.zeros_like(tau)
    tau[:, :, body_index("left_knee")] = (0.0, 10.0, 0.0)
    omega[:, :, body_index("left_knee")] = (0.0, 2.0, 0.0)  # +20 W
    tau[:, :, body_index("right_hip")] = (5.0, 0.0, 0.0)
    omega[:, :, body_index("right_hip")] = (-1.0, 0.0, 0.0)  # -5 W, counted as |.| = 5 W
    walk.torque, walk.joint_velocity = tau, omega
    np.testing.assert_allclose(metrics.mean_torque_squared(walk), [100.0 + 25.0])
    np.testing.assert_allclose(metrics.mean_power(walk), [25.0])
    energy = 25.0 * frames / fps  # J
    distance = speed * (frames - 1) / fps  # m, 1.5 m
    np.testing.assert_allclose(metrics.energy(walk), [energy])
    np.testing.assert_allclose(metrics.distance_travelled(walk), [distance])
    mass = bodies.mass[0].sum()
    np.testing.assert_allclose(metrics.cost_of_transport(walk), [energy / (mass * 9.81 * distance)])
    row = metrics.tracking_metrics(walk)[0]
    assert np.isnan(row["mpjpe_mm"]) and row["mean_power_w"] == pytest.approx(25.0)


def test_bad_input_names_the_field():
    walk = synthetic_walk(make_bodies(), frames=40)
    walk.foot_contact = np.zeros((40, 1, 3), dtype=bool)
    with pytest.raises(AnalysisError, match="foot_contact"):
        gait.analyze_gait(walk)
    walk = synthetic_walk(make_bodies(), frames=40)
    walk.body_pos[7, 0, 3, 1] = np.nan
    with pytest.raises(AnalysisError, match=r"body_pos.*\(7, 0, 3, 1\)"):
        gait.analyze_gait(walk)
