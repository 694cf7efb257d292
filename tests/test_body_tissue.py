"""`body.tissue.adjust_geometry`: straight legs, thigh soft tissue, per-body rest-overlap removal.

Oracles are independent of the code under test: forward kinematics written out here, capsule extents from the
axis end points, segment distances by enumerating the stationary point and the four edges of the (s, t) square
(checked against brute-force sampling), and BMI from the masses and that extent.
"""

import numpy as np
import pytest

from shapeverse_warp.body.select import resolve_bodies
from shapeverse_warp.body.shape_space import bodies_from_betas
from shapeverse_warp.body.skeleton import BODY_COUNT, BODY_PARENTS, body_index
from shapeverse_warp.body.tissue import adjust_geometry

FIELDS = ("joint_offset", "capsule_center", "capsule_axis", "capsule_half_length", "capsule_radius", "mass",
          "com", "inertia", "betas")
LH, RH = body_index("left_hip"), body_index("right_hip")
LEG = {side: [body_index(f"{side}_{part}") for part in ("hip", "knee", "ankle", "toe")] for side in ("left", "right")}


@pytest.fixture(scope="module")
def presets():
    return resolve_bodies(["base", "small_1", "large_1", "large_2"])


@pytest.fixture(scope="module")
def heavy_batch():
    """base, large_1 and a heavy woman (β = 0, 3) whose thighs overlap at rest (by ~1.7 mm, measured)."""
    fitted = resolve_bodies(["base", "large_1"])
    heavy = bodies_from_betas([[0.0, 3.0]], gender="female", names=["heavy_female"])
    return _concat(fitted, heavy)


def _concat(a, b):
    from shapeverse_warp.body.character import BodyBatch

    return BodyBatch(**{f: np.concatenate([getattr(a, f), getattr(b, f)]) for f in FIELDS},
                     gender=a.gender + b.gender, names=a.names + b.names)


def _fk(bodies):
    """World joint positions at rest, (N, B, 3): parents precede children, offsets add up (frames world-aligned)."""
    pos = np.zeros_like(bodies.joint_offset)
    for b in range(BODY_COUNT):
        parent = BODY_PARENTS[b]
        pos[:, b] = bodies.joint_offset[:, b] + (pos[:, parent] if parent >= 0 else 0.0)
    return pos


def _ends(bodies):
    center = _fk(bodies) + bodies.capsule_center
    half = bodies.capsule_axis * bodies.capsule_half_length[..., None]
    return center - half, center + half


def _z_extent(bodies):
    """(lowest, highest) capsule point z per body [m]: z is linear along the axis, so an end point is extreme."""
    a, e = _ends(bodies)
    r = bodies.capsule_radius
    low = (np.minimum(a[..., 2], e[..., 2]) - r).min(axis=1)
    return low, (np.maximum(a[..., 2], e[..., 2]) + r).max(axis=1)


def _segment_distance(p0, p1, q0, q1):
    """Exact segment-segment distance by enumeration: the interior stationary point of |p(s) - q(t)|², if it lies
    in [0, 1]², and the minimum on each of the four edges (a clamped 1-D quadratic). Scalars, float64."""
    d1, d2, w = p1 - p0, q1 - q0, p0 - q0

    def dist(s, t):
        return float(np.linalg.norm(p0 + s * d1 - q0 - t * d2))

    candidates = []
    m = np.array([[d1 @ d1, -(d1 @ d2)], [-(d1 @ d2), d2 @ d2]])
    if abs(np.linalg.det(m)) > 1e-14:
        s, t = np.linalg.solve(m, [-(d1 @ w), d2 @ w])
        if 0.0 <= s <= 1.0 and 0.0 <= t <= 1.0:
            candidates.append(dist(s, t))
    for s in (0.0, 1.0):  # t free: argmin of |p(s) - q0 - t d2|
        t = np.clip(((p0 + s * d1 - q0) @ d2) / max(d2 @ d2, 1e-300), 0.0, 1.0)
        candidates.append(dist(s, t))
    for t in (0.0, 1.0):
        s = np.clip(((q0 + t * d2 - p0) @ d1) / max(d1 @ d1, 1e-300), 0.0, 1.0)
        candidates.append(dist(s, t))
    return min(candidates)


def _sampled_distance(p0, p1, q0, q1, count=801):
    t = np.linspace(0.0, 1.0, count)[:, None]
    a, b = p0 + t * (p1 - p0), q0 + t * (q1 - q0)
    return float(np.sqrt(((a[:, None] - b[None]) ** 2).sum(-1).min()))


def _surface_gaps(bodies, pairs):
    """Surface distance at rest [m], (N, len(pairs))."""
    a, e = _ends(bodies)
    r = bodies.capsule_radius
    return np.array([[_segment_distance(a[n, i], e[n, i], a[n, j], e[n, j]) - r[n, i] - r[n, j] for i, j in pairs]
                     for n in range(bodies.count)])


def _limb_pairs():
    from shapeverse_warp.body.collision import self_collision_pairs

    return self_collision_pairs("limbs")


def _snapshot(bodies):
    return {f: getattr(bodies, f).copy() for f in FIELDS} | {"gender": list(bodies.gender),
                                                              "names": list(bodies.names)}


def _assert_same(bodies, snap):
    for f in FIELDS:
        np.testing.assert_array_equal(getattr(bodies, f), snap[f], err_msg=f)
    assert bodies.gender == snap["gender"] and bodies.names == snap["names"]


def test_distance_oracle_matches_sampling(rng):
    # The oracle itself: never above the sampled distance, and within the sampling step of it.
    for _ in range(200):
        p0, p1, q0, q1 = rng.normal(size=(4, 3)) * 0.2
        exact, sampled = _segment_distance(p0, p1, q0, q1), _sampled_distance(p0, p1, q0, q1)
        step = (np.linalg.norm(p1 - p0) + np.linalg.norm(q1 - q0)) / 800
        assert exact <= sampled + 1e-12
        assert sampled - exact <= step


# ----------------------------------------------------------------------------------------------- all flags off


def test_flags_off_returns_an_equal_copy(presets):
    snap = _snapshot(presets)
    out = adjust_geometry(presets)
    _assert_same(out, snap)
    _assert_same(presets, snap)
    assert out is not presets and out.capsule_radius is not presets.capsule_radius
    out.capsule_radius[0, LH] += 1.0  # a copy: editing it leaves the input alone
    _assert_same(presets, snap)


def test_inputs_unchanged_by_every_step(heavy_batch):
    snap = _snapshot(heavy_batch)
    out = adjust_geometry(heavy_batch, thigh_tissue=0.003, straighten_legs=True, resolve_rest_overlap=True)
    _assert_same(heavy_batch, snap)
    assert not np.array_equal(out.capsule_radius, heavy_batch.capsule_radius)


@pytest.mark.parametrize("kwargs", [{"thigh_tissue": -0.001}, {"gap": -0.01}])
def test_rejects_negative_amounts(presets, kwargs):
    with pytest.raises(ValueError):
        adjust_geometry(presets, **kwargs)


# ------------------------------------------------------------------------------------------- straightened legs


def _random_bodies(rng, count=6):
    betas = np.column_stack([rng.uniform(-2.5, 2.5, count), rng.uniform(-2.0, 3.0, count)])
    genders = list(rng.choice(["male", "female", "neutral"], count))
    return bodies_from_betas(betas, gender=genders)


@pytest.mark.parametrize("source", ["presets", "random"])
def test_straightened_legs(presets, rng, source):
    bodies = presets if source == "presets" else _random_bodies(rng)
    out = adjust_geometry(bodies, straighten_legs=True)
    before, after = _fk(bodies), _fk(out)
    for side, (hip, knee, ankle, toe) in LEG.items():
        # The fitted legs do splay (this test can fail): the ankles are > 3 cm further out than the hips.
        assert np.all(np.abs(before[:, ankle, 1]) - np.abs(before[:, hip, 1]) > 0.03)
        for joint in (knee, ankle):
            np.testing.assert_allclose(after[:, joint, 1], after[:, hip, 1], atol=1e-6)
        # Hip joint itself does not move sideways; its y sign is the side's.
        np.testing.assert_allclose(after[:, hip, 1], before[:, hip, 1], atol=1e-12)
        assert np.all(np.sign(after[:, hip, 1]) == (1 if side == "left" else -1))
        for joint in (knee, ankle):
            seg0, seg1 = bodies.joint_offset[:, joint], out.joint_offset[:, joint]
            np.testing.assert_allclose(np.linalg.norm(seg1, axis=1), np.linalg.norm(seg0, axis=1), rtol=1e-12)
            np.testing.assert_allclose(seg1[:, 0], seg0[:, 0], atol=1e-12)  # sagittal part kept
            assert np.all(seg1[:, 2] < 0.0)  # still hanging down
        # Foot and toe ride along unturned: the sole stays flat.
        for b in (ankle, toe):
            for f in ("capsule_center", "capsule_axis", "capsule_half_length", "capsule_radius", "com", "inertia"):
                np.testing.assert_array_equal(getattr(out, f)[:, b], getattr(bodies, f)[:, b], err_msg=f)
        np.testing.assert_array_equal(out.joint_offset[:, toe], bodies.joint_offset[:, toe])
    np.testing.assert_array_equal(out.mass, bodies.mass)
    np.testing.assert_allclose(out.mass.sum(1), bodies.mass.sum(1), rtol=0, atol=0)
    low, _ = _z_extent(out)
    np.testing.assert_allclose(low, 0.0, atol=1e-9)
    # Only the root's z moved among the trunk and arms.
    untouched = [b for b in range(BODY_COUNT) if b not in (LEG["left"][1], LEG["left"][2], LEG["right"][1],
                                                           LEG["right"][2])]
    np.testing.assert_array_equal(out.joint_offset[:, untouched[1:]], bodies.joint_offset[:, untouched[1:]])
    np.testing.assert_array_equal(out.joint_offset[:, 0, :2], bodies.joint_offset[:, 0, :2])
    # The legs got longer in z by the lateral part folded into them: the pelvis rises (by ~3-5 mm here).
    assert np.all(out.joint_offset[:, 0, 2] > bodies.joint_offset[:, 0, 2] + 1e-3)


def _x_rotation(before, after):
    """The rotation about x taking the y-z part of ``before`` onto that of ``after`` (N, 3, 3), from angles."""
    angle = np.arctan2(after[:, 2], after[:, 1]) - np.arctan2(before[:, 2], before[:, 1])
    c, s = np.cos(angle), np.sin(angle)
    rot = np.zeros((len(angle), 3, 3))
    rot[:, 0, 0] = 1.0
    rot[:, 1, 1], rot[:, 1, 2], rot[:, 2, 1], rot[:, 2, 2] = c, -s, s, c
    return rot


def test_straightened_segments_turn_rigidly(presets):
    out = adjust_geometry(presets, straighten_legs=True)
    for hip, knee, ankle, _toe in LEG.values():
        for body, child in ((hip, knee), (knee, ankle)):
            rot = _x_rotation(presets.joint_offset[:, child], out.joint_offset[:, child])
            # A real turn (can fail): 4-7 degrees on these bodies.
            assert np.all(np.abs(np.degrees(np.arctan2(rot[:, 2, 1], rot[:, 1, 1]))) > 2.0)
            for f in ("capsule_center", "capsule_axis", "com"):
                np.testing.assert_allclose(getattr(out, f)[:, body],
                                           np.einsum("nij,nj->ni", rot, getattr(presets, f)[:, body]), atol=1e-12)
            expect = rot @ presets.inertia[:, body] @ np.transpose(rot, (0, 2, 1))
            np.testing.assert_allclose(out.inertia[:, body], expect, atol=1e-15)
            np.testing.assert_allclose(np.linalg.eigvalsh(out.inertia[:, body]),
                                       np.linalg.eigvalsh(presets.inertia[:, body]), rtol=1e-10)
            np.testing.assert_array_equal(out.capsule_radius[:, body], presets.capsule_radius[:, body])
            np.testing.assert_array_equal(out.capsule_half_length[:, body], presets.capsule_half_length[:, body])
            # Capsule against the segment: the same placement (angle to the segment, distance to its end).
            seg0, seg1 = presets.joint_offset[:, child], out.joint_offset[:, child]
            np.testing.assert_allclose(np.einsum("ni,ni->n", out.capsule_axis[:, body], seg1),
                                       np.einsum("ni,ni->n", presets.capsule_axis[:, body], seg0), atol=1e-12)
            np.testing.assert_allclose(np.linalg.norm(out.capsule_center[:, body] - seg1, axis=1),
                                       np.linalg.norm(presets.capsule_center[:, body] - seg0, axis=1), atol=1e-12)


def test_straightening_narrows_rest_stance(presets):
    out = adjust_geometry(presets, straighten_legs=True)
    before, after = _fk(presets), _fk(out)
    a = body_index("left_ankle")
    # Hand numbers (measured on the shipped shape space): rest ankle |y| 0.194 / 0.170 / 0.179 / 0.204 m
    # before, the hips' 0.121 / 0.099 / 0.096 / 0.121 m after.
    np.testing.assert_allclose(np.abs(before[:, a, 1]), [0.194, 0.170, 0.179, 0.204], atol=2e-3)
    np.testing.assert_allclose(np.abs(after[:, a, 1]), [0.121, 0.099, 0.096, 0.121], atol=2e-3)


# -------------------------------------------------------------------------------------------------- thigh tissue


def _bmi(bodies):
    low, high = _z_extent(bodies)
    return bodies.mass.sum(axis=1) / (high - low) ** 2


@pytest.mark.parametrize("source", ["presets", "random"])
@pytest.mark.parametrize("tissue,threshold", [(0.003, 22.0), (0.0015, 30.0)])
def test_thigh_tissue_follows_bmi(presets, rng, source, tissue, threshold):
    bodies = presets if source == "presets" else _random_bodies(rng, 8)
    report = {}
    out = adjust_geometry(bodies, thigh_tissue=tissue, bmi_threshold=threshold, report=report)
    bmi = _bmi(bodies)
    expect = tissue * np.maximum(0.0, bmi - threshold)
    assert np.any(expect > 0.005)  # (can fail) some body is well above the threshold
    for b in (LH, RH):
        np.testing.assert_allclose(out.capsule_radius[:, b] - bodies.capsule_radius[:, b], expect, atol=1e-12)
    others = [b for b in range(BODY_COUNT) if b not in (LH, RH)]
    np.testing.assert_array_equal(out.capsule_radius[:, others], bodies.capsule_radius[:, others])
    for f in ("mass", "inertia", "com", "capsule_center", "capsule_axis", "capsule_half_length"):
        np.testing.assert_array_equal(getattr(out, f), getattr(bodies, f), err_msg=f)
    np.testing.assert_allclose([e["thigh_tissue_m"] for e in report["bodies"]], expect, atol=1e-12)
    np.testing.assert_allclose([e["bmi"] for e in report["bodies"]], bmi, rtol=1e-9)
    np.testing.assert_allclose(_z_extent(out)[0], _z_extent(bodies)[0], atol=1e-12)  # still standing on z = 0


def test_thigh_tissue_hand_numbers(presets):
    out = adjust_geometry(presets, thigh_tissue=0.003)
    added = out.capsule_radius[:, LH] - presets.capsule_radius[:, LH]
    # Preset BMIs 22.9, 18.3, 36.7, 35.4 (presets.py): 0.003 * (BMI - 22) = 2.7 mm, 0, 44.1 mm, 40.2 mm.
    np.testing.assert_allclose(added, [0.0027, 0.0, 0.0441, 0.0402], atol=5e-4)
    assert added[1] == 0.0  # small_1 is below the threshold: exactly nothing


# ------------------------------------------------------------------------------------------------- rest overlap


def test_resolve_thigh_overlap_per_body(heavy_batch):
    from shapeverse_warp.body.collision import rest_overlap_pairs

    pairs = _limb_pairs()
    gap = 0.012
    before = _surface_gaps(heavy_batch, pairs)
    thigh = pairs.index((LH, RH))
    assert before[2, thigh] < 0.0  # the heavy woman's thighs overlap at rest (can fail)
    assert before[0, thigh] > 0.05  # base's do not
    assert (LH, RH) in rest_overlap_pairs(heavy_batch)

    report = {}
    out = adjust_geometry(heavy_batch, resolve_rest_overlap=True, gap=gap, report=report)
    after = _surface_gaps(out, pairs)
    assert np.all(after >= gap - 1e-6)
    np.testing.assert_allclose(after[2, thigh], gap, atol=1e-9)  # exactly the gap, not more
    # Bodies (and capsules) with nothing closer than the gap are untouched; base is one.
    overlapping = before < gap
    for n in range(heavy_batch.count):
        involved = {b for k, (i, j) in enumerate(pairs) if overlapping[n, k] for b in (i, j)}
        changed = set(np.flatnonzero(out.capsule_radius[n] != heavy_batch.capsule_radius[n]))
        assert changed <= involved, (heavy_batch.names[n], changed, involved)
        assert bool(changed) == bool(involved)
    assert not overlapping[0].any()
    np.testing.assert_array_equal(out.capsule_radius[0], heavy_batch.capsule_radius[0])
    # Both thighs shrink alike, never below half their radius.
    shrink = heavy_batch.capsule_radius - out.capsule_radius
    np.testing.assert_allclose(shrink[2, LH], shrink[2, RH], atol=1e-12)
    np.testing.assert_allclose(shrink[2, LH], 0.5 * (gap - before[2, thigh]), atol=1e-9)
    assert np.all(out.capsule_radius >= 0.5 * heavy_batch.capsule_radius - 1e-12)
    # Nothing but radii changed, and the body stands where it stood.
    for f in FIELDS:
        if f != "capsule_radius" and f != "joint_offset":
            np.testing.assert_array_equal(getattr(out, f), getattr(heavy_batch, f), err_msg=f)
    np.testing.assert_allclose(_z_extent(out)[0], _z_extent(heavy_batch)[0], atol=1e-12)
    # The batch filter no longer switches thigh-thigh off for everyone.
    assert (LH, RH) not in rest_overlap_pairs(out)
    limbs = set(pairs)
    assert not limbs & set(rest_overlap_pairs(out))
    assert report["unresolved"] == []
    heavy_pairs = [rec["pair"] for rec in report["bodies"][2]["shrink"]]
    assert ("left_hip", "right_hip") in heavy_pairs
    assert report["bodies"][0]["shrink"] == []


def test_resolve_only_listed_pairs(heavy_batch):
    out = adjust_geometry(heavy_batch, resolve_rest_overlap=True, pairs=[(LH, RH)])
    changed = np.argwhere(out.capsule_radius != heavy_batch.capsule_radius)
    # Only the heavy woman's two thighs.
    assert sorted(map(tuple, changed)) == [(2, LH), (2, RH)]


def test_unresolvable_overlap_is_left_and_reported(heavy_batch):
    # A 0.3 m gap would take more than half of the thigh radii (~0.1 m): refused, nothing changes.
    report = {}
    out = adjust_geometry(heavy_batch, resolve_rest_overlap=True, pairs=[(LH, RH)], gap=0.3, report=report)
    np.testing.assert_array_equal(out.capsule_radius, heavy_batch.capsule_radius)
    assert [name for name, _pair in report["unresolved"]] == heavy_batch.names
    assert all(pair == ("left_hip", "right_hip") for _name, pair in report["unresolved"])


def test_all_steps_together(heavy_batch, presets):
    bodies = _concat(heavy_batch, presets)
    pairs = _limb_pairs()
    report = {}
    out = adjust_geometry(bodies, thigh_tissue=0.003, straighten_legs=True, resolve_rest_overlap=True, report=report)
    after = _surface_gaps(out, pairs)
    assert np.all(after >= 0.012 - 1e-6)
    np.testing.assert_allclose(_z_extent(out)[0], 0.0, atol=1e-9)
    # Heavy bodies: the tissue made the thighs overlap and the resolve brought them back to exactly the gap.
    thigh = pairs.index((LH, RH))
    names = list(out.names)
    for heavy in ("large_1", "heavy_female"):
        np.testing.assert_allclose(after[names.index(heavy), thigh], 0.012, atol=1e-9)
    # large_1's thighs were 16 mm apart: 44 mm of tissue, 41.5 mm shrink back, 2.7 mm more than fitted at rest.
    n = names.index("large_1")
    assert 0.001 < out.capsule_radius[n, LH] - bodies.capsule_radius[n, LH] < 0.005
    # base keeps its 2.7 mm of tissue (its thighs are 6 cm apart).
    n = names.index("base")
    assert after[n, thigh] > 0.05
    np.testing.assert_allclose(out.capsule_radius[n, LH] - bodies.capsule_radius[n, LH],
                               report["bodies"][n]["thigh_tissue_m"], atol=1e-12)
    assert report["bodies"][n]["thigh_tissue_m"] > 0.002
    assert report["unresolved"] == []


@pytest.mark.parametrize("fraction,resolved", [(0.45, True), (0.55, False)])
def test_shrink_stops_at_half_the_radius(heavy_batch, fraction, resolved):
    # A gap that needs `fraction` of the smaller thigh radius from each thigh of the heavy woman.
    one = heavy_batch.select([2])
    surface = _surface_gaps(one, [(LH, RH)])[0, 0]
    radius = min(one.capsule_radius[0, LH], one.capsule_radius[0, RH])
    gap = surface + 2.0 * fraction * radius
    report = {}
    out = adjust_geometry(one, resolve_rest_overlap=True, pairs=[(LH, RH)], gap=gap, report=report)
    if resolved:
        np.testing.assert_allclose(_surface_gaps(out, [(LH, RH)])[0, 0], gap, atol=1e-9)
        np.testing.assert_allclose(one.capsule_radius[0, [LH, RH]] - out.capsule_radius[0, [LH, RH]],
                                   fraction * radius, atol=1e-9)
        assert report["unresolved"] == []
    else:
        np.testing.assert_array_equal(out.capsule_radius, one.capsule_radius)
        assert report["unresolved"] == [("heavy_female", ("left_hip", "right_hip"))]


@pytest.mark.parametrize("per_bmi", [0.1, 0.25])
def test_hip_abduction_turns_each_leg_about_its_hip(presets, per_bmi):
    """Each leg's knee and ankle joints move as the hip→joint vector rotated outward about x by
    per_bmi·(BMI − threshold) (the rotation written out here), the foot carried along flat; the hips and the
    trunk stay where they were relative to the root; bodies under the threshold are unchanged."""
    threshold = 22.0
    out = adjust_geometry(presets, straighten_legs=True, hip_abduction=per_bmi, bmi_threshold=threshold)
    straight = adjust_geometry(presets, straighten_legs=True)
    before, after = _fk(straight) - _fk(straight)[:, :1], _fk(out) - _fk(out)[:, :1]
    bmi = _bmi(straight)
    for n in range(presets.count):
        angle = np.radians(per_bmi * max(0.0, bmi[n] - threshold))
        for side, sign in (("left", 1.0), ("right", -1.0)):
            hip = LEG[side][0]
            c, s = np.cos(angle), np.sin(sign * angle)
            for joint in LEG[side][1:3]:  # knee, ankle
                v = before[n, joint] - before[n, hip]
                expected = before[n, hip] + np.array([v[0], c * v[1] - s * v[2], s * v[1] + c * v[2]])
                np.testing.assert_allclose(after[n, joint], expected, atol=1e-9)
            # The foot stays flat: the toe joint goes with the ankle, unturned.
            toe, ankle = LEG[side][3], LEG[side][2]
            np.testing.assert_allclose(after[n, toe] - after[n, ankle], before[n, toe] - before[n, ankle], atol=1e-12)
            # Outward: the ankle's |y| grows by about L·sin(angle) (L: hip to ankle, downward).
            ankle = LEG[side][2]
            drop = before[n, hip, 2] - before[n, ankle, 2]
            grow = abs(after[n, ankle, 1]) - abs(before[n, ankle, 1])
            assert grow == pytest.approx(drop * np.sin(angle) - abs(before[n, ankle, 1] - before[n, hip, 1])
                                         * (1 - np.cos(angle)), abs=1e-9)
        still = [LEG["left"][0], LEG["right"][0], *range(body_index("spine1"), BODY_COUNT)]
        np.testing.assert_allclose(after[n, still], before[n, still], atol=1e-12)
    light = bmi <= threshold
    assert light.any() and (~light).any()  # base and small_1 under the threshold, large_1 and large_2 above
    for field in ("joint_offset", "capsule_center", "capsule_axis", "com", "inertia"):
        np.testing.assert_array_equal(getattr(out, field)[light], getattr(straight, field)[light])


def test_hip_abduction_keeps_the_body_on_the_ground_and_masses(presets):
    out = adjust_geometry(presets, straighten_legs=True, hip_abduction=0.3)
    low, _ = _z_extent(out)
    np.testing.assert_allclose(low, 0.0, atol=1e-9)
    np.testing.assert_array_equal(out.mass, presets.mass)
    # Inertia turned with the segment: its eigenvalues are unchanged.
    straight = adjust_geometry(presets, straighten_legs=True)
    np.testing.assert_allclose(np.linalg.eigvalsh(out.inertia), np.linalg.eigvalsh(straight.inertia), atol=1e-12)
    report = {}
    adjust_geometry(presets, straighten_legs=True, hip_abduction=0.3, report=report)
    assert report["bodies"][3]["hip_abduction_deg"] == pytest.approx(0.3 * (_bmi(straight)[3] - 22.0), rel=1e-9)


def test_random_bodies_over_height_and_bmi():
    """``random_space="height_bmi"``: the resolved bodies' heights and BMIs (from their capsules) lie in the
    ranges asked for, both sexes alternate, and the range's corners are reached by a large draw."""
    from shapeverse_warp.body.select import random_specs

    specs = random_specs(400, seed=3, space="height_bmi", height=(1.55, 1.90), bmi=(16.0, 45.0))
    h = np.array([s["height"] for s in specs])
    b = np.array([s["mass"] / s["height"] ** 2 for s in specs])
    assert h.min() >= 1.55 and h.max() <= 1.90 and b.min() >= 16.0 - 1e-3 and b.max() <= 45.0 + 1e-3
    assert h.min() < 1.57 and h.max() > 1.88 and b.min() < 17.0 and b.max() > 44.0
    assert [s["gender"] for s in specs[:4]] == ["male", "female", "male", "female"]
    assert random_specs(5, seed=3, space="height_bmi") == specs[:5]
    with pytest.warns(Warning):  # BMI 45 lies beyond the fitted population: extrapolated, and said so
        bodies = resolve_bodies(specs[:12])
    low, high = _z_extent(bodies)
    np.testing.assert_allclose(high - low, h[:12], atol=0.02)
    np.testing.assert_allclose(bodies.mass.sum(axis=1), [s["mass"] for s in specs[:12]], rtol=1e-3)
