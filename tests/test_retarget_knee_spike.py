"""No knee spike where the cleanup corrects a foot near the ground (issue 37).

On the CMU walk (shapeverse_warp/motion/data/walk_mocap.bvh, small_1) the landing left foot at frames 31-34
is held out of the ground while the pushing right foot, out of its leg's reach, brought the pelvis down:
the held foot's knee took it all, 10.0° more bent than the actor's at frame 32. Now the pushing foot (heel
up, the actor's ankle rising) rolls over its toe instead of lowering the pelvis, and where a raised foot
would bend its knee more than ``knee_flex_deg`` the pelvis rises as far as the other foot's reach allows
(``ContactSettings.knee_lift``). Measured against the test's own forward kinematics of the files
(tests/test_retarget_lafan1.py): the landing knee at most 3.0° from the actor's; on the generated walk and turn
(LAFAN1 conventions, five presets) the largest knee error 3.3 and 3.9° (was 7.8 and 9.2°).
"""

from __future__ import annotations

import numpy as np
from test_retarget_acceptance import leg_angles
from test_retarget_lafan1 import CMU_FILES, PRESETS, SOURCES, cmu_pose, measure

from shapeverse_warp.body import select, skeleton
from shapeverse_warp.motion import load_motion
from shapeverse_warp.motion.retarget import ReferenceMotion


def test_cmu_walk_landing_knee_stays_the_actors():
    path = CMU_FILES["cmu_walk"]
    src = leg_angles(cmu_pose(path))
    ref = ReferenceMotion(load_motion(path, ground_contact="on"), select.resolve_bodies(["small_1"]), "cpu")
    out = ref.evaluate_clip(0)
    body = leg_angles({name: out["body_pos"][:, k] for k, name in enumerate(skeleton.BODY_NAMES)})
    err = np.abs(body["left_knee"] - src["left_knee"])[29:37]
    assert err.max() <= 3.5, np.round(err, 1)


def test_generated_walk_and_turn_knees_without_spikes(tmp_path):
    bodies = select.resolve_bodies(PRESETS)
    for name, limit in (("gen_walk", 4.5), ("gen_turn", 4.5)):
        for row in measure(SOURCES[name](tmp_path / f"{name}.bvh"), bodies):
            for key in ("left_knee", "right_knee"):
                assert row[key][1] <= limit, (name, row["body"], key, row[key])
