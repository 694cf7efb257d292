"""The ground-contact cleanup against the source's own joints (``clip.source_pos``, the change report's
``source`` section): a synthetic AMASS-style file, a standing leg curl whose left knee flexes to 60° (the thigh
forward by half of it, so the foot rises toe down while its toe stays within 6 cm of the floor).

The foot is slow and low, so it counted as a planted foot drifting up and was pulled down, the knee
straightening by up to 3°: the 60° knee peaked at 56.7-56.8° (joint lines; 47-49° of knee hinge on small_1 and
base, whose rest knees are bent). Where the actor's own foot is off its floor it is no longer held on the
ground (``ContactSettings.follow_source``).
"""

from __future__ import annotations

import numpy as np
import pytest

from shapeverse_warp import maths as rm
from shapeverse_warp.body import select, skeleton
from shapeverse_warp.motion import MotionClip, load_motion
from shapeverse_warp.motion.amass import write_amass
from shapeverse_warp.motion.retarget import ReferenceMotion


def leg_curl(path, peak_deg=60.0, frames=61, fps=30.0):
    t = np.arange(frames) / fps
    rot = np.zeros((frames, skeleton.BODY_COUNT, 4))
    rot[..., 3] = 1.0
    knee, hip = skeleton.body_index("left_knee"), skeleton.body_index("left_hip")
    phi = np.radians(peak_deg) * np.sin(np.pi * t / t[-1]) ** 2
    rot[:, knee] = rm.quat_from_axis_angle(np.broadcast_to(skeleton.joint_axes()[knee], (frames, 3)), phi)
    rot[:, hip] = rm.quat_from_axis_angle(np.broadcast_to(np.array([0.0, 1.0, 0.0]), (frames, 3)), -phi / 2)
    root = np.zeros((frames, 3))
    root[:, 2] = 0.92
    write_amass(MotionClip("leg_curl", fps, rot, root, loop=False), path)
    return path


def test_amass_60_degree_knee_reaches_60_degrees(tmp_path):
    clip = load_motion(leg_curl(tmp_path / "leg_curl_poses.npz"), forward="x", ground_contact="on")
    assert clip.source_pos is not None
    bodies = select.resolve_bodies(["small_1", "base", "large_2"])
    ref = ReferenceMotion(clip, bodies, "cpu")
    for i, name in enumerate(bodies.names):
        report = ref.contact_report(i)["source"]
        knee = report["joint_angle_error_deg"]["left_knee"]
        assert knee["source_range"][1] == pytest.approx(60.0, abs=0.1), (name, knee)
        assert knee["body_range"][1] >= 59.0, (name, knee)  # was 56.7 (small_1), 56.8 (base)
        assert knee["mean"] < 2.0, (name, knee)
        assert report["feet"]["right"]["ground_offset_max_m"] <= 0.01, (name, report["feet"]["right"])
