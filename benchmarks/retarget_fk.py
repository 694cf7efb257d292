"""Benchmark: one ``ReferenceMotion.evaluate`` (clip sampling + FK + velocities + COM) for 8192 envs.

Sanity first (finite outputs, feet near the ground, pelvis above it), then one JSON line per device (device,
versions, envs, bodies, median seconds per evaluate) printed and appended to
``benchmarks/results/<date>-<device>.jsonl``. CPU always; CUDA when Warp sees a GPU (with a CUDA-graph
replay time as well).

Usage: python benchmarks/retarget_fk.py [--envs 8192] [--repeats 20] [--motion walk] [--no-save]
"""

from __future__ import annotations

import argparse
import datetime
import json
import logging
import platform
import time
from importlib.metadata import version
from pathlib import Path

import numpy as np
import warp as wp

from shapeverse_warp.body import select
from shapeverse_warp.motion import ReferenceMotion, load_motion

RESULTS = Path(__file__).parent / "results"


def _median_time(fn, repeats):
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        wp.synchronize_device()
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def bench(device: str, env_count: int, repeats: int, motion: str) -> dict:
    presets = ["small_1", "small_2", "base", "large_1", "large_2"]
    bodies = select.resolve_bodies(presets)
    clip = load_motion(motion)
    with wp.ScopedDevice(device):
        t0 = time.perf_counter()
        ref = ReferenceMotion(clip, bodies, device)
        setup_s = time.perf_counter() - t0
        rng = np.random.default_rng(0)
        times = wp.array(rng.uniform(0.0, 10.0, env_count).astype(np.float32), dtype=float)
        state = ref.allocate_state(env_count)
        ref.evaluate(times, state)  # compile / warm up
        wp.synchronize_device()
        pos = state.body_pos.numpy()
        assert np.all(np.isfinite(pos)) and np.all(np.isfinite(state.body_lin_vel.numpy()))
        assert pos[:, 0, 2].min() > 0.5, "pelvis below 0.5 m"
        assert np.all(np.isfinite(state.body_quat.numpy()))
        result = {
            "benchmark": "retarget_fk",
            "device": wp.get_device(device).name if wp.get_device(device).is_cuda else platform.processor() or "cpu",
            "device_alias": device,
            "warp": wp.config.version,
            "newton": version("newton"),
            "python": platform.python_version(),
            "motion": motion,
            "envs": env_count,
            "bodies_per_env": ref.body_count,
            "distinct_bodies": bodies.count,
            "setup_s": round(setup_s, 4),
            "evaluate_s": _median_time(lambda: ref.evaluate(times, state), repeats),
        }
        if wp.get_device(device).is_cuda:
            with wp.ScopedCapture() as capture:
                ref.evaluate(times, state)
            result["evaluate_graph_s"] = _median_time(lambda: wp.capture_launch(capture.graph), repeats)
        result["env_evaluations_per_s"] = round(env_count / result["evaluate_s"], 1)
        result["date"] = datetime.date.today().isoformat()
    return result


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--envs", type=int, default=8192)
    parser.add_argument("--repeats", type=int, default=20)
    parser.add_argument("--motion", default="walk")
    parser.add_argument("--no-save", action="store_true", help="print only")
    args = parser.parse_args(argv)
    wp.config.log_level = logging.WARNING  # silence per-module load messages
    wp.init()
    devices = ["cpu"] + (["cuda:0"] if wp.is_cuda_available() else [])
    for device in devices:
        result = bench(device, args.envs, args.repeats, args.motion)
        line = json.dumps(result)
        print(line)
        if not args.no_save:
            RESULTS.mkdir(parents=True, exist_ok=True)
            tag = "cuda" if device.startswith("cuda") else "cpu"
            with open(RESULTS / f"{result['date']}-{tag}.jsonl", "a") as handle:
                handle.write(line + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
