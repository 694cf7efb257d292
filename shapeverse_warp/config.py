"""Hydra structured-config schemas: one group per concern, typed, validated when composed.

``conf/config.yaml`` lists the groups (body, motion, sim, control, reward, env, ppo, train, export);
experiment files (``conf/experiment/*.yaml``, ``# @package _global_``) override them and are selected with
``+experiment=NAME`` (``experiment`` is deliberately not in the defaults list). The schemas are registered
in hydra's ConfigStore as ``<group>/schema`` and are the base of each group's default file, so unknown
keys and wrong types fail at composition with hydra's error naming the key.

Every group's schema is generated from its runtime settings class in :mod:`shapeverse_warp.settings`
(:func:`schema_of`), so a default lives in one place; :func:`run_settings` turns a composed config into the
typed tree :class:`~shapeverse_warp.settings.RunSettings`, once, at the entry.
"""

from __future__ import annotations

import copy
import dataclasses
import logging
import re
import types
import typing
from dataclasses import dataclass, field, fields
from typing import Any, Optional

from hydra.core.config_store import ConfigStore
from omegaconf import DictConfig, OmegaConf

from shapeverse_warp.errors import ConfigError
from shapeverse_warp.settings import (
    BY_DEVICE,
    BodyConfig,
    ControlConfig,
    EnvConfig,
    ExportConfig,
    MotionConfig,
    PPOConfig,
    RewardConfig,
    RunSettings,
    SimConfig,
    TrainConfig,
)


def _omegaconf_type(annotation):
    """The OmegaConf-compatible type of a runtime settings field (tuples become lists, ``X | None``
    becomes ``Optional[X]``)."""
    origin = typing.get_origin(annotation)
    args = typing.get_args(annotation)
    if origin in (types.UnionType, typing.Union) and type(None) in args:
        inner = [a for a in args if a is not type(None)]
        return Optional[_omegaconf_type(inner[0])]  # noqa: UP045 (OmegaConf needs typing.Optional)
    if annotation is tuple or origin is tuple:
        return list[float]
    if annotation is dict or origin is dict:
        return dict[str, Any]
    return annotation


def by_device(cuda_value, cpu_value) -> str:
    """The interpolation that picks ``cuda_value`` on CUDA, ``cpu_value`` on the CPU (:func:`_by_device`)."""
    return f"${{sv.by_device:${{train.device}},{cuda_value},{cpu_value}}}"


def schema_of(runtime_cls, name: str, interpolations: dict | None = None):
    """A structured-config schema mirroring a runtime settings dataclass field for field, defaults
    included, so the two can never disagree; ``interpolations``: field -> the interpolation that is its
    default in the composed config instead."""
    hints = typing.get_type_hints(runtime_cls)
    specs = []
    for f in dataclasses.fields(runtime_cls):
        value = f.default if f.default is not dataclasses.MISSING else f.default_factory()
        value = (interpolations or {}).get(f.name, value)
        if isinstance(value, tuple):
            value = list(value)
        if isinstance(value, (list, dict)):
            default = field(default_factory=lambda v=value: copy.deepcopy(v))
        else:
            default = field(default=value)
        specs.append((f.name, _omegaconf_type(hints[f.name]), default))
    return dataclasses.make_dataclass(name, specs)


BodySchema = schema_of(BodyConfig, "BodySchema")
MotionSchema = schema_of(MotionConfig, "MotionSchema")
SimSchema = schema_of(SimConfig, "SimSchema")
ControlSchema = schema_of(ControlConfig, "ControlSchema")
RewardSchema = schema_of(RewardConfig, "RewardSchema")
EnvSchema = schema_of(EnvConfig, "EnvSchema")
PPOSchema = schema_of(PPOConfig, "PPOSchema")
TrainSchema = schema_of(TrainConfig, "TrainSchema", {key: by_device(*values) for key, values in BY_DEVICE.items()})
ExportSchema = schema_of(ExportConfig, "ExportSchema")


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
    import os

    import warp as wp

    # Warp's banner would interleave with hydra's output (the entry points silence it the same way).
    if os.environ.get("SHAPEVERSE_VERBOSE") != "1":
        wp.config.log_level = logging.WARNING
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


def run_settings(cfg: DictConfig) -> RunSettings:
    """The typed settings tree of a composed config (ConfigError for a key no schema has). Called once, at the
    entry (``train.py``, ``evaluate.py``, the early checkpoint check); everything below takes the tree. A run
    from a trained policy uses :meth:`RunSettings.finetuned` (``train.finetune`` on top of ``ppo``)."""
    check_groups(cfg)

    def plain(node):
        return OmegaConf.to_container(node, resolve=True)

    reward = plain(cfg.reward)
    return RunSettings(
        body=BodyConfig(**plain(cfg.body)),
        motion=MotionConfig(**plain(cfg.motion)),
        sim=SimConfig(**plain(cfg.sim)),
        control=ControlConfig(**plain(cfg.control)),
        reward=RewardConfig(**{**reward, "weights": tuple(reward["weights"]), "scales": tuple(reward["scales"])}),
        env=EnvConfig(**plain(cfg.env)),
        ppo=PPOConfig(**plain(cfg.ppo)),
        train=TrainConfig(**plain(cfg.train)),
        export=ExportConfig(**plain(cfg.export)),
        checkpoint=cfg.get("checkpoint"),
    )


def run_body_specs(run: RunSettings) -> list:
    """The bodies of a run: ``body.bodies`` plus ``body.random_count`` random ones."""
    from shapeverse_warp.body.select import population_specs

    body = run.body
    return population_specs(list(body.bodies), int(body.random_count),
                            float(body.random_beta_max), int(body.random_seed), float(body.preset_fraction),
                            **random_space(body))


def random_space(body) -> dict:
    """The ``body`` group's random-body space, as :func:`shapeverse_warp.body.select.random_specs` takes it."""
    return {"space": str(body.random_space), "height": tuple(float(v) for v in body.random_height),
            "bmi": tuple(float(v) for v in body.random_bmi)}
