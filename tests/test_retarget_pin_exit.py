"""A planted toe leaves the ground when the actor's does, not a frame before (issue 37).

The acceptance test's generated walk in LAFAN1's conventions (tests/test_retarget_lafan1.py): its left toe
moves 0.5-0.65 cm (scaled) in the last frame of each stance. The pinned toe's exit speed was a central
difference, which counts the next frame's step: the body's toe was let go a frame early and moved 1.2-1.3 cm
there on three presets. Measured with the test's own forward kinematics of the file: over every stance of
the source, on the five presets, the body's toe travels no more than the actor's (scaled) plus 2 mm.
"""

from __future__ import annotations

import pytest
from test_retarget_lafan1 import PRESETS, SOURCES, measure

from shapeverse_warp.body import select


@pytest.fixture(scope="module")
def walk_rows(tmp_path_factory):
    path = SOURCES["gen_walk"](tmp_path_factory.mktemp("pin_exit") / "gen_walk.bvh")
    return measure(path, select.resolve_bodies(PRESETS))


def test_generated_walk_toe_leaves_with_the_actors(walk_rows):
    for row in walk_rows:
        for side, feet in row["feet"].items():
            assert feet["slides_m"], (row["body"], side)
            for body, actor in feet["slides_m"]:
                assert body <= actor + 0.002, (row["body"], side, feet["slides_m"])
