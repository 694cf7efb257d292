"""BVH line ends: LF, CR LF and CR-only (classic Mac OS) files read alike.

The same CMU trial (tests/data/cmu/35_17_run_30fps.bvh, LF) is written with each line end; every clip must
equal the LF one exactly, and an error in a CR-only file names the right line.
"""

from __future__ import annotations

import pathlib

import numpy as np
import pytest

from shapeverse_warp.errors import MotionFormatError
from shapeverse_warp.motion import load_motion

SOURCE = pathlib.Path(__file__).parent / "data" / "cmu" / "35_17_run_30fps.bvh"


@pytest.fixture(scope="module")
def reference():
    return load_motion(SOURCE, ground_contact="off")


@pytest.mark.parametrize("newline", ["\r\n", "\r"], ids=["crlf", "cr"])
def test_line_ends_read_alike(tmp_path, reference, newline):
    text = SOURCE.read_bytes().decode()
    assert "\r" not in text
    path = tmp_path / "run.bvh"
    path.write_bytes(text.replace("\n", newline).encode())
    clip = load_motion(path, ground_contact="off")
    assert clip.frame_count == reference.frame_count
    np.testing.assert_array_equal(clip.joint_rot, reference.joint_rot)
    np.testing.assert_array_equal(clip.root_pos, reference.root_pos)
    assert clip.fps == reference.fps


def test_cr_only_error_names_the_line(tmp_path):
    lines = SOURCE.read_bytes().decode().split("\n")
    motion = lines.index("MOTION")
    lines[motion + 3] = lines[motion + 3].replace(" ", " x ", 1)  # the second frame's second value
    path = tmp_path / "bad.bvh"
    path.write_bytes("\r".join(lines).encode())
    with pytest.raises(MotionFormatError, match=rf"bad\.bvh.*line {motion + 4}\b.*'x'"):
        load_motion(path)
