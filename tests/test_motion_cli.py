"""`shapeverse motion info` / `motion retarget` end to end on small inputs."""

import json

import numpy as np

from shapeverse_warp.cli import main


def test_motion_info(capsys, tmp_path):
    out = tmp_path / "info.json"
    assert main(["motion", "info", "walk", "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "77 frames at 60 Hz" in text and "joints dropped" in text
    doc = json.loads(out.read_text())
    assert doc["frames"] == 77 and abs(doc["duration_s"] - 1.2667) < 1e-3


def test_motion_info_missing_file(capsys, tmp_path):
    assert main(["motion", "info", str(tmp_path / "none.bvh")]) == 2
    assert "none.bvh" in capsys.readouterr().err


def test_motion_retarget_json(tmp_path):
    out = tmp_path / "deep" / "walk.json"
    assert main(["motion", "retarget", "--motion", "walk", "--height", "1.72", "--mass", "105",
                 "--json", str(out)]) == 0
    doc = json.loads(out.read_text())
    pos = np.array(doc["body_pos"])
    assert doc["fps"] == 60.0 and pos.shape == (77, 22, 3) and len(doc["body_names"]) == 22
    left = np.array(doc["knee_flexion_deg"]["left"])
    assert left.shape == (77,) and 55 < left.max() < 80
    np.testing.assert_allclose(doc["root_height_m"], pos[:, 0, 2], atol=1e-6)
    assert abs(doc["height_m"] - 1.72) < 0.01 and abs(doc["mass_kg"] - 105) < 1.0
    assert not list(out.parent.glob(".*tmp*"))  # atomic: no temporary left behind
