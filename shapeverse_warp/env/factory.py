"""Build an :class:`ImitationEnv` from body specs and a clip name: the one place that assembles the parts."""

from __future__ import annotations

import copy
import dataclasses
import warnings
from functools import lru_cache

import numpy as np

from shapeverse_warp.body.presets import PRESETS
from shapeverse_warp.body.select import resolve_bodies
from shapeverse_warp.body.shape_space import default_shape_space
from shapeverse_warp.body.tissue import adjust_geometry
from shapeverse_warp.config import run_body_specs
from shapeverse_warp.env.imitation_env import ImitationEnv
from shapeverse_warp.env.observation import shape_features
from shapeverse_warp.motion.library import library_sources, load_library
from shapeverse_warp.settings import BodyConfig, ControlConfig, EnvConfig, RewardConfig, RunSettings, SimConfig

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


GEOMETRY_KEYS = ("thigh_tissue", "bmi_threshold", "straighten_legs", "rest_overlap", "hip_abduction")
"""The ``body`` group's keys of the simulated capsule geometry (``BodyConfig``)."""


def default_geometry() -> dict:
    """The capsule-geometry settings of the ``body`` group's defaults."""
    body = BodyConfig()
    return {key: getattr(body, key) for key in GEOMETRY_KEYS}


def simulated_bodies(bodies, geometry: dict | None = None):
    """The bodies as simulated: the fitted capsules with the ``body`` group's geometry applied
    (:func:`shapeverse_warp.body.tissue.adjust_geometry`: straightened legs, hips abducted by girth, thigh soft
    tissue, rest overlaps resolved per body); ``geometry`` None: the defaults."""
    g = {**default_geometry(), **(geometry or {})}
    return adjust_geometry(bodies, thigh_tissue=float(g["thigh_tissue"]), bmi_threshold=float(g["bmi_threshold"]),
                           straighten_legs=bool(g["straighten_legs"]), hip_abduction=float(g["hip_abduction"]),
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


# --------------------------------------------------------------------------------- memory estimate
MEMORY_FRACTION = 0.9
"""Largest share of the device's memory the envs may take (:func:`check_env_memory`); the rest is left to
the learner's rollout storage, the networks and the process."""
WORLD_BASE_BYTES = 200_000
"""Bytes per world besides the constraint rows and contacts: the Newton model and state of one 22-body
character, MuJoCo-Warp's per-body and per-DOF data, the mass matrix and its factor, the env's buffers."""
CONSTRAINT_ROW_FLOATS = 30
"""float32 values per MuJoCo-Warp constraint row besides its Jacobian row of ``nv`` values."""
CONTACT_FLOATS = 50
"""float32 values per MuJoCo-Warp contact slot (frame, position, distance, friction, solref, solimp, ...)."""
ENV_FIXED_BYTES = 300_000_000
"""Bytes not proportional to the world count (kernel modules, the clip tables, the population statistics):
the first env built in a CPU process measured 313 MB resident."""


def dof_count(revolute_as_spherical: bool = False) -> int:
    """Velocity coordinates ``nv`` of one character: 6 for the free root, 3 per ball joint, 1 per hinge."""
    from shapeverse_warp.body import skeleton

    per_type = {skeleton.JOINT_FREE: 6, skeleton.JOINT_SPHERICAL: 3, skeleton.JOINT_REVOLUTE: 1}
    return int(sum(per_type[int(t)] for t in skeleton.joint_types(revolute_as_spherical)))


def estimate_env_bytes(num_envs: int, sim_cfg: SimConfig | None = None) -> int:
    """Memory an :class:`ImitationEnv` of ``num_envs`` worlds takes [bytes], before it is built.

    ``ENV_FIXED_BYTES + num_envs · (WORLD_BASE_BYTES + 4 · (njmax · (nv + CONSTRAINT_ROW_FLOATS) +
    nconmax · CONTACT_FLOATS))``, with ``nconmax``/``njmax`` per world as the solver sizes them
    (``sim.nconmax``/``sim.njmax`` or :data:`shapeverse_warp.sim.world.CAPACITY`). Calibrated on the CPU
    against the resident memory of built envs (260 minus 4 worlds of the base body on the walk, nv = 57):
    254 kB per world with the ``limbs`` pairs (64 contacts, 128 rows; the formula gives 257 kB) and 502 kB
    with ``all`` (192, 768; the formula 506 kB).
    """
    from shapeverse_warp.sim.world import CAPACITY

    sim_cfg = sim_cfg or SimConfig()
    default_contacts, default_rows = CAPACITY[sim_cfg.self_collision_pairs if sim_cfg.self_collision else "limbs"]
    contacts = int(sim_cfg.nconmax or default_contacts)
    rows = int(sim_cfg.njmax or default_rows * contacts // default_contacts)
    nv = dof_count(bool(sim_cfg.revolute_as_spherical))
    per_world = WORLD_BASE_BYTES + 4 * (rows * (nv + CONSTRAINT_ROW_FLOATS) + contacts * CONTACT_FLOATS)
    return ENV_FIXED_BYTES + int(num_envs) * per_world


def device_memory_bytes(device=None) -> tuple[int, str]:
    """Total memory of the Warp device the env is built on [bytes] and the device's name: the GPU's
    (``wp.get_device(device).total_memory``) or, on the CPU, the machine's physical memory (psutil when
    installed, else ``os.sysconf``)."""
    import os

    import warp as wp

    dev = wp.get_device(device)
    if dev.is_cuda:
        return int(dev.total_memory), str(dev.alias)
    try:
        import psutil

        return int(psutil.virtual_memory().total), "cpu"
    except ImportError:
        return int(os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")), "cpu"


def check_env_memory(num_envs: int, sim_cfg: SimConfig | None = None, device=None,
                     limit_bytes: int | None = None) -> int:
    """Refuse, before anything is allocated, an env whose estimated memory (:func:`estimate_env_bytes`)
    exceeds ``limit_bytes`` (default: :data:`MEMORY_FRACTION` of the device's memory); returns the estimate.

    Raises:
        ConfigError: naming ``env.num_envs`` (``train.num_envs``), the estimate and the limit.
    """
    from shapeverse_warp.errors import ConfigError

    estimate = estimate_env_bytes(num_envs, sim_cfg)
    if limit_bytes is None:
        total, name = device_memory_bytes(device)
        limit_bytes = int(MEMORY_FRACTION * total)
        what = f"{MEMORY_FRACTION:.0%} of the {total / 2**30:.3g} GiB of {name}"
    else:
        what = "the limit given"
    if estimate > limit_bytes:
        per_world = (estimate - ENV_FIXED_BYTES) / max(int(num_envs), 1)
        raise ConfigError(
            f"env.num_envs (train.num_envs): {int(num_envs)} envs need about {estimate / 2**30:.3g} GiB "
            f"({per_world / 1e3:.0f} kB per env), above {limit_bytes / 2**30:.3g} GiB ({what}); use at most "
            f"{max(int((limit_bytes - ENV_FIXED_BYTES) // per_world), 0)} envs")
    return estimate


def make_env(body_specs, motion, env_cfg: EnvConfig, reward_cfg: RewardConfig | None = None,
             sim_cfg: SimConfig | None = None, control_cfg: ControlConfig | None = None, device=None,
             base=None, geometry: dict | None = None) -> ImitationEnv:
    """An imitation env for the given bodies (preset names or body dicts) and clip (name or path, or the
    ``motion`` config group as a mapping: clip or clips, weights and loader options).

    With ``sim.compile_workers`` above 1 the Warp modules the build and the step use are compiled in parallel
    (``sim.warmup.prefetch`` before the build, ``ImitationEnv.warm_up`` after it; the env's ``warm_up_report``
    says what they loaded and took); the env is the same either way.

    Args:
        base: the base body B as a one-body BodyBatch of fitted capsules (default: the ``base`` preset).
        geometry: the ``body`` group's capsule-geometry settings (``GEOMETRY_KEYS``; default: its defaults),
            applied to every body and to the base body.
    """
    from shapeverse_warp.sim.warmup import compile_workers, prefetch

    sim_cfg = sim_cfg or SimConfig()
    check_env_memory(env_cfg.num_envs, sim_cfg, device)  # before anything is sized by num_envs
    # Start-up: the named Warp modules of the build and the step compiled in parallel now, the rest (MuJoCo-Warp's
    # per-model closure kernels) once the env exists (ImitationEnv.warm_up); sim.compile_workers 0/1: neither.
    workers = compile_workers(sim_cfg.compile_workers)
    prefetched = prefetch(device, workers) if workers > 1 else {"skipped": "compile_workers <= 1"}
    clips, weights = load_library(motion)
    for clip, source in zip(clips, library_sources(motion, clips), strict=True):
        clip.check_trainable(source, frame_time=1.0 / float(sim_cfg.fps))
    bodies = _quiet_extrapolation(tile_bodies, body_specs, env_cfg.num_envs, geometry)
    base = base_body(geometry) if base is None else simulated_bodies(base, geometry)
    mean, std = population_shape_statistics()
    env = ImitationEnv(
        bodies, clips, env_cfg, reward_cfg or RewardConfig(), sim_cfg, control_cfg or ControlConfig(),
        base_betas=base.betas[0], base_subtree_mass=base.subtree_mass[0], shape_mean=mean, shape_std=std,
        device=device, base_body=base, clip_weights=weights,
    )
    env.warm_up_report = {"prefetch": prefetched, "warm_up": env.warm_up(workers)}
    return env


__all__ = ["GEOMETRY_KEYS", "build_env", "check_env_memory", "estimate_env_bytes", "make_env",
           "population_shape_statistics", "simulated_bodies", "tile_bodies",
           "base_body", "PRESETS"]


def build_env(run: RunSettings, device: str, body_specs=None, **env_overrides) -> ImitationEnv:
    """The imitation env a run's settings describe (optionally other bodies / env settings, e.g. for
    evaluation). The env gets its own copies of the groups: ``run`` is not changed by the overrides or the env."""
    run = copy.deepcopy(run)
    env_cfg = run.env
    for key, value in env_overrides.items():
        setattr(env_cfg, key, value)
    specs = run_body_specs(run) if body_specs is None else body_specs
    body = run.body
    motion = dataclasses.asdict(run.motion)  # clip and loader options (unit, up, ...)
    return make_env(specs, motion, env_cfg, run.reward, run.sim, run.control, device=device,
                    base=resolve_bodies([body.base]), geometry={key: getattr(body, key) for key in GEOMETRY_KEYS})

