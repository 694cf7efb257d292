"""A squat on the ball of the foot (issue 37): heels rising to 45°, toes planted, knees bent to 143°.

The motion is the acceptance test's generator (``ball_squat``: the toe joints fixed on the ground, the toe
segment flat, the foot pitched heel up with the depth, legs solved by two-bone IK), written in LAFAN1's
conventions; the oracle is the test's own forward kinematics of the written file. Retargeted with the
default cleanup on the five presets, every frame: the toe joint stays where the actor's does (on the ground,
within 1 cm of its height in the first frame, standing, and within 1 cm of its start on the ground plane), the
body's lowest foot point on the ground (within 1 cm), the foot pitched as the actor's (ankle -> toe within 5°:
the heel up, not put down), knee and hip within 3° mean of the actor's. With the cleanup off the feet float
4.5-7.2 cm up (the bodies' legs bend differently at 143°); with the still-foot rule off (``height_still`` at
``height_on``) the toes of four presets rise 2.0-2.9 cm.
"""

from __future__ import annotations

import numpy as np
import pytest
from test_retarget_acceptance import foot_lows, leg_angles
from test_retarget_lafan1 import PRESETS, lafan1_generated, source_pose

from shapeverse_warp.body import select, skeleton
from shapeverse_warp.motion import load_motion
from shapeverse_warp.motion.retarget import ReferenceMotion


def _pitch(pos, side):
    v = pos[f"{side}_toe"] - pos[f"{side}_ankle"]
    return np.degrees(np.arctan2(v[:, 2], np.linalg.norm(v[:, :2], axis=-1)))


def squat_measures(path, bodies, ground_contact="on"):
    src = source_pose(path)
    ref = ReferenceMotion(load_motion(path, ground_contact=ground_contact), bodies, "cpu")
    src_angles = leg_angles(src)
    rows = []
    for i in range(bodies.count):
        out = ref.evaluate_clip(i)
        pos = {name: out["body_pos"][:, k] for k, name in enumerate(skeleton.BODY_NAMES)}
        lows = foot_lows(bodies, i, out)
        angles = leg_angles(pos)
        row = {"body": bodies.names[i]}
        for side in ("left", "right"):
            toe = pos[f"{side}_toe"]
            row[side] = {"toe_rise_m": float(np.abs(toe[:, 2] - toe[0, 2]).max()),
                         "toe_travel_m": float(np.linalg.norm(toe[:, :2] - toe[0, :2], axis=-1).max()),
                         "foot_low_m": float(np.abs(lows[side]).max()),
                         "pitch_err_deg": float(np.abs(_pitch(pos, side) - _pitch(src, side)).max()),
                         "source_heel_deg": float(_pitch(src, side).min() - _pitch(src, side)[0])}
        for key in src_angles:
            row[key] = float(np.abs(angles[key] - src_angles[key]).mean())
        rows.append(row)
    return rows


@pytest.fixture(scope="module")
def squat(tmp_path_factory):
    return lafan1_generated(tmp_path_factory.mktemp("squat") / "ball_squat.bvh", "ball_squat")


def test_squat_on_the_ball_of_the_foot_keeps_toes_down_and_heels_up(squat):
    bodies = select.resolve_bodies(PRESETS)
    for row in squat_measures(squat, bodies):
        for side in ("left", "right"):
            got, who = row[side], (row["body"], side)
            assert got["source_heel_deg"] < -40.0, (who, got)  # the actor's heel rises 45°
            assert got["toe_rise_m"] <= 0.01, (who, got)
            assert got["toe_travel_m"] <= 0.01, (who, got)
            assert got["foot_low_m"] <= 0.01, (who, got)
            assert got["pitch_err_deg"] <= 5.0, (who, got)
        for key in ("left_knee", "right_knee", "left_hip", "right_hip"):
            assert row[key] < 3.0, (row["body"], key, row[key])
