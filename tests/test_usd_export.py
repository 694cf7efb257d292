"""USD export: the written stage, opened with pxr, against an independent scipy computation of the capsules.

There is no body model here: a small helper builds plausible capsule characters of varied sizes from the
skeleton's rest directions and hand-picked bone lengths, and a rollout of random poses (forward kinematics
with scipy rotations).
"""

import numpy as np
import pytest
from pxr import Gf, Usd, UsdGeom
from scipy.spatial.transform import Rotation

from shapeverse_warp.body.character import BodyBatch
from shapeverse_warp.body.skeleton import BODY_COUNT, BODY_NAMES, BODY_PARENTS, rest_directions
from shapeverse_warp.errors import ExportError
from shapeverse_warp.io import NullExporter, Rollout, UsdExporter
from shapeverse_warp.io.usd import sanitize_prim_names, write_usd
from shapeverse_warp.io.usd_read import open_stage, read_stage_summary, read_usd_capsules

# Bone length [m] from each body's joint along its rest direction, for a 1.75 m adult.
BONE_LENGTH = {
    "pelvis": 0.10, "left_hip": 0.42, "left_knee": 0.42, "left_ankle": 0.14, "left_toe": 0.06,
    "right_hip": 0.42, "right_knee": 0.42, "right_ankle": 0.14, "right_toe": 0.06,
    "spine1": 0.12, "spine2": 0.12, "spine3": 0.15, "neck": 0.10, "head": 0.20,
    "left_collar": 0.15, "left_shoulder": 0.28, "left_elbow": 0.25, "left_wrist": 0.08,
    "right_collar": 0.15, "right_shoulder": 0.28, "right_elbow": 0.25, "right_wrist": 0.08,
}  # fmt: skip
RADIUS = {
    "pelvis": 0.11, "left_hip": 0.075, "left_knee": 0.055, "left_ankle": 0.045, "left_toe": 0.035,
    "right_hip": 0.075, "right_knee": 0.055, "right_ankle": 0.045, "right_toe": 0.035,
    "spine1": 0.10, "spine2": 0.10, "spine3": 0.11, "neck": 0.05, "head": 0.09,
    "left_collar": 0.05, "left_shoulder": 0.045, "left_elbow": 0.04, "left_wrist": 0.035,
    "right_collar": 0.05, "right_shoulder": 0.045, "right_elbow": 0.04, "right_wrist": 0.035,
}  # fmt: skip
# Lateral attachment of hips and collars to their parents [m].
LATERAL = {"left_hip": 0.09, "right_hip": -0.09, "left_collar": 0.05, "right_collar": -0.05}


def make_bodies(count, rng):
    """``count`` capsule characters, stature scale in [0.85, 1.2], girth scale in [0.8, 1.5]."""
    rest = rest_directions().astype(np.float64)
    stature = rng.uniform(0.85, 1.2, count)
    girth = rng.uniform(0.8, 1.5, count)
    lengths = np.array([BONE_LENGTH[n] for n in BODY_NAMES])[None] * stature[:, None]
    radius = np.array([RADIUS[n] for n in BODY_NAMES])[None] * girth[:, None] * np.sqrt(stature)[:, None]
    offset = np.zeros((count, BODY_COUNT, 3))
    for b, name in enumerate(BODY_NAMES):
        p = BODY_PARENTS[b]
        if p < 0:
            continue
        offset[:, b] = rest[p] * lengths[:, p, None]
        if name in LATERAL:
            offset[:, b] = rest[p] * 0.5 * lengths[:, p, None]
            offset[:, b, 1] += LATERAL[name] * girth
    axis = np.broadcast_to(rest, (count, BODY_COUNT, 3)).copy()
    # Feet pitched down a little: exercises capsules whose axis is not a principal axis.
    for name in ("left_ankle", "right_ankle"):
        axis[:, BODY_NAMES.index(name)] = np.array([1.0, 0.0, -0.35]) / np.hypot(1.0, 0.35)
    center = axis * 0.5 * lengths[..., None]
    half = np.maximum(0.5 * lengths - 0.5 * radius, 0.01)
    mass = 1000.0 * (np.pi * radius**2 * 2 * half + 4 / 3 * np.pi * radius**3)
    leg = (lengths[:, 1] + lengths[:, 2]) + radius[:, 3]
    offset[:, 0, 2] = leg
    inertia = np.zeros((count, BODY_COUNT, 3, 3))
    inertia[...] = np.eye(3) * (0.4 * mass * radius**2)[..., None, None]
    return BodyBatch(
        betas=np.stack((np.log(stature) * 10, girth - 1.0, rng.normal(size=count)), axis=1).astype(
            np.float32
        ),
        gender=[("male", "female", "neutral")[i % 3] for i in range(count)],
        joint_offset=offset,
        capsule_center=center,
        capsule_axis=axis,
        capsule_half_length=half,
        capsule_radius=radius,
        mass=mass,
        com=center.copy(),
        inertia=inertia,
        names=[f"size {i}" for i in range(count - 1)] + ["size 0"],  # a repeat: prim names must be unique
    )


def forward_kinematics(bodies, local_rot, root_pos):
    """World body positions (T, N, B, 3) and quaternions x, y, z, w (T, N, B, 4) from local rotations.

    local_rot: scipy Rotation of shape (T * N * B,) in (T, N, B) order; root_pos: (T, N, 3).
    """
    frame_count, count = root_pos.shape[:2]
    local = local_rot.as_quat().reshape(frame_count, count, BODY_COUNT, 4)
    world_q = np.zeros_like(local)
    pos = np.zeros((frame_count, count, BODY_COUNT, 3))
    for b in range(BODY_COUNT):
        p = BODY_PARENTS[b]
        if p < 0:
            world_q[:, :, b] = local[:, :, b]
            pos[:, :, b] = root_pos
            continue
        parent = Rotation.from_quat(world_q[:, :, p].reshape(-1, 4))
        child = parent * Rotation.from_quat(local[:, :, b].reshape(-1, 4))
        world_q[:, :, b] = child.as_quat().reshape(frame_count, count, 4)
        offset = np.broadcast_to(bodies.joint_offset[:, b], (frame_count, count, 3)).reshape(-1, 3)
        pos[:, :, b] = pos[:, :, p] + parent.apply(offset).reshape(frame_count, count, 3)
    return pos, world_q


def make_rollout(count=3, frame_count=20, seed=7, reference=True):
    rng = np.random.default_rng(seed)
    bodies = make_bodies(count, rng)
    rotvec = rng.normal(scale=0.35, size=(frame_count, count, BODY_COUNT, 3))
    rotvec[:, :, 0] *= 0.3
    t = np.arange(frame_count) / 30.0
    root = np.zeros((frame_count, count, 3))
    root[..., 0] = 1.2 * t[:, None] + rng.normal(scale=0.1, size=count)
    root[..., 1] = rng.normal(scale=0.05, size=(frame_count, count))
    root[..., 2] = bodies.joint_offset[None, :, 0, 2] + 0.02 * np.sin(8 * t)[:, None]
    pos, quat = forward_kinematics(bodies, Rotation.from_rotvec(rotvec.reshape(-1, 3)), root)
    ref_pos = ref_quat = None
    if reference:
        ref_rot = Rotation.from_rotvec(0.5 * rotvec.reshape(-1, 3))
        ref_pos, ref_quat = forward_kinematics(bodies, ref_rot, root + (0.05, 0.0, 0.0))
    rewards = {
        "pose": rng.uniform(0.2, 1.0, (frame_count, count)),
        "energy": rng.uniform(0.0, 1.0, (frame_count, count)),
    }
    return Rollout(
        fps=30.0,
        bodies=bodies,
        body_pos=pos,
        body_quat=quat,
        clip_name="walk",
        theta=rng.uniform(0.0, 0.6, count).astype(np.float32),
        reference_pos=ref_pos,
        reference_quat=ref_quat,
        reward_terms=rewards,
    )


def expected_endpoints(rollout, frame, character, body, source="sim"):
    """Capsule cylinder endpoints in the world, from body pose and capsule params, with scipy."""
    pos = rollout.body_pos if source == "sim" else rollout.reference_pos
    quat = rollout.body_quat if source == "sim" else rollout.reference_quat
    bodies = rollout.bodies
    rot = Rotation.from_quat(quat[frame, character, body])
    axis = bodies.capsule_axis[character, body] / np.linalg.norm(bodies.capsule_axis[character, body])
    half = bodies.capsule_half_length[character, body]
    center = bodies.capsule_center[character, body]
    local = np.stack((center - half * axis, center + half * axis))
    return pos[frame, character, body] + rot.apply(local)


AXIS_VECTOR = {"X": (1.0, 0.0, 0.0), "Y": (0.0, 1.0, 0.0), "Z": (0.0, 0.0, 1.0)}


@pytest.fixture(scope="module")
def rollout():
    return make_rollout()


@pytest.mark.parametrize("suffix", [".usda", ".usdc", ".usd"])
def test_stage_layout_and_capsules(tmp_path, rollout, suffix):
    path = write_usd(rollout, tmp_path / "nested" / f"out{suffix}", progress=False)
    assert path.is_file()
    assert [p.name for p in path.parent.iterdir()] == [path.name]  # no temp file left behind
    header = path.read_bytes()[:8]
    assert header.startswith(b"#usda") == (suffix == ".usda")
    assert header.startswith(b"PXR-USDC") == (suffix != ".usda")

    stage = open_stage(path)
    assert UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.z
    assert UsdGeom.GetStageMetersPerUnit(stage) == 1.0
    assert stage.GetTimeCodesPerSecond() == 30.0 and stage.GetFramesPerSecond() == 30.0
    assert stage.GetStartTimeCode() == 0.0 and stage.GetEndTimeCode() == rollout.frame_count - 1
    assert stage.GetDefaultPrim().GetPath() == "/World"

    count = rollout.character_count
    capsules = [p for p in stage.Traverse() if p.IsA(UsdGeom.Capsule)]
    assert len(capsules) == 2 * count * BODY_COUNT  # characters and ghosts
    # World, Ground, Light, Characters, Ghosts, then per character and ghost an Xform and its capsules.
    assert len(list(stage.Traverse())) == 5 + 2 * count * (1 + BODY_COUNT)
    names = [p.GetName() for p in stage.GetPrimAtPath("/World/Characters").GetChildren()]
    assert names == ["size_0", "size_1", "size_0_2"]
    assert stage.GetPrimAtPath("/World/Ground").IsA(UsdGeom.Mesh)

    bodies = rollout.bodies
    for n, name in enumerate(names):
        for b, body in enumerate(BODY_NAMES):
            capsule = UsdGeom.Capsule(stage.GetPrimAtPath(f"/World/Characters/{name}/{body}"))
            assert capsule, body
            assert capsule.GetRadiusAttr().Get() == pytest.approx(bodies.capsule_radius[n, b], rel=1e-12)
            assert capsule.GetHeightAttr().Get() == pytest.approx(
                2 * bodies.capsule_half_length[n, b], rel=1e-12
            )
            ops = capsule.GetOrderedXformOps()
            assert [len(op.GetTimeSamples()) for op in ops] == [rollout.frame_count] * 2
            # Capsule axis: the principal axis where the body's capsule axis is one, else Z.
            axis = bodies.capsule_axis[n, b]
            if np.max(np.abs(axis)) > 1 - 1e-6:
                assert np.abs(AXIS_VECTOR[capsule.GetAxisAttr().Get()]) @ np.abs(axis) == pytest.approx(1.0)


@pytest.mark.parametrize("suffix", [".usda", ".usdc"])
def test_sampled_transforms_equal_simulation(tmp_path, rollout, suffix):
    spacing = 1.7
    path = write_usd(rollout, tmp_path / f"out{suffix}", character_spacing_m=spacing, progress=False)
    stage = open_stage(path)
    names = sanitize_prim_names(rollout.bodies.names)
    checked = 0
    for frame in (0, 7, rollout.frame_count - 1):
        for n, name in enumerate(names):
            for root, source in (("Characters", "sim"), ("Ghosts", "ref")):
                for b, body in enumerate(BODY_NAMES):
                    prim = stage.GetPrimAtPath(f"/World/{root}/{name}/{body}")
                    capsule = UsdGeom.Capsule(prim)
                    world = UsdGeom.Xformable(prim).ComputeLocalToWorldTransform(Usd.TimeCode(frame))
                    axis = np.array(AXIS_VECTOR[capsule.GetAxisAttr().Get()])
                    half = 0.5 * capsule.GetHeightAttr().Get()
                    got = np.array([world.Transform(Gf.Vec3d(*(s * half * axis))) for s in (-1.0, 1.0)])
                    got -= (0.0, n * spacing, 0.0)  # the documented display offset
                    want = expected_endpoints(rollout, frame, n, b, source)
                    # Endpoints are unordered for a symmetric capsule; the axis sign may flip.
                    if np.linalg.norm(got - want) > np.linalg.norm(got[::-1] - want):
                        got = got[::-1]
                    np.testing.assert_allclose(got, want, atol=2e-6)
                    checked += 1
    assert checked == 3 * len(names) * 2 * BODY_COUNT


def test_metadata_and_reward_samples(tmp_path, rollout):
    path = write_usd(
        rollout,
        tmp_path / "meta.usda",
        metadata={"checkpoint": "run7/model.pt", "seeds": [1, 2]},
        progress=False,
    )
    stage = open_stage(path)
    layer_data = stage.GetRootLayer().customLayerData["shapeverse"]
    assert layer_data["checkpoint"] == "run7/model.pt" and list(layer_data["seeds"]) == [1, 2]
    assert list(layer_data["character_names"]) == ["size_0", "size_1", "size_0_2"]
    bodies = rollout.bodies
    heights = bodies.height()
    for n, name in enumerate(sanitize_prim_names(bodies.names)):
        prim = stage.GetPrimAtPath(f"/World/Characters/{name}")
        get = lambda key, prim=prim: prim.GetAttribute(f"shapeverse:{key}").Get()  # noqa: E731
        np.testing.assert_allclose(np.array(get("betas")), bodies.betas[n], rtol=1e-6)
        mass = bodies.mass[n].sum()
        assert get("mass_kg") == pytest.approx(mass, rel=1e-6)
        assert get("height_m") == pytest.approx(heights[n], rel=1e-6)
        assert get("bmi") == pytest.approx(mass / heights[n] ** 2, rel=1e-6)
        assert get("theta") == pytest.approx(rollout.theta[n], rel=1e-6)
        assert get("name") == bodies.names[n]
        assert get("clip") == "walk"
        assert get("gender") == bodies.gender[n]
        assert tuple(get("display_offset_m")) == (0.0, 1.5 * n, 0.0)
        for term, values in rollout.reward_terms.items():
            attr = prim.GetAttribute(f"shapeverse:reward:{term}")
            assert attr.GetTimeSamples() == [float(t) for t in range(rollout.frame_count)]
            got = np.array([attr.Get(t) for t in range(rollout.frame_count)])
            np.testing.assert_allclose(got, values[:, n], rtol=1e-6)
    for prim in stage.GetPrimAtPath("/World/Ghosts").GetChildren():
        for capsule in prim.GetChildren():
            assert list(UsdGeom.Capsule(capsule).GetDisplayOpacityAttr().Get()) == [pytest.approx(0.3)]


def test_summary_reader_matches_rollout(tmp_path, rollout):
    path = write_usd(rollout, tmp_path / "s.usdc", ghost=False, progress=False)
    summary = read_stage_summary(path, frames=[3])
    assert summary["up_axis"] == "Z" and summary["meters_per_unit"] == 1.0
    assert summary["end_time_code"] == rollout.frame_count - 1 and summary["ghosts"] == []
    assert summary["prim_count"] == 4 + rollout.character_count * (1 + BODY_COUNT)
    segments = read_usd_capsules(path, [3, 11])
    for f, frame in enumerate((3, 11)):
        for n in range(rollout.character_count):
            for b in (0, 3, 16):
                want = expected_endpoints(rollout, frame, n, b)
                got = segments.endpoints[f, n, b]
                if np.linalg.norm(got - want) > np.linalg.norm(got[::-1] - want):
                    got = got[::-1]
                np.testing.assert_allclose(got, want, atol=2e-6)
    np.testing.assert_allclose(segments.radius, rollout.bodies.capsule_radius, rtol=1e-12)


def _poisoned(rollout, field, index, value=np.nan):
    array = getattr(rollout, field).copy()
    array[index] = value
    kwargs = {
        k: getattr(rollout, k) for k in ("fps", "bodies", "body_pos", "body_quat", "clip_name", "theta")
    }
    kwargs[field] = array
    return Rollout(**kwargs)


def test_bad_rollout_writes_nothing(tmp_path, rollout):
    target = tmp_path / "out" / "bad.usdc"
    with pytest.raises(ValueError, match=r"body_pos\[4, 1, 7, 2\]"):
        write_usd(_poisoned(rollout, "body_pos", (4, 1, 7, 2)), target, progress=False)
    assert not target.parent.exists() or list(target.parent.iterdir()) == []
    with pytest.raises(ExportError, match="zero quaternion"):
        write_usd(_poisoned(rollout, "body_quat", (2, 0, 5), 0.0), target, progress=False)
    with pytest.raises(ExportError, match="extension"):
        write_usd(rollout, tmp_path / "out.abc", progress=False)
    # An existing file is left untouched by a failed export.
    good = write_usd(rollout, tmp_path / "keep.usda", progress=False)
    before = good.read_bytes()
    with pytest.raises(ExportError):
        write_usd(_poisoned(rollout, "body_pos", (0, 0, 0, 0), np.inf), good, progress=False)
    assert good.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["keep.usda"]


def test_unwritable_destination(tmp_path, rollout):
    blocker = tmp_path / "a_file"
    blocker.write_text("not a folder")
    with pytest.raises(ExportError, match="a_file"):
        write_usd(rollout, blocker / "sub" / "out.usda", progress=False)


def test_exporters(tmp_path, rollout):
    null = NullExporter()
    null.begin(rollout.bodies, rollout.fps, "walk", rollout.theta)
    null.record(rollout.body_pos[0], rollout.body_quat[0], {"pose": rollout.reward_terms["pose"][0]})
    assert null.end() is None

    exporter = UsdExporter(tmp_path / "exp.usda", preview_png=tmp_path / "exp.png", progress=False)
    exporter.begin(rollout.bodies, rollout.fps, "walk", rollout.theta)
    for t in range(rollout.frame_count):
        terms = {k: v[t] for k, v in rollout.reward_terms.items()}
        exporter.record(rollout.body_pos[t], rollout.body_quat[t], terms, rollout.reference_pos[t],
                        rollout.reference_quat[t])  # fmt: skip
    assert exporter.frame_count == rollout.frame_count
    written = exporter.end()
    assert written == tmp_path / "exp.usda" and (tmp_path / "exp.png").is_file()
    summary = read_stage_summary(written, frames=[5])
    assert len(summary["characters"]) == len(summary["ghosts"]) == rollout.character_count
    np.testing.assert_allclose(
        summary["characters"][1]["reward_terms"]["energy"], rollout.reward_terms["energy"][:, 1], rtol=1e-6
    )
    m = summary["characters"][2]["transforms"][5][9]  # spine1 capsule frame, column-vector convention
    want = expected_endpoints(rollout, 5, 2, 9).mean(axis=0)
    np.testing.assert_allclose(m[:3, 3], want, atol=2e-6)


def test_usd_exporter_takes_warp_arrays(tmp_path, rollout, device):
    import warp as wp

    exporter = UsdExporter(tmp_path / "w.usdc", progress=False, ghost=False)
    with pytest.raises(ExportError, match="before begin"):
        exporter.record(rollout.body_pos[0], rollout.body_quat[0])
    exporter.begin(rollout.bodies, rollout.fps, "run")
    for t in (0, 9):
        exporter.record(
            wp.array(rollout.body_pos[t], dtype=wp.vec3d), wp.array(rollout.body_quat[t], dtype=wp.vec4d)
        )
    summary = read_stage_summary(exporter.end(), frames=[1])
    assert summary["end_time_code"] == 1.0
    assert summary["characters"][0]["metadata"]["clip"] == "run"
    m = summary["characters"][1]["transforms"][1][13]  # head capsule at the second recorded frame (t = 9)
    np.testing.assert_allclose(m[:3, 3], expected_endpoints(rollout, 9, 1, 13).mean(axis=0), atol=2e-6)
