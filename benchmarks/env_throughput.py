"""Imitation-env throughput: full env-steps/s next to the raw physics of the same bodies, in one run.

For each population (``presets``: the five presets tiled; ``random``: β ~ N(0, 1) clipped to ±2.5, half
male, half female) and each env count:

* full: ``make_env`` + graph-captured ``ImitationEnv.step`` (actions -> PD targets -> substeps -> state
  read-back -> reward -> termination -> final obs -> masked reset -> obs) with random small actions;
* raw: ``CharacterWorlds`` of the same bodies, same ``SimConfig`` (substeps, solver), PD every substep,
  random small PD offsets copied in each frame, ``CharacterWorlds.step`` (graph-captured substeps).

Sanity before timing (after the warm-up frames): obs, rewards and state finite, every pelvis above the
ground. The device is synchronized before every clock read. One JSON line per case, printed and appended
to ``benchmarks/results/<date>-<device>.jsonl``.

    python benchmarks/env_throughput.py                         # CPU: 4 and 16 envs
    python benchmarks/env_throughput.py --device cuda:0         # 1024, 4096, 8192 envs
    python benchmarks/env_throughput.py --device cuda:0 --envs 4096 --populations presets --frames 300
"""

from __future__ import annotations

import argparse
import datetime
import json
import logging
import platform
import time
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

import numpy as np
import torch
import warp as wp

import shapeverse_warp.sim.world as sim_world
from shapeverse_warp.env.factory import base_body, make_env, tile_bodies
from shapeverse_warp.env.imitation_env import EnvConfig
from shapeverse_warp.sim.graph import FrameGraph
from shapeverse_warp.sim.world import CharacterWorlds, SimConfig

RESULTS = Path(__file__).resolve().parent / "results"
PRESET_NAMES = ["base", "small_1", "small_2", "large_1", "large_2"]
RANDOM_DISTINCT = 512
"""Distinct random bodies, tiled beyond that: every world has its own parameter rows either way, so the
solver's cost does not depend on how many are distinct; building thousands of distinct ones only costs
setup time."""

_rest_overlap_pairs = sim_world.rest_overlap_pairs


def _rest_overlap_pairs_unique(bodies, margin: float = 0.01):
    """``rest_overlap_pairs`` evaluated on the distinct bodies only (same answer: it is a union over bodies).
    Setup-time shortcut for large tiled populations; the function loops over bodies in Python."""
    n = bodies.count
    key = np.concatenate([bodies.joint_offset.reshape(n, -1), bodies.capsule_center.reshape(n, -1),
                          bodies.capsule_axis.reshape(n, -1), bodies.capsule_half_length, bodies.capsule_radius],
                         axis=1)
    _, first = np.unique(key, axis=0, return_index=True)
    return _rest_overlap_pairs(bodies.select(np.sort(first)), margin)


def population(kind: str, env_count: int, seed: int = 0) -> list:
    """Body specs (preset names or β dicts) of a population; env i gets ``specs[i % len(specs)]``."""
    if kind == "presets":
        return list(PRESET_NAMES)
    if kind == "random":
        rng = np.random.default_rng(seed)
        distinct = min(env_count, RANDOM_DISTINCT)
        betas = np.clip(rng.normal(size=(distinct, 2)), -2.5, 2.5)
        return [{"betas": [float(b) for b in betas[i]], "gender": "male" if i % 2 == 0 else "female"}
                for i in range(distinct)]
    raise ValueError(f"--populations: unknown population {kind!r} (presets, random)")


def _versions() -> dict:
    out = {"python": platform.python_version()}
    for name in ("warp-lang", "newton", "mujoco-warp", "torch", "numpy"):
        try:
            out[name] = version(name)
        except PackageNotFoundError:
            pass
    return out


def _timed(device, fn, frames: int) -> float:
    wp.synchronize_device(device)
    start = time.perf_counter()
    for i in range(frames):
        fn(i)
    wp.synchronize_device(device)
    return time.perf_counter() - start


def bench_env(specs, env_count, device, sim_cfg: SimConfig, warmup: int, frames: int,
              seed: int) -> tuple[float, bool, dict]:
    """Full env-steps/s of ``ImitationEnv.step`` with random small actions; (steps/s, sane, details)."""
    n = env_count
    env = make_env(specs, "walk", EnvConfig(num_envs=n, seed=seed), sim_cfg=sim_cfg, device=device)
    env.reset()
    gen = torch.Generator(device=env.device).manual_seed(seed)
    bank = [torch.rand(n, env.num_actions, generator=gen, device=env.device) * 0.2 - 0.1 for _ in range(8)]
    dones = 0
    for i in range(warmup):
        obs, rewards, done, _ = env.step(bank[i % len(bank)])
        dones += int(done.sum())
    sane = bool(torch.isfinite(obs).all() and torch.isfinite(rewards).all()
                and np.isfinite(env.sim.body_pos.numpy()).all() and (env.sim.body_pos.numpy()[:, 0, 2] > 0.0).all())
    elapsed = _timed(env.wp_device, lambda i: env.step(bank[i % len(bank)]), frames)
    details = {"warmup_dones": dones, "env_step_ms": 1e3 * elapsed / frames, "num_obs": env.num_obs,
               "num_actions": env.num_actions}
    return n * frames / elapsed, sane, details


def bench_raw(bodies, device, sim_cfg: SimConfig, warmup: int, frames: int, seed: int) -> tuple[float, bool, dict]:
    """Raw physics: CharacterWorlds.step (captured with the state commit, as the env does) with random small
    PD offsets copied in every frame."""
    sim = CharacterWorlds(bodies, sim_cfg, device=device, base_subtree_mass=base_body().subtree_mass[0])
    state, state_next, control = sim.state(), sim.state(), sim.control()
    graph = FrameGraph(sim.device, enabled=sim_cfg.use_graph and sim.graph_supported())
    rng = np.random.default_rng(seed)
    bank = [wp.array(rng.uniform(-0.05, 0.05, size=(bodies.count, sim.body_count, 3)).astype(np.float32),
                     dtype=wp.vec3, device=sim.device) for _ in range(8)]

    def physics():
        sim.step(state, state_next, control)
        state.assign(state_next)

    def frame(i):
        wp.copy(control.action, bank[i % len(bank)])
        graph.launch(physics)

    for i in range(warmup):
        frame(i)
    sim.read_state(state)
    pos = sim.body_pos.numpy()
    sane = bool(np.isfinite(pos).all() and np.isfinite(state.joint_qd.numpy()).all() and (pos[:, 0, 2] > 0.0).all())
    elapsed = _timed(sim.device, frame, frames)
    details = {"raw_step_ms": 1e3 * elapsed / frames}
    return bodies.count * frames / elapsed, sane, details


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--envs", type=int, nargs="+", default=None,
                        help="env counts (default: 1024 4096 8192 on CUDA, 4 16 on the CPU)")
    parser.add_argument("--populations", nargs="+", default=["presets", "random"], choices=["presets", "random"])
    parser.add_argument("--frames", type=int, default=None, help="timed frames (default: 200 CUDA, 20 CPU)")
    parser.add_argument("--warmup", type=int, default=None, help="untimed frames first (default: 20 CUDA, 5 CPU)")
    parser.add_argument("--substeps", type=int, default=SimConfig.substeps)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--no-save", action="store_true", help="print only, do not append to results/")
    args = parser.parse_args(argv)

    wp.config.log_level = logging.WARNING  # silence per-module load messages
    wp.init()
    device = wp.get_device(args.device)
    cuda = device.is_cuda
    envs = args.envs or ([1024, 4096, 8192] if cuda else [4, 16])
    frames = args.frames or (200 if cuda else 20)
    warmup = args.warmup or (20 if cuda else 5)
    sim_cfg = SimConfig(substeps=args.substeps)
    sim_world.rest_overlap_pairs = _rest_overlap_pairs_unique  # setup only; identical result
    versions = _versions()
    device_name = device.name if cuda else platform.processor() or "cpu"
    alias = "cuda" if cuda else "cpu"
    lines = []
    for kind in args.populations:
        for n in envs:
            specs = population(kind, n, args.seed)
            t0 = time.perf_counter()
            raw, raw_sane, raw_details = bench_raw(tile_bodies(specs, n), device, sim_cfg, warmup, frames, args.seed)
            full, env_sane, env_details = bench_env(specs, n, device, sim_cfg, warmup, frames, args.seed)
            record = {
                "benchmark": "env_throughput", "device": str(device), "device_name": device_name,
                "population": kind, "distinct_bodies": min(n, len(specs)),
                "envs": n, "substeps": sim_cfg.substeps, "fps": sim_cfg.fps, "frames": frames, "warmup": warmup,
                "env_steps_per_s": round(full, 2), "raw_env_steps_per_s": round(raw, 2),
                "ratio": round(full / raw, 4), "sane": env_sane and raw_sane, "env_sane": env_sane,
                "raw_sane": raw_sane, **env_details, **raw_details,
                "wall_s": round(time.perf_counter() - t0, 1), "versions": versions,
                "date": datetime.date.today().isoformat(),
            }
            line = json.dumps(record)
            print(line, flush=True)
            lines.append(line)
            if cuda:
                torch.cuda.empty_cache()
    if not args.no_save:
        RESULTS.mkdir(parents=True, exist_ok=True)
        out = RESULTS / f"{datetime.date.today().isoformat()}-{alias}.jsonl"
        with open(out, "a") as f:
            f.write("\n".join(lines) + "\n")
        print(f"appended {len(lines)} lines to {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
