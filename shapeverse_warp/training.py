"""The main job: build the env, train PPO, evaluate every body at the end.

``train.py`` at the repository root is a thin hydra entry point that builds the run's settings tree
(:func:`shapeverse_warp.config.run_settings`) and calls :func:`run_training` with it.
"""

from __future__ import annotations

import logging
import os
from pathlib import Path

from shapeverse_warp.config import resolve_device, run_body_specs
from shapeverse_warp.env.factory import build_env
from shapeverse_warp.errors import ConfigError
from shapeverse_warp.settings import RunSettings

__all__ = ["build_env", "init_source", "run_body_specs", "run_training"]

log = logging.getLogger("shapeverse_warp")


def _resume_target(run: RunSettings, run_dir: Path) -> Path | None:
    resume = run.train.resume
    if resume in (False, None, "false", "False", ""):
        return None
    if resume in (True, "true", "True"):
        return run_dir / "checkpoints"
    from shapeverse_warp.rl import pretrained

    if pretrained.is_pretrained(str(resume)):
        raise ConfigError(f"train.resume: {resume} is a shipped policy without optimizer or env state; "
                          f"start a new run from it with train.init={resume}")
    path = Path(str(resume))
    if not path.exists():
        raise ConfigError(f"train.resume: {path} does not exist")
    return path


def init_source(run: RunSettings, device: str) -> str | None:
    """Where a fresh run's policy comes from: None (from scratch), ``pretrained[:<name>]`` or a path.
    ``train.init=auto`` is the shipped policy on the CPU and scratch on CUDA."""
    init = str(run.train.init).strip()
    if init == "auto":
        init = "scratch" if device.startswith("cuda") else "pretrained"
    if init == "scratch":
        return None
    from shapeverse_warp.rl import pretrained

    if not pretrained.is_pretrained(init) and not Path(init).exists():
        raise ConfigError(f"train.init: {init!r} is not auto, scratch, pretrained, pretrained:<name> "
                          "or an existing checkpoint path")
    return init


def run_training(run: RunSettings, run_dir: Path) -> Path | None:
    """Train as configured, in ``run_dir``; returns the final checkpoint path (None on ranks other than 0
    of a distributed run).

    ``run_dir`` is locked (:class:`~shapeverse_warp.outputs.RunLock`, ``run_dir/.lock``) for the whole run,
    the closing evaluation included, by rank 0: a second run into the same directory fails at once, naming
    the directory and the pid of this one. The lock is released however the run ends (an error, SIGINT or
    SIGTERM included)."""
    from shapeverse_warp.outputs import RunLock

    if run.train.max_iterations < 1:
        raise ConfigError(f"train.max_iterations: must be >= 1, got {run.train.max_iterations}")
    if os.environ.get("RANK", "0") != "0":  # the other ranks of a distributed run share rank 0's directory
        return _train(run, Path(run_dir))
    with RunLock(run_dir):
        return _train(run, Path(run_dir))


def _train(run: RunSettings, run_dir: Path) -> Path | None:
    """:func:`run_training` with ``run_dir`` locked."""
    from shapeverse_warp.rl.runner import OnPolicyRunner

    device = resolve_device(run.train.device)
    distributed = None
    rank = 0
    if run.train.distributed:
        from shapeverse_warp.rl.distributed import init_distributed

        distributed = init_distributed(device)
        rank = distributed.rank
        device = str(distributed.device) if distributed.device.type == "cuda" else "cpu"
    # Each rank takes its own slice of the body population and its own reset phases.
    specs = run_body_specs(run)
    offset = (rank * int(run.train.num_envs)) % len(specs)
    from shapeverse_warp.progress import heartbeat

    with heartbeat(f"building {int(run.train.num_envs)} envs ({len(specs)} bodies)"):
        env = build_env(run, device, body_specs=specs[offset:] + specs[:offset], seed=int(run.env.seed) + rank)
    target = _resume_target(run, run_dir)
    init = init_source(run, device) if target is None else None
    s = run.finetuned() if init is not None else run
    names = sorted(set(env.bodies.names))
    shown = names if len(names) <= 12 else [n for n in names if not n.startswith("random_")]
    log.info("device %s, %d envs, bodies %s%s, clip %s, obs %d, actions %d", device, env.num_envs, shown,
             f" and {len(names) - len(shown)} random ones" if len(shown) < len(names) else "",
             ", ".join(env.library.names),
             env.num_obs, env.num_actions)
    warm = getattr(env, "warm_up_report", {})
    if "modules" in warm.get("warm_up", {}):
        pre, step = warm["prefetch"], warm["warm_up"]
        log.info("start-up: %d + %d Warp modules loaded by %d threads in %.1f + %.1f s (sim.compile_workers)",
                 pre.get("modules", 0), step["modules"], step["workers"], pre.get("load_s", 0.0), step["load_s"])
    else:
        log.info("start-up: env built, Warp modules compiled at their first launch (sim.compile_workers <= 1)")
    runner = OnPolicyRunner(env, s.ppo, log_dir=run_dir, device=env.device, seed=run.train.seed,
                            distributed=distributed, progress_bar=run.train.progress_bar,
                            keep_checkpoints=int(run.train.keep_checkpoints))
    path = None
    if target is not None:
        path = runner.resume(target)
        log.info("resumed from %s at iteration %d", path, runner.iteration)
    elif init is not None:
        path = runner.initialize(init)
        update = (f"KL-bounded update: {', '.join(f'{k}={v}' for k, v in s.ppo_finetune.items())}"
                  if s.ppo_finetune else "the full PPO step, train.kl_bounded=false")
        log.info("init: fine-tuning %s (%s; %s); train.init=scratch learns from scratch",
                 init if str(path) == init else f"{init} = {path}",
                 "train.init=auto on the CPU" if str(run.train.init) == "auto" else f"train.init={run.train.init}",
                 update)
    else:
        log.info("init: from scratch (%s)", "train.init=auto on CUDA" if str(run.train.init) == "auto"
                 else "train.init=scratch")
    keep_best = _keep_best(run, device, rank, run_dir, target, init, path)
    remaining = int(run.train.max_iterations) - runner.iteration
    if remaining > 0:
        runner.learn(remaining, save_interval=int(run.train.save_interval),
                     on_save=keep_best.consider if keep_best is not None else None)
    from shapeverse_warp.rl.runner import resolve_checkpoint

    if distributed is not None:
        from shapeverse_warp.rl.distributed import shutdown_distributed

        # Rank 0 alone writes checkpoints, logs and the evaluation; the others wait (at the shutdown
        # barrier) for its last save.
        shutdown_distributed()
        if rank != 0:
            return None
    checkpoint = resolve_checkpoint(run_dir / "checkpoints")
    if keep_best is not None:
        checkpoint = keep_best.finish()
    if run.train.evaluate_at_end:
        from shapeverse_warp.evaluation import run_evaluation

        result = run_evaluation(run, checkpoint, run_dir / "evaluation")
        if keep_best is not None and result.get("outputs", {}).get("report"):
            from shapeverse_warp.atomic import atomic_write_text
            from shapeverse_warp.keep_best import report_section

            report = Path(result["outputs"]["report"])
            atomic_write_text(report, report.read_text() + "\n" + report_section(keep_best.state))
    return checkpoint


def _keep_best(run: RunSettings, device: str, rank: int, run_dir: Path, target, init, path):
    """The run's :class:`~shapeverse_warp.keep_best.KeepBest` (rank 0 of a run from a trained policy with
    ``train.keep_best``; a resumed one continues its ``keep_best.json``), else None."""
    from shapeverse_warp.keep_best import STATE_NAME, KeepBest

    if rank != 0 or not run.train.keep_best:
        return None
    checkpoint_dir = run_dir / "checkpoints"
    if target is not None:
        import json

        try:
            start = json.loads((checkpoint_dir / STATE_NAME).read_text())["start_path"]
        except (OSError, ValueError, KeyError, TypeError):
            return None  # a run from scratch, or one without keep-best
        return KeepBest(run, device, Path(start), checkpoint_dir)
    if init is None:
        return None
    return KeepBest(run, device, Path(path), checkpoint_dir)
