"""Build an :class:`ImitationEnv` from body specs and a clip name: the one place that assembles the parts."""

from __future__ import annotations

import warnings
from functools import lru_cache

import numpy as np
from omegaconf import DictConfig, OmegaConf

from shapeverse_warp.body.presets import PRESETS
from shapeverse_warp.body.select import resolve_bodies
from shapeverse_warp.body.shape_space import default_shape_space
from shapeverse_warp.body.tissue import adjust_geometry
from shapeverse_warp.config import BodySchema, run_body_specs, settings
from shapeverse_warp.env.imitation_env import ImitationEnv, shape_features
from shapeverse_warp.motion.loaders import load_motion
from shapeverse_warp.settings import ControlConfig, EnvConfig, RewardConfig, SimConfig

BASE_PRESET = "base"


@lru_cache(maxsize=1)
def population_shape_statistics(sample_count: int = 512, seed: int = 7) -> tuple[np.ndarray, np.ndarray]:
    """Mean and std of the capsule lengths/radii over a seeded adult population (β ~ N(0, 1), clipped to
    ±2.5, half male, half female): the normalization of the body-shape observation."""
    rng = np.random.default_rng(seed)
    space = default_shape_space()
    betas = np.clip(rng.normal(size=(sample_count, 2)), -2.5, 2.5)
    gender = ["male" if i % 2 == 0 else "female" for i in range(sample_count)]
    features = shape_features(space.bodies_from_betas(betas, gender=gender))
    return features.mean(axis=0), features.std(axis=0)


GEOMETRY_KEYS = ("thigh_tissue", "bmi_threshold", "straighten_legs", "rest_overlap")
"""The ``body`` group's keys of the simulated capsule geometry (``BodySchema``)."""


def default_geometry() -> dict:
    """The capsule-geometry settings of the ``body`` group's defaults."""
    schema = BodySchema()
    return {key: getattr(schema, key) for key in GEOMETRY_KEYS}


def simulated_bodies(bodies, geometry: dict | None = None):
    """The bodies as simulated: the fitted capsules with the ``body`` group's geometry applied
    (:func:`shapeverse_warp.body.tissue.adjust_geometry`: straightened legs, thigh soft tissue, rest overlaps
    resolved per body); ``geometry`` None: the defaults."""
    g = {**default_geometry(), **(geometry or {})}
    return adjust_geometry(bodies, thigh_tissue=float(g["thigh_tissue"]), bmi_threshold=float(g["bmi_threshold"]),
                           straighten_legs=bool(g["straighten_legs"]),
                           resolve_rest_overlap=g["rest_overlap"] == "per_body")


def tile_bodies(specs, num_envs: int, geometry: dict | None = None):
    """Bodies for ``num_envs`` envs: env i gets ``specs[i % len(specs)]``, as simulated (``geometry``)."""
    unique = simulated_bodies(resolve_bodies(specs), geometry)
    return unique.select(np.arange(num_envs) % unique.count)


def base_body(geometry: dict | None = None):
    """The base body B (θ = 0): the ``base`` preset, as simulated."""
    return simulated_bodies(resolve_bodies([BASE_PRESET]), geometry)


def _quiet_extrapolation(func, *args):
    """``func(*args)`` with its ShapeExtrapolationWarnings summarized when there are many (a random
    population covers the whole shape space on purpose): up to three are passed on, more become one."""
    from shapeverse_warp.errors import ShapeExtrapolationWarning

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        result = func(*args)
    extrapolated = [w for w in caught if issubclass(w.category, ShapeExtrapolationWarning)]
    for w in caught:
        if w not in extrapolated or len(extrapolated) <= 3:
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    if len(extrapolated) > 3:
        warnings.warn(f"{len(extrapolated)} bodies lie beyond the fitted population, their capsules extrapolated "
                      f"(first: {str(extrapolated[0].message).split(';')[0]})", ShapeExtrapolationWarning,
                      stacklevel=3)
    return result


def make_env(body_specs, motion, env_cfg: EnvConfig, reward_cfg: RewardConfig | None = None,
             sim_cfg: SimConfig | None = None, control_cfg: ControlConfig | None = None, device=None,
             base=None, geometry: dict | None = None) -> ImitationEnv:
    """An imitation env for the given bodies (preset names or body dicts) and clip (name or path, or the
    ``motion`` config group as a mapping: clip and loader options).

    Args:
        base: the base body B as a one-body BodyBatch of fitted capsules (default: the ``base`` preset).
        geometry: the ``body`` group's capsule-geometry settings (``GEOMETRY_KEYS``; default: its defaults),
            applied to every body and to the base body.
    """
    bodies = _quiet_extrapolation(tile_bodies, body_specs, env_cfg.num_envs, geometry)
    base = base_body(geometry) if base is None else simulated_bodies(base, geometry)
    clip = load_motion(motion)
    mean, std = population_shape_statistics()
    return ImitationEnv(
        bodies, clip, env_cfg, reward_cfg or RewardConfig(), sim_cfg or SimConfig(), control_cfg or ControlConfig(),
        base_betas=base.betas[0], base_subtree_mass=base.subtree_mass[0], shape_mean=mean, shape_std=std,
        device=device, base_body=base,
    )


__all__ = ["GEOMETRY_KEYS", "build_env", "make_env", "population_shape_statistics", "simulated_bodies", "tile_bodies",
           "base_body", "PRESETS"]


def build_env(cfg: DictConfig, device: str, body_specs=None, **env_overrides) -> ImitationEnv:
    """The imitation env a config describes (optionally other bodies / env settings, e.g. for evaluation)."""
    s = settings(cfg)
    env_cfg = s["env"]
    for key, value in env_overrides.items():
        setattr(env_cfg, key, value)
    specs = run_body_specs(cfg) if body_specs is None else body_specs
    body = OmegaConf.to_container(cfg.body, resolve=True)
    motion = OmegaConf.to_container(cfg.motion, resolve=True)  # clip and loader options (unit, up, ...)
    return make_env(specs, motion, env_cfg, s["reward"], s["sim"], s["control"], device=device,
                    base=resolve_bodies([body["base"]]), geometry={key: body[key] for key in GEOMETRY_KEYS})
