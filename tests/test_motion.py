"""Motion loaders: round trips for AMASS / BVH / DeepMimic on generated files, scipy as the Euler and
axis-angle oracle, the DeepMimic conversion checked against hand-derived poses, and clear errors."""

import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from shapeverse_warp.body import select, skeleton
from shapeverse_warp.errors import MotionFormatError
from shapeverse_warp.kernels.twins import math as rm
from shapeverse_warp.motion import MotionClip, detect_format, load_motion
from shapeverse_warp.motion.amass import write_amass
from shapeverse_warp.motion.bvh_write import write_bvh
from shapeverse_warp.motion.deepmimic import source_rest_directions, write_deepmimic


def _angle_error_deg(a, b):
    return np.degrees(rm.quat_angle(rm.quat_mul(a, rm.quat_conj(b))))


@pytest.fixture(scope="module")
def walk():
    return load_motion("walk")


@pytest.fixture(scope="module")
def base_offsets():
    return select.resolve_bodies(["base"]).joint_offset[0]


def _random_clip(rng, frames=6):
    rot = rm.quat_from_rotvec(rng.normal(scale=0.6, size=(frames, skeleton.BODY_COUNT, 3)))
    root = rng.normal(size=(frames, 3)) * 0.2 + np.array([0.0, 0.0, 0.9])
    return MotionClip("rand", 50.0, rot, root, loop=False).project_hinges()


# --- round trips ---------------------------------------------------------------------------------------

@pytest.mark.parametrize("width", [72, 156, 165])
def test_amass_round_trip(tmp_path, rng, width):
    clip = _random_clip(rng)
    clip.source_betas = rng.normal(size=10)
    clip.source_gender = "female"
    path = tmp_path / "subject_poses.npz"
    write_amass(clip, path, width=width)
    assert detect_format(path) == "amass"
    back = load_motion(path, forward="x")  # a random clip travels anywhere: keep the file's axes
    assert back.fps == 50.0 and back.source_gender == "female" and back.frame_count == clip.frame_count
    np.testing.assert_allclose(back.source_betas, clip.source_betas)
    assert _angle_error_deg(back.joint_rot, clip.joint_rot).max() < 1e-6
    np.testing.assert_allclose(back.root_pos, clip.root_pos, atol=1e-12)


def test_amass_axes_against_scipy(tmp_path):
    """SMPL's rest frame (Y up, facing +Z, left +X) to ours: a left-knee flexion about SMPL's +X (its
    lateral axis) is a rotation about our +Y; the root orient Rx(90°) (standard AMASS standing pose) makes a
    character upright facing world -Y."""
    poses = np.zeros((2, 72))
    poses[:, :3] = Rotation.from_euler("x", 90, degrees=True).as_rotvec()
    poses[:, 3 * 4:3 * 4 + 3] = [0.7, 0.0, 0.0]  # SMPL left knee
    path = tmp_path / "a.npz"
    np.savez(path, poses=poses, trans=np.zeros((2, 3)), mocap_framerate=np.array(120.0), gender=np.array(b"male"))
    clip = load_motion(path, forward="x")  # the file's own axes (by default it would be turned to face +X)
    knee = clip.joint_rot[0, skeleton.body_index("left_knee")]
    np.testing.assert_allclose(rm.quat_to_rotvec(knee), [0.0, 0.7, 0.0], atol=1e-12)
    root = clip.joint_rot[0, 0]
    np.testing.assert_allclose(rm.quat_rotate(root, [0.0, 0.0, 1.0]), [0.0, 0.0, 1.0], atol=1e-12)  # up
    np.testing.assert_allclose(rm.quat_rotate(root, [1.0, 0.0, 0.0]), [0.0, -1.0, 0.0], atol=1e-12)  # forward
    assert clip.source_gender == "male" and clip.fps == 120.0


@pytest.mark.parametrize("arms_down", [False, True])
def test_bvh_round_trip(tmp_path, rng, base_offsets, arms_down):
    clip = _random_clip(rng)
    path = tmp_path / "take.bvh"
    write_bvh(clip, path, base_offsets, rest_directions=source_rest_directions() if arms_down else None)
    assert detect_format(path) == "bvh"
    back = load_motion(path, up="z", forward="x")  # write_bvh writes our axes; a random pose tells neither
    assert back.fps == pytest.approx(50.0) and back.dropped_joints == []
    assert _angle_error_deg(back.joint_rot, clip.joint_rot).max() < 1e-3
    np.testing.assert_allclose(back.root_pos, clip.root_pos, atol=1e-5)


def test_deepmimic_round_trip(tmp_path, rng):
    # A DeepMimic file with random joint rotations: read -> write -> read gives the same clip and frames.
    frames = []
    for _ in range(5):
        f = [1 / 30, *rng.normal(size=3)]
        for count in (4, 4, 4, 4, 1, 4, 4, 1, 4, 1, 4, 4, 1):
            if count == 4:
                q = Rotation.random(random_state=rng.integers(1 << 30)).as_quat()
                f += [q[3], q[0], q[1], q[2]]
            else:
                f.append(float(rng.uniform(-1.5, 0.0)))
        frames.append(f)
    src = tmp_path / "clip.txt"
    src.write_text(json.dumps({"Loop": "wrap", "Frames": frames}))
    first = load_motion(src)
    out = tmp_path / "again.txt"
    write_deepmimic(first, out)
    second = load_motion(out)
    assert _angle_error_deg(second.joint_rot, first.joint_rot).max() < 1e-5
    np.testing.assert_allclose(second.root_pos, first.root_pos, atol=1e-8)
    back = np.array(json.loads(out.read_text())["Frames"])
    np.testing.assert_allclose(back[:, 1:4], np.array(frames)[:, 1:4], atol=1e-8)
    for start in (20, 29, 34, 43):  # hinges
        np.testing.assert_allclose(back[:, start], np.array(frames)[:, start], atol=1e-6)


def test_native_round_trip(tmp_path, walk):
    path = tmp_path / "walk_copy.npz"
    walk.to_npz(path)
    back = load_motion(path)
    assert detect_format(path) == "native" and back.cycle_yaw == walk.cycle_yaw and back.loop
    np.testing.assert_allclose(back.joint_rot, walk.joint_rot, atol=1e-6)


# --- conversions checked against hand-derived facts ------------------------------------------------------

def _dm_frame(**joints):
    """A humanoid3d frame at rest with some joints set: quaternions given as (w, x, y, z), hinges as floats."""
    layout = [("chest", 4), ("neck", 4), ("right_hip", 4), ("right_knee", 1), ("right_ankle", 4),
              ("right_shoulder", 4), ("right_elbow", 1), ("left_hip", 4), ("left_knee", 1), ("left_ankle", 4),
              ("left_shoulder", 4), ("left_elbow", 1)]
    f = [1 / 30, 0.0, 0.85, 0.0, 1.0, 0.0, 0.0, 0.0]
    for name, count in layout:
        f += list(joints.get(name, [1.0, 0.0, 0.0, 0.0] if count == 4 else [0.0]))
    return f


def test_deepmimic_conversion_poses(tmp_path):
    """Hand-derived: DeepMimic's rest (arms down) puts our upper arms along -Z; a knee value of -0.5 rad
    (DeepMimic flexion) is +0.5 rad about our +Y; a 90° chest rotation spreads 30° per spine body."""
    s = np.sqrt(0.5)
    # Chest: 90° about DeepMimic's +Y (up) -> our +Z.
    frame = _dm_frame(left_knee=[-0.5], chest=[s, 0.0, s, 0.0])
    path = tmp_path / "pose.txt"
    path.write_text(json.dumps({"Loop": "none", "Frames": [frame, frame]}))
    clip = load_motion(path)
    b = skeleton.body_index
    knee = clip.joint_rot[0, b("left_knee")]
    np.testing.assert_allclose(rm.quat_to_rotvec(knee), [0.0, 0.5, 0.0], atol=1e-9)
    for spine in ("spine1", "spine2", "spine3"):
        np.testing.assert_allclose(rm.quat_to_rotvec(clip.joint_rot[0, b(spine)]), [0.0, 0.0, np.pi / 6], atol=1e-9)
    # World direction of the left upper arm (T-pose +Y) at DeepMimic's rest: the chest turned by 90° about
    # +Z, then hanging down: -Z.
    g = clip.joint_rot[0, 0]
    for name in ("spine1", "spine2", "spine3", "left_collar", "left_shoulder"):
        g = rm.quat_mul(g, clip.joint_rot[0, b(name)])
    np.testing.assert_allclose(rm.quat_rotate(g, [0.0, 1.0, 0.0]), [0.0, 0.0, -1.0], atol=1e-9)
    np.testing.assert_allclose(clip.root_pos[0], [0.0, 0.0, 0.85])
    assert not clip.loop


def test_bvh_euler_orders_and_cmu_names_against_scipy(tmp_path, rng):
    """A CMU-named, Y-up, centimetre BVH with mixed channel orders: our knee's world rotation equals scipy's
    composition of the Euler channels, expressed in our axes (Y-up facing +Z -> Z-up facing +X)."""
    names = [("Hips", None, (0, 0, 0)), ("LeftUpLeg", 0, (10, -5, 0)), ("LeftLeg", 1, (0, -42, 0)),
             ("LeftFoot", 2, (0, -41, 0)), ("RightUpLeg", 0, (-10, -5, 0)), ("RightLeg", 4, (0, -42, 0)),
             ("RightFoot", 5, (0, -41, 0)), ("LowerBack", 0, (0, 5, 0)), ("Spine", 7, (0, 10, 0)),
             ("Neck", 8, (0, 30, 0)), ("Head", 9, (0, 10, 0))]
    orders = ["ZYX", "YXZ", "XZY", "ZXY", "YZX", "XYZ", "ZXY", "XYZ", "YXZ", "ZYX", "ZXY"]
    frames = 3
    rots = Rotation.random(frames * len(names), random_state=3)
    lines = ["HIERARCHY"]

    def emit(i, depth):
        name, _, off = names[i]
        pad = "  " * depth
        lines.append(f"{pad}{'ROOT' if i == 0 else 'JOINT'} {name}")
        lines.append(pad + "{")
        lines.append(f"{pad}  OFFSET {off[0]} {off[1]} {off[2]}")
        ch = " ".join(f"{a}rotation" for a in orders[i])
        lines.append(f"{pad}  CHANNELS {'6 Xposition Yposition Zposition ' if i == 0 else '3 '}{ch}")
        kids = [k for k, n in enumerate(names) if n[1] == i]
        for k in kids:
            emit(k, depth + 1)
        if not kids:
            lines.extend([f"{pad}  End Site", pad + "  {", f"{pad}    OFFSET 0 5 0", pad + "  }"])
        lines.append(pad + "}")

    emit(0, 0)
    order = []

    def walk(i):
        order.append(i)
        for k, n in enumerate(names):
            if n[1] == i:
                walk(k)

    walk(0)
    lines += ["MOTION", f"Frames: {frames}", "Frame Time: 0.0083333"]
    for f in range(frames):
        row = []
        for i in order:
            if i == 0:
                row += [1.0 + f, 90.0, 2.0]
            row += list(rots[f * len(names) + i].as_euler(orders[i], degrees=True))
        lines.append(" ".join(f"{v:.9f}" for v in row))
    path = tmp_path / "cmu.bvh"
    path.write_text("\n".join(lines) + "\n")
    clip = load_motion(path, up="y", forward="z")  # random poses: the motion tells no axes
    assert clip.fps == 120.0  # 1 / 0.0083333 = 120.0005, rounded
    # CMU's spine: LowerBack, Spine, Spine1 are spine1, spine2, spine3 (Spine is not dropped).
    assert clip.dropped_joints == [] and clip.metadata["rig"] == "cmu-motionbuilder"
    assert [clip.metadata["joint_map"][b] for b in ("spine1", "spine2")] == ["LowerBack", "Spine"]
    assert clip.source_leg_length == pytest.approx(0.83, abs=1e-6)  # cm -> m
    axes = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])  # rows: our x, y, z in BVH coords
    for f in range(frames):
        chain = rots[f * len(names) + 0] * rots[f * len(names) + 1] * rots[f * len(names) + 2]
        want = Rotation.from_matrix(axes @ chain.as_matrix() @ axes.T).as_quat()
        got = clip.joint_rot[f, 0]
        for name in ("left_hip", "left_knee"):
            got = rm.quat_mul(got, clip.joint_rot[f, skeleton.body_index(name)])
        assert _angle_error_deg(got, want) < 1e-4
        np.testing.assert_allclose(clip.root_pos[f], [0.02, 0.01 + 0.01 * f, 0.9], atol=1e-9)


def test_clip_helpers(walk):
    assert walk.project_hinges().joint_rot.shape == walk.joint_rot.shape
    lin, ang = walk.velocities()
    assert abs(lin[:, 0].mean() - walk.mean_speed()) < 0.05
    assert np.all(np.isfinite(ang))


# --- errors ----------------------------------------------------------------------------------------------

def _expect(path, *words):
    with pytest.raises(MotionFormatError) as info:
        load_motion(path)
    message = str(info.value)
    assert path.name in message, message
    for w in words:
        assert w in message, message
    return message


def _dm(tmp_path, frames, name="bad.txt", loop="wrap"):
    path = tmp_path / name
    path.write_text(json.dumps({"Loop": loop, "Frames": frames}))
    return path


def test_deepmimic_errors(tmp_path):
    good = _dm_frame()
    _expect(_dm(tmp_path, []), "Frames", "zero frames")
    _expect(_dm(tmp_path, [good[:40]]), "Frames[0]", "44")
    _expect(_dm(tmp_path, [good[:10] + ["abc"] + good[11:]]), "Frames[0][10]", "non-numeric")
    nan = list(good)
    nan[5] = float("nan")
    _expect(_dm(tmp_path, [nan]), "Frames", "not finite")
    long = list(good)
    long[4:8] = [2.0, 0.0, 0.0, 0.0]
    _expect(_dm(tmp_path, [long]), "root_rotation", "norm")
    path = tmp_path / "cut.txt"
    path.write_text(json.dumps({"Loop": "wrap", "Frames": [good, good]})[:200])
    _expect(path, "truncated")
    path = tmp_path / "nokey.json"
    path.write_text(json.dumps({"Loop": "wrap"}))
    _expect(path, "Frames", "missing key")


def test_amass_errors(tmp_path):
    def write(name, **arrays):
        path = tmp_path / name
        np.savez(path, **arrays)
        return path

    ok = {"trans": np.zeros((2, 3)), "mocap_framerate": np.array(30.0)}
    _expect(write("w.npz", poses=np.zeros((2, 70)), **ok), "poses", "width 70")
    _expect(write("z.npz", poses=np.zeros((0, 72)), trans=np.zeros((0, 3)), mocap_framerate=np.array(30.0)),
            "poses", "zero frames")
    bad = np.zeros((2, 72))
    bad[1, 7] = np.nan
    _expect(write("n.npz", poses=bad, **ok), "poses[1, 7]" if False else "poses[1", "not finite")
    _expect(write("t.npz", poses=np.zeros((2, 72)), mocap_framerate=np.array(30.0)), "trans", "missing key")
    _expect(write("r.npz", poses=np.zeros((2, 72)), trans=np.zeros((2, 3))), "mocap_framerate", "missing key")
    _expect(write("s.npz", poses=np.array([["a"] * 72] * 2), **ok), "poses", "non-numeric")
    path = write("cut.npz", poses=np.ones((50, 72)), **ok)
    path.write_bytes(path.read_bytes()[:300])
    _expect(path, "truncated")
    _expect(write("k.npz", foo=np.zeros(3)), "poses", "missing key")


def test_bvh_errors(tmp_path, rng, base_offsets):
    clip = _random_clip(rng, frames=3)
    good = tmp_path / "good.bvh"
    write_bvh(clip, good, base_offsets)
    text = good.read_text()

    def variant(name, new):
        path = tmp_path / name
        path.write_text(new)
        return path

    _expect(variant("cut.bvh", text[: len(text) - 40]), "truncated")
    _expect(variant("ch.bvh", text.replace("CHANNELS 3 Zrotation", "CHANNELS 4 Zrotation", 1)), "channel count")
    _expect(variant("nm.bvh", text.replace("Xrotation", "Wrotation", 1)), "unknown channel name 'Wrotation'")
    _expect(variant("zero.bvh", text.replace("Frames: 3", "Frames: 0")), "Frames", "zero frames")
    last = text.rstrip().rsplit(" ", 1)[0] + " abc\n"
    _expect(variant("nn.bvh", last), "non-numeric", "'abc'")
    _expect(variant("nan.bvh", text.rstrip().rsplit(" ", 1)[0] + " nan\n"), "not finite")
    renamed = text
    for name in ("left_hip", "right_hip"):
        renamed = renamed.replace(f"JOINT {name}", f"JOINT thing_{name[:2]}")
    _expect(variant("names.bvh", renamed), "unknown joint names", "left_hip")
    with pytest.raises(MotionFormatError, match="name_map.*unknown canonical body 'knee'"):
        load_motion(good, name_map={"left_knee": "knee"})


def test_unknown_files(tmp_path):
    with pytest.raises(MotionFormatError, match="no such motion file"):
        load_motion(tmp_path / "missing.bvh")
    path = tmp_path / "notes.bvh"
    path.write_text("hello")
    _expect(path, "unknown motion format")


def test_close_loop_removes_the_wrap_jump():
    """The embedded walk's last frame differs from its first (28° at the right shoulder); after
    close_loop the two are equal, the first frame is untouched, and the step across the wrap is no
    larger than the largest step inside the clip."""
    from shapeverse_warp.kernels.twins.math import quat_angle, quat_conj, quat_mul
    from shapeverse_warp.motion.loaders import load_motion

    clip = load_motion("walk")
    q = clip.joint_rot
    wrap_before = quat_angle(quat_mul(q[0], quat_conj(q[-1]))).max()
    assert np.degrees(wrap_before) > 10.0
    closed = clip.close_loop()
    c = closed.joint_rot
    np.testing.assert_allclose(quat_angle(quat_mul(c[0], quat_conj(c[-1]))), 0.0, atol=1e-6)
    np.testing.assert_allclose(c[0], q[0], atol=1e-12)
    inner = quat_angle(quat_mul(c[1:], quat_conj(c[:-1]))).max()
    across = quat_angle(quat_mul(c[1], quat_conj(c[-1]))).max()  # frame F-1 == frame 0, so F-1 -> 1
    assert across <= inner + 1e-9
    assert closed.root_pos[-1, 2] == pytest.approx(closed.root_pos[0, 2])
    # Forward progress per cycle is kept.
    assert closed.root_pos[-1, 0] - closed.root_pos[0, 0] == pytest.approx(clip.root_pos[-1, 0] - clip.root_pos[0, 0])
