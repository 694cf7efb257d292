"""Time to quality: train a population on one device and evaluate it at fixed marks of training wall-clock.

Usage:
    python benchmarks/time_to_quality.py [--run-dir DIR] [--mark-s 60] [--max-wall-s 540] [--until walk|mpjpe]
        [--mpjpe-mm 30] [--seconds 5] [--start-phases 2] [--tag NAME] [hydra overrides ...]

Training is exactly the main job's (``train.py``: same config composition, env, runner, init), here from
scratch by default on CUDA (``train.init=auto``). Every ``--mark-s`` seconds of *training* wall-clock
(evaluation time is excluded and reported separately), the current policy's mean action is rolled out for
``--seconds`` from clip time 0 and ``--start-phases`` seeded random phases for every body, and one JSON
line is printed and appended to ``benchmarks/results/<date>-<device>.jsonl``:

    benchmark "time_to_quality", device, device_name, commit, tag, experiment, overrides, envs, wall_s
    (training wall-clock since the start, across resumed calls), elapsed_s (including evaluations and
    start-up), iteration, samples, success_rate (body → fraction of start phases that never terminate),
    mpjpe_mm (body → mean over phases), walking (bodies with success ≥ 0.95), versions. With a motion library
    (``motion.clips=[walk,run]``) every body is evaluated in every clip and the keys are ``clip/body``
    (``clips`` lists them); "every body walks" then means every body in every clip.

It stops when every body walks (``--until walk``) or also tracks within ``--mpjpe-mm`` (``--until mpjpe``),
or when ``--max-wall-s`` of training is spent in this call (per call, not in all); the run state is saved in
``--run-dir`` at every mark and at the end, so the next call (same arguments) resumes it, wall-clock
included. ``--export PATH`` also writes the final
policy without optimizer and per-rank state (a few MB, for shipping); ``--snapshot-every N`` writes such a
policy every N iterations to ``<run-dir>/snapshots/it_<iteration>.pt`` (to follow a long training afterwards).
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import torch
import warp as wp

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))
from sim_throughput import _versions as versions  # noqa: E402


def commit() -> str:
    if os.environ.get("SHAPEVERSE_COMMIT"):
        return os.environ["SHAPEVERSE_COMMIT"]
    try:
        return subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True,
                              check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def compose(overrides: list[str]):
    from hydra import compose as hydra_compose
    from hydra import initialize_config_dir

    from shapeverse_warp.config import register

    register()
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base=None):
        return hydra_compose(config_name="config", overrides=overrides)


def strip_checkpoint(src: Path, dst: Path) -> None:
    """The checkpoint without optimizer and per-rank state (what the package ships)."""
    data = torch.load(src, map_location="cpu", weights_only=True)
    data.pop("optimizer", None)
    data.pop("rank_states", None)
    dst.parent.mkdir(parents=True, exist_ok=True)
    torch.save(data, dst)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run-dir", type=Path, default=Path("/tmp/time_to_quality"))
    parser.add_argument("--mark-s", type=float, default=60.0)
    parser.add_argument("--max-wall-s", type=float, default=540.0)
    parser.add_argument("--until", choices=("walk", "mpjpe", "never"), default="walk")
    parser.add_argument("--mpjpe-mm", type=float, default=30.0)
    parser.add_argument("--seconds", type=float, default=5.0)
    parser.add_argument("--start-phases", type=int, default=2)
    parser.add_argument("--chunk", type=int, default=10, help="iterations between clock reads")
    parser.add_argument("--tag", default="")
    parser.add_argument("--export", type=Path, default=None)
    parser.add_argument("--snapshot-every", type=int, default=0)
    parser.add_argument("overrides", nargs="*", default=["+experiment=population"])
    args = parser.parse_args()

    from shapeverse_warp.config import resolve_device, run_settings
    from shapeverse_warp.evaluation import WALKS_AT, phase_table, rollout_policy, start_phases
    from shapeverse_warp.rl.runner import OnPolicyRunner, resolve_checkpoint
    from shapeverse_warp.training import build_env, init_source

    started = time.time()
    cfg = run_settings(compose(list(args.overrides)))
    device = resolve_device(cfg.train.device)
    run_dir = args.run_dir
    state_file = run_dir / "time_to_quality.json"
    state = json.loads(state_file.read_text()) if state_file.is_file() else {"wall_s": 0.0, "next_mark": 0.0}

    env = build_env(cfg, device)
    resuming = (run_dir / "checkpoints" / "latest").is_file()
    init = None if resuming else init_source(cfg, device)
    s = cfg.finetuned() if init is not None else cfg
    runner = OnPolicyRunner(env, s.ppo, log_dir=run_dir, device=env.device, seed=cfg.train.seed,
                            progress_bar=False, keep_checkpoints=3)
    if resuming:
        runner.resume(run_dir)
    elif init is not None:
        runner.initialize(init)

    specs = list(dict.fromkeys(cfg.body.bodies))
    phases = start_phases(args.start_phases, 0)
    clip_names = list(env.library.names)
    per_clip = len(specs) * len(phases)
    eval_env = build_env(cfg, device, body_specs=specs, num_envs=per_clip * len(clip_names), random_start=False,
                         max_episode_length=10**9)
    eval_env.set_start_phases(np.tile(np.repeat(phases, len(specs)), len(clip_names)))
    eval_env.set_clips(np.repeat(np.arange(len(clip_names)), per_clip))
    eval_env.set_theta(eval_env.theta_np.copy())  # each body's shape θ, never sampled
    frames = int(round(args.seconds / eval_env.frame_dt))
    dev = wp.get_device(device)
    results = ROOT / "benchmarks" / "results" / f"{datetime.date.today()}-{str(dev).replace(':', '')}.jsonl"
    results.parent.mkdir(parents=True, exist_ok=True)

    @torch.no_grad()
    def policy(obs):
        return runner.actor_critic.act_inference(runner._normalize(obs.to(runner.device)))

    def evaluate() -> dict:
        runner.actor_critic.eval()
        rollout = rollout_policy(eval_env, policy, frames)
        table = {}
        for c, name in enumerate(clip_names):
            part = phase_table(rollout.select(np.arange(c * per_clip, (c + 1) * per_clip)), len(specs), phases,
                               float(eval_env.library.durations[c]))
            table.update(part if len(clip_names) == 1 else {f"{name}/{k}": v for k, v in part.items()})
        runner.actor_critic.train()
        row = {
            "benchmark": "time_to_quality", "device": str(dev), "device_name": dev.name, "commit": commit(),
            "tag": args.tag, "experiment": [o for o in args.overrides if "experiment" in o],
            "overrides": list(args.overrides), "envs": env.num_envs, "wall_s": round(state["wall_s"], 1),
            "elapsed_s": round(time.time() - started, 1), "iteration": runner.iteration,
            "samples": runner.iteration * runner.cfg.num_steps_per_env * env.num_envs,
            "success_rate": {k: v["success_rate"] for k, v in table.items()},
            "mpjpe_mm": {k: (None if v["mpjpe_mm"] is None else round(v["mpjpe_mm"], 1)) for k, v in table.items()},
            "walking": sorted(k for k, v in table.items() if v["success_rate"] >= WALKS_AT),
            "start_phases": len(phases), "eval_seconds": args.seconds, "clips": clip_names, "versions": versions(),
        }
        print(json.dumps(row), flush=True)
        with open(results, "a") as file:
            file.write(json.dumps(row) + "\n")
        return row

    def done(row) -> bool:
        walking = len(row["walking"]) == len(specs) * len(clip_names)
        if args.until == "walk":
            return walking
        if args.until == "mpjpe":
            return walking and all(v is not None and v <= args.mpjpe_mm for v in row["mpjpe_mm"].values())
        return False

    call_wall = 0.0
    finished = False
    try:
        while call_wall < args.max_wall_s:
            if state["wall_s"] >= state["next_mark"]:
                row = evaluate()
                state["next_mark"] += args.mark_s
                if done(row):
                    finished = True
                    break
                # A checkpoint and the state at every mark: a call cut short (its machine taken back, a
                # limit reached) loses at most one mark's training.
                runner._save_to_log_dir()
                run_dir.mkdir(parents=True, exist_ok=True)
                state_file.write_text(json.dumps(state))
            wp.synchronize_device(dev)
            tick = time.time()
            runner.learn(args.chunk, save_interval=0, save_at_end=False)
            wp.synchronize_device(dev)
            step = time.time() - tick
            state["wall_s"] += step
            call_wall += step
            if args.snapshot_every > 0 and runner.iteration // args.snapshot_every > state.get("snapshots", 0):
                state["snapshots"] = runner.iteration // args.snapshot_every
                runner._save_to_log_dir()
                strip_checkpoint(resolve_checkpoint(run_dir), run_dir / "snapshots" / f"it_{runner.iteration:05d}.pt")
    finally:
        runner._save_to_log_dir()
        runner.close()
        state["finished"] = finished
        run_dir.mkdir(parents=True, exist_ok=True)
        state_file.write_text(json.dumps(state))
    if not finished:
        evaluate()
    if args.export is not None:
        strip_checkpoint(resolve_checkpoint(run_dir), args.export)
        print(f"exported {args.export}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
