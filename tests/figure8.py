"""A figure-8 walk for the retargeting tests, built from the CMU walk (shapeverse_warp/motion/data/walk_mocap.bvh,
CMU 35_01: two gait cycles whose last frame starts the next).

The walk's cycle is repeated, its root path (straight, along its travel) bent onto a figure-8 of two circles
of radius ``radius`` (the first turning left, the second right, meeting where the path crosses itself), the
heading following the path: each frame's root is put at the point of the curve at its arc length along the
travel, displaced sideways by its own sway, and the root rotation turned about the vertical by the curve's
heading. Joint rotations are the actor's. Written as a BVH in inches (the hierarchy and root channels of the
source, OFFSETs and positions converted from CMU units), as the issue's figure-8 walk is.

The bend turns the whole body about the root, so a planted foot moves by the curvature times its distance
from the root squared over two (a few centimetres per stance on a 1.4 m circle): the actor's "slide" the
tests compare with is measured on the written file.
"""

from __future__ import annotations

import pathlib

import numpy as np
from scipy.spatial.transform import Rotation as R

REPO = pathlib.Path(__file__).resolve().parents[1]
WALK = REPO / "shapeverse_warp" / "motion" / "data" / "walk_mocap.bvh"
CMU_UNIT = 0.056444
INCH = 0.0254


def _curve(s, radius):
    """Figure-8 of two circles of ``radius`` by arc length ``s`` (n,): ground-plane (x, z) along the travel and
    its left normal, and the heading [rad] (n,)."""
    lobe = 2 * np.pi * radius
    s = np.mod(s, 2 * lobe)
    first = s < lobe
    a = np.where(first, s, s - lobe) / radius
    # first circle turning left (centre at +n), second turning right (centre at -n), both through the origin
    along = radius * np.sin(a)
    side = np.where(first, radius * (1 - np.cos(a)), -radius * (1 - np.cos(a)))
    heading = np.where(first, a, -a)
    return along, side, heading


def write_figure8(path, cycles=7, radius=1.4, source=WALK):
    """The figure-8 walk at ``path``; returns it."""
    lines = source.read_text().splitlines()
    motion = next(i for i, line in enumerate(lines) if line.strip() == "MOTION")
    values = np.array([[float(v) for v in line.split()] for line in lines[motion + 3:] if line.strip()])
    scale = CMU_UNIT / INCH
    header = []
    for line in lines[:motion]:
        if line.strip().startswith("OFFSET"):
            pad = line[:len(line) - len(line.lstrip())]
            nums = [float(v) * scale for v in line.split()[1:]]
            line = pad + "OFFSET " + " ".join(f"{v:.5f}" for v in nums)
        header.append(line)
    period = len(values) - 1  # the last frame starts the next cycle
    step = values[period, :3] - values[0, :3]
    up = np.array([0.0, 1.0, 0.0])  # CMU: Y up
    d = step * np.array([1.0, 0.0, 1.0])
    d /= np.linalg.norm(d)
    n = R.from_rotvec(up * np.pi / 2).apply(d)  # R_y(θ) d = cos θ d + sin θ n
    frames = []
    for k in range(cycles):
        block = values[:period].copy()
        block[:, [0, 2]] += k * step[[0, 2]]
        frames.append(block)
    frames.append(values[:1].copy())
    frames[-1][:, [0, 2]] += cycles * step[[0, 2]]
    table = np.concatenate(frames)
    root = table[:, :3] * CMU_UNIT  # metres
    p0 = root[0]
    s = (root - p0) @ d
    lateral = (root - p0) @ n
    along, side, heading = _curve(s, radius)
    normal = R.from_rotvec(np.outer(heading, up)).apply(n)
    new_root = p0 + np.outer(along, d) + np.outer(side, n) + lateral[:, None] * normal
    new_root[:, 1] = root[:, 1]
    rot = R.from_euler("ZYX", table[:, 3:6], degrees=True)
    turned = R.from_rotvec(np.outer(heading, up)) * rot
    out = table.copy()
    out[:, :3] = new_root / INCH
    out[:, 3:6] = turned.as_euler("ZYX", degrees=True)
    body = ["MOTION", f"Frames: {len(out)}", lines[motion + 2].strip()]
    body += [" ".join(f"{v:.5f}" for v in row) for row in out]
    path.write_text("\n".join(header + body) + "\n")
    return path


RUN = REPO / "tests" / "data" / "cmu" / "35_17_run_30fps.bvh"
RUN_START, RUN_PERIOD = 3, 22
"""One gait cycle of the CMU run (35_17 at 30 fps, 41 frames): frame 25 repeats frame 3 within 1.3° per channel
on average (the nearest of any start and period: 0 and 22 too), and from frame 3 no stance straddles the seam
(from frame 0 the right stance did, its toe jumping 4 cm there)."""


def write_figure8_run(path, cycles=16, radius=3.0):
    """The CMU run's cycle (frames 3-25) repeated ``cycles`` times and bent onto a figure-8 of two circles
    of ``radius`` [m] (:func:`write_figure8`), in inches; returns the path."""
    lines = RUN.read_text().splitlines()
    motion = next(i for i, line in enumerate(lines) if line.strip() == "MOTION")
    rows = [line for line in lines[motion + 3:] if line.strip()][RUN_START:RUN_START + RUN_PERIOD + 1]
    cycle = path.with_name(path.stem + "_cycle.bvh")
    cycle.write_text("\n".join(lines[:motion + 1] + [f"Frames: {len(rows)}", lines[motion + 2]] + rows) + "\n")
    return write_figure8(path, cycles=cycles, radius=radius, source=cycle)
