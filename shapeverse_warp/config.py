"""Hydra structured-config schemas: one group per concern, typed, validated when composed.

``conf/config.yaml`` lists the groups (body, motion, sim, control, reward, env, ppo, train, export);
experiment files (``conf/experiment/*.yaml``, ``# @package _global_``) override them and are selected with
``+experiment=NAME`` (``experiment`` is deliberately not in the defaults list). The schemas are registered
in hydra's ConfigStore as ``<group>/schema`` and are the base of each group's default file, so unknown
keys and wrong types fail at composition with hydra's error naming the key.

The sim, control, reward, env and ppo schemas are generated from the runtime settings classes of
:mod:`shapeverse_warp.settings` (:func:`schema_of`), so a default lives in one place; :func:`settings`
turns a composed config back into those classes.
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
from shapeverse_warp.settings import ControlConfig, EnvConfig, PPOConfig, RewardConfig, SimConfig


@dataclass
class BodySchema:
    """Which bodies the envs get. ``bodies``: preset names or dicts with keys among preset, betas, height,
    mass, bmi, gender, name; env i gets ``bodies[i % len(bodies)]``. ``base``: the base body B (θ = 0).
    ``random_count``: that many bodies drawn uniformly from the shape space (β0, β1 in ±``random_beta_max``,
    male and female alternating, seeded by ``random_seed``) join ``bodies``; the listed bodies are repeated
    so they keep ``preset_fraction`` of the envs (see :func:`shapeverse_warp.body.select.population_specs`).

    Geometry of the simulated capsules (:func:`shapeverse_warp.body.tissue.adjust_geometry`): ``thigh_tissue``
    [m per BMI unit above ``bmi_threshold``] of soft tissue on the thighs, so heavy thighs meet in the walk;
    ``straighten_legs``: remove the fitted mesh's frontal leg splay (the clip's rest pose has the legs
    straight down; the splay widened every reference step); ``rest_overlap``: ``per_body`` shrinks, in each
    body alone, the capsules of a colliding pair that overlap at rest (the pair stays on everywhere), ``batch``
    switches such a pair off in every world (the earlier behaviour); ``hip_abduction`` [degrees per BMI unit above
    ``bmi_threshold``]: each leg turned outward at rest, the soft tissue between heavy thighs holding the knees
    apart, so the reference a heavy body plays steps wider too (0: none).

    ``random_space``: where the random bodies come from: ``betas`` (uniform in the β box above) or ``height_bmi``
    (standing height uniform in ``random_height`` [m], BMI uniform in ``random_bmi`` [kg/m²], male and female
    alternating: the supported adult range, corners included)."""

    bodies: list[Any] = field(default_factory=lambda: ["base"])
    base: Any = "base"
    random_count: int = 0
    random_beta_max: float = 3.0
    random_seed: int = 0
    random_space: str = "betas"
    random_height: list[float] = field(default_factory=lambda: [1.55, 1.90])
    random_bmi: list[float] = field(default_factory=lambda: [16.0, 45.0])
    preset_fraction: float = 0.25
    thigh_tissue: float = 0.003
    bmi_threshold: float = 22.0
    straighten_legs: bool = True
    rest_overlap: str = "per_body"
    hip_abduction: float = 0.1


@dataclass
class MotionSchema:
    """Reference clip: an embedded name (walk, run) or a file path (AMASS .npz, .bvh, DeepMimic .txt/.json).

    For files (null: detected; see docs/MOTION.md): ``unit`` (m, cm, mm, inch, cmu or metres per unit),
    ``up`` / ``forward`` (the file's axes: x, y, z, -x, -y, -z), ``joint_map`` (a JSON/YAML file, or a
    mapping, of {file joint: canonical body}). ``shapeverse_warp.motion.load_motion(cfg.motion)`` reads
    them all. ``ground_contact``: auto | on | off, the per-body ground-contact cleanup of the reference
    (auto: on for files and the run, off for the embedded walk the shipped policy tracks). ``clips``: a
    motion library (a list of clip names or files, each loaded with these options) in place of ``clip``;
    each env tracks one of them per episode, drawn at reset with ``weights`` (null: equal)."""

    clip: str = "walk"
    clips: Optional[list] = None  # noqa: UP045
    weights: Optional[list] = None  # noqa: UP045
    unit: Optional[str] = None  # noqa: UP045 (OmegaConf needs typing.Optional)
    up: Optional[str] = None  # noqa: UP045
    forward: Optional[str] = None  # noqa: UP045
    joint_map: Any = None
    ground_contact: str = "auto"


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


def schema_of(runtime_cls, name: str):
    """A structured-config schema mirroring a runtime settings dataclass field for field, defaults
    included, so the two can never disagree."""
    hints = typing.get_type_hints(runtime_cls)
    specs = []
    for f in dataclasses.fields(runtime_cls):
        value = f.default if f.default is not dataclasses.MISSING else f.default_factory()
        if isinstance(value, tuple):
            value = list(value)
        if isinstance(value, (list, dict)):
            default = field(default_factory=lambda v=value: copy.deepcopy(v))
        else:
            default = field(default=value)
        specs.append((f.name, _omegaconf_type(hints[f.name]), default))
    return dataclasses.make_dataclass(name, specs)


SimSchema = schema_of(SimConfig, "SimSchema")
ControlSchema = schema_of(ControlConfig, "ControlSchema")
RewardSchema = schema_of(RewardConfig, "RewardSchema")
EnvSchema = schema_of(EnvConfig, "EnvSchema")
PPOSchema = schema_of(PPOConfig, "PPOSchema")


@dataclass
class TrainSchema:
    """Run settings. ``device``: auto (CUDA when Warp sees one, else CPU), cpu, cuda:0. ``num_envs``: envs
    (per rank). ``resume``: false, true (latest checkpoint in the run directory) or a checkpoint path.
    ``init``: where a fresh run's policy starts: ``auto`` (the shipped policy on the CPU, which cannot
    learn a walk from scratch in minutes; from scratch on CUDA), ``scratch``, ``pretrained``,
    ``pretrained:<name>`` or a checkpoint path. ``finetune``: ``ppo`` settings applied on top of the
    group when the run starts from a trained policy (a KL-bounded update, so a small batch cannot undo
    the walk). ``keep_checkpoints``: the newest checkpoints kept (plus the final one and the one
    ``latest`` names); 0 keeps all. ``overwrite``: a run directory that already holds a run is refused
    unless ``resume`` continues it or ``overwrite`` replaces it (its checkpoints, metrics, events and
    evaluation are removed first). ``keep_best`` (with ``keep_best_start_phases``, ``keep_best_seconds``):
    a run from a trained policy ends with ``checkpoints/best.pt``, the best of the start policy and its
    checkpoints by a validation rollout, no worse than the start on any body (:mod:`shapeverse_warp.keep_best`)."""

    max_iterations: int = 100
    seed: int = 0
    device: str = "auto"
    num_envs: int = 8
    resume: Any = False
    save_interval: int = 10
    distributed: bool = False
    progress_bar: bool = True
    evaluate_at_end: bool = True
    init: str = "auto"
    # A fine-tune's lr adapts to a small KL per minibatch and the update stops once KL(π_old‖π) exceeds
    # max_kl (measured: with 16 envs and the fixed lr the shipped policy moves by KL 0.3-1.1 per iteration
    # and stops walking within 60 iterations; docs/TRAINING.md).
    finetune: dict[str, Any] = field(default_factory=lambda: {
        "schedule": "adaptive", "desired_kl": 0.001, "min_learning_rate": 1.0e-7, "max_learning_rate": 5.0e-5,
        "max_kl": 0.002})
    keep_checkpoints: int = 5
    overwrite: bool = False
    # A run that starts from a trained policy ends with the best of it and its checkpoints, never worse than
    # it on any listed body (shapeverse_warp/keep_best.py): each checkpoint is screened when saved on
    # body.bodies from clip time 0 and keep_best_start_phases seeded phases for keep_best_seconds; the best
    # is confirmed over the evaluation's start phases. false: the last checkpoint is the result.
    keep_best: bool = True
    keep_best_start_phases: int = 2
    keep_best_seconds: float = 2.0


@dataclass
class ExportSchema:
    """Outputs of evaluation: USD stage, preview PNG (and ``preview_gif``: the animated side view, preview.gif,
    next to the filmstrip), biomechanics report. ``start_phases``: besides clip
    time 0, each body is also rolled out from this many seeded random phases of the clip
    (``phase_seed``); success is the fraction of all those rollouts that never terminate (the USD stage,
    preview and report show the rollout from clip time 0). ``theta``: null (each body's shape θ) or
    one value in [0, 1] for every body. ``theta_sweep``: θ values (e.g. [0, 0.25, 0.5, 0.75, 1]; [] none) at
    which every body is also rolled out
    (the θ study: ``theta_sweep.json``, ``theta_sweep.png`` and a report section). ``random_bodies``:
    that many random bodies of the shape space (``random_seed``; a seed other than training's
    ``body.random_seed`` gives bodies the policy never saw) are evaluated besides ``body.bodies``
    (``body.random_count`` is for training only). ``body_set``: null, or a named evaluation set of bodies
    (:data:`shapeverse_warp.body.sets.BODY_SETS`: ``bmi_sweep``, BMI 19–45 within each sex at one stature)
    rolled out instead of ``body.bodies`` and the random bodies; the report then adds the set's section.
    ``shown_bodies``: the most bodies a picture shows (preview.png, preview.gif, Figure 2 of the report): a larger
    set is shown by that many bodies chosen to span it (:func:`shapeverse_warp.body.sets.spanning_subset`: lowest
    and highest BMI of each sex, shortest, tallest); the stage, the tables and metrics.json keep every body;
    0: every body."""

    usd: bool = True
    usd_path: str = "rollout.usdc"
    preview: bool = True
    preview_gif: bool = True
    report: bool = True
    seconds: float = 6.0
    settle_seconds: float = 1.0
    character_spacing_m: float = 1.5
    ghost: bool = True
    # Five bodies x 9 starts x 6 s: 24 s of rollout, 42 s for the whole demo on a 2-core CPU (measured); the
    # report pools the gait cycles of every start phase (≈ 26 per body at 6 s).
    start_phases: int = 8
    phase_seed: int = 0
    theta: Optional[float] = None  # noqa: UP045 (OmegaConf needs typing.Optional)
    theta_sweep: list[float] = field(default_factory=list)
    random_bodies: int = 0
    random_seed: int = 1
    body_set: Optional[str] = None  # noqa: UP045
    # The preview of 55 bodies drew for 76-99 s on a 2-core CPU (the GIF 65-83 s), of 6 of them 8-10 s
    # (docs/PERFORMANCE.md, "Evaluation at scale").
    shown_bodies: int = 6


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


def settings(cfg: DictConfig, finetune: bool = False) -> dict:
    """Runtime settings objects from a composed config (ConfigError for a key no schema has); with
    ``finetune``, ``train.finetune`` is applied on top of ``ppo``."""
    check_groups(cfg)

    def plain(node):
        return OmegaConf.to_container(node, resolve=True)

    ppo = plain(cfg.ppo)
    if finetune:
        overrides = plain(cfg.train.finetune) or {}
        unknown = sorted(set(overrides) - set(ppo))
        if unknown:
            raise ConfigError(f"train.finetune.{unknown[0]}: not a ppo setting; ppo has {', '.join(sorted(ppo))}")
        ppo.update(overrides)
    reward = plain(cfg.reward)
    finetune_overrides = overrides if finetune else {}
    return {
        "sim": SimConfig(**plain(cfg.sim)),
        "control": ControlConfig(**plain(cfg.control)),
        "reward": RewardConfig(**{**reward, "weights": tuple(reward["weights"]), "scales": tuple(reward["scales"])}),
        "env": EnvConfig(**plain(cfg.env)),
        "ppo": PPOConfig(**ppo),
        "ppo_finetune": finetune_overrides,
    }


def run_body_specs(cfg: DictConfig) -> list:
    """The bodies of a run: ``body.bodies`` plus ``body.random_count`` random ones."""
    from shapeverse_warp.body.select import population_specs

    body = cfg.body
    return population_specs(OmegaConf.to_container(body.bodies, resolve=True), int(body.random_count),
                            float(body.random_beta_max), int(body.random_seed), float(body.preset_fraction),
                            **random_space(body))


def random_space(body) -> dict:
    """The ``body`` group's random-body space, as :func:`shapeverse_warp.body.select.random_specs` takes it."""
    return {"space": str(body.random_space), "height": tuple(float(v) for v in body.random_height),
            "bmi": tuple(float(v) for v in body.random_bmi)}
