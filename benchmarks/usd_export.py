"""USD export throughput: 5 characters x 22 bodies x 600 frames (10 s at 60 Hz) to .usdc and .usda.

Sanity first (the file opens, the prim count and the number of time samples are right), then one JSON
line per format with device, versions, sizes and seconds, printed and appended to
``benchmarks/results/<date>-cpu.jsonl``.

    python benchmarks/usd_export.py [--characters 5] [--frames 600] [--repeats 3] [--no-save]
"""

from __future__ import annotations

import argparse
import datetime
import json
import platform
import tempfile
import time
from importlib.metadata import version
from pathlib import Path

import numpy as np

from shapeverse_warp.body.character import BodyBatch
from shapeverse_warp.body.skeleton import BODY_COUNT, BODY_PARENTS, rest_directions
from shapeverse_warp.io.rollout import Rollout
from shapeverse_warp.io.usd import write_usd
from shapeverse_warp.io.usd_read import read_stage_summary

RESULTS = Path(__file__).resolve().parent / "results"


def synthetic_bodies(character_count: int, rng) -> BodyBatch:
    """Capsule characters of varied size: 0.25 m bones along the rest directions, scaled per character."""
    rest = rest_directions().astype(np.float64)
    scale = rng.uniform(0.85, 1.2, character_count)[:, None]
    length = 0.25 * scale * np.ones((character_count, BODY_COUNT))
    radius = rng.uniform(0.04, 0.1, (character_count, BODY_COUNT))
    offset = np.zeros((character_count, BODY_COUNT, 3))
    for b in range(1, BODY_COUNT):
        offset[:, b] = rest[BODY_PARENTS[b]] * length[:, BODY_PARENTS[b], None]
    offset[:, 0, 2] = 1.0
    center = rest[None] * 0.5 * length[..., None]
    mass = rng.uniform(1.0, 10.0, (character_count, BODY_COUNT))
    return BodyBatch(
        betas=rng.normal(size=(character_count, 2)).astype(np.float32),
        gender=["neutral"] * character_count,
        joint_offset=offset,
        capsule_center=center,
        capsule_axis=np.broadcast_to(rest, center.shape).copy(),
        capsule_half_length=np.maximum(0.5 * length - radius, 0.01),
        capsule_radius=radius,
        mass=mass,
        com=center.copy(),
        inertia=np.broadcast_to(np.eye(3) * 0.01, (character_count, BODY_COUNT, 3, 3)).copy(),
        names=[f"character {i}" for i in range(character_count)],
    )


def synthetic_rollout(character_count: int, frame_count: int, seed: int = 0) -> Rollout:
    """Random body poses (normalised random quaternions) along a forward path, with two reward terms."""
    rng = np.random.default_rng(seed)
    bodies = synthetic_bodies(character_count, rng)
    rest = bodies.rest_positions()
    drift = np.zeros((frame_count, 1, 1, 3))
    drift[..., 0] = 1.3 * np.arange(frame_count)[:, None, None] / 60.0
    pos = rest[None] + drift + rng.normal(scale=0.02, size=(frame_count, character_count, BODY_COUNT, 3))
    quat = rng.normal(size=(frame_count, character_count, BODY_COUNT, 4))
    quat /= np.linalg.norm(quat, axis=-1, keepdims=True)
    terms = {k: rng.uniform(size=(frame_count, character_count)) for k in ("pose", "energy")}
    return Rollout(
        fps=60.0,
        bodies=bodies,
        body_pos=pos,
        body_quat=quat,
        reference_pos=pos + 0.03,
        reference_quat=quat,
        reward_terms=terms,
    )


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--characters", type=int, default=5)
    parser.add_argument("--frames", type=int, default=600)
    parser.add_argument("--repeats", type=int, default=3, help="timed writes per format (best is reported)")
    parser.add_argument("--no-save", action="store_true", help="print only, do not append to results/")
    args = parser.parse_args(argv)

    rollout = synthetic_rollout(args.characters, args.frames)
    assert np.isfinite(rollout.body_pos).all() and (rollout.body_pos[..., 2] > -0.5).all()
    lines = []
    with tempfile.TemporaryDirectory() as folder:
        for suffix, ghost in ((".usdc", False), (".usdc", True), (".usda", False)):
            path = Path(folder) / f"bench{suffix}"
            seconds = []
            for _ in range(max(1, args.repeats)):
                start = time.perf_counter()
                write_usd(rollout, path, ghost=ghost, progress=False)
                seconds.append(time.perf_counter() - start)
            summary = read_stage_summary(path)
            groups = 2 if ghost else 1
            expected_prims = 3 + groups * (1 + args.characters * (1 + BODY_COUNT))
            assert summary["prim_count"] == expected_prims, (summary["prim_count"], expected_prims)
            samples = {c["sample_count"] for entry in summary["characters"] for c in entry["capsules"]}
            assert samples == {args.frames}, samples
            assert summary["end_time_code"] == args.frames - 1
            capsule_count = groups * args.characters * BODY_COUNT
            line = {
                "benchmark": "usd_export",
                "device": "cpu",
                "date": datetime.date.today().isoformat(),
                "format": suffix[1:],
                "ghosts": ghost,
                "characters": args.characters,
                "bodies": BODY_COUNT,
                "frames": args.frames,
                "capsule_prims": capsule_count,
                "transform_samples": 2 * capsule_count * args.frames,
                "seconds_best": round(min(seconds), 4),
                "seconds_all": [round(s, 4) for s in seconds],
                "file_bytes": path.stat().st_size,
                "versions": {
                    "python": platform.python_version(),
                    "usd-core": version("usd-core"),
                    "numpy": np.__version__,
                    "shapeverse_warp": version("shapeverse_warp"),
                },
                "cpu": platform.processor() or platform.machine(),
            }
            lines.append(line)
            print(json.dumps(line), flush=True)
    if not args.no_save:
        RESULTS.mkdir(parents=True, exist_ok=True)
        out = RESULTS / f"{datetime.date.today().isoformat()}-cpu.jsonl"
        with out.open("a") as handle:
            for line in lines:
                handle.write(json.dumps(line) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
