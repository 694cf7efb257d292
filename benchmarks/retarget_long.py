"""Benchmark: ``shapeverse motion retarget`` of a long BVH with the default ground-contact cleanup.

The file is built from the embedded CMU walk (shapeverse_warp/motion/data/walk_mocap.bvh): its two gait
cycles repeated, the root advanced by the cycle's displacement each time, to ``--frames`` frames at 30 Hz
(60 000 frames: 33 minutes of walking, ~50 MB). The command runs in a subprocess; its wall time and peak
resident memory (``getrusage`` of the child) are measured, the output is checked first (finite, frame count,
pelvis above the ground, feet on it), then one JSON line (device, commit, command, seconds, peak RSS, frames)
is printed and appended to ``benchmarks/results/<date>-cpu.jsonl``.

Usage: python benchmarks/retarget_long.py [--frames 60000] [--preset base] [--no-save]
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
RESULTS = Path(__file__).parent / "results"
WALK = REPO / "shapeverse_warp" / "motion" / "data" / "walk_mocap.bvh"


def write_long_walk(path: Path, frame_count: int) -> None:
    head, motion = WALK.read_text().split("MOTION\n")
    lines = motion.strip().split("\n")
    values = np.array([row.split() for row in lines[2:]], dtype=np.float64)
    cycle = values[:-1]  # the last frame starts the next cycle
    step = values[-1, :3] - values[0, :3]
    step[1] = 0.0  # Y up: the root advances on the ground plane
    repeats = -(-frame_count // len(cycle))
    table = np.concatenate([cycle + np.r_[k * step, np.zeros(cycle.shape[1] - 3)] for k in range(repeats)])
    with path.open("w") as f:
        f.write(f"{head}MOTION\nFrames: {frame_count}\n{lines[1]}\n")
        np.savetxt(f, table[:frame_count], fmt="%.5f")


def _commit() -> str:
    try:
        return subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=REPO, capture_output=True, text=True,
                              check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=60000)
    parser.add_argument("--preset", default="base")
    parser.add_argument("--no-save", action="store_true")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        bvh, out = Path(tmp) / f"walk_{args.frames}.bvh", Path(tmp) / "out.json"
        write_long_walk(bvh, args.frames)
        command = [sys.executable, "-m", "shapeverse_warp", "motion", "retarget", "--motion", str(bvh),
                   "--preset", args.preset, "--json", str(out)]
        env = {**os.environ, "PYTHONPATH": str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", "")}
        t0 = time.perf_counter()
        result = subprocess.run(command, capture_output=True, text=True, cwd=REPO, env=env)
        seconds = time.perf_counter() - t0
        peak_mb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024.0  # kB on Linux
        if result.returncode != 0:
            raise SystemExit(f"retarget failed ({result.returncode}): {result.stderr[-2000:]}")
        data = json.loads(out.read_text())
        size_mb = bvh.stat().st_size / 1e6
    pos = np.asarray(data["body_pos"], dtype=np.float64)
    assert pos.shape[0] == args.frames and np.all(np.isfinite(pos)), pos.shape
    assert pos[:, 0, 2].min() > 0.5, "pelvis below 0.5 m"
    assert data["ground_contact"]["applied"], "the cleanup did not run"
    for side, foot in data["ground_contact"]["report"]["feet"].items():
        assert foot["ground_frames"] > 0.3 * args.frames and foot["min_height_m"] > -0.01, (side, foot)
    row = {
        "benchmark": "retarget_long",
        "device": platform.processor() or "cpu",
        "device_alias": "cpu",
        "cpus": os.cpu_count(),
        "load_average": round(os.getloadavg()[0], 2),
        "python": platform.python_version(),
        "commit": _commit(),
        "command": f"shapeverse motion retarget --motion walk_{args.frames}.bvh --preset {args.preset} --json out.json",
        "frames": args.frames,
        "file_mb": round(size_mb, 1),
        "seconds": round(seconds, 2),
        "peak_rss_mb": round(peak_mb, 1),
        "date": datetime.date.today().isoformat(),
    }
    print(json.dumps(row))
    if not args.no_save:
        RESULTS.mkdir(exist_ok=True)
        with (RESULTS / f"{row['date']}-cpu.jsonl").open("a") as f:
            f.write(json.dumps(row) + "\n")


if __name__ == "__main__":
    main()
