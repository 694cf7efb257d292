"""PPO samples/s end to end (rollout + update) with the imitation env, and the time split.

Usage: python benchmarks/train_throughput.py [--envs 4096 8192] [--iterations 10] [--device cuda:0]
Prints one JSON line per case and appends it to benchmarks/results/<date>-<device>.jsonl. The first
iterations (kernel compilation, graph capture) are excluded from the timing.
"""

from __future__ import annotations

import argparse
import datetime
import json
from pathlib import Path

import numpy as np
import torch
import warp as wp


def versions() -> dict:
    import importlib.metadata as md

    return {d: md.version(d) for d in ("warp-lang", "newton", "mujoco-warp", "torch")}


def run_case(envs: int, iterations: int, warmup: int, device: str, bodies) -> dict:
    from shapeverse_warp.env.factory import make_env
    from shapeverse_warp.env.imitation_env import EnvConfig
    from shapeverse_warp.rl.ppo import PPOConfig
    from shapeverse_warp.rl.runner import OnPolicyRunner

    env = make_env(bodies, "walk", EnvConfig(num_envs=envs), device=device)
    runner = OnPolicyRunner(env, PPOConfig(), log_dir=None, device=env.device, seed=0, progress_bar=False)
    runner.learn(warmup, save_interval=0)
    wp.synchronize()
    collect, learn = [], []
    for _ in range(iterations):
        runner.learn(1, save_interval=0)
        row = runner.last_metrics
        collect.append(row["perf/collect_s"])
        learn.append(row["perf/learn_s"])
    wp.synchronize()
    samples = runner.cfg.num_steps_per_env * envs
    total = np.median(np.array(collect) + np.array(learn))
    obs = env.get_observations()
    sane = bool(torch.isfinite(obs).all().item())
    return {
        "benchmark": "train_throughput", "device": str(wp.get_device(device)),
        "device_name": wp.get_device(device).name, "envs": envs, "samples_per_s": samples / total,
        "collect_s_median": float(np.median(collect)), "learn_s_median": float(np.median(learn)),
        "samples_per_iteration": samples, "iterations_timed": iterations, "bodies": list(bodies), "sane": sane,
        "versions": versions(),
    }


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--envs", type=int, nargs="+", default=None)
    parser.add_argument("--iterations", type=int, default=10)
    parser.add_argument("--warmup", type=int, default=2)
    parser.add_argument("--device", default=None)
    parser.add_argument("--bodies", nargs="+", default=["base", "small_1", "small_2", "large_1", "large_2"])
    args = parser.parse_args()
    wp.init()
    device = args.device or ("cuda:0" if wp.is_cuda_available() else "cpu")
    envs = args.envs or ([4096, 8192] if device.startswith("cuda") else [8])
    out = Path(__file__).parent / "results" / f"{datetime.date.today()}-{device.replace(':', '')}.jsonl"
    out.parent.mkdir(parents=True, exist_ok=True)
    for count in envs:
        row = run_case(count, args.iterations, args.warmup, device, args.bodies)
        line = json.dumps(row)
        print(line, flush=True)
        with out.open("a") as f:
            f.write(line + "\n")


if __name__ == "__main__":
    main()
