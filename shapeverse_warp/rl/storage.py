"""Rollout storage, GAE(λ) and the minibatch generator.

Time-out bootstrapping happens before a transition is stored (see ``runner.py``): when an episode is cut by
the time limit, the state reached is not terminal, so the runner adds γ·V(s_reached) to that step's reward
and the step is then treated as a done by GAE. V(s_reached) is computed from ``extras["final_obs"]`` (the
observation before the auto-reset) when the env provides it; otherwise from the observation at which the
action was taken, V(s_t), the approximation rsl_rl makes (s_t and s_reached are one step apart).
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import torch


def compute_gae(rewards: torch.Tensor, values: torch.Tensor, dones: torch.Tensor, last_values: torch.Tensor,
                gamma: float, lam: float) -> tuple[torch.Tensor, torch.Tensor]:
    """Generalized advantage estimation over a rollout of T steps of N envs.

    δ_t = r_t + γ (1 − d_t) V_{t+1} − V_t,   A_t = δ_t + γ λ (1 − d_t) A_{t+1},   R_t = A_t + V_t,
    with V_T = ``last_values`` (the value of the observation after the last step).

    Args:
        rewards: (T, N), already including the time-out bootstrap term.
        values: (T, N), V(s_t).
        dones: (T, N) bool or float, 1 where the episode ended at step t (termination or time-out).
        last_values: (N,), V(s_T).
        gamma: discount factor.
        lam: GAE λ.

    Returns:
        (advantages, returns), both (T, N).
    """
    steps = rewards.shape[0]
    not_done = 1.0 - dones.to(rewards.dtype)
    advantages = torch.zeros_like(rewards)
    next_advantage = torch.zeros_like(last_values)
    next_values = last_values
    for t in reversed(range(steps)):
        delta = rewards[t] + gamma * not_done[t] * next_values - values[t]
        next_advantage = delta + gamma * lam * not_done[t] * next_advantage
        advantages[t] = next_advantage
        next_values = values[t]
    return advantages, advantages + values


@dataclass
class Minibatch:
    """One minibatch of flattened transitions (B = T·N / num_mini_batches rows)."""

    obs: torch.Tensor  # (B, num_obs), normalized
    actions: torch.Tensor  # (B, num_actions)
    old_log_probs: torch.Tensor  # (B,)
    old_values: torch.Tensor  # (B,)
    old_mean: torch.Tensor  # (B, num_actions)
    old_std: torch.Tensor  # (B, num_actions)
    advantages: torch.Tensor  # (B,)
    returns: torch.Tensor  # (B,)


class RolloutStorage:
    """Fixed-size buffers for ``num_steps`` transitions of ``num_envs`` environments.

    Buffers have shape (num_steps, num_envs, ...) and live on ``device``.
    """

    def __init__(self, num_steps: int, num_envs: int, num_obs: int, num_actions: int,
                 device: torch.device | str = "cpu"):
        self.num_steps = num_steps
        self.num_envs = num_envs
        self.device = torch.device(device)

        def buffer(*shape, dtype=torch.float32):
            return torch.zeros(num_steps, num_envs, *shape, dtype=dtype, device=self.device)

        self.obs = buffer(num_obs)
        self.actions = buffer(num_actions)
        self.log_probs = buffer()
        self.values = buffer()
        self.mean = buffer(num_actions)
        self.std = buffer(num_actions)
        self.rewards = buffer()
        self.dones = buffer(dtype=torch.bool)
        self.advantages = buffer()
        self.returns = buffer()
        self.step = 0

    def add(self, obs, actions, log_probs, values, mean, std, rewards, dones) -> None:
        """Stores one transition of every env (shapes as the buffers without the leading T)."""
        if self.step >= self.num_steps:
            raise IndexError(f"RolloutStorage: already holds {self.num_steps} steps; call clear()")
        t = self.step
        self.obs[t].copy_(obs)
        self.actions[t].copy_(actions)
        self.log_probs[t].copy_(log_probs)
        self.values[t].copy_(values)
        self.mean[t].copy_(mean)
        self.std[t].copy_(std)
        self.rewards[t].copy_(rewards)
        self.dones[t].copy_(dones)
        self.step += 1

    def clear(self) -> None:
        """Starts a new rollout (buffers are overwritten, not freed)."""
        self.step = 0

    def compute_returns(self, last_values: torch.Tensor, gamma: float, lam: float,
                        normalize_advantages: bool) -> None:
        """Fills ``advantages`` and ``returns`` by GAE; optionally normalizes advantages over the batch."""
        self.advantages, self.returns = compute_gae(self.rewards, self.values, self.dones, last_values,
                                                    gamma, lam)
        if normalize_advantages:
            self.advantages = (self.advantages - self.advantages.mean()) / (self.advantages.std() + 1e-8)

    def minibatches(self, num_mini_batches: int) -> Iterator[Minibatch]:
        """Yields the T·N transitions in ``num_mini_batches`` random, disjoint minibatches (one epoch).

        The permutation is drawn from torch's global generator (seeded and checkpointed by the runner).
        When T·N is not a multiple of ``num_mini_batches`` the minibatches differ in size by one.
        """
        batch_size = self.num_steps * self.num_envs
        permutation = torch.randperm(batch_size, device=self.device)
        flat = {
            "obs": self.obs.flatten(0, 1), "actions": self.actions.flatten(0, 1),
            "old_log_probs": self.log_probs.flatten(), "old_values": self.values.flatten(),
            "old_mean": self.mean.flatten(0, 1), "old_std": self.std.flatten(0, 1),
            "advantages": self.advantages.flatten(), "returns": self.returns.flatten(),
        }
        for indices in torch.tensor_split(permutation, num_mini_batches):
            yield Minibatch(**{name: tensor[indices] for name, tensor in flat.items()})
