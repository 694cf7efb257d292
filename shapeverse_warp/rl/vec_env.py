"""The seam between simulator and learner: a batched, auto-resetting environment.

The learner (``shapeverse_warp.rl``) only ever sees this protocol. Any object with these attributes and
methods can be trained by :class:`shapeverse_warp.rl.runner.OnPolicyRunner`; no base class is required.
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

import torch


@runtime_checkable
class VecEnv(Protocol):
    """A batch of ``num_envs`` independent environments stepped together, auto-resetting.

    Attributes:
        num_envs: number of environments in the batch (per process when training distributed).
        num_obs: length of one observation vector.
        num_actions: length of one action vector.
        device: torch device on which every tensor below lives.
        max_episode_length: steps after which an episode is cut by a time limit.

    Tensors returned by ``reset``/``step`` may be views of the environment's own buffers (zero copy):
    they are valid until the next ``step`` call; clone them to keep them longer.

    ``step(actions) -> (obs, rewards, dones, extras)``:
        actions: float32, shape (num_envs, num_actions); the environment clips/scales them.
        obs: float32, shape (num_envs, num_obs). After a done, the row is already the *new* episode's first
            observation (auto-reset).
        rewards: float32, shape (num_envs,), the reward of the transition just taken.
        dones: bool, shape (num_envs,): the episode ended at this step (termination or time limit).
        extras: dict with
            ``"time_outs"``: bool, shape (num_envs,): the episode was cut by the time limit (a subset of
                dones); the learner bootstraps the value of the state reached.
            ``"log"``: dict name -> float or 0-d tensor: this step's batch mean of each reward term and
                the fraction of environments ended by each termination cause. The runner averages
                each over an iteration and logs it.
            ``"final_obs"`` (optional): float32, shape (num_envs, num_obs): the observation of the state
                reached by this step *before* the auto-reset. When present, time-out bootstrapping uses
                V(final_obs); otherwise V(obs at which the action was taken).
            ``"episode"`` (optional): dict name -> float or 0-d tensor of episode statistics, logged as is.
            ``"episode_terms"`` (optional): dict name -> float32 (num_envs,) per-step values (e.g. one reward
                term); the runner sums each over every episode and logs the mean over the last 100 finished
                episodes as ``episode/<name>_return_mean``, next to ``episode/return_mean``.

    Optional methods the runner uses when present:
        ``get_observations() -> obs``: the current observations without stepping.
        ``state_dict() -> dict`` / ``load_state_dict(dict)``: the environment's full state (including its
            random generator). The runner saves it in checkpoints, which makes a resumed run continue
            exactly where the interrupted one stopped; without them a resumed run starts from a reset.
    """

    num_envs: int
    num_obs: int
    num_actions: int
    device: torch.device
    max_episode_length: int

    def reset(self) -> torch.Tensor:
        """Resets every environment; returns observations, float32, shape (num_envs, num_obs)."""
        ...

    def step(self, actions: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, dict[str, Any]]:
        """Advances every environment by one policy step; see the class docstring for the returned values."""
        ...
