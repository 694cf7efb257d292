"""Bad input to the motion commands, round 2: generated files and flags a user or a careless script could
pass to ``shapeverse motion info|retarget``. Each case runs the real entry point in a subprocess and asserts
the exit code, one line on stderr naming the file or flag and the field, no traceback, and that no output
file was created or changed (an existing output keeps its bytes). Valid inputs that used to be refused
(negative values after list flags, a deeply nested rig) must succeed. A large valid BVH loads within 10x
its size in memory.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tracemalloc
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))
from test_motion_conventions import write_walk_bvh  # noqa: E402

REPO = Path(__file__).resolve().parents[1]


def run(*argv, env=None):
    return subprocess.run([sys.executable, "-m", "shapeverse_warp", *argv], capture_output=True, text=True,
                          timeout=240, cwd=REPO, env={**os.environ, **(env or {})})


def _error_lines(stderr: str) -> list[str]:
    return [ln for ln in stderr.splitlines() if ln.startswith("error:")]


def expect_error(result, *words, outputs=(), before=None):
    """Exit 2, exactly one ``error:`` line holding ``words``, no traceback, outputs absent or unchanged."""
    assert result.returncode == 2, (result.returncode, result.stderr[-2000:])
    assert "Traceback" not in result.stderr, result.stderr[-3000:]
    lines = _error_lines(result.stderr)
    assert len(lines) == 1, result.stderr
    for w in words:
        assert w in lines[0], (w, lines[0])
    for out in outputs:
        out = Path(out)
        if before is not None and out in before:
            assert out.read_bytes() == before[out], f"{out} changed"
        else:
            assert not out.exists(), f"{out} was written"
        assert not list(out.parent.glob(f".{out.stem}.*tmp*")) if out.parent.exists() else True


@pytest.fixture()
def walk_bvh(tmp_path):
    return write_walk_bvh(tmp_path / "walk.bvh", "cmu-motionbuilder")


# --- retarget flags ---------------------------------------------------------------------------------------

@pytest.mark.parametrize("fps", ["0", "-30", "nan", "inf", "1e9", "abc"])
def test_retarget_bad_fps_leaves_existing_output(tmp_path, fps):
    out = tmp_path / "x.json"
    out.write_text('{"previous": true}\n')
    before = {out: out.read_bytes()}
    expect_error(run("motion", "retarget", "--motion", "walk", "--fps", fps, "--json", str(out)),
                 "--fps", outputs=[out], before=before)


@pytest.mark.parametrize("cycles", ["0", "-2", "abc", "100000"])
def test_retarget_bad_cycles(tmp_path, cycles):
    out = tmp_path / "x.json"
    expect_error(run("motion", "retarget", "--motion", "walk", "--cycles", cycles, "--json", str(out)),
                 "--cycles", outputs=[out])


def test_retarget_all_outputs_or_none(tmp_path):
    """The USD target cannot be written (its folder is a file): the JSON is not written either, and an
    existing JSON keeps its content."""
    blocker = tmp_path / "blocker"
    blocker.write_text("a file, not a folder\n")
    out_json = tmp_path / "a.json"
    out_json.write_text("old\n")
    before = {out_json: out_json.read_bytes()}
    out_usd = blocker / "a.usda"
    expect_error(run("motion", "retarget", "--motion", "walk", "--json", str(out_json), "--usd", str(out_usd)),
                 "a.usda", "blocker", outputs=[out_json, out_usd], before=before)


def test_negative_values_after_list_flags(tmp_path, walk_bvh):
    out = tmp_path / "small.json"
    result = run("motion", "retarget", "--motion", str(walk_bvh), "--betas", "-0.9,1.7", "--forward", "z",
                 "--up", "y", "--json", str(out))
    assert result.returncode == 0, result.stderr[-2000:]
    doc = json.loads(out.read_text())
    assert doc["frames"] > 0 and np.all(np.isfinite(doc["body_pos"]))
    result = run("motion", "info", str(walk_bvh), "--forward", "-z", "--up", "y")
    assert result.returncode == 0, result.stderr[-2000:]
    assert "forward -z (given)" in result.stdout


# --- degenerate files -------------------------------------------------------------------------------------

def _edit(path: Path, old: str, new: str, count: int = 1) -> Path:
    text = path.read_text()
    assert old in text
    path.write_text(text.replace(old, new, count))
    return path


def test_bvh_coincident_hips(tmp_path, walk_bvh):
    text = walk_bvh.read_text()
    lines = text.splitlines()
    # Every leg OFFSET on the lateral axis (file x) set to 0: left and right hips, knees, ankles coincide.
    for i, line in enumerate(lines):
        if line.strip().startswith("OFFSET") and i > 0 and ("UpLeg" in lines[i - 2] or "HipJoint" in lines[i - 2]):
            parts = line.split()
            lines[i] = line[: line.index("OFFSET")] + f"OFFSET 0 {parts[2]} {parts[3]}"
    path = tmp_path / "hips.bvh"
    path.write_text("\n".join(lines) + "\n")
    out = tmp_path / "hips.json"
    expect_error(run("motion", "retarget", "--motion", str(path), "--json", str(out)),
                 "hips.bvh", "HIERARCHY", "same rest position", outputs=[out])


def test_bvh_frame_time_huge(tmp_path, walk_bvh):
    path = _edit(walk_bvh, "Frame Time: 0.016667", "Frame Time: 1e308")
    out = tmp_path / "ft.json"
    expect_error(run("motion", "retarget", "--motion", str(path), "--json", str(out)), "walk.bvh", "Frame Time",
                 outputs=[out])


def test_bvh_header_claims_1e11_frames(tmp_path, walk_bvh):
    path = _edit(walk_bvh, "Frames: 61", "Frames: 100000000000")
    expect_error(run("motion", "info", str(path)), "walk.bvh", "Frames", "cannot fit")


def test_bvh_huge_angle_and_position(tmp_path, walk_bvh):
    lines = walk_bvh.read_text().splitlines()
    start = lines.index("MOTION") + 3
    row = lines[start + 2].split()
    row[7] = "1e300"
    lines[start + 2] = " ".join(row)
    (tmp_path / "angle.bvh").write_text("\n".join(lines) + "\n")
    expect_error(run("motion", "info", str(tmp_path / "angle.bvh")), "angle.bvh", "frames[2, 7]", "beyond")
    row[7] = "0"
    row[0] = "1e300"
    lines[start + 2] = " ".join(row)
    (tmp_path / "far.bvh").write_text("\n".join(lines) + "\n")
    expect_error(run("motion", "info", str(tmp_path / "far.bvh")), "far.bvh", "frames[2, 0]", "beyond")


def test_bvh_not_utf8(tmp_path, walk_bvh):
    path = tmp_path / "latin1.bvh"
    path.write_bytes(walk_bvh.read_bytes().replace(b"Head", b"T\xeate"))
    expect_error(run("motion", "info", str(path)), "latin1.bvh", "not UTF-8", "line")


def test_bvh_deeply_nested_is_read(tmp_path, walk_bvh):
    """20 000 nested joints under the head: parsed without recursion, dropped, the walk still reads."""
    depth = 20000
    text = walk_bvh.read_text()
    head = text.index("JOINT Head")
    end_site = text.index("End Site", head)
    close = text.index("}", text.index("}", end_site) + 1)
    chain = "".join(f"JOINT extra{i}\n{{\nOFFSET 0 0.1 0\nCHANNELS 0\n" for i in range(depth))
    chain += "End Site\n{\nOFFSET 0 0.1 0\n}\n" + "}\n" * depth
    nested = text[:end_site] + chain + text[close:]
    path = tmp_path / "deep.bvh"
    path.write_text(nested)
    result = run("motion", "info", str(path))
    assert result.returncode == 0 and "Traceback" not in result.stderr, result.stderr[-2000:]
    assert "more)" in result.stdout  # the dropped list is shortened, one line
    # And a malformed deep file (one brace missing) fails in one line.
    path.write_text(nested.replace("}\n" * depth, "}\n" * (depth - 1), 1))
    expect_error(run("motion", "info", str(path)), "deep.bvh")


def test_bvh_unit_and_map_errors(tmp_path, walk_bvh):
    expect_error(run("motion", "info", str(walk_bvh), "--unit", "furlong"), "walk.bvh", "unit", "furlong")
    expect_error(run("motion", "info", str(walk_bvh), "--unit", "-1"), "walk.bvh", "unit")
    expect_error(run("motion", "info", str(walk_bvh), "--up", "w"), "walk.bvh", "up", "'w'")
    expect_error(run("motion", "info", str(walk_bvh), "--joint-map", str(tmp_path / "none.json")),
                 "none.json", "no such file")
    bad = tmp_path / "bad.json"
    bad.write_text('{"LeftLeg": "shin"}')
    expect_error(run("motion", "info", str(walk_bvh), "--joint-map", str(bad)), "walk.bvh", "bad.json",
                 "LeftLeg", "unknown canonical body 'shin'")
    # Legs of 1e-4 units: no unit makes them human.
    text = walk_bvh.read_text().splitlines()
    out_lines = []
    for line in text:
        if line.strip().startswith("OFFSET"):
            parts = line.split()
            line = line[: line.index("OFFSET")] + "OFFSET " + " ".join(f"{float(v) * 1e-5:.9f}" for v in parts[1:])
        out_lines.append(line)
    (tmp_path / "tiny.bvh").write_text("\n".join(out_lines) + "\n")
    expect_error(run("motion", "info", str(tmp_path / "tiny.bvh")), "tiny.bvh", "unit", "--unit")


def test_amass_huge_poses_and_rate(tmp_path):
    rng = np.random.default_rng(3)
    base = {"poses": rng.normal(scale=0.1, size=(4, 72)), "trans": np.zeros((4, 3)),
            "mocap_framerate": np.array(30.0)}
    poses = base["poses"].copy()
    poses[1, 10] = 1e300
    path = tmp_path / "huge.npz"
    np.savez(path, **{**base, "poses": poses})
    out = tmp_path / "huge.json"
    expect_error(run("motion", "retarget", "--motion", str(path), "--json", str(out)), "huge.npz", "poses[1, 10]",
                 "beyond", outputs=[out])
    path = tmp_path / "rate.npz"
    np.savez(path, **{**base, "mocap_framerate": np.array(1e308)})
    expect_error(run("motion", "info", str(path)), "rate.npz", "mocap_framerate")
    expect_error(run("motion", "info", str(tmp_path / "huge.npz"), "--joint-map", "x.json"), "huge.npz",
                 "joint_map")


def test_deepmimic_tiny_dt_and_bom(tmp_path):
    frames = []
    for f in range(3):
        frame = [1e-300, 0.1 * f, 0.9, 0.0, 1.0, 0.0, 0.0, 0.0]
        for count in (4, 4, 4, 1, 4, 4, 1, 4, 1, 4, 4, 1):
            frame += [1.0, 0.0, 0.0, 0.0] if count == 4 else [-0.1 * f]
        frames.append(frame)
    path = tmp_path / "dt.txt"
    path.write_text(json.dumps({"Loop": "none", "Frames": frames}))
    expect_error(run("motion", "info", str(path)), "dt.txt", "Frames[0][0]", "frame rate")
    for frame in frames:
        frame[0] = 1 / 30
    bom = tmp_path / "bom.txt"
    bom.write_bytes(b"\xef\xbb\xbf" + json.dumps({"Loop": "none", "Frames": frames}).encode())
    result = run("motion", "info", str(bom))
    assert result.returncode == 0, result.stderr[-2000:]


# --- memory -----------------------------------------------------------------------------------------------

def test_large_bvh_peak_memory(tmp_path):
    """A ~10 MB valid BVH loads with a peak of Python/NumPy allocations under 10x the file size."""
    from shapeverse_warp.motion import load_motion

    small = write_walk_bvh(tmp_path / "small.bvh", "cmu-motionbuilder").read_text()
    head, rows = small.split("Frame Time:")
    rows = rows.splitlines()[1:]
    repeats = 200
    big = tmp_path / "big.bvh"
    with open(big, "w") as handle:
        handle.write(head.replace("Frames: 61", f"Frames: {61 * repeats}"))
        handle.write(f"Frame Time: {1 / 60:.6f}\n")
        for _ in range(repeats):
            handle.write("\n".join(rows) + "\n")
    size = big.stat().st_size
    assert size > 8e6, size
    tracemalloc.start()
    try:
        clip = load_motion(big)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert clip.frame_count == 61 * repeats
    assert peak < 10 * size, (peak / size, size)
