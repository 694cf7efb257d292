"""Preview PNG: written atomically, not blank, drawn from a rollout or read back from the USD stage."""

import numpy as np
import pytest
from matplotlib import image
from test_usd_export import make_rollout

from shapeverse_warp.io import ExportError
from shapeverse_warp.io.preview import stadium_polygon, write_preview_png
from shapeverse_warp.io.usd import capsule_segments, read_usd_capsules, write_usd


@pytest.fixture(scope="module")
def rollout():
    return make_rollout(count=3, frame_count=16, seed=3)


def test_stadium_polygon_is_capsule_outline():
    a, b, r = np.array([0.0, 0.0]), np.array([0.3, 0.4]), 0.1
    outline = stadium_polygon(a, b, r)
    # Every outline point is at distance r from the segment a-b (closed form of a stadium).
    d = b - a
    s = np.clip(((outline - a) @ d) / (d @ d), 0.0, 1.0)
    distance = np.linalg.norm(outline - (a + s[:, None] * d), axis=1)
    np.testing.assert_allclose(distance, r, atol=1e-12)
    # Shoelace area equals rectangle + disc (up to the polygon's chord error).
    x, y = outline.T
    area = 0.5 * abs(np.dot(x, np.roll(y, 1)) - np.dot(y, np.roll(x, 1)))
    assert area == pytest.approx(2 * r * 0.5 + np.pi * r**2, rel=0.02)


@pytest.mark.parametrize("layout", ["side_by_side", "overlay"])
def test_preview_png_not_blank(tmp_path, rollout, layout):
    path = write_preview_png(rollout, tmp_path / "png" / "preview.png", frames=4, layout=layout)
    assert path.is_file() and [p.name for p in path.parent.iterdir()] == ["preview.png"]
    pixels = image.imread(path)
    assert pixels.ndim == 3 and pixels.shape[1] > 400
    assert pixels[..., :3].var() > 0.005
    # The character colours are present (tab:blue of the first character, within PNG quantisation).
    blue = np.array((0.122, 0.467, 0.706))
    assert (np.abs(pixels[..., :3] - blue).max(axis=-1) < 0.03).sum() > 200


def test_preview_from_stage_equals_rollout(tmp_path, rollout):
    stage = write_usd(rollout, tmp_path / "r.usdc", progress=False)
    frames = [0, 5, 15]
    from_stage = read_usd_capsules(stage, frames)
    from_rollout = capsule_segments(rollout, frames)
    a, b = from_stage.endpoints, from_rollout.endpoints
    # A capsule is symmetric: compare the unordered pair of ends.
    same = np.minimum(np.abs(a - b).max(axis=(-1, -2)), np.abs(a[..., ::-1, :] - b).max(axis=(-1, -2)))
    assert same.max() < 2e-6
    png = write_preview_png(stage, tmp_path / "from_stage.png", frames=frames)
    assert image.imread(png)[..., :3].var() > 0.005


def test_preview_errors(tmp_path, rollout):
    with pytest.raises(ExportError, match="layout"):
        write_preview_png(rollout, tmp_path / "x.png", layout="top")
    with pytest.raises(ExportError, match="frames"):
        write_preview_png(rollout, tmp_path / "x.png", frames=[0, 99])
    assert list(tmp_path.iterdir()) == []


def test_usd_cli_summary_and_preview(tmp_path, rollout, capsys):
    import argparse
    import json

    from shapeverse_warp.io import cli

    parser = argparse.ArgumentParser()
    cli.register(parser.add_subparsers())
    stage = write_usd(rollout, tmp_path / "c.usda", progress=False)
    args = parser.parse_args(["usd", "summary", str(stage), "--json", str(tmp_path / "s.json")])
    assert args.func(args) == 0
    summary = json.loads((tmp_path / "s.json").read_text())
    assert summary["time_codes"] == [0.0, rollout.frame_count - 1.0]
    assert [c["capsules"] for c in summary["characters"]] == [22] * rollout.character_count
    args = parser.parse_args(["usd", "preview", str(stage), "--png", str(tmp_path / "p.png"), "--frames", "3"])
    assert args.func(args) == 0
    assert image.imread(tmp_path / "p.png")[..., :3].var() > 0.005
    capsys.readouterr()
