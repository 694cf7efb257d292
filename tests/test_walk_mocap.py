"""The embedded CMU walk ``walk_mocap``: the file and its provenance, loading by name, the extraction script,
an independent forward kinematics of the BVH file (scipy) against the retargeted clip and the gait analysis,
an env over the library [walk, walk_mocap], and the report's "mocap adult walk" column.

The oracle FK below is written from the BVH convention alone (``R = R_1 R_2 R_3`` in listed channel order,
child position = parent position + parent rotation · OFFSET); it shares no code with
``shapeverse_warp.motion.bvh``.
"""

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from shapeverse_warp.analysis import norms
from shapeverse_warp.analysis.foot_contact import contact_from_height
from shapeverse_warp.analysis.reference_walk import MOCAP_WALK, clip_gait, clip_rollout
from shapeverse_warp.body.skeleton import body_index
from shapeverse_warp.motion.loaders import EMBEDDED, embedded_path, load_motion

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "shapeverse_warp" / "motion" / "data"
CMU_UNIT = 0.056444  # metres per CMU unit (1/0.45 inch)


def _read_bvh(path):
    """(joints [{name, parent, offset, channels, start}], frame count, frame time, values (F, C))."""
    head, motion = Path(path).read_text().split("MOTION")
    tokens = head.split()
    joints, stack, channels, i = [], [], 0, 0
    while i < len(tokens):
        tok = tokens[i]
        if tok in ("ROOT", "JOINT", "End"):
            name = tokens[i + 1] if tok != "End" else joints[stack[-1]]["name"] + "_end"
            joints.append({"name": name, "parent": stack[-1] if stack else -1, "channels": [], "start": 0})
            i += 2
        elif tok == "{":
            stack.append(len(joints) - 1)
            i += 1
        elif tok == "}":
            stack.pop()
            i += 1
        elif tok == "OFFSET":
            joints[stack[-1]]["offset"] = np.array([float(x) for x in tokens[i + 1 : i + 4]])
            i += 4
        elif tok == "CHANNELS":
            count = int(tokens[i + 1])
            joints[stack[-1]].update(channels=tokens[i + 2 : i + 2 + count], start=channels)
            channels += count
            i += 2 + count
        else:
            i += 1
    lines = motion.strip().splitlines()
    values = np.array([[float(x) for x in line.split()] for line in lines[2:]])
    return joints, int(lines[0].split(":")[1]), float(lines[1].split(":")[1]), values


def _oracle_positions(joints, values):
    """World joint positions (F, J, 3) in the file's units and axes."""
    frames = len(values)
    pos = np.zeros((frames, len(joints), 3))
    rot = [None] * len(joints)
    for j, joint in enumerate(joints):
        local = Rotation.identity(frames)
        offset = np.tile(joint["offset"], (frames, 1))
        names = joint["channels"]
        rotations = [n for n in names if n.endswith("rotation")]
        if rotations:
            angles = np.stack([values[:, joint["start"] + names.index(n)] for n in rotations], axis=1)
            local = Rotation.from_euler("".join(n[0] for n in rotations), angles, degrees=True)
        for k, axis in enumerate("XYZ"):
            if f"{axis}position" in names:
                offset[:, k] = values[:, joint["start"] + names.index(f"{axis}position")]
        if joint["parent"] < 0:
            pos[:, j], rot[j] = offset, local
        else:
            pos[:, j] = pos[:, joint["parent"]] + rot[joint["parent"]].apply(offset)
            rot[j] = rot[joint["parent"]] * local
    return pos


@pytest.fixture(scope="module")
def raw():
    """The embedded file's joints, frame time and oracle positions [m] over four periods (the last frame
    starts the next cycle, so one period is frames 0..66)."""
    joints, frames, frame_time, values = _read_bvh(embedded_path(MOCAP_WALK))
    pos = _oracle_positions(joints, values[:-1]) * CMU_UNIT
    return {"index": {j["name"]: k for k, j in enumerate(joints)}, "frame_time": frame_time,
            "pos": np.concatenate([pos] * 4)}


@pytest.fixture(scope="module")
def base():
    from shapeverse_warp.body.select import resolve_bodies
    from shapeverse_warp.env.factory import simulated_bodies

    return simulated_bodies(resolve_bodies(["base"]))


@pytest.fixture(scope="module")
def base_gait(base):
    return clip_gait(MOCAP_WALK, base)


def _stance_fractions(contact):
    """Stance fraction of every stride (heel strike to heel strike) of one foot's contact flags."""
    on = np.flatnonzero(contact[1:] & ~contact[:-1]) + 1
    off = np.flatnonzero(~contact[1:] & contact[:-1]) + 1
    out = []
    for start, end in zip(on[:-1], on[1:]):
        lift = off[(off > start) & (off <= end)]
        if len(lift):
            out.append((lift[0] - start) / (end - start))
    return np.array(out)


def test_embedded_file_parses_with_the_header_frame_count_and_rate():
    path = embedded_path(MOCAP_WALK)
    assert path == DATA / "walk_mocap.bvh" and MOCAP_WALK in EMBEDDED
    assert path.stat().st_size < 1 << 20
    joints, frames, frame_time, values = _read_bvh(path)
    assert (frames, frame_time) == (68, 0.0333332)
    assert values.shape == (68, sum(len(j["channels"]) for j in joints)) == (68, 96)
    from shapeverse_warp.motion.bvh import load_bvh

    clip = load_bvh(path)
    assert clip.frame_count == frames and clip.fps == 30.0  # 1 / 0.0333332 s, rounded to the integer
    assert clip.metadata["rig"] == "cmu-motionbuilder" and clip.metadata["unit"] == "cmu"
    # Provenance: the file's hash and the licence notice ship next to it.
    provenance = json.loads((DATA / "PROVENANCE.json").read_text())["clips"][MOCAP_WALK]
    assert provenance["sha256"] == hashlib.sha256(path.read_bytes()).hexdigest()
    assert (provenance["frames"], provenance["fps"], provenance["source_file"]) == (68, 30.0, "035/35_01.bvh")
    notice = (DATA / "LICENSE-CMU").read_text()
    assert "mocap.cs.cmu.edu" in notice and "NSF EIA-0196217" in notice and "you may not resell" in notice


def test_loads_by_name_as_a_straight_line_loop_of_two_gait_cycles():
    from omegaconf import OmegaConf

    clip = load_motion(MOCAP_WALK)
    assert clip.name == MOCAP_WALK and clip.source_format == "embedded"
    assert clip.loop and clip.cycle_yaw == 0.0 and clip.frame_count == 68
    assert clip.duration == pytest.approx(67 / 30.0)
    # Our axes: travels along +X at a walking pace, pelvis near its standing height.
    travel = clip.root_pos[-1] - clip.root_pos[0]
    assert travel[0] / clip.duration == pytest.approx(1.28, abs=0.03) and abs(travel[1]) < 0.05
    assert OmegaConf.load(ROOT / "conf" / "motion" / "walk_mocap.yaml").clip == MOCAP_WALK
    with pytest.raises(Exception, match="takes no unit option"):
        load_motion(MOCAP_WALK, unit="cm")


def test_extraction_script_keeps_every_fourth_frame_line_unchanged(tmp_path):
    """A stand-in source (359 frames at 120 Hz) whose frames 9, 13, ..., 277 are the embedded file's lines
    and every other frame something else: the script must give back the embedded file byte for byte."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("extract_cmu_walk", ROOT / "scripts" / "extract_cmu_walk.py")
    script = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(script)
    text = embedded_path(MOCAP_WALK).read_text()
    hierarchy, motion = text.split("MOTION\n")
    kept = motion.splitlines()[2:]
    other = " ".join(["1.0000"] * 96)
    frames = [other] * 359
    for k, line in enumerate(kept):
        frames[9 + 4 * k] = line
    source = hierarchy + "MOTION\nFrames: 359\nFrame Time: .0083333\n" + "\n".join(frames) + "\n"
    assert script.extract(source, 9, 277, 4) == text
    (tmp_path / "35_01.bvh").write_text(source)
    assert script.main(["--source", str(tmp_path / "35_01.bvh"), "--out", str(tmp_path / "out.bvh")]) == 0
    assert (tmp_path / "out.bvh").read_text() == text
    with pytest.raises(ValueError, match="header says 358 frames, the file has 359"):
        script.extract(source.replace("Frames: 359", "Frames: 358"), 9, 277, 4, "35_01.bvh")
    with pytest.raises(ValueError, match="frame 13 has 95 values"):
        script.extract(source.replace(kept[1], kept[1].rsplit(" ", 1)[0]), 9, 277, 4)


def test_retargeted_thighs_keep_the_source_frontal_plane_angle(raw, base):
    """CMU's thighs rest 20° splayed: the retargeted thigh's angle from vertical in the frontal plane follows
    the source's (it was 20° adducted while the splay counted as the T-pose)."""
    out = clip_rollout(MOCAP_WALK, base, cycles=1, fps=30.0, ground_contact="off")
    ours = out.body_pos[:-1, 0]
    pos, ix = raw["pos"][:67], raw["index"]
    for side, sign in (("left", 1.0), ("right", -1.0)):
        cap = side.capitalize()
        thigh = pos[:, ix[f"{cap}Leg"]] - pos[:, ix[f"{cap}UpLeg"]]  # file axes: X left, Y up, Z forward
        source = np.degrees(np.arctan2(sign * thigh[:, 0], -thigh[:, 1]))
        ours_thigh = ours[:, body_index(f"{side}_knee")] - ours[:, body_index(f"{side}_hip")]  # X fwd, Y left
        retargeted = np.degrees(np.arctan2(sign * ours_thigh[:, 1], -ours_thigh[:, 2]))
        assert np.abs(retargeted - source).mean() < 2.0, side


def test_stance_of_the_source_by_foot_height_and_speed_lies_in_the_normal_range(raw):
    """Oracle stance: a foot is on the ground while its heel (ankle joint) or toe joint is within 4 cm of
    that joint's lowest point and slower than 1 m/s (file axes, Y up); mean over both feet's strides."""
    pos, ix, dt = raw["pos"], raw["index"], raw["frame_time"]

    def down(p):
        speed = np.linalg.norm(np.gradient(p, dt, axis=0), axis=1)
        return (p[:, 1] - p[:, 1].min() < 0.04) & (speed < 1.0)

    fractions = np.concatenate([_stance_fractions(down(pos[:, ix[f"{s}Foot"]]) | down(pos[:, ix[f"{s}ToeBase"]]))
                                for s in ("Left", "Right")])
    assert len(fractions) >= 12
    norm = norms.NORMS["stance_fraction"]
    assert norm.status(fractions.mean()) == "within", fractions.mean()


def _per_joint_contact(heel, toe):
    """A foot is down while its heel (ankle joint) or its toe joint is within 2 cm of that joint's own
    lowest height (left above 4 cm): heights (T,) [m]."""
    return contact_from_height(heel - heel.min(), 0.02, 0.04) | contact_from_height(toe - toe.min(), 0.02, 0.04)


def test_retargeting_keeps_the_gait_timing(raw, base, base_gait):
    """One contact rule on both sides, the oracle's joint heights of the source and the retargeted base
    body's: stance agrees within 3 points of the cycle; the analysed cadence is the source's two steps per
    1.117 s cycle (107.5 steps/min) and lies in the normal range."""
    pos, ix = raw["pos"], raw["index"]
    source = np.concatenate([
        _stance_fractions(_per_joint_contact(pos[:, ix[f"{s}Foot"], 1], pos[:, ix[f"{s}ToeBase"], 1]))
        for s in ("Left", "Right")])
    ours = clip_rollout(MOCAP_WALK, base, cycles=4, fps=30.0).body_pos[:, 0]
    retargeted = np.concatenate([
        _stance_fractions(_per_joint_contact(ours[:, body_index(f"{s}_ankle"), 2], ours[:, body_index(f"{s}_toe"), 2]))
        for s in ("left", "right")])
    assert len(source) >= 12 and len(retargeted) >= 12
    assert retargeted.mean() == pytest.approx(source.mean(), abs=0.03)
    assert base_gait.cycle_count >= 6
    assert base_gait.mean("cadence") == pytest.approx(120.0 / (67 / 30.0) * 2, rel=0.02)
    assert norms.NORMS["cadence"].status(base_gait.mean("cadence")) == "within"


def _source_stance(raw):
    """The source's stance by the oracle rule of
    :func:`test_stance_of_the_source_by_foot_height_and_speed_lies_in_the_normal_range` (4 cm, 1 m/s)."""
    pos, ix, dt = raw["pos"], raw["index"], raw["frame_time"]

    def down(p):
        speed = np.linalg.norm(np.gradient(p, dt, axis=0), axis=1)
        return (p[:, 1] - p[:, 1].min() < 0.04) & (speed < 1.0)

    return np.concatenate([_stance_fractions(down(pos[:, ix[f"{s}Foot"]]) | down(pos[:, ix[f"{s}ToeBase"]]))
                           for s in ("Left", "Right")]).mean()


def test_project_stance_of_walk_mocap_on_base_agrees_with_the_source(raw, base_gait):
    """The analysis of the retargeted clip (contacts from the foot capsules) against the oracle's stance of
    the raw file (59.1 %): 62.9 % on base."""
    assert base_gait.contact_source == "geometry"
    assert base_gait.mean("stance_fraction") == pytest.approx(_source_stance(raw), abs=0.04)


@pytest.mark.xfail(strict=True, reason="walk_mocap's stance on base is 62.9 % (left strides 62.1 / 57.4 %, "
                   "right 65.7 %: the retargeted right foot stands toe down, heel 2.7 cm and toe tip 1.0 cm above "
                   "its lowest point in mid-stance, and its toe tip leaves the floor last), above the 58-62 % "
                   "range; the source with its toe tips counted (same 4 cm / 1 m/s rule) is 63.6 / 58.8 % left, "
                   "64.7 % right; docs/MOTION.md, walk_mocap")
def test_project_stance_of_walk_mocap_on_base_lies_in_the_normal_range(base_gait):
    assert norms.NORMS["stance_fraction"].status(base_gait.mean("stance_fraction")) == "within"


def test_env_over_walk_and_walk_mocap_evaluates_each_clips_reference():
    import torch

    from shapeverse_warp.env.factory import make_env
    from shapeverse_warp.settings import EnvConfig

    motion = {"clip": "walk", "clips": ["walk", MOCAP_WALK]}
    env = make_env(["base"], motion, EnvConfig(num_envs=4, seed=3), device="cpu")
    assert env.library.names == ["walk", MOCAP_WALK]
    env.set_clips([0, 1, 0, 1])
    env.reset()
    clip, times, ref = env.env_clip.numpy(), env.ref_time.numpy(), env.ref_now.numpy()
    assert list(clip) == [0, 1, 0, 1]
    np.testing.assert_allclose(env.library.durations, [76 / 60.0, 67 / 30.0], rtol=1e-5)
    for e in range(env.num_envs):
        want = env.library.references[clip[e]].evaluate_times([times[e]], body=0)
        np.testing.assert_allclose(ref["body_pos"][e], want["body_pos"][0], atol=2e-5)
    obs, rewards, _, _ = env.step(torch.zeros(env.num_envs, env.num_actions))
    assert torch.isfinite(obs).all() and torch.isfinite(rewards).all()


def test_report_has_the_mocap_adult_walk_column_with_the_clips_own_values(tmp_path, base):
    """The report's comparison walk is computed at report time on the reference's body: its row in
    metrics.json and its cells in report.md hold clip_gait of walk_mocap on that body at that rate."""
    from shapeverse_warp.analysis.report import write_report

    body = clip_rollout("walk", base, cycles=3)
    write_report(tmp_path, {"base": body}, reference_rollout=body)
    data = json.loads((tmp_path / "metrics.json").read_text())
    text = (tmp_path / "report.md").read_text()
    mocap = data["mocap_walk"]
    want = clip_gait(MOCAP_WALK, base, fps=body.fps)
    assert (mocap["clip"], mocap["body"], mocap["fps"]) == (MOCAP_WALK, "base", 60.0)
    for key in ("stance_fraction", "cadence", "step_width", "knee_swing_peak_deg", "speed"):
        assert mocap["gait"][key] == pytest.approx(want.mean(key), rel=1e-6), key
        assert mocap["norm_status"][key] == norms.NORMS[key].status(want.mean(key))
    row = next(li for li in text.splitlines() if li.startswith("| *mocap adult walk* |"))
    assert f"{want.mean('cadence'):.1f} ±" in row and f"{want.mean('stance_fraction') * 100:.1f} ±" in row
    norm_table = text[text.index("## Against normal adult walking"):]
    assert "| reference clip | mocap adult walk | bodies below |" in norm_table
    stance = next(li for li in norm_table.splitlines() if li.startswith("| stance [% cycle] |"))
    assert f"{want.mean('stance_fraction') * 100:.1f} ± " in stance.split(" | ")[5]
    # None: no comparison walk, no column.
    write_report(tmp_path / "none", {"base": body}, reference_rollout=body, comparison_walk=None)
    assert json.loads((tmp_path / "none" / "metrics.json").read_text())["mocap_walk"] is None
    assert "mocap adult walk" not in (tmp_path / "none" / "report.md").read_text()


def test_theta_study_section_prints_the_mocap_adult_walk_row(base_gait):
    from shapeverse_warp.analysis.theta_study import METRICS, comparison_row, markdown_section

    row = comparison_row("mocap adult walk", base_gait)
    assert row["theta"] is None and row["success"] is None and row["mpjpe_mm"] is None
    assert row["stance_percent"] == pytest.approx(base_gait.mean("stance_fraction") * 100)
    assert row["step_width_cm"] == pytest.approx(base_gait.mean("step_width") * 100)
    body = {"body": "base", "theta": 0.5, **{key: 1.0 for key, *_ in METRICS}}
    text = markdown_section([body], [], observes_theta=True, comparison=row)
    line = next(li for li in text.splitlines() if li.startswith("| *mocap adult walk* |"))
    cells = line.split(" | ")
    assert cells[1:4] == ["–", "–", "–"]
    assert cells[9] == f"{row['stance_percent']:.1f}" and cells[8] == f"{row['step_width_cm']:.1f}"
    assert "| base | 0.5 |" in text
