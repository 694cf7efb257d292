"""Checkpoints: what a training checkpoint holds, how it is written and read back, and the files around it.

Files in a run directory (rank 0 writes them):
    checkpoints/model_<iteration>.pt   full training state (see :func:`save`), written to a temporary name,
                                       fsynced, then renamed
    checkpoints/latest                 text: the file name of the newest complete checkpoint, replaced
                                       atomically after that checkpoint is on disk

A checkpoint (format 1) is a ``torch.save`` dict of tensors and plain values, readable with
``weights_only=True``: ``format``, ``iteration``, ``num_obs``, ``num_actions``, ``model`` (the ActorCritic's
state dict), ``optimizer``, ``normalizer``, ``learning_rate``, ``ppo_cfg`` (the PPOConfig as a dict),
``world_size`` and ``rank_states`` (per rank: RNG states of torch, CUDA, NumPy and Python, the env's state,
the running episode sums). :func:`read_checkpoint` checks every field a loader reads.

The functions taking a ``runner`` move the training state between an :class:`OnPolicyRunner` (that
``runner``) and a file; its ``save``, ``load``, ``initialize`` and ``resume`` call them. :func:`load_policy`
reads a checkpoint for evaluation without a runner.
"""

from __future__ import annotations

import pickle
import random
import warnings
from dataclasses import asdict, fields
from pathlib import Path

import numpy as np
import torch

from shapeverse_warp import signals
from shapeverse_warp.atomic import atomic_write
from shapeverse_warp.errors import CheckpointError, TrainingError
from shapeverse_warp.rl.finite_checks import first_nonfinite_state
from shapeverse_warp.rl.networks import ActorCritic
from shapeverse_warp.rl.normalizer import EmpiricalNormalizer
from shapeverse_warp.settings import PPOConfig

CHECKPOINT_FORMAT = 1
LATEST_NAME = "latest"


ACTION_HINT = (" (the free timing of physiology=muscle adds one action, the clip rate: a policy trained with "
                "physiology=similar needs physiology=similar, docs/PHYSIOLOGY.md)")


def resolve_checkpoint(path_or_dir: str | Path) -> Path:
    """A checkpoint file from a file path, a run directory (uses ``checkpoints/latest``), a checkpoints
    directory or its ``latest`` pointer file (follows ``latest``), or a shipped policy (``pretrained``,
    ``pretrained:<name>``; see :mod:`shapeverse_warp.rl.pretrained`). Raises CheckpointError when nothing is found."""
    from shapeverse_warp.rl import pretrained

    if pretrained.is_pretrained(str(path_or_dir)):
        return pretrained.pretrained_path(str(path_or_dir))
    path = Path(path_or_dir)
    if path.is_file() and path.name != LATEST_NAME:
        return path
    for pointer in ((path,) if path.is_file() else (path / "checkpoints" / LATEST_NAME, path / LATEST_NAME)):
        directory = pointer.parent
        if pointer.is_file():
            try:
                name = pointer.read_text().strip()
            except (OSError, UnicodeDecodeError) as exc:
                raise CheckpointError(f"{pointer}: unreadable pointer file ({exc})") from None
            target = directory / name
            if not target.is_file():
                raise CheckpointError(f"{pointer}: points to {name!r}, which does not exist")
            return target
    raise CheckpointError(f"{path}: no checkpoint file and no checkpoints/{LATEST_NAME} pointer")


def prune_checkpoints(checkpoint_dir: Path, keep: int) -> list[Path]:
    """Deletes all but the newest ``keep`` ``model_<iteration>.pt`` files in ``checkpoint_dir``, never the
    one ``latest`` names; returns the deleted paths."""
    def iteration(path: Path) -> int:
        stem = path.stem.removeprefix("model_")
        return int(stem) if stem.isdigit() else -1

    files = sorted((p for p in checkpoint_dir.glob("model_*.pt") if iteration(p) >= 0), key=iteration)
    pointer = checkpoint_dir / LATEST_NAME
    protected = {pointer.read_text().strip()} if pointer.is_file() else set()
    deleted = []
    for path in files[:-keep] if keep > 0 else []:
        if path.name not in protected:
            path.unlink(missing_ok=True)
            deleted.append(path)
    return deleted


def read_checkpoint(path: Path, device: torch.device | str) -> dict:
    try:
        data = torch.load(path, map_location=device, weights_only=True)
    except Exception as exc:  # torch raises many types for unreadable files
        if isinstance(exc, pickle.UnpicklingError):
            # torch's text suggests weights_only=False, which is wrong advice for a file that is not ours.
            detail = "not a PyTorch checkpoint of tensors and plain values"
        else:
            detail = (str(exc).strip().splitlines() or [""])[0][:200] + "; truncated or corrupt file?"
        raise CheckpointError(f"{path}: cannot read checkpoint ({type(exc).__name__}: {detail})") from exc
    if not isinstance(data, dict) or "model" not in data or "num_obs" not in data:
        raise CheckpointError(f"{path}: not a shapeverse_warp PPO checkpoint (missing 'model'/'num_obs')")
    _check_checkpoint_fields(path, data)
    return data


def _check_checkpoint_fields(path: Path, data: dict) -> None:
    """Every field a loader reads has the type it expects, or one CheckpointError line names the field."""
    def bad(field, why):
        raise CheckpointError(f"{path}: field {field!r} {why}")

    for field in ("num_obs", "num_actions", "iteration"):
        value = data.get(field)
        if field == "iteration" and value is None:
            continue
        if isinstance(value, bool) or not isinstance(value, (int, torch.Tensor)) or (
                isinstance(value, torch.Tensor) and (value.numel() != 1 or value.is_floating_point())):
            bad(field, f"must be an integer, got {type(value).__name__}")
        if int(value) < (0 if field == "iteration" else 1):
            bad(field, f"must be >= {0 if field == 'iteration' else 1}, got {int(value)}")
    for field in ("model", "normalizer"):
        value = data.get(field)
        if field == "normalizer" and value is None:
            continue
        if not isinstance(value, dict) or not all(isinstance(k, str) and isinstance(v, torch.Tensor)
                                                  for k, v in value.items()):
            bad(field, f"must map names to tensors, got {type(value).__name__}")
    if "ppo_cfg" in data and not isinstance(data["ppo_cfg"], (dict, type(None))):
        bad("ppo_cfg", f"must be a mapping of ppo settings, got {type(data['ppo_cfg']).__name__}")


def to_storable(value):
    """Env state made loadable with ``torch.load(weights_only=True)``: NumPy arrays become tagged byte
    tensors (any dtype, any shape); dicts, lists and tuples are converted recursively."""
    if isinstance(value, np.ndarray):
        array = np.ascontiguousarray(value)
        return {"__ndarray__": torch.from_numpy(array.reshape(-1).view(np.uint8).copy()),
                "dtype": array.dtype.str, "shape": list(array.shape)}
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, dict):
        return {key: to_storable(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return type(value)(to_storable(item) for item in value)
    return value


def from_storable(value):
    """Inverse of ``to_storable``. Tensors come back on the CPU, where an env's ``state_dict`` left them
    (the checkpoint is read onto the training device; a generator state, for one, must be a CPU tensor)."""
    if isinstance(value, torch.Tensor):
        return value.cpu()
    if isinstance(value, dict):
        if "__ndarray__" in value:
            raw = value["__ndarray__"].cpu().numpy()
            return raw.view(np.dtype(value["dtype"])).reshape(value["shape"]).copy()
        return {key: from_storable(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return type(value)(from_storable(item) for item in value)
    return value


# ----------------------------------------------------------------------------------------- RNG states
def rng_state(device: torch.device) -> dict:
    np_state = np.random.get_state()
    state = {
        "torch": torch.get_rng_state(),
        "numpy": {"keys": torch.from_numpy(np_state[1].astype(np.int64)), "pos": int(np_state[2]),
                  "has_gauss": int(np_state[3]), "cached_gaussian": float(np_state[4])},
        "python": random.getstate(),
    }
    if device.type == "cuda":
        state["cuda"] = torch.cuda.get_rng_state(device)
    return state


def set_rng_state(state: dict, device: torch.device) -> None:
    torch.set_rng_state(state["torch"].cpu())
    numpy_state = state["numpy"]
    np.random.set_state(("MT19937", numpy_state["keys"].cpu().numpy().astype(np.uint32), numpy_state["pos"],
                         numpy_state["has_gauss"], numpy_state["cached_gaussian"]))
    python_state = state["python"]
    random.setstate((python_state[0], tuple(python_state[1]), python_state[2]))
    if device.type == "cuda" and "cuda" in state:
        torch.cuda.set_rng_state(state["cuda"].cpu(), device)


def seed_everything(seed: int) -> None:
    """Seeds Python's, NumPy's and torch's global generators."""
    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)


# ---------------------------------------------------------------------------------- training state
def save_to_run_dir(runner) -> None:
    """Saves ``checkpoints/model_<iteration>.pt`` in the runner's log_dir, then points ``latest`` at it and
    prunes old checkpoints (nothing without a log_dir)."""
    if runner.log_dir is None:
        return
    checkpoint_dir = runner.log_dir / "checkpoints"
    path = checkpoint_dir / f"model_{runner.iteration}.pt"
    with signals.shielded():  # a second signal waits for the checkpoint and its pointer
        runner.save(path)
        if runner.is_main:
            atomic_write(checkpoint_dir / LATEST_NAME, lambda file: file.write(f"{path.name}\n".encode()),
                         durable=True)
    if runner.is_main and runner.keep_checkpoints:
        prune_checkpoints(checkpoint_dir, runner.keep_checkpoints)


def rank_state(runner) -> dict:
    """This rank's part of a checkpoint: RNG states, env state, running episode sums."""
    env_state = None
    if hasattr(runner.env, "state_dict"):
        env_state = to_storable(runner.env.state_dict())
    return {"rng": rng_state(runner.device), "env": env_state, **runner.episodes.state_dict()}


def save(runner, path: str | Path) -> None:
    """Writes the full training state to ``path`` (atomically, rank 0 only; every rank must call it).

    Contents: model, optimizer, normalizer, iteration, learning rate, config, obs/action sizes, world
    size, and per rank its RNG states (torch, CUDA, NumPy, Python) and env state.

    Raises:
        TrainingError: a model parameter or normalizer statistic is not finite (nothing is written).
    """
    bad = first_nonfinite_state(runner)
    if bad is not None:  # the weights of a run gone bad are never written (latest keeps the good one)
        raise TrainingError(f"{path}: not saved: {bad} is not finite (iteration {runner.iteration})")
    own_state = rank_state(runner)
    if runner.distributed is not None and runner.distributed.world_size > 1:
        rank_states = runner.distributed.all_gather_object(own_state)
    else:
        rank_states = [own_state]
    if not runner.is_main:
        return
    data = {
        "format": CHECKPOINT_FORMAT,
        "iteration": runner.iteration,
        "num_obs": runner.num_obs,
        "num_actions": runner.num_actions,
        "model": runner.actor_critic.state_dict(),
        "optimizer": runner.ppo.optimizer.state_dict(),
        "normalizer": runner.normalizer.state_dict(),
        "learning_rate": runner.ppo.learning_rate,
        "ppo_cfg": asdict(runner.cfg),
        "world_size": runner.world_size,
        "rank_states": rank_states,
    }
    atomic_write(Path(path), lambda file: torch.save(data, file), durable=True)


def load(runner, path: str | Path, strict_obs: bool = True) -> dict:
    """Loads a checkpoint written by ``save``; returns its contents.

    Restores model, optimizer, normalizer, iteration and learning rate, and this rank's RNG and env
    states (rank r takes the state saved by rank r; ranks the checkpoint does not have are re-seeded
    with seed + r and reset their envs), so a run resumes exactly, with the same or another number of
    ranks.

    Args:
        path: checkpoint file.
        strict_obs: when False, a checkpoint with another observation size is accepted as a warm start:
            every tensor whose shape matches is loaded (hidden and output layers, log-std); the input
            layers, normalizer, optimizer, RNG and env state keep their fresh values.

    Raises:
        CheckpointError: unreadable file, or an action size (or, with strict_obs, observation size)
            different from this runner's, naming the file and both sizes.
    """
    path = Path(path)
    data = read_checkpoint(path, runner.device)
    # load_state_dict copies into the existing storages, which a captured rollout graph reads; it is
    # dropped anyway so that nothing can replay against stale tensors (the next rollout recaptures).
    runner.graphed.graph = None
    if int(data["num_actions"]) != runner.num_actions:
        raise CheckpointError(f"{path}: num_actions is {data['num_actions']} in the checkpoint but "
                              f"{runner.num_actions} in this env{ACTION_HINT}")
    if int(data["num_obs"]) != runner.num_obs:
        if strict_obs:
            raise CheckpointError(f"{path}: num_obs is {data['num_obs']} in the checkpoint but "
                                  f"{runner.num_obs} in this env")
        own = runner.actor_critic.state_dict()
        matching = {k: v for k, v in data["model"].items() if k in own and own[k].shape == v.shape}
        runner.actor_critic.load_state_dict(matching, strict=False)
        warnings.warn(f"{path}: num_obs {data['num_obs']} != {runner.num_obs}; loaded {len(matching)} of "
                      f"{len(own)} tensors as a warm start", stacklevel=2)
        return data
    try:
        runner.actor_critic.load_state_dict(data["model"])
        runner.normalizer.load_state_dict(data["normalizer"])
        runner.ppo.optimizer.load_state_dict(data["optimizer"])
    except (RuntimeError, KeyError, ValueError) as exc:
        raise CheckpointError(f"{path}: does not fit this network ({exc})") from exc
    runner.ppo.set_learning_rate(float(data["learning_rate"]))
    runner.iteration = int(data["iteration"])
    runner._resumed_iteration = runner.iteration

    rank_states = data.get("rank_states", [])
    runner._obs = None
    if runner.rank < len(rank_states):
        state = rank_states[runner.rank]
        set_rng_state(state["rng"], runner.device)
        if state.get("env") is not None and hasattr(runner.env, "load_state_dict"):
            try:
                runner.env.load_state_dict(from_storable(state["env"]))
                runner._obs = (runner.env.get_observations() if hasattr(runner.env, "get_observations")
                               else None)
            except (ValueError, KeyError, RuntimeError) as exc:
                warnings.warn(f"{path}: env state not restored ({exc}); envs are reset", stacklevel=2)
        if runner._obs is not None:
            runner._obs = runner._obs.to(runner.device).clone()
            runner.episodes.load_state_dict(state)
    else:
        seed_everything(runner.seed + runner.rank)
    return data


def initialize(runner, path_or_spec: str | Path) -> Path:
    """Starts a new run from a trained policy (a fine-tune): network and observation statistics come
    from the checkpoint; iteration, optimizer, RNG and env state stay fresh.

    A checkpoint with fewer observations than this env is accepted when the extra observations are
    appended at the end (e.g. θ in the θ-conditioned mode): their input weights start at zero and
    their statistics at mean 0, variance 1, so the policy starts out acting exactly as the checkpoint.

    Raises:
        CheckpointError: unreadable file, another action size, or more observations than this env.
    """
    path = resolve_checkpoint(path_or_spec)
    data = read_checkpoint(path, runner.device)
    runner.graphed.graph = None  # as in load()
    if int(data["num_actions"]) != runner.num_actions:
        raise CheckpointError(f"{path}: num_actions is {data['num_actions']} in the checkpoint but "
                              f"{runner.num_actions} in this env{ACTION_HINT}")
    extra = runner.num_obs - int(data["num_obs"])
    if extra < 0:
        raise CheckpointError(f"{path}: num_obs is {data['num_obs']} in the checkpoint but "
                              f"{runner.num_obs} in this env")
    model = dict(data["model"])
    normalizer = dict(data["normalizer"])
    if extra > 0:
        for key in ("actor.0.weight", "critic.0.weight"):
            weight = model[key]
            model[key] = torch.cat([weight, weight.new_zeros(weight.shape[0], extra)], dim=1)
        normalizer["mean"] = torch.cat([normalizer["mean"], normalizer["mean"].new_zeros(extra)])
        normalizer["var"] = torch.cat([normalizer["var"], normalizer["var"].new_ones(extra)])
    try:
        runner.actor_critic.load_state_dict(model)
        runner.normalizer.load_state_dict(normalizer)
    except (RuntimeError, KeyError) as exc:
        raise CheckpointError(f"{path}: does not fit this network ({exc})") from exc
    if runner.distributed is not None and runner.distributed.world_size > 1:
        runner.distributed.broadcast_module(runner.actor_critic)
        runner.distributed.broadcast_module(runner.normalizer)
    return path


# ------------------------------------------------------------------------------------------ evaluation
def load_policy(path: str | Path, device: str | torch.device = "cpu"):
    """Loads a checkpoint for evaluation.

    Returns:
        (policy, normalizer, meta): ``policy(obs) -> actions`` maps raw observations (B, num_obs) to the
        deterministic actions μ(normalize(obs)) (B, num_actions) without gradients; ``normalizer`` is the
        checkpoint's :class:`EmpiricalNormalizer` (already applied by ``policy``); ``meta`` holds
        num_obs, num_actions, iteration, world_size, ppo_cfg and the path.
    """
    path = Path(path)
    device = torch.device(device)
    data = read_checkpoint(path, device)
    known = {f.name for f in fields(PPOConfig)}
    cfg = PPOConfig(**{k: v for k, v in data.get("ppo_cfg", {}).items() if k in known})
    actor_critic = ActorCritic(int(data["num_obs"]), int(data["num_actions"]), cfg.actor_hidden_dims,
                               cfg.critic_hidden_dims, cfg.activation, cfg.init_noise_std).to(device)
    normalizer = EmpiricalNormalizer(int(data["num_obs"]), clip=cfg.obs_clip).to(device)
    try:
        actor_critic.load_state_dict(data["model"])
        normalizer.load_state_dict(data["normalizer"])
    except (RuntimeError, KeyError) as exc:
        raise CheckpointError(f"{path}: does not fit its own config ({exc})") from exc
    actor_critic.eval()
    use_normalizer = cfg.normalize_observations

    @torch.no_grad()
    def policy(obs: torch.Tensor) -> torch.Tensor:
        obs = obs.to(device, torch.float32)
        return actor_critic.act_inference(normalizer(obs) if use_normalizer else obs)

    meta = {"path": str(path), "num_obs": int(data["num_obs"]), "num_actions": int(data["num_actions"]),
            "iteration": int(data["iteration"]), "world_size": int(data.get("world_size", 1)),
            "ppo_cfg": cfg}
    return policy, normalizer, meta
