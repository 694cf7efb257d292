"""The main job: compose settings, build the env, train PPO, evaluate every body at the end.

``train.py`` at the repository root is a thin hydra entry point that calls :func:`run_training`.
"""

from __future__ import annotations

import logging
from pathlib import Path

from omegaconf import DictConfig, OmegaConf

from shapeverse_warp.config import check_groups, resolve_device
from shapeverse_warp.env.factory import make_env
from shapeverse_warp.env.imitation_env import EnvConfig, ImitationEnv, RewardConfig
from shapeverse_warp.errors import ConfigError
from shapeverse_warp.rl.ppo import PPOConfig
from shapeverse_warp.sim.world import ControlConfig, SimConfig

log = logging.getLogger("shapeverse_warp")


def settings(cfg: DictConfig) -> dict:
    """Runtime settings objects from a composed config (ConfigError for a key no schema has)."""
    check_groups(cfg)

    def plain(node):
        return OmegaConf.to_container(node, resolve=True)

    reward = plain(cfg.reward)
    return {
        "sim": SimConfig(**plain(cfg.sim)),
        "control": ControlConfig(**plain(cfg.control)),
        "reward": RewardConfig(**{**reward, "weights": tuple(reward["weights"]), "scales": tuple(reward["scales"])}),
        "env": EnvConfig(**plain(cfg.env)),
        "ppo": PPOConfig(**plain(cfg.ppo)),
    }


def build_env(cfg: DictConfig, device: str, body_specs=None, **env_overrides) -> ImitationEnv:
    """The imitation env a config describes (optionally other bodies / env settings, e.g. for evaluation)."""
    s = settings(cfg)
    env_cfg = s["env"]
    for key, value in env_overrides.items():
        setattr(env_cfg, key, value)
    specs = list(OmegaConf.to_container(cfg.body.bodies, resolve=True)) if body_specs is None else body_specs
    base = OmegaConf.to_container(cfg.body, resolve=True)["base"]
    from shapeverse_warp.body.select import resolve_bodies

    return make_env(specs, cfg.motion.clip, env_cfg, s["reward"], s["sim"], s["control"], device=device,
                    base=resolve_bodies([base]))


def _resume_target(cfg: DictConfig, run_dir: Path) -> Path | None:
    resume = cfg.train.resume
    if resume in (False, None, "false", "False", ""):
        return None
    if resume in (True, "true", "True"):
        return run_dir / "checkpoints"
    path = Path(str(resume))
    if not path.exists():
        raise ConfigError(f"train.resume: {path} does not exist")
    return path


def run_training(cfg: DictConfig, run_dir: Path) -> Path | None:
    """Train as configured, in ``run_dir``; returns the final checkpoint path (None on ranks other than 0
    of a distributed run)."""
    from shapeverse_warp.rl.runner import OnPolicyRunner

    if cfg.train.max_iterations < 1:
        raise ConfigError(f"train.max_iterations: must be >= 1, got {cfg.train.max_iterations}")
    device = resolve_device(cfg.train.device)
    distributed = None
    rank = 0
    if cfg.train.distributed:
        from shapeverse_warp.rl.distributed import init_distributed

        distributed = init_distributed(device)
        rank = distributed.rank
        device = str(distributed.device) if distributed.device.type == "cuda" else "cpu"
    # Each rank takes its own slice of the body population and its own reset phases.
    specs = list(OmegaConf.to_container(cfg.body.bodies, resolve=True))
    offset = (rank * int(cfg.train.num_envs)) % len(specs)
    env = build_env(cfg, device, body_specs=specs[offset:] + specs[:offset], seed=int(cfg.env.seed) + rank)
    s = settings(cfg)
    log.info("device %s, %d envs, bodies %s, clip %s, obs %d, actions %d", device, env.num_envs,
             sorted(set(env.bodies.names)), cfg.motion.clip, env.num_obs, env.num_actions)
    runner = OnPolicyRunner(env, s["ppo"], log_dir=run_dir, device=env.device, seed=cfg.train.seed,
                            distributed=distributed, progress_bar=cfg.train.progress_bar)
    target = _resume_target(cfg, run_dir)
    if target is not None:
        path = runner.resume(target)
        log.info("resumed from %s at iteration %d", path, runner.iteration)
    remaining = int(cfg.train.max_iterations) - runner.iteration
    if remaining > 0:
        runner.learn(remaining, save_interval=int(cfg.train.save_interval))
    from shapeverse_warp.rl.runner import resolve_checkpoint

    if distributed is not None:
        from shapeverse_warp.rl.distributed import shutdown_distributed

        # Rank 0 alone writes checkpoints, logs and the evaluation; the others wait (at the shutdown
        # barrier) for its last save.
        shutdown_distributed()
        if rank != 0:
            return None
    checkpoint = resolve_checkpoint(run_dir / "checkpoints")
    if cfg.train.evaluate_at_end:
        from shapeverse_warp.evaluation import run_evaluation

        run_evaluation(cfg, checkpoint, run_dir / "evaluation")
    return checkpoint
