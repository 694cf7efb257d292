"""Benchmark: β → capsule bodies for a batch (default 8192) on CPU and CUDA when present.

Prints one JSON line per device (device, versions, sizes, median time of the kernel launch and of the full
``bodies_from_betas`` call) and appends it to benchmarks/results/<date>-<device>.jsonl.

Usage: python benchmarks/body_batch.py [--bodies 8192] [--repeats 20]
"""

from __future__ import annotations

import argparse
import datetime
import json
import logging
import os
import platform
import time

import numpy as np
import warp as wp

from shapeverse_warp.body.shape_space import PARAM_COUNT, default_shape_space
from shapeverse_warp.body.skeleton import BODY_COUNT, BODY_PARENTS
from shapeverse_warp.kernels import body as kb


def _bench(device: str, betas: np.ndarray, gender: np.ndarray, repeats: int) -> dict:
    space = default_shape_space()
    n = betas.shape[0]
    with wp.ScopedDevice(device):
        inputs = [wp.array(space.coef, dtype=float), wp.array(space.components, dtype=float),
                  wp.array(BODY_PARENTS, dtype=int), wp.array(betas, dtype=float), wp.array(gender, dtype=int)]
        outputs = [wp.empty((n, BODY_COUNT), dtype=t) for t in
                   (wp.vec3, wp.vec3, wp.vec3, float, float, float, wp.vec3, wp.mat33, float)]
        wp.launch(kb.eval_bodies_kernel, dim=n, inputs=inputs, outputs=outputs)  # compile / warm up
        wp.synchronize_device()
        kernel_times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            wp.launch(kb.eval_bodies_kernel, dim=n, inputs=inputs, outputs=outputs)
            wp.synchronize_device()
            kernel_times.append(time.perf_counter() - t0)
        # Sanity before a number counts: finite, positive radii and masses, bodies of human height.
        batch = space.bodies_from_betas(betas, gender=[("male", "female", "neutral")[g] for g in gender],
                                        device=device)
        assert np.all(np.isfinite(batch.inertia)) and np.all(batch.capsule_radius > 0) and np.all(batch.mass > 0)
        assert np.all((batch.height() > 1.3) & (batch.height() < 2.1))
        full_times = []
        for _ in range(max(3, repeats // 4)):
            t0 = time.perf_counter()
            space.bodies_from_betas(betas, gender="neutral", device=device)
            full_times.append(time.perf_counter() - t0)
    dev = wp.get_device(device)
    return {
        "benchmark": "body_batch",
        "date": datetime.date.today().isoformat(),
        "device": device,
        "device_name": dev.name,
        "warp": wp.config.version,
        "numpy": np.__version__,
        "python": platform.python_version(),
        "bodies": n,
        "body_count": BODY_COUNT,
        "beta_count": betas.shape[1],
        "param_count": PARAM_COUNT,
        "kernel_median_ms": 1000 * float(np.median(kernel_times)),
        "bodies_from_betas_median_ms": 1000 * float(np.median(full_times)),
        "repeats": repeats,
    }


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--bodies", type=int, default=8192)
    parser.add_argument("--repeats", type=int, default=20)
    args = parser.parse_args(argv)
    wp.config.log_level = logging.WARNING  # silence per-module load messages
    wp.init()
    rng = np.random.default_rng(0)
    space = default_shape_space()
    betas = rng.uniform(-3.0, 3.0, (args.bodies, space.beta_count))
    gender = rng.integers(0, 3, args.bodies).astype(np.int32)
    devices = ["cpu"] + (["cuda:0"] if wp.is_cuda_available() else [])
    folder = os.path.join(os.path.dirname(os.path.abspath(__file__)), "results")
    os.makedirs(folder, exist_ok=True)
    for device in devices:
        result = _bench(device, betas, gender, args.repeats)
        line = json.dumps(result)
        print(line)
        tag = device.replace(":", "")
        with open(os.path.join(folder, f"{result['date']}-{tag}.jsonl"), "a") as f:
            f.write(line + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
