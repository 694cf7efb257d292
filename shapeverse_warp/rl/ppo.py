"""Proximal policy optimization: the update step and its hyperparameters (``PPOConfig``).

One ``update`` runs ``num_learning_epochs`` passes over the rollout, each split into ``num_mini_batches``
random minibatches. Per minibatch, with ρ = π_new(a|o) / π_old(a|o) and advantages Â:

* policy loss  L_π = −mean(min(ρ Â, clip(ρ, 1 − ε, 1 + ε) Â))                      (clipped surrogate)
* value loss   L_V = mean(max((V − R)², (V_old + clip(V − V_old, −ε, ε) − R)²))   (clipped value)
               or mean((V − R)²) when ``use_clipped_value_loss`` is false
* entropy      H = mean(entropy of π_new)
* loss         L = L_π + value_loss_coef · L_V − entropy_coef · H

Before each step, with the ``adaptive`` schedule, the KL(π_old‖π_new) of the minibatch (closed form for
diagonal Gaussians, averaged over ranks) moves the learning rate: ÷1.5 when KL > 2·desired_kl, ×1.5 when
KL < desired_kl / 2, kept within [min_learning_rate, max_learning_rate]. Gradients are averaged over ranks,
clipped to a global norm of ``max_grad_norm``, and Adam steps. With ``max_kl`` set, the update stops
for the rest of the iteration at the first minibatch whose KL already exceeds it (a KL early stop, as
CleanRL's ``target_kl``): a bound on how far one iteration can move the policy, whatever the batch size.
"""

from __future__ import annotations

import torch
from torch import nn

from shapeverse_warp.rl.distributed import DistributedContext
from shapeverse_warp.rl.networks import ActorCritic
from shapeverse_warp.rl.storage import RolloutStorage
from shapeverse_warp.settings import PPOConfig

__all__ = ["PPO", "PPOConfig", "gaussian_kl", "make_optimizer"]


def make_optimizer(parameters, learning_rate: float, fused: bool = False) -> torch.optim.Adam:
    """Adam over ``parameters``: torch's default implementation, or with ``fused`` the fused CUDA kernel
    when every parameter is on CUDA (``foreach`` otherwise: the CPU's fastest, since fused CPU Adam is
    not in every torch this runs on). All kinds keep the same state_dict layout, so a checkpoint's
    optimizer state loads into any of them (torch moves the ``step`` counters where each kind keeps them)."""
    parameters = list(parameters)
    if not fused:
        return torch.optim.Adam(parameters, lr=learning_rate)
    if parameters and all(p.is_cuda for p in parameters):
        return torch.optim.Adam(parameters, lr=learning_rate, fused=True)
    return torch.optim.Adam(parameters, lr=learning_rate, foreach=True)


def gaussian_kl(mean_old: torch.Tensor, std_old: torch.Tensor, mean_new: torch.Tensor,
                std_new: torch.Tensor) -> torch.Tensor:
    """KL(N(μ_old, σ_old²) ‖ N(μ_new, σ_new²)) of diagonal Gaussians, summed over action dims: (B,)."""
    return (torch.log(std_new / std_old)
            + (std_old.square() + (mean_old - mean_new).square()) / (2.0 * std_new.square()) - 0.5).sum(-1)


class PPO:
    """The PPO update for an :class:`ActorCritic` (optionally data-parallel through ``distributed``)."""

    def __init__(self, actor_critic: ActorCritic, cfg: PPOConfig,
                 distributed: DistributedContext | None = None):
        self.actor_critic = actor_critic
        self.cfg = cfg.validate()
        self.distributed = distributed
        self.learning_rate = float(cfg.learning_rate)
        self.optimizer = make_optimizer(actor_critic.parameters(), self.learning_rate,
                                        fused=cfg.fused_optimizer)

    def set_learning_rate(self, learning_rate: float) -> None:
        """Sets the lr of every parameter group."""
        self.learning_rate = float(learning_rate)
        for group in self.optimizer.param_groups:
            group["lr"] = self.learning_rate

    def _adapt_learning_rate(self, kl: torch.Tensor) -> None:
        cfg = self.cfg
        kl_value = float(kl)
        if kl_value > 2.0 * cfg.desired_kl:
            self.set_learning_rate(max(cfg.min_learning_rate, self.learning_rate / 1.5))
        elif 0.0 < kl_value < cfg.desired_kl / 2.0:
            self.set_learning_rate(min(cfg.max_learning_rate, self.learning_rate * 1.5))

    def update(self, storage: RolloutStorage) -> dict[str, float]:
        """Runs the epochs × minibatches of one iteration; returns mean losses and statistics."""
        cfg = self.cfg
        policy = self.actor_critic
        params = list(policy.parameters())
        totals = {"loss/surrogate": 0.0, "loss/value": 0.0, "loss/entropy": 0.0, "policy/kl": 0.0,
                  "policy/clip_fraction": 0.0}
        sums = {name: torch.zeros((), device=storage.device) for name in totals}
        update_count = 0
        stopped = False
        for _epoch in range(cfg.num_learning_epochs):
            if stopped:
                break
            for batch in storage.minibatches(cfg.num_mini_batches):
                advantages = batch.advantages
                if cfg.advantage_normalization == "minibatch":
                    advantages = (advantages - advantages.mean()) / (advantages.std() + 1e-8)

                dist = policy.distribution(batch.obs)
                log_probs = dist.log_prob(batch.actions).sum(-1)
                entropy = dist.entropy().sum(-1).mean()
                values = policy.evaluate(batch.obs)

                with torch.no_grad():
                    kl = gaussian_kl(batch.old_mean, batch.old_std, dist.mean, dist.stddev).mean()
                    if self.distributed is not None and self.distributed.world_size > 1:
                        self.distributed.all_reduce_mean(kl)
                if cfg.schedule == "adaptive":
                    self._adapt_learning_rate(kl)
                if cfg.max_kl is not None and update_count > 0 and float(kl) > cfg.max_kl:
                    stopped = True
                    break

                ratio = torch.exp(log_probs - batch.old_log_probs)
                ratio_clipped = ratio.clamp(1.0 - cfg.clip_param, 1.0 + cfg.clip_param)
                surrogate = -torch.min(ratio * advantages, ratio_clipped * advantages).mean()
                if cfg.use_clipped_value_loss:
                    values_clipped = batch.old_values + (values - batch.old_values).clamp(-cfg.clip_param,
                                                                                          cfg.clip_param)
                    value_loss = torch.max((values - batch.returns).square(),
                                           (values_clipped - batch.returns).square()).mean()
                else:
                    value_loss = (values - batch.returns).square().mean()
                loss = surrogate + cfg.value_loss_coef * value_loss - cfg.entropy_coef * entropy

                self.optimizer.zero_grad(set_to_none=True)
                loss.backward()
                if self.distributed is not None and self.distributed.world_size > 1:
                    self.distributed.all_reduce_gradients(params)
                nn.utils.clip_grad_norm_(params, cfg.max_grad_norm)
                self.optimizer.step()

                with torch.no_grad():
                    sums["loss/surrogate"] += surrogate.detach()
                    sums["loss/value"] += value_loss.detach()
                    sums["loss/entropy"] += entropy.detach()
                    sums["policy/kl"] += kl
                    sums["policy/clip_fraction"] += ((ratio - 1.0).abs() > cfg.clip_param).float().mean()
                update_count += 1
        for name in totals:
            totals[name] = float(sums[name]) / update_count
        totals["policy/updates"] = update_count
        totals["policy/lr"] = self.learning_rate
        totals["policy/action_std"] = float(policy.action_std.detach().mean())
        return totals
