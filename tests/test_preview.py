"""Preview PNG: written atomically, not blank, drawn from a rollout or read back from the USD stage."""

import numpy as np
import pytest
from matplotlib import image
from test_usd_export import make_rollout

from shapeverse_warp.colors import body_color
from shapeverse_warp.errors import ExportError
from shapeverse_warp.io.preview import stadium_polygon, write_preview_png
from shapeverse_warp.io.usd import capsule_segments, write_usd
from shapeverse_warp.io.usd_read import read_usd_capsules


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
    # The character colours are present (the first character's name's colour, within PNG quantisation).
    first = np.array(body_color(rollout.bodies.names[0]))
    assert (np.abs(pixels[..., :3] - first).max(axis=-1) < 0.03).sum() > 200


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


def _walker_and_stopper(frame_count=40):
    """Character 0 walks at 3.2 m/s; character 1 on the same path, but it terminates at frame 6 (then frozen)."""
    r = make_rollout(count=2, frame_count=frame_count, seed=4)
    travel = 2.0 * np.arange(frame_count) / r.fps  # on top of make_rollout's 1.2 m/s
    for pos in (r.body_pos, r.reference_pos):
        pos[:, 1] = pos[:, 1] - pos[:, 1, :1] + pos[:, 0, :1]  # character 1 on character 0's path
        pos[..., 0] += travel[:, None, None]
    done = np.zeros((frame_count, 2), dtype=bool)
    done[6:, 1] = True
    r.done = done
    return r


def test_side_by_side_never_overlaps_a_stopped_body():
    from shapeverse_warp.io.preview import _Layout, side_by_side_shifts

    r = _walker_and_stopper()
    segments = capsule_segments(r, np.arange(0, 40, 6))
    lay = _Layout(segments, "side_by_side", 0.3, "test.png")
    # Horizontal extent of each drawn character per panel, computed here from the drawn capsules.
    xs = lay.ends[..., 0] + lay.shift[None, :, None, None]
    lo = (xs.min(axis=-1) - lay.radius[None]).min(axis=-1)
    hi = (xs.max(axis=-1) + lay.radius[None]).max(axis=-1)
    assert np.all(lo[:, 1] >= hi[:, 0] + 0.3 - 1e-9), "character 1 overlaps character 0 in some panel"
    # The tightest such shift: some panel has them exactly 0.3 m apart.
    assert np.min(lo[:, 1] - hi[:, 0]) == pytest.approx(0.3)
    # The case matters: a shift from each character's mean position (the layout before) overlaps here.
    root_x = lay.ends[:, :, 0, :, 0].mean(axis=-1)
    rel = lay.ends[..., 0] - root_x[:, :, None, None]
    width = float(np.max(rel.max(axis=(2, 3)) + lay.radius.max(axis=1)[None])
                  - np.min(rel.min(axis=(2, 3)) - lay.radius.max(axis=1)[None]))
    naive = np.arange(2) * (width + 0.3) - root_x.mean(axis=0)
    naive_x = lay.ends[..., 0] + naive[None, :, None, None]
    naive_lo = (naive_x.min(axis=-1) - lay.radius[None]).min(axis=-1)
    naive_hi = (naive_x.max(axis=-1) + lay.radius[None]).max(axis=-1)
    assert np.any(naive_lo[:, 1] < naive_hi[:, 0])
    assert side_by_side_shifts(lay.ends, lay.radius, 0.3).tolist() == lay.shift.tolist()


def test_animated_preview_gif(tmp_path):
    from PIL import Image

    from shapeverse_warp.io.preview import animation_frames, write_preview_gif

    r = _walker_and_stopper(frame_count=30)
    path = write_preview_gif(r, tmp_path / "anim.gif", fps=10.0, width_px=480)
    assert [p.name for p in tmp_path.iterdir()] == ["anim.gif"]
    frames = animation_frames(30, 30.0, 10.0)
    assert frames.tolist() == list(range(0, 30, 3))
    with Image.open(path) as gif:
        assert gif.n_frames == len(frames) and gif.size[0] == 480
        durations, pictures = [], []
        for k in range(gif.n_frames):
            gif.seek(k)
            durations.append(gif.info["duration"])
            pictures.append(np.asarray(gif.convert("RGB"), dtype=np.int16))
    # Real time: 10 frames of 3 rollout frames each at 30 Hz = 1 s.
    assert sum(durations) == pytest.approx(1000, abs=10)
    blue = np.array((0.122, 0.467, 0.706)) * 255
    for picture in pictures:
        assert picture.std() > 10
        assert (np.abs(picture - blue).max(axis=-1) < 30).sum() > 100  # character 0 drawn in every frame
    assert np.abs(pictures[-1] - pictures[0]).max(axis=-1).mean() > 1  # the animation moves
    with pytest.raises(ExportError, match="gif"):
        write_preview_gif(r, tmp_path / "anim.png")
    with pytest.raises(ExportError, match="fps"):
        write_preview_gif(r, tmp_path / "b.gif", fps=0)
    assert [p.name for p in tmp_path.iterdir()] == ["anim.gif"]


def test_usd_preview_positional_output_png_and_gif(tmp_path, rollout, capsys):
    from PIL import Image

    from shapeverse_warp.cli import main

    stage = write_usd(rollout, tmp_path / "s.usdc", progress=False)
    assert main(["usd", "preview", str(stage), str(tmp_path / "p.png"), "--frames", "3"]) == 0
    assert image.imread(tmp_path / "p.png")[..., :3].var() > 0.005
    assert main(["usd", "preview", str(stage), "--png", str(tmp_path / "q.png")]) == 0
    assert main(["usd", "preview", str(stage), str(tmp_path / "a.gif"), "--fps", "10"]) == 0
    with Image.open(tmp_path / "a.gif") as gif:
        assert gif.n_frames == len(range(0, rollout.frame_count, 3))
    capsys.readouterr()
    before = sorted(p.name for p in tmp_path.iterdir())
    assert main(["usd", "preview", str(stage)]) == 2
    assert "give the output file" in capsys.readouterr().err
    assert main(["usd", "preview", str(stage), str(tmp_path / "x.png"), "--png", str(tmp_path / "y.png")]) == 2
    assert "two outputs" in capsys.readouterr().err
    assert main(["usd", "preview", str(stage), str(tmp_path / "x.jpg")]) == 2
    assert "x.jpg" in capsys.readouterr().err
    assert main(["usd", "preview", str(tmp_path / "none.usdc"), str(tmp_path / "x.png")]) == 2
    assert "none.usdc: no such file" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == before


def test_usd_progress_bar_counts_characters_not_ghosts(tmp_path, monkeypatch):
    import tqdm

    from shapeverse_warp.io.usd import PROGRESS_MIN_FRAMES

    bars = []

    class Recorder:
        def __init__(self, total, **kwargs):
            self.total, self.count = total, 0
            bars.append(self)

        def update(self, n):
            self.count += n

        def close(self):
            pass

    monkeypatch.setattr(tqdm, "tqdm", Recorder)
    r = make_rollout(count=3, frame_count=PROGRESS_MIN_FRAMES, seed=2)
    assert r.reference_pos is not None  # the stage gets 3 ghosts as well
    write_usd(r, tmp_path / "long.usdc", progress=True)
    assert [(b.total, b.count) for b in bars] == [(3, 3), (3, 3)]  # the prims defined, then the samples authored
