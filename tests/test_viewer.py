"""The browser viewer's data and files: stage reading against scipy, body frames and joint offsets rebuilt
from the stage against the rollout that wrote it, capsule meshes against closed forms and trimesh, the
HTML export's embedded recording decoded, and the command line's errors."""

import base64
import re

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from test_usd_export import expected_endpoints, make_rollout

from shapeverse_warp.body.skeleton import BODY_COUNT, BODY_PARENTS, body_index
from shapeverse_warp.cli import main
from shapeverse_warp.errors import ExportError
from shapeverse_warp.io.usd import write_usd
from shapeverse_warp.io.usd_read import find_stage
from shapeverse_warp.viewer.app import body_rows, capsule_mesh, export_frames, gait_curves, label_text
from shapeverse_warp.viewer.data import body_rollout, from_rollout, load_stage

FRAMES = 24


@pytest.fixture(scope="module")
def rollout():
    r = make_rollout(count=3, frame_count=FRAMES, seed=11)
    done = np.zeros((FRAMES, 3), dtype=bool)
    done[9:, 1] = True  # character 1 terminates at frame 9
    r.done = done
    return r


@pytest.fixture(scope="module")
def stage(tmp_path_factory, rollout):
    return write_usd(rollout, tmp_path_factory.mktemp("stage") / "rollout.usdc", progress=False)


@pytest.fixture(scope="module")
def data(stage):
    return load_stage(stage)


def _same_segment(a, b):
    """Largest distance between two capsule segments, ends compared unordered (a capsule is symmetric)."""
    return np.minimum(np.abs(a - b).max(axis=-1).max(axis=-1), np.abs(a[..., ::-1, :] - b).max(axis=-1).max(axis=-1))


def test_stage_capsules_equal_scipy(rollout, data):
    assert data.frame_count == FRAMES and data.character_count == 3 and data.fps == 30.0
    ends = data.capsule_endpoints()
    ghost = data.capsule_endpoints(ghost=True)
    for frame in (0, 7, FRAMES - 1):
        for n in range(3):
            for b in (0, body_index("left_ankle"), body_index("right_wrist")):
                want = expected_endpoints(rollout, frame, n, b)
                assert _same_segment(ends[frame, n, b], want) < 2e-6
                want = expected_endpoints(rollout, frame, n, b, source="ref")
                assert _same_segment(ghost[frame, n, b], want) < 2e-6
    np.testing.assert_allclose(data.capsule_radius, rollout.bodies.capsule_radius, rtol=1e-6)
    np.testing.assert_allclose(data.display_offset[:, 1], [0.0, 1.5, 3.0])
    assert data.names == list(rollout.bodies.names)
    assert data.termination_frame.tolist() == [-1, 9, -1] and data.done_recorded
    np.testing.assert_allclose(data.reward_terms["pose"], rollout.reward_terms["pose"], rtol=1e-6)
    # The same data straight from the rollout.
    direct = from_rollout(rollout)
    assert np.abs(direct.capsule_endpoints() - ends).max() < 2e-6
    assert direct.termination_frame.tolist() == [-1, 9, -1]


def test_body_frames_and_rebuilt_bodies(rollout, data):
    pos, quat = data.body_frames()
    np.testing.assert_allclose(pos, rollout.body_pos, atol=2e-6)
    # Rotations equal up to the quaternion's sign: compare matrices with scipy.
    got = Rotation.from_quat(quat.reshape(-1, 4)).as_matrix()
    want = Rotation.from_quat(rollout.body_quat.reshape(-1, 4)).as_matrix()
    assert np.abs(got - want).max() < 2e-6
    rebuilt = body_rollout(data)
    bodies = rollout.bodies
    np.testing.assert_allclose(rebuilt.bodies.joint_offset[:, 1:], bodies.joint_offset[:, 1:], atol=2e-6)
    axis = bodies.capsule_axis / np.linalg.norm(bodies.capsule_axis, axis=-1, keepdims=True)
    # Capsule axes are equal up to sign (a capsule is symmetric).
    dots = np.abs(np.einsum("nbi,nbi->nb", rebuilt.bodies.capsule_axis, axis))
    np.testing.assert_allclose(dots, 1.0, atol=1e-6)
    np.testing.assert_allclose(rebuilt.bodies.mass, bodies.mass, rtol=1e-6)
    # Standing pelvis height by its definition, computed here by hand from the original body: rest pose
    # (joint offsets summed along the chain, identity rotations), lowest capsule point on z = 0.
    rest = np.zeros((3, BODY_COUNT, 3))
    for b in range(BODY_COUNT):
        p = BODY_PARENTS[b]
        rest[:, b] = 0.0 if p < 0 else rest[:, p] + bodies.joint_offset[:, b]
    center_z = rest[..., 2] + bodies.capsule_center[..., 2]
    lowest = (center_z - np.abs(axis[..., 2]) * bodies.capsule_half_length - bodies.capsule_radius).min(axis=1)
    np.testing.assert_allclose(rebuilt.bodies.joint_offset[:, 0, 2], -lowest, atol=2e-6)
    # The stage's own heights are met by the rebuilt bodies.
    np.testing.assert_allclose(rebuilt.bodies.height(), [m["height_m"] for m in data.metadata], atol=2e-5)
    assert rebuilt.done[:, 1].tolist() == [False] * 9 + [True] * (FRAMES - 9)
    assert not rebuilt.done[:, [0, 2]].any()


def test_gait_curves_knee_equals_hand_computed(rollout, data):
    curves = gait_curves(data)
    assert len(curves) == 3
    hip, knee, ankle = (body_index(f"left_{b}") for b in ("hip", "knee", "ankle"))
    for n in range(3):
        thigh = rollout.body_pos[:, n, knee] - rollout.body_pos[:, n, hip]
        shank = rollout.body_pos[:, n, ankle] - rollout.body_pos[:, n, knee]
        cos = np.einsum("ti,ti->t", thigh, shank) / np.linalg.norm(thigh, axis=1) / np.linalg.norm(shank, axis=1)
        angle = np.degrees(np.arccos(np.clip(cos, -1, 1)))
        np.testing.assert_allclose(np.abs(curves[n]["knee_deg"]), angle, atol=1e-3)
        ref_thigh = rollout.reference_pos[:, n, knee] - rollout.reference_pos[:, n, hip]
        ref_shank = rollout.reference_pos[:, n, ankle] - rollout.reference_pos[:, n, knee]
        cos = np.einsum("ti,ti->t", ref_thigh, ref_shank) / np.linalg.norm(ref_thigh, axis=1) / np.linalg.norm(
            ref_shank, axis=1)
        np.testing.assert_allclose(np.abs(curves[n]["reference_knee_deg"]), np.degrees(np.arccos(np.clip(cos, -1, 1))),
                                   atol=1e-3)
        np.testing.assert_allclose(curves[n]["time_s"][-1], (FRAMES - 1) / 30.0)


def test_body_rows_and_labels(rollout, data):
    rows = body_rows(data)
    height = rollout.bodies.height()
    mass = rollout.bodies.total_mass
    for n, row in enumerate(rows):
        assert row["name"] == rollout.bodies.names[n]
        assert row["height_m"] == pytest.approx(height[n], rel=1e-6)
        assert row["mass_kg"] == pytest.approx(mass[n], rel=1e-6)
        assert row["bmi"] == pytest.approx(mass[n] / height[n] ** 2, rel=1e-5)
        assert row["theta"] == pytest.approx(float(rollout.theta[n]), abs=1e-6)
    assert rows[1]["terminated_s"] == pytest.approx(9 / 30.0)
    assert rows[0]["terminated_s"] is None
    assert f"{height[2]:.2f} m" in label_text(data, 2) and f"{mass[2]:.1f} kg" in label_text(data, 2)


@pytest.mark.parametrize("radius,height,axis", [(0.05, 0.3, "Z"), (0.11, 0.0, "X"), (0.04, 0.2, "Y")])
def test_capsule_mesh(radius, height, axis):
    trimesh = pytest.importorskip("trimesh")
    vertices, faces = capsule_mesh(radius, height, axis)
    direction = np.array([{"X": (1, 0, 0), "Y": (0, 1, 0), "Z": (0, 0, 1)}[axis]], dtype=np.float64)[0]
    # Every vertex lies on the capsule surface: distance r from the axis segment.
    v = vertices.astype(np.float64)
    s = np.clip(v @ direction, -0.5 * height, 0.5 * height)
    np.testing.assert_allclose(np.linalg.norm(v - s[:, None] * direction, axis=1), radius, rtol=1e-5)
    mesh = trimesh.Trimesh(v, faces, process=False)
    assert mesh.is_watertight and mesh.is_winding_consistent
    # Outward normals: a positive volume, close to the capsule's (the polyhedron is inscribed, so smaller).
    exact = np.pi * radius**2 * height + 4.0 / 3.0 * np.pi * radius**3
    assert 0.9 * exact < mesh.volume < exact


def test_find_stage(tmp_path, stage):
    run = tmp_path / "run"
    (run / "evaluation").mkdir(parents=True)
    (run / "evaluation" / "rollout.usdc").write_bytes(stage.read_bytes())
    assert find_stage(run) == run / "evaluation" / "rollout.usdc"
    assert find_stage(run / "evaluation") == run / "evaluation" / "rollout.usdc"
    with pytest.raises(ExportError, match="no such file"):
        find_stage(tmp_path / "missing")
    (tmp_path / "notes.txt").write_text("x")
    with pytest.raises(ExportError, match=r"notes\.txt: not a USD stage"):
        find_stage(tmp_path / "notes.txt")
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(ExportError, match="empty: no USD stage"):
        find_stage(empty)
    two = tmp_path / "two"
    two.mkdir()
    for name in ("a.usdc", "b.usda"):
        (two / name).write_bytes(b"")
    with pytest.raises(ExportError, match="2 USD stages"):
        find_stage(two)


def test_load_stage_refuses_other_files(tmp_path):
    from pxr import Usd, UsdGeom

    other = tmp_path / "sphere.usda"
    stage = Usd.Stage.CreateNew(str(other))
    UsdGeom.Sphere.Define(stage, "/World/Ball")
    stage.Save()
    with pytest.raises(ExportError, match=r"sphere\.usda: no characters under /World/Characters"):
        load_stage(other)
    junk = tmp_path / "junk.usdc"
    junk.write_bytes(b"not a crate file at all")
    with pytest.raises(ExportError, match=r"junk\.usdc: cannot open as a USD stage"):
        load_stage(junk)


def _embedded_recording(html: str) -> dict:
    """Decode the scene recording the HTML carries: base64, then an 8-byte size and one zstd frame holding an
    8-byte msgpack length, the msgpack payload and binary buffers (viser's .viser format)."""
    import msgspec
    import zstandard

    payload = re.search(r'window\.__VISER_EMBED_DATA__="([^"]+)"', html).group(1)
    raw = base64.b64decode(payload)
    inner = zstandard.ZstdDecompressor().decompress(raw[8:], max_output_size=int.from_bytes(raw[:8], "little"))
    length = int.from_bytes(inner[:8], "little")
    return msgspec.msgpack.decode(inner[8 : 8 + length])


def test_export_html(tmp_path, stage, data):
    pytest.importorskip("viser")
    out = tmp_path / "out" / "walk.html"
    assert main(["view", str(stage), "--export", str(out), "--fps", "15"]) == 0
    assert [p.name for p in out.parent.iterdir()] == ["walk.html"]
    html = out.read_text()
    assert "<html" in html.lower()
    recording = _embedded_recording(html)
    frames = export_frames(data, 15.0)
    assert frames.tolist() == list(range(0, FRAMES, 2))
    assert recording["durationSeconds"] == pytest.approx(len(frames) * 2 / 30.0)
    names = {m[1].get("name") for m in recording["messages"] if isinstance(m[1], dict)}
    prim = data.prim_names[2]
    assert f"/bodies/{prim}/b{BODY_COUNT - 1:02d}" in names and f"/ghosts/{prim}/b00" in names
    # The last pose sent for a capsule is the stage's at the last exported frame (positions are
    # relative to the character's frame, which carries the display offset).
    last = {}
    for _, message in recording["messages"]:
        props = message.get("props") or {}
        if message.get("name") == f"/bodies/{prim}/b00" and "position" in props:
            last = props
        if message.get("type") == "SetPositionMessage" and message.get("name") == f"/bodies/{prim}/b00":
            last = message
    assert last, "no pose recorded for the pelvis capsule"
    np.testing.assert_allclose(last["position"], data.capsule_pos[frames[-1], 2, 0], atol=1e-5)
    out_no_ghost = tmp_path / "noghost.html"
    assert main(["view", str(stage), "--export", str(out_no_ghost), "--no-ghosts"]) == 0
    names = {m[1].get("name") for m in _embedded_recording(out_no_ghost.read_text())["messages"]}
    assert not any(str(n).startswith("/ghosts") for n in names)


def test_view_bad_inputs(tmp_path, capsys):
    out = tmp_path / "x.html"
    assert main(["view", str(tmp_path / "missing.usdc"), "--export", str(out)]) == 2
    assert "missing.usdc: no such file" in capsys.readouterr().err
    (tmp_path / "walk.npz").write_bytes(b"x")
    assert main(["view", str(tmp_path / "walk.npz"), "--export", str(out)]) == 2
    assert "walk.npz: not a USD stage" in capsys.readouterr().err
    junk = tmp_path / "junk.usdc"
    junk.write_bytes(b"garbage")
    assert main(["view", str(junk), "--export", str(out)]) == 2
    assert "junk.usdc: cannot open" in capsys.readouterr().err
    assert not out.exists() and sorted(p.name for p in tmp_path.iterdir()) == ["junk.usdc", "walk.npz"]


def test_view_export_refuses_overwriting_the_stage(stage, capsys):
    before = stage.read_bytes()
    assert main(["view", str(stage), "--export", str(stage)]) == 2
    assert "--export" in capsys.readouterr().err
    assert stage.read_bytes() == before
