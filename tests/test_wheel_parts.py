"""benchmarks/wheel_parts.py: every part folder ends within the budget, and joining the pieces of a split wheel
in the order the last part's ``cat <wheel>.part*`` uses gives back the original bytes."""

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "benchmarks"))
from wheel_parts import folder_bytes, part_folders, rebalance  # noqa: E402

WHEEL = "warp_lang-1.0-py3-none-any.whl"


def _layout(tmp_path, pieces, wheels):
    """Part folders p1.. with the given split-wheel pieces (bytes) and whole wheels; LAST in the last one."""
    rng = np.random.default_rng(0)
    original = rng.integers(0, 256, size=sum(pieces), dtype=np.uint8).tobytes()
    offset = 0
    for k, size in enumerate(pieces):
        folder = tmp_path / f"p{k + 1}"
        folder.mkdir()
        (folder / "stage.sh").write_text("#!/bin/sh\n")
        (folder / f"{WHEEL}.part{k:02d}").write_bytes(original[offset: offset + size])
        offset += size
        for name, wheel_size in wheels.get(k + 1, []):
            (folder / name).write_bytes(b"w" * wheel_size)
    (tmp_path / f"p{len(pieces)}" / "LAST").write_text("")
    return original


def _joined(whl):
    pieces = sorted((p for folder in part_folders(whl) for p in folder.glob(f"{WHEEL}.part*")), key=lambda p: p.name)
    return b"".join(p.read_bytes() for p in pieces)


@pytest.mark.parametrize("budget", [700, 420, 300])
def test_rebalanced_parts_fit_and_join_to_the_same_wheel(tmp_path, budget):
    original = _layout(tmp_path, [600, 600, 300], {3: [("a.whl", 80), ("b.whl", 150)]})
    rebalance(tmp_path, budget)
    folders = part_folders(tmp_path)
    assert all(folder_bytes(f) <= budget for f in folders), [(f.name, folder_bytes(f)) for f in folders]
    assert _joined(tmp_path) == original
    assert (folders[-1] / "LAST").exists() and sum((f / "LAST").exists() for f in folders) == 1
    assert {p.name for f in folders for p in f.glob("*.whl")} == {"a.whl", "b.whl"}
    if budget == 300:  # 1,730 bytes cannot fit in three folders of 300: new ones were made, each with stage.sh
        assert len(folders) > 3 and all((f / "stage.sh").exists() for f in folders)


def test_parts_within_the_budget_are_left_alone(tmp_path):
    original = _layout(tmp_path, [100, 100], {})
    before = {p: p.read_bytes() for p in tmp_path.rglob("*") if p.is_file()}
    rebalance(tmp_path, 1000)
    assert {p: p.read_bytes() for p in tmp_path.rglob("*") if p.is_file()} == before
    assert _joined(tmp_path) == original


def test_a_whole_wheel_that_fits_no_part_opens_a_new_one(tmp_path):
    """A part of two unsplittable wheels that together overflow it, beside a full part: one wheel moves to a
    new part, which becomes the one staged last."""
    original = _layout(tmp_path, [650], {})
    last = tmp_path / "p2"
    last.mkdir()
    (last / "stage.sh").write_text("#!/bin/sh\n")
    (last / "mujoco.whl").write_bytes(b"m" * 300)
    (last / "usd.whl").write_bytes(b"u" * 420)
    (tmp_path / "p1" / "LAST").rename(last / "LAST")
    rebalance(tmp_path, 700)
    folders = part_folders(tmp_path)
    assert [f.name for f in folders] == ["p1", "p2", "p3"] and all(folder_bytes(f) <= 700 for f in folders)
    assert (folders[-1] / "LAST").exists() and (folders[-1] / "stage.sh").exists()
    assert sorted(p.name for f in folders for p in f.glob("*.whl")) == ["mujoco.whl", "usd.whl"]
    assert _joined(tmp_path) == original


def test_check_joins_opens_the_joined_wheel_and_names_a_broken_one(tmp_path):
    """A real zip archive cut into pieces over two parts joins back (check_joins: none broken); pieces whose
    names give another join order are named."""
    import io
    import zipfile

    from wheel_parts import check_joins

    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w") as archive:
        archive.writestr("warp/__init__.py", "x = 1\n" * 4000)
        archive.writestr("warp/native.bin", np.random.default_rng(1).bytes(30000))
    data = buffer.getvalue()
    for k, (lo, hi) in enumerate([(0, len(data) // 2), (len(data) // 2, len(data))]):
        folder = tmp_path / f"p{k + 1}"
        folder.mkdir()
        (folder / "stage.sh").write_text("#!/bin/sh\n")
        (folder / f"{WHEEL}.part{k:02d}").write_bytes(data[lo:hi])
    (tmp_path / "p2" / "LAST").write_text("")
    rebalance(tmp_path, len(data) // 3 + 2000)
    assert check_joins(tmp_path) == []
    first, second = sorted(p for f in part_folders(tmp_path) for p in f.glob(f"{WHEEL}.part*"))[:2]
    first_bytes, second_bytes = first.read_bytes(), second.read_bytes()
    first.write_bytes(second_bytes)
    second.write_bytes(first_bytes)
    assert check_joins(tmp_path) == [WHEEL.split(".whl")[0]]
