"""Field-by-field validation of a composed configuration, before anything is built or written.

Hydra's schemas check types at composition (``train.max_iterations=abc`` fails there); this module checks
what a type cannot say: finite values, ranges, choices, list lengths, and settings that only make sense
together (minibatches no larger than the rollout, an evaluation of at least two frames). Every rule
names its field (``ppo.num_mini_batches: ...``), and :data:`RULES` has one entry per schema field (a test
keeps it that way). This is the one home of the range rules: the runtime settings classes
(:mod:`shapeverse_warp.settings`) apply them too (``PPOConfig.validate``, ``RewardConfig.validate``, the
table methods), through :func:`check_settings` and :func:`check_field`. ``train.py`` and ``evaluate.py``
call :func:`validate_config` before hydra creates the run directory (:func:`shapeverse_warp.entry.precheck`)
and again inside the job.
"""

from __future__ import annotations

import math
import re
import warnings
from collections.abc import Callable
from dataclasses import fields, is_dataclass
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf

from shapeverse_warp import policy_index
from shapeverse_warp.body.sets import BODY_SETS
from shapeverse_warp.errors import BodyError, ConfigError
from shapeverse_warp.joint_tables import DEFAULT_EFFORT_WEIGHTS, DEFAULT_GAINS, DEFAULT_STRENGTH_PER_FFM

SEED_MAX = 2**31 - 1
"""Largest seed: Warp's random streams take a 32-bit signed seed (the env seed is train.seed + rank)."""
ENV_MAX = 2**20
"""Largest number of envs per rank (memory grows linearly; 4096 fill an H100 well)."""
RANDOM_BETA_MAX = 3.0
"""Largest ``body.random_beta_max``: β0 and β1 are drawn in ±this, inside the supported box."""
EXPORT_SECONDS_MAX = 600.0
"""Longest evaluation rollout [s]: the rollout is kept in memory, frame by frame, for every body."""


def _fail(name: str, value, why: str):
    from shapeverse_warp.errors import as_given

    # repr keeps every digit of a float (1.0000001 is not printed as the bound 1); an integer of hundreds of
    # digits is named by its digit count.
    huge = isinstance(value, int) and not isinstance(value, bool) and abs(value) >= 10**20
    shown = as_given(value) if huge else repr(value)
    raise ConfigError(f"{name}: {why}, got {shown}")


def _is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def integer(low: int | None = None, high: int | None = None) -> Callable[[str, Any], None]:
    """An int (not a bool) in [low, high]."""
    def check(name, value):
        if not isinstance(value, int) or isinstance(value, bool):
            _fail(name, value, "must be an integer")
        if low is not None and value < low:
            _fail(name, value, f"must be >= {low}")
        if high is not None and value > high:
            _fail(name, value, f"must be <= {high}")
    return check


def number(low: float | None = None, high: float | None = None, low_open: bool = False) -> Callable:
    """A finite number in [low, high] (``(low, high]`` with ``low_open``)."""
    def check(name, value):
        if not _is_number(value):
            _fail(name, value, "must be a number")
        if not math.isfinite(value):
            _fail(name, value, "must be a finite number")
        if low is not None and (value <= low if low_open else value < low):
            _fail(name, value, f"must be {'>' if low_open else '>='} {low:g}")
        if high is not None and value > high:
            _fail(name, value, f"must be <= {high:g}")
    return check


def positive(high: float | None = None) -> Callable:
    return number(0.0, high, low_open=True)


def boolean(name, value):
    if not isinstance(value, bool):
        _fail(name, value, "must be true or false")


def choice(*allowed: str) -> Callable:
    def check(name, value):
        if value not in allowed:
            _fail(name, value, f"must be one of {', '.join(allowed)}")
    return check


def text(name, value):
    if not isinstance(value, str) or not value.strip():
        _fail(name, value, "must be a non-empty string")


def optional(rule: Callable) -> Callable:
    def check(name, value):
        if value is not None:
            rule(name, value)
    return check


def sequence(item: Callable, length: int | None = None, min_length: int = 1, max_length: int | None = None):
    """A list whose items pass ``item`` (named ``name[i]``)."""
    def check(name, value):
        if not isinstance(value, (list, tuple)):
            _fail(name, value, "must be a list")
        if length is not None and len(value) != length:
            _fail(name, value, f"must have {length} values")
        if len(value) < min_length:
            _fail(name, value, f"must have at least {min_length} value{'s' if min_length > 1 else ''}")
        if max_length is not None and len(value) > max_length:
            _fail(name, value, f"must have at most {max_length} values")
        for i, entry in enumerate(value):
            item(f"{name}[{i}]", entry)
    return check


def _device(name, value):
    if not isinstance(value, str) or not re.fullmatch(r"auto|cpu|cuda(:\d+)?", value):
        _fail(name, value, "must be auto, cpu, cuda or cuda:N")


def _resume(name, value):
    if isinstance(value, bool) or value is None:
        return
    if not isinstance(value, str) or not value.strip():
        _fail(name, value, "must be false, true or a checkpoint path")
    if value == "pretrained" or value.startswith("pretrained:"):
        _fail(name, value, f"is a shipped policy without optimizer or env state; start from it with train.init={value}")


def _init(name, value):
    if not isinstance(value, str) or not value.strip():
        _fail(name, value, "must be auto, scratch, pretrained, pretrained:<name> or a checkpoint path")
    if value in ("auto", "scratch"):
        return
    if policy_index.is_pretrained(value):
        if not policy_index.is_known(value):
            _fail(name, value, "is not a shipped policy; choose one of " + policy_index.choices())
    elif not Path(value).expanduser().exists():
        _fail(name, value, "is not auto, scratch, pretrained, pretrained:<name> or an existing checkpoint path")


def _gains(name, value):
    if value is None:
        return
    if not isinstance(value, dict):
        _fail(name, value, f"must be a mapping of joint groups ({', '.join(DEFAULT_GAINS)}) to [kp, kd, limit]")
    for group, gains in value.items():
        if group not in DEFAULT_GAINS:
            raise ConfigError(f"{name}.{group}: unknown joint group; groups are {', '.join(DEFAULT_GAINS)}")
        sequence(number(0.0), length=3)(f"{name}.{group}", gains)


def _usd_path(name, value):
    text(name, value)
    if Path(value).suffix not in (".usda", ".usdc", ".usd"):
        _fail(name, value, "must end in .usda, .usdc or .usd")


def _clip(name, value):
    text(name, value)
    from shapeverse_warp.motion.loaders import EMBEDDED

    if value not in EMBEDDED and not Path(value).expanduser().exists():
        import os

        path = Path(value).expanduser()
        if os.path.islink(path) or any(os.path.islink(p) for p in path.parents):
            from shapeverse_warp.motion.loaders import _missing_reason

            raise ConfigError(f"{name}: {path}: {_missing_reason(path)}")
        _fail(name, value, f"is neither an embedded clip ({', '.join(EMBEDDED)}) nor an existing file")


def _bodies(name, value):
    if not isinstance(value, (list, tuple)) or not value:
        from shapeverse_warp.body.presets import PRESETS

        _fail(name, value, f"must be a non-empty list of bodies (preset names: {', '.join(PRESETS)}; or "
                           "dicts with betas, height and mass or bmi, gender)")
    _resolve(name, list(value))


def _base(name, value):
    _resolve(name, [value])


def _resolve(name, specs):
    from shapeverse_warp.body.select import resolve_bodies

    try:
        with warnings.catch_warnings():
            # The job resolves the bodies again and shows the extrapolation warnings then.
            warnings.simplefilter("ignore")
            resolve_bodies(specs)
    except BodyError as exc:
        message = str(exc)
        if name == "body.base":
            message = message.replace("bodies[0].", "").replace("bodies[0]: ", "")
            raise ConfigError(f"body.base: {message}") from None
        if message.startswith("bodies"):
            raise ConfigError(f"body.{message}") from None
        for index, spec in enumerate(specs):  # the message does not say which body: find it
            try:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    resolve_bodies([spec])
            except BodyError:
                raise ConfigError(f"{name}[{index}]: {message}") from None
        raise ConfigError(f"{name}: {message}") from None


def _finetune(name, value):
    if not isinstance(value, dict):
        _fail(name, value, "must be a mapping of ppo settings")
    for key, entry in value.items():
        if key not in RULES["ppo"]:
            raise ConfigError(f"{name}.{key}: not a ppo setting; ppo has {', '.join(sorted(RULES['ppo']))}")
        RULES["ppo"][key](f"{name}.{key}", entry)


def _anything(name, value):
    pass


def _unit(name, value):
    if _is_number(value):
        positive()(name, value)
    else:
        text(name, value)


FUTURE_FRAME_MAX = 120
"""Farthest future reference frame [policy frames] (``env.future_frames``; 2 s at the default 60 Hz)."""
FUTURE_FRAMES_MAX = 8
"""Most future reference frames in the observation (each adds a reference block of 199 floats)."""


def future_frames(name, value):
    """A list of at most 8 strictly increasing frame offsets in [2, 120] (k = 1 is always observed)."""
    sequence(integer(2, FUTURE_FRAME_MAX), min_length=0, max_length=FUTURE_FRAMES_MAX)(name, value)
    for i in range(1, len(value)):
        if value[i] <= value[i - 1]:
            _fail(name, value, f"must be strictly increasing ({name}[{i}] = {value[i]} follows {value[i - 1]})")


def timing(env_cfg):
    """The free timing's settings of an EnvConfig (``env.timing``, ``env.rate_range``, ``env.rate_scale``,
    ``env.pace``, ``env.step_length_exponent``): the rules of :data:`RULES`, so 0 < ρ_min ≤ 1 ≤ ρ_max ≤ 3
    (ρ = 1, the clip's own rate, must be reachable)."""
    for key in ("timing", "rate_range", "rate_scale", "pace", "step_length_exponent"):
        check_field("env", key, getattr(env_cfg, key))


def _rate_range(name, value):
    sequence(number(0.0, 3.0), length=2)(name, value)
    if not value[0] <= 1.0 <= value[1] or value[0] <= 0.0:
        _fail(name, value, "expected [ρ_min, ρ_max] with 0 < ρ_min <= 1 <= ρ_max")


def _joint_table(allowed, low_open=False, high=1e4):
    def check(name, value):
        if value is None:
            return
        if not isinstance(value, dict):
            _fail(name, value, "expected a mapping of joint -> number")
        for key, v in value.items():
            if key not in allowed:
                _fail(f"{name}.{key}", v, f"unknown joint; joints: {sorted(allowed)}")
            number(0.0, high, low_open=low_open)(f"{name}.{key}", v)
    return check


def _random_range(low: float, high: float):
    """[lo, hi] with low <= lo <= hi <= high: the range a random body's height or BMI is drawn from."""
    def check(name, value):
        sequence(number(low, high), length=2)(name, value)
        if value[0] > value[1]:
            _fail(name, value, "the first value must not exceed the second")
    return check


AXES = ("x", "y", "z", "-x", "-y", "-z")


_LR = number(0.0, 1.0, low_open=True)
_HIDDEN = sequence(integer(1, 16384), min_length=1, max_length=16)

RULES: dict[str, dict[str, Callable[[str, Any], None]]] = {
    "body": {
        "bodies": _bodies, "base": _base, "random_count": integer(0, ENV_MAX),
        "random_beta_max": number(0.0, RANDOM_BETA_MAX), "random_seed": integer(0, SEED_MAX),
        "preset_fraction": number(0.0, 1.0), "thigh_tissue": number(0.0, 0.05), "bmi_threshold": number(10.0, 60.0),
        "straighten_legs": boolean, "rest_overlap": choice("per_body", "batch"), "hip_abduction": number(0.0, 1.0),
        "random_space": choice("betas", "height_bmi"), "random_height": _random_range(1.2, 2.2),
        "random_bmi": _random_range(12.0, 60.0),
    },
    # The motion loaders check the file options in detail (naming the file); here: their types.
    "motion": {
        "clip": _clip, "unit": optional(_unit), "up": optional(choice(*AXES)), "forward": optional(choice(*AXES)),
        "joint_map": _anything, "ground_contact": choice("auto", "on", "off"),
        "clips": optional(sequence(_clip, max_length=64)), "weights": optional(sequence(number(0.0))),
    },
    "sim": {
        "fps": number(1.0, 1000.0), "substeps": integer(1, 100), "solver": choice("mujoco_warp", "mujoco_c"),
        "iterations": integer(1, 1000), "ls_iterations": integer(0, 1000),
        "constraint_solver": choice("newton", "cg"), "tolerance": optional(number(0.0, 1.0)),
        "jacobian": choice("auto", "dense", "sparse"),
        "integrator": choice("implicitfast", "implicit", "euler", "rk4", "discrete"),
        "cone": choice("pyramidal", "elliptic"),
        "friction": number(0.0, 10.0), "armature": number(0.0, 10.0), "self_collision": boolean,
        "self_collision_pairs": choice("all", "limbs"), "revolute_as_spherical": boolean,
        "nconmax": optional(integer(1, 10**7)),
        "njmax": optional(integer(1, 10**7)), "use_graph": boolean, "compile_workers": optional(integer(0, 1024)),
    },
    "control": {
        "gains": _gains, "scale_with_subtree_mass": boolean, "damping_in_solver": boolean,
        "action_scale": positive(10.0), "action_clip": positive(100.0), "gravity_compensation": boolean,
        "clamp_targets_to_limits": boolean, "interpolate_reference": boolean,
        "strength": choice("muscle", "similar"),
        "strength_per_ffm": _joint_table(DEFAULT_STRENGTH_PER_FFM, low_open=True),
        "strength_bmi_loss": _joint_table(DEFAULT_STRENGTH_PER_FFM, high=0.05),
        "strength_bmi_reference": number(10.0, 60.0),
    },
    "reward": {
        "weights": sequence(number(0.0, 1e3), length=4), "scales": sequence(positive(1e6), length=4),
        "energy_k": number(0.0, 1.0), "theta_scale": number(0.0, 1e3), "theta_max": number(0.0, 1.0),
        "theta_sample_probability": number(0.0, 1.0), "theta_mode": choice("need", "similar"),
        "theta_strength_scale": number(0.0, 1e3), "energy": choice("effort", "similar"),
        "effort_k": number(0.0, 1e4), "effort_weights": _joint_table(DEFAULT_EFFORT_WEIGHTS),
        "feet": choice("heading", "similar"), "lateral_freedom": number(0.0, 1.0), "timing_scale": number(0.0, 1e4),
        "timing_theta": boolean, "effort_per": choice("second", "metre"),
    },
    "env": {
        "num_envs": integer(1, ENV_MAX), "max_episode_length": integer(1, 10**9), "early_termination": boolean,
        "pelvis_fraction": number(0.0, 1.0), "head_fraction": number(0.0, 1.0), "contact_height": number(0.0, 0.5),
        "tracking_threshold": positive(100.0), "velocity_bound": positive(1e6), "random_start": boolean,
        "seed": integer(0, SEED_MAX), "use_graph": boolean, "observe_theta": boolean,
        "future_frames": future_frames, "timing": choice("free", "similar"), "rate_range": _rate_range,
        "rate_scale": number(0.0, 3.0, low_open=True), "pace": choice("time_warp", "stride"),
        "step_length_exponent": number(0.0, 0.9),
    },
    "ppo": {
        "num_steps_per_env": integer(1, 100_000), "num_learning_epochs": integer(1, 1000),
        "num_mini_batches": integer(1), "learning_rate": _LR, "schedule": choice("adaptive", "fixed"),
        "desired_kl": positive(100.0), "min_learning_rate": _LR, "max_learning_rate": _LR,
        "gamma": number(0.0, 1.0), "lam": number(0.0, 1.0), "clip_param": positive(10.0),
        "use_clipped_value_loss": boolean, "value_loss_coef": number(0.0, 1e6), "entropy_coef": number(0.0, 1e3),
        "max_grad_norm": positive(1e6), "advantage_normalization": choice("batch", "minibatch", "none"),
        "bootstrap_time_outs": boolean, "init_noise_std": positive(10.0), "actor_hidden_dims": _HIDDEN,
        "critic_hidden_dims": _HIDDEN, "activation": choice("elu", "relu", "tanh", "silu"),
        "normalize_observations": boolean, "obs_clip": positive(1e6), "max_kl": optional(positive(100.0)),
        "fused_optimizer": boolean, "tf32": boolean, "graph_rollout": boolean,
    },
    "train": {
        "max_iterations": integer(1, 10**9), "seed": integer(0, SEED_MAX), "device": _device,
        "num_envs": integer(1, ENV_MAX), "resume": _resume, "save_interval": integer(1), "distributed": boolean,
        "progress_bar": boolean, "evaluate_at_end": boolean, "overwrite": boolean, "init": _init,
        "finetune": _finetune, "kl_bounded": boolean, "keep_checkpoints": integer(0), "keep_best": boolean,
        "keep_best_start_phases": integer(0, 1000), "keep_best_seconds": positive(EXPORT_SECONDS_MAX),
    },
    "export": {
        "usd": boolean, "usd_path": _usd_path, "preview": boolean, "preview_gif": boolean,
        "report": boolean,
        "seconds": positive(EXPORT_SECONDS_MAX), "settle_seconds": number(0.0, EXPORT_SECONDS_MAX),
        "character_spacing_m": number(0.0, 100.0), "ghost": boolean, "start_phases": integer(0, 1000),
        "phase_seed": integer(0, SEED_MAX), "theta": optional(number(0.0, 1.0)),
        "theta_sweep": sequence(number(0.0, 1.0), min_length=0, max_length=100), "random_bodies": integer(0, 1000),
        "random_seed": integer(0, SEED_MAX), "body_set": optional(choice(*BODY_SETS)),
        "shown_bodies": integer(0, 1000),
    },
}
"""group -> field -> check(name, value); a check raises ConfigError naming the field."""

def _checkpoint(name, value):
    """``checkpoint``: a path (checked where it is read) or a shipped policy whose name is known (refused
    before hydra starts, not after the job has begun)."""
    text(name, value)
    if policy_index.is_pretrained(value) and not policy_index.is_known(value):
        raise ConfigError(f"{name}: {value} is not a shipped policy; choose one of {policy_index.choices()}")


TOP_LEVEL = {"checkpoint": optional(_checkpoint)}


def _plain(cfg: DictConfig, key: str):
    """The resolved value of ``key``; an interpolation that cannot be resolved is a ConfigError."""
    try:
        node = OmegaConf.select(cfg, key, throw_on_missing=True)
        return OmegaConf.to_container(node, resolve=True) if OmegaConf.is_config(node) else node
    except ConfigError:
        raise
    except Exception as exc:  # omegaconf raises several types for bad interpolations and missing values
        first = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
        raise ConfigError(f"{key}: cannot resolve the value ({first})") from None


def _learning_rate_bounds(prefix: str, ppo: dict) -> None:
    if ppo["min_learning_rate"] > ppo["max_learning_rate"]:
        raise ConfigError(f"{prefix}.min_learning_rate: {ppo['min_learning_rate']:g} is above "
                          f"{prefix}.max_learning_rate {ppo['max_learning_rate']:g}")


GROUP_RULES: dict[str, Callable[[str, dict], None]] = {"ppo": _learning_rate_bounds}
"""group -> check(prefix, values) of settings of one group valid alone but not together."""


def check_field(group: str, key: str, value) -> None:
    """The rule of ``group.key`` (:data:`RULES`) applied to ``value``: ConfigError naming ``group.key``."""
    RULES[group][key](f"{group}.{key}", value)


def check_settings(group: str, settings):
    """Every field of a runtime settings object (``PPOConfig``, ``RewardConfig``, ...; a dataclass whose fields
    are the group's keys) and the group's cross-field rules (:data:`GROUP_RULES`); returns ``settings``.

    Raises:
        ConfigError: the first field at fault, named ``group.key``.
    """
    if not is_dataclass(settings):
        raise TypeError(f"check_settings: expected a settings dataclass, got {type(settings).__name__}")
    values = {f.name: getattr(settings, f.name) for f in fields(settings)}
    for key, value in values.items():
        check_field(group, key, value)
    if group in GROUP_RULES:
        GROUP_RULES[group](group, values)
    return settings


def _check_together(values: dict[str, dict[str, Any]], purpose: str) -> None:
    """Settings that are valid alone but not together."""
    ppo, env, export, train = values["ppo"], values["env"], values["export"], values["train"]
    for prefix, settings in (("ppo", ppo), ("train.finetune", {**ppo, **(train.get("finetune") or {})})):
        _learning_rate_bounds(prefix, settings)
        samples = settings["num_steps_per_env"] * env["num_envs"]
        if settings["num_mini_batches"] > samples:
            raise ConfigError(
                f"{prefix}.num_mini_batches: {settings['num_mini_batches']} minibatches of a rollout of {samples} "
                f"samples (ppo.num_steps_per_env {settings['num_steps_per_env']} x env.num_envs {env['num_envs']}) "
                f"would leave some empty; use at most {samples}")
    if purpose == "evaluate" or train["evaluate_at_end"]:
        # (A rollout shorter than export.settle_seconds is allowed: the report then has tracking but no gait.)
        frames = export["seconds"] * values["sim"]["fps"]
        if frames < 2:
            raise ConfigError(f"export.seconds: {export['seconds']:g} s is {frames:.2g} frames at sim.fps "
                              f"{values['sim']['fps']:g}; at least 2 frames are needed")
    if train["overwrite"] and train["resume"] not in (False, None, "false", "False", ""):
        raise ConfigError("train.overwrite: true together with train.resume; resume continues the run in the "
                          "directory, overwrite replaces it: choose one")


def validate_config(cfg: DictConfig, purpose: str = "train") -> None:
    """Check every field of a composed config (``purpose``: "train" or "evaluate").

    Raises:
        ConfigError: the first field at fault, named (``group.key: why, got value``).
    """
    known = set(RULES) | set(TOP_LEVEL)  # the schema's groups and keys (a test keeps them equal)
    unknown = sorted(set(cfg.keys()) - known - {"hydra"})
    if unknown:
        raise ConfigError(f"{unknown[0]}: unknown key; the configuration has {', '.join(sorted(known))}")
    values: dict[str, dict[str, Any]] = {}
    for group, rules in RULES.items():
        node = _plain(cfg, group) or {}
        schema_keys = set(rules)
        extra = sorted(set(node) - schema_keys)
        if extra:
            raise ConfigError(f"{group}.{extra[0]}: unknown key; {group} has {', '.join(sorted(schema_keys))}")
        for key in sorted(schema_keys):
            if key in rules and key in node:
                rules[key](f"{group}.{key}", node[key])
        values[group] = node
    for key, rule in TOP_LEVEL.items():
        rule(key, _plain(cfg, key))
    defaults = {"overwrite": False, "resume": False, "evaluate_at_end": True, "finetune": {}}
    values["train"] = {**defaults, **values["train"]}
    _check_together(values, purpose)
