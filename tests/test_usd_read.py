"""One reader of the stages: every stage the package reads is opened in ``io/usd_read``, and what its readers
give (the summary's transforms, the preview's capsule segments, the viewer's per-frame poses) agrees."""

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from test_usd_export import make_rollout

from shapeverse_warp.io.usd import write_usd
from shapeverse_warp.io.usd_read import read_stage_poses, read_stage_summary, read_usd_capsules
from shapeverse_warp.viewer.data import load_stage

FRAMES = (0, 7, 19)
PACKAGE = Path(__file__).resolve().parents[1] / "shapeverse_warp"


@pytest.fixture(scope="module")
def stage(tmp_path_factory):
    rollout = make_rollout()
    done = np.zeros(rollout.body_pos.shape[:2], bool)
    done[12:, 1] = True
    return write_usd(dataclasses.replace(rollout, done=done), tmp_path_factory.mktemp("read") / "rollout.usdc",
                     progress=False)


def test_only_the_reader_opens_stages():
    openers = sorted(str(p.relative_to(PACKAGE)) for p in PACKAGE.rglob("*.py")
                     if "Usd.Stage.Open(" in p.read_text(encoding="utf-8"))
    assert openers == ["io/usd_read.py"], openers


def test_the_readers_agree(stage):
    summary = read_stage_summary(stage, frames=FRAMES)
    segments = read_usd_capsules(stage, FRAMES)
    poses = read_stage_poses(stage)
    data = load_stage(stage)
    chars = summary["characters"]
    assert poses["prim_names"] == [c["name"] for c in chars] == data.prim_names
    assert poses["names"] == segments.names == data.names
    assert poses["fps"] == summary["time_codes_per_second"] == segments.fps
    np.testing.assert_array_equal(poses["termination_frame"], segments.termination_frames)
    np.testing.assert_array_equal(poses["termination_frame"], [c["termination_frame"] for c in chars])
    np.testing.assert_array_equal(poses["capsule_radius"], segments.radius)
    np.testing.assert_array_equal(poses["capsule_radius"], [[cap["radius"] for cap in c["capsules"]] for c in chars])
    for term, values in poses["reward_terms"].items():
        for n, c in enumerate(chars):
            np.testing.assert_allclose(values[:, n], c["reward_terms"][term])
    for i, frame in enumerate(FRAMES):
        for n, c in enumerate(chars):
            for b, cap in enumerate(c["capsules"]):
                m = c["transforms"][frame][b]
                rot = Rotation.from_quat(data.capsule_quat[frame, n, b]).as_matrix()
                np.testing.assert_allclose(m[:3, 3], poses["capsule_pos"][frame, n, b], atol=1e-5)
                np.testing.assert_allclose(m[:3, :3], rot, atol=1e-5)
                axis = np.zeros(3)
                axis["XYZ".index(cap["axis"])] = 0.5 * cap["height"]
                ends = data.capsule_pos[frame, n, b] + np.stack((-rot @ axis, rot @ axis))
                np.testing.assert_allclose(segments.endpoints[i, n, b], ends, atol=1e-5)
