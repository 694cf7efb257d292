"""``OnPolicyRunner``: the training loop. Collects rollouts from a VecEnv, runs PPO, logs and checkpoints.

One iteration: ``num_steps_per_env`` env steps with the current policy (normalizer frozen), GAE, the
normalizer commit, one PPO update, logging, and a checkpoint every ``save_interval`` iterations.

The rooms around the loop: :mod:`~shapeverse_warp.rl.checkpoints` (what a checkpoint holds, writing, reading,
``latest``, :func:`load_policy`), :mod:`~shapeverse_warp.rl.run_log` (metrics.csv, TensorBoard, the progress
bar's numbers, episode statistics), :mod:`~shapeverse_warp.rl.rollout_graph` (the CUDA graph of the
rollout's policy step) and :mod:`~shapeverse_warp.rl.finite_checks` (the once-per-rollout and once-per-update
finite checks).

No host sync per rollout step: the policy step, the normalizer's accumulation, the storage and the episode
sums stay on the device; the rollout reads back once at its end (episode statistics and log means).
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import torch

from shapeverse_warp import signals
from shapeverse_warp.errors import TrainingError
from shapeverse_warp.rl import checkpoints
from shapeverse_warp.rl.checkpoints import (  # noqa: F401 (the runner's names of earlier versions)
    CHECKPOINT_FORMAT,
    LATEST_NAME,
    load_policy,
    prune_checkpoints,
    read_checkpoint,
    resolve_checkpoint,
    seed_everything,
)
from shapeverse_warp.rl.checkpoints import read_checkpoint as _read_checkpoint  # noqa: F401
from shapeverse_warp.rl.distributed import DistributedContext
from shapeverse_warp.rl.finite_checks import first_nonfinite_state, rollout_fault, update_fault
from shapeverse_warp.rl.networks import ActorCritic
from shapeverse_warp.rl.normalizer import EmpiricalNormalizer
from shapeverse_warp.rl.ppo import PPO, PPOConfig
from shapeverse_warp.rl.rollout_graph import _WARNED, GraphedRollout, accumulate_moments  # noqa: F401
from shapeverse_warp.rl.run_log import EpisodeStats, MetricsCSV, RunLog, progress_postfix, scalar_mean  # noqa: F401
from shapeverse_warp.rl.storage import RolloutStorage
from shapeverse_warp.rl.vec_env import VecEnv


class OnPolicyRunner:
    """Trains an :class:`ActorCritic` on a VecEnv with PPO.

    Args:
        env: a :class:`shapeverse_warp.rl.vec_env.VecEnv`.
        ppo_cfg: hyperparameters.
        log_dir: run directory for checkpoints and logs; None writes nothing (``save`` still works).
        device: torch device of the networks and storage (normally ``env.device``).
        seed: seed of the global generators (rank r uses seed + r).
        distributed: a :class:`DistributedContext` for data-parallel training, or None.
        progress_bar: show a tqdm bar (rank 0 only).
        keep_checkpoints: after each save, only the newest this many ``model_<iteration>.pt`` stay (the one
            ``latest`` names always stays, and so does the final one, being the newest); 0 keeps all.
    """

    def __init__(self, env: VecEnv, ppo_cfg: PPOConfig, log_dir: str | Path | None = None,
                 device: str | torch.device = "cpu", seed: int = 0,
                 distributed: DistributedContext | None = None, progress_bar: bool = True,
                 keep_checkpoints: int = 0):
        self.env = env
        self.cfg = ppo_cfg.validate()
        self.device = torch.device(device)
        self.seed = int(seed)
        self.distributed = distributed
        self.rank = distributed.rank if distributed is not None else 0
        self.world_size = distributed.world_size if distributed is not None else 1
        self.is_main = self.rank == 0
        self.log_dir = Path(log_dir) if log_dir is not None else None
        self.progress_bar = progress_bar
        if int(keep_checkpoints) < 0:
            raise ValueError(f"keep_checkpoints: must be >= 0, got {keep_checkpoints}")
        self.keep_checkpoints = int(keep_checkpoints)
        seed_everything(self.seed + self.rank)
        if self.device.type == "cuda":
            # Process-wide; set either way so the config alone decides (default off: torch's default).
            torch.backends.cuda.matmul.allow_tf32 = bool(self.cfg.tf32)

        self.num_obs = int(env.num_obs)
        self.num_actions = int(env.num_actions)
        cfg = self.cfg
        self.actor_critic = ActorCritic(self.num_obs, self.num_actions, cfg.actor_hidden_dims,
                                        cfg.critic_hidden_dims, cfg.activation, cfg.init_noise_std)
        self.actor_critic.to(self.device)
        self.normalizer = EmpiricalNormalizer(self.num_obs, clip=cfg.obs_clip).to(self.device)
        if distributed is not None and distributed.world_size > 1:
            distributed.broadcast_module(self.actor_critic)
            distributed.broadcast_module(self.normalizer)
        self.ppo = PPO(self.actor_critic, cfg, distributed)
        self.storage = RolloutStorage(cfg.num_steps_per_env, env.num_envs, self.num_obs, self.num_actions,
                                      self.device)
        self.iteration = 0
        self._obs: torch.Tensor | None = None
        # ppo.graph_rollout: the captured policy step and its in-place normalizer moments.
        self.graphed = GraphedRollout(
            self._policy_step, self.num_obs, env.num_envs, self.device,
            lambda: [*self.actor_critic.parameters(), *self.actor_critic.buffers(), *self.normalizer.buffers()])
        self.episodes = EpisodeStats(cfg.num_steps_per_env, env.num_envs, self.device)
        self.run_log: RunLog | None = None
        self._resumed_iteration: int | None = None
        self._start_time = time.time()

    # ---------------------------------------------------------------------------------- helpers
    def _normalize(self, obs: torch.Tensor) -> torch.Tensor:
        return self.normalizer(obs) if self.cfg.normalize_observations else obs

    def _initial_obs(self) -> torch.Tensor:
        if self._obs is None:
            self._obs = self.env.reset()
        if self.cfg.normalize_observations and float(self.normalizer.count) == 0.0:
            # Fresh run: start the statistics from the first observations so the first rollout is normalized.
            self.normalizer.update(self._obs, self.distributed)
        return self._obs

    def _open_logs(self) -> None:
        if self.run_log is None:
            self.run_log = RunLog(self.log_dir, self.is_main, self._resumed_iteration)

    def close(self) -> None:
        """Flushes and closes the TensorBoard writer."""
        if self.run_log is not None:
            self.run_log.close()
            self.run_log = None

    # The ppo.graph_rollout state under the names earlier versions (and the tests) use.
    @property
    def _rollout_graph(self):
        return self.graphed.graph

    @property
    def _graph_unavailable(self) -> bool:
        return self.graphed.unavailable

    @property
    def _moments(self):
        return self.graphed.moments

    # ------------------------------------------------------------------------------------ rollout
    def _policy_step(self, obs: torch.Tensor, moments=None) -> tuple[torch.Tensor, ...]:
        """The per-step policy work of the rollout, for raw observations ``obs``: returns (obs_norm,
        actions, log_probs, values, mean, std) and adds ``obs`` to the pending normalizer statistics.

        One function for the eager and the CUDA-graph rollout, with no host sync (``ActorCritic.act``
        samples without one). With ``moments`` (ppo.graph_rollout) it is graph-safe: the statistics are
        folded in place into ``moments`` (``accumulate_moments``, the same arithmetic as
        ``EmpiricalNormalizer.accumulate``), handed to the normalizer after the rollout."""
        policy = self.actor_critic
        obs_norm = self._normalize(obs)
        actions, log_probs, mean, std = policy.act(obs_norm)
        values = policy.evaluate(obs_norm)
        if self.cfg.normalize_observations:
            if moments is None:
                self.normalizer.accumulate(obs)
            else:
                accumulate_moments(moments, obs, self.graphed.batch_count)
        return obs_norm, actions, log_probs, values, mean, std

    def _graphed_step(self, obs: torch.Tensor):
        """The step function of a ppo.graph_rollout rollout (:meth:`GraphedRollout.step_function`)."""
        return self.graphed.step_function(obs)

    @torch.no_grad()
    def _collect(self, obs: torch.Tensor) -> tuple[torch.Tensor, dict[str, float]]:
        cfg = self.cfg
        policy = self.actor_critic
        storage = self.storage
        storage.clear()
        self.episodes.begin_rollout()
        log_sums: dict[str, torch.Tensor | float] = {}
        episode_sums: dict[str, torch.Tensor | float] = {}
        step_rewards = torch.zeros((), device=self.device)
        # ppo.graph_rollout: a replayed CUDA graph whose outputs are static buffers, overwritten by the next
        # step (everything below copies or consumes them within the step; envs copy actions in step()).
        step = self._graphed_step(obs) if cfg.graph_rollout else self._policy_step
        for t in range(cfg.num_steps_per_env):
            obs_norm, actions, log_probs, values, mean, std = step(obs)
            next_obs, rewards, dones, extras = self.env.step(actions)
            rewards = rewards.to(self.device, torch.float32).reshape(-1)
            dones = dones.to(self.device).reshape(-1).bool()
            self.episodes.add_step(t, rewards, dones, extras.get("episode_terms", {}))
            step_rewards += rewards.mean()

            stored_rewards = rewards
            time_outs = extras.get("time_outs")
            if cfg.bootstrap_time_outs and time_outs is not None:
                time_outs = time_outs.to(self.device).reshape(-1).to(torch.float32)
                if "final_obs" in extras:
                    bootstrap_values = policy.evaluate(self._normalize(extras["final_obs"].to(self.device)))
                else:
                    bootstrap_values = values
                stored_rewards = rewards + cfg.gamma * bootstrap_values * time_outs
            storage.add(obs_norm, actions, log_probs, values, mean, std, stored_rewards, dones)

            for key, value in extras.get("log", {}).items():
                log_sums[key] = log_sums.get(key, 0.0) + scalar_mean(value)
            for key, value in extras.get("episode", {}).items():
                episode_sums[key] = episode_sums.get(key, 0.0) + scalar_mean(value)
            # Clone: the env may overwrite its observation buffer in place on the next step.
            obs = next_obs.to(self.device).clone()

        if cfg.graph_rollout and cfg.normalize_observations:
            self.graphed.hand_moments_to(self.normalizer)
        last_values = policy.evaluate(self._normalize(obs))
        storage.compute_returns(last_values, cfg.gamma, cfg.lam,
                                normalize_advantages=cfg.advantage_normalization == "batch")
        self.episodes.end_rollout()

        steps = cfg.num_steps_per_env
        log = {f"env/{key}": float(value) / steps for key, value in log_sums.items()}
        log.update({f"episode_env/{key}": float(value) / steps for key, value in episode_sums.items()})
        log["reward/step_mean"] = float(step_rewards) / steps
        return obs, log

    # ----------------------------------------------------------------------------------- training
    def learn(self, num_iterations: int, save_interval: int = 50, save_at_end: bool = True,
              on_save=None) -> None:
        """Runs ``num_iterations`` more iterations; checkpoints every ``save_interval`` and (unless
        ``save_at_end`` is False) at the end. ``on_save(iteration, path)`` (rank 0, a log_dir only) is called
        after each checkpoint is written, e.g. to validate it (:mod:`shapeverse_warp.keep_best`).

        Raises:
            TrainingError: a rollout's rewards or observations, or an update's losses, parameters or
                normalizer statistics, are not finite. The message names the iteration and the first
                non-finite quantity; that iteration is neither logged nor saved, so ``checkpoints/latest``
                keeps naming the last good checkpoint. (One device sync per rollout and per update.)
        """
        from tqdm import tqdm

        obs = self._initial_obs()
        self._open_logs()
        first = self.iteration
        last = first + int(num_iterations)
        # A resumed run's bar continues from its iteration (16/150, not 0/134). The ETA follows a smoothed
        # rate (smoothing=0.05: an exponential mean over ≈ 20 iterations), so one slow iteration on shared
        # cores does not swing it.
        bar = tqdm(total=last, initial=first, desc="PPO", unit="it", dynamic_ncols=True, smoothing=0.05,
                   disable=not (self.progress_bar and self.is_main))
        samples_per_iteration = self.cfg.num_steps_per_env * self.env.num_envs * self.world_size
        stopped = None
        signals.defer(True)  # SIGINT/SIGTERM (when train.py handles them): finish the iteration, save, stop
        try:
            while self.iteration < last:
                start = time.time()
                self.actor_critic.train()
                obs, log = self._collect(obs)
                collect_time = time.time() - start
                fault = rollout_fault(self)
                if fault is not None:
                    self._stop(self.iteration + 1, fault, "from the env, before the PPO update")
                if self.cfg.normalize_observations:
                    self.normalizer.commit(self.distributed)
                learn_start = time.time()
                losses = self.ppo.update(self.storage)
                learn_time = time.time() - learn_start
                fault = update_fault(self, losses)
                if fault is not None:
                    self._stop(self.iteration + 1, fault, "after the PPO update")
                self.iteration += 1
                self._obs = obs

                iteration_time = collect_time + learn_time
                row: dict[str, Any] = {"iteration": self.iteration}
                row.update(log)
                row.update(self.episodes.metrics())
                row.update(losses)
                row["perf/samples_per_s"] = samples_per_iteration / max(iteration_time, 1e-9)
                row["perf/collect_s"] = collect_time
                row["perf/learn_s"] = learn_time
                row["perf/total_s"] = time.time() - self._start_time
                self._log(row)
                bar.set_postfix(progress_postfix(row))
                bar.update(1)
                stopped = signals.stop_requested(self.distributed)
                if stopped is not None:
                    break
                if save_interval and self.iteration % save_interval == 0 and self.iteration < last:
                    self._save_to_log_dir()
                    self._saved(on_save)
            if save_at_end or stopped is not None:
                self._save_to_log_dir()
                if stopped is None:
                    self._saved(on_save)
            if stopped is None and (self.distributed is None or self.world_size == 1):
                stopped = signals.pending()  # a signal during the last iteration's save
            if stopped is not None:
                checkpoint = self.log_dir / "checkpoints" / f"model_{self.iteration}.pt" if self.log_dir else None
                raise signals.TrainingStopped(stopped, self.iteration, checkpoint)
        finally:
            signals.defer(False)
            bar.close()
            if self.run_log is not None:
                self.run_log.flush()

    def _saved(self, on_save) -> None:
        if on_save is not None and self.is_main and self.log_dir is not None:
            on_save(self.iteration, self.log_dir / "checkpoints" / f"model_{self.iteration}.pt")

    def _log(self, row: dict[str, Any]) -> None:
        self.last_metrics = row
        if self.is_main and self.run_log is not None:
            self.run_log.write(row)

    def _stop(self, iteration: int, what: str, when: str) -> None:
        """Raise the TrainingError of a non-finite ``what`` at ``iteration``, naming the checkpoint kept."""
        kept = "no checkpoint was saved before it"
        if self.log_dir is not None:
            pointer = self.log_dir / "checkpoints" / LATEST_NAME
            try:
                name = pointer.read_text().strip() if pointer.is_file() else ""
            except (OSError, UnicodeDecodeError):
                name = ""
            if name:
                kept = f"checkpoints/{LATEST_NAME} still names the last good checkpoint, {name}"
        elif self.iteration > 0:
            kept = "no log directory, nothing saved"
        raise TrainingError(f"iteration {iteration}: {what} is not finite ({when}); training stopped without "
                            f"saving this iteration's weights ({kept})")

    def _first_nonfinite_state(self) -> str | None:
        return first_nonfinite_state(self)

    # -------------------------------------------------------------------------------- checkpoints
    def _save_to_log_dir(self) -> None:
        """``checkpoints/model_<iteration>.pt`` and the ``latest`` pointer in log_dir (nothing without one)."""
        checkpoints.save_to_run_dir(self)

    def save(self, path: str | Path) -> None:
        """Writes the full training state to ``path`` (atomically, rank 0 only; every rank must call it).

        Contents: model, optimizer, normalizer, iteration, learning rate, config, obs/action sizes, world
        size, and per rank its RNG states (torch, CUDA, NumPy, Python) and env state.

        Raises:
            TrainingError: a model parameter or normalizer statistic is not finite (nothing is written).
        """
        checkpoints.save(self, path)

    def load(self, path: str | Path, strict_obs: bool = True) -> dict:
        """Loads a checkpoint written by ``save`` and returns its contents: model, optimizer, normalizer,
        iteration, learning rate and this rank's RNG and env states (:func:`checkpoints.load` has the
        details: ranks, ``strict_obs`` warm starts, the errors)."""
        return checkpoints.load(self, path, strict_obs)

    def initialize(self, path_or_spec: str | Path) -> Path:
        """Starts a new run from a trained policy (a fine-tune): network and observation statistics come
        from the checkpoint; iteration, optimizer, RNG and env state stay fresh (:func:`checkpoints.initialize`
        has the details: checkpoints with fewer observations, the errors)."""
        return checkpoints.initialize(self, path_or_spec)

    def resume(self, path_or_dir: str | Path) -> Path:
        """Resumes from a checkpoint file or a run directory (its ``checkpoints/latest``); returns the file
        loaded."""
        path = resolve_checkpoint(path_or_dir)
        self.load(path, strict_obs=True)
        return path
