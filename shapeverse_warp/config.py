"""Hydra structured-config schemas: one group per concern, typed, validated when composed.

``conf/config.yaml`` lists the groups (body, motion, sim, control, reward, env, ppo, train, export);
experiment files (``conf/experiment/*.yaml``, ``# @package _global_``) override them and are selected with
``+experiment=NAME`` (``experiment`` is deliberately not in the defaults list). The schemas are registered
in hydra's ConfigStore as ``<group>/schema`` and are the base of each group's default file, so unknown
keys and wrong types fail at composition with hydra's error naming the key.

Each schema mirrors the runtime settings class of its module (field for field; a test checks it).
"""

from __future__ import annotations

import logging
import re
from dataclasses import dataclass, field, fields
from typing import Any

from hydra.core.config_store import ConfigStore
from omegaconf import DictConfig, OmegaConf

from shapeverse_warp.errors import ConfigError


@dataclass
class BodySchema:
    """Which bodies the envs get. ``bodies``: preset names or dicts with keys among preset, betas, height,
    mass, bmi, gender, name; env i gets ``bodies[i % len(bodies)]``. ``base``: the base body B (θ = 0)."""

    bodies: list[Any] = field(default_factory=lambda: ["base"])
    base: Any = "base"


@dataclass
class MotionSchema:
    """Reference clip: an embedded name (walk, run) or a file path (AMASS .npz, .bvh, DeepMimic .txt/.json)."""

    clip: str = "walk"


@dataclass
class SimSchema:
    fps: float = 60.0
    substeps: int = 4
    solver: str = "mujoco_warp"
    iterations: int = 20
    ls_iterations: int = 10
    integrator: str = "implicitfast"
    cone: str = "pyramidal"
    friction: float = 1.0
    armature: float = 0.02
    self_collision: bool = True
    revolute_as_spherical: bool = False
    nconmax: int | None = None
    njmax: int | None = None
    use_graph: bool = True


@dataclass
class ControlSchema:
    gains: dict[str, list[float]] | None = None
    scale_with_subtree_mass: bool = True
    damping_in_solver: bool = True
    action_scale: float = 0.5
    action_clip: float = 1.0


@dataclass
class RewardSchema:
    weights: list[float] = field(default_factory=lambda: [0.65, 0.1, 0.15, 0.1])
    scales: list[float] = field(default_factory=lambda: [2.0, 0.1, 40.0, 10.0])
    energy_k: float = 1.0e-9
    theta_scale: float = 0.1
    theta_max: float = 0.5


@dataclass
class EnvSchema:
    num_envs: int = 8
    max_episode_length: int = 300
    early_termination: bool = True
    pelvis_fraction: float = 0.3
    head_fraction: float = 0.5
    contact_height: float = 0.005
    tracking_threshold: float = 0.25
    velocity_bound: float = 50.0
    random_start: bool = True
    seed: int = 0
    use_graph: bool = True


@dataclass
class PPOSchema:
    num_steps_per_env: int = 24
    num_learning_epochs: int = 5
    num_mini_batches: int = 4
    learning_rate: float = 3e-4
    schedule: str = "adaptive"
    desired_kl: float = 0.01
    min_learning_rate: float = 1e-5
    max_learning_rate: float = 1e-2
    gamma: float = 0.99
    lam: float = 0.95
    clip_param: float = 0.2
    use_clipped_value_loss: bool = True
    value_loss_coef: float = 1.0
    entropy_coef: float = 0.0
    max_grad_norm: float = 1.0
    advantage_normalization: str = "batch"
    bootstrap_time_outs: bool = True
    init_noise_std: float = 0.3
    actor_hidden_dims: list[int] = field(default_factory=lambda: [512, 256, 128])
    critic_hidden_dims: list[int] = field(default_factory=lambda: [512, 256, 128])
    activation: str = "elu"
    normalize_observations: bool = True
    obs_clip: float = 5.0


@dataclass
class TrainSchema:
    """Run settings. ``device``: auto (CUDA when Warp sees one, else CPU), cpu, cuda:0. ``num_envs``: envs
    (per rank). ``resume``: false, true (latest checkpoint in the run directory) or a checkpoint path."""

    max_iterations: int = 100
    seed: int = 0
    device: str = "auto"
    num_envs: int = 8
    resume: Any = False
    save_interval: int = 10
    distributed: bool = False
    progress_bar: bool = True
    evaluate_at_end: bool = True


@dataclass
class ExportSchema:
    """Outputs of evaluation: USD stage, preview PNG, biomechanics report."""

    usd: bool = True
    usd_path: str = "rollout.usdc"
    preview: bool = True
    report: bool = True
    seconds: float = 6.0
    settle_seconds: float = 1.0
    character_spacing_m: float = 1.5
    ghost: bool = True


@dataclass
class Config:
    body: BodySchema = field(default_factory=BodySchema)
    motion: MotionSchema = field(default_factory=MotionSchema)
    sim: SimSchema = field(default_factory=SimSchema)
    control: ControlSchema = field(default_factory=ControlSchema)
    reward: RewardSchema = field(default_factory=RewardSchema)
    env: EnvSchema = field(default_factory=EnvSchema)
    ppo: PPOSchema = field(default_factory=PPOSchema)
    train: TrainSchema = field(default_factory=TrainSchema)
    export: ExportSchema = field(default_factory=ExportSchema)
    checkpoint: str | None = None


GROUPS = {
    "body": BodySchema, "motion": MotionSchema, "sim": SimSchema, "control": ControlSchema,
    "reward": RewardSchema, "env": EnvSchema, "ppo": PPOSchema, "train": TrainSchema, "export": ExportSchema,
}


def _cuda_available() -> bool:
    import warp as wp

    wp.config.log_level = logging.WARNING  # silence per-module load messages
    wp.init()
    return wp.is_cuda_available()


def _by_device(device: str, cuda_value, cpu_value):
    """Resolver ``${sv.by_device:${train.device},CUDA_VALUE,CPU_VALUE}``: the config, not code, picks sizes."""
    use_cuda = device.startswith("cuda") or (device == "auto" and _cuda_available())
    return cuda_value if use_cuda else cpu_value


def register() -> None:
    """Register the schemas and resolvers (idempotent)."""
    if not OmegaConf.has_resolver("sv.by_device"):
        OmegaConf.register_new_resolver("sv.by_device", _by_device)
    cs = ConfigStore.instance()
    cs.store(name="config_schema", node=Config)
    for group, schema in GROUPS.items():
        cs.store(group=group, name="schema", node=schema)


def resolve_device(device: str) -> str:
    """``auto`` -> "cuda:0" when Warp sees a GPU, else "cpu"; "cpu", "cuda" and "cuda:N" as given.

    Raises:
        ConfigError: any other name, or a CUDA device when Warp sees none.
    """
    if device == "auto":
        return "cuda:0" if _cuda_available() else "cpu"
    if not isinstance(device, str) or not re.fullmatch(r"cpu|cuda(:\d+)?", device):
        raise ConfigError(f"train.device: {device!r} is not auto, cpu, cuda or cuda:N")
    if device.startswith("cuda") and not _cuda_available():
        raise ConfigError(f"train.device: {device!r} but Warp sees no CUDA device (use cpu or auto)")
    return device


def check_groups(cfg: DictConfig) -> None:
    """Keys added to a group with ``+group.key=value`` (which hydra accepts even on a typed group) are
    rejected, naming the key, before they reach a settings class.

    Raises:
        ConfigError: ``group.key: unknown key`` with the group's known keys.
    """
    for group, schema in GROUPS.items():
        if group not in cfg:
            continue
        known = {f.name for f in fields(schema)}
        unknown = sorted(set(cfg[group].keys()) - known)
        if unknown:
            raise ConfigError(f"{group}.{unknown[0]}: unknown key; {group} has {', '.join(sorted(known))}")
