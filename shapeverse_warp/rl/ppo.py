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

from dataclasses import dataclass, field

import torch
from torch import nn

from shapeverse_warp.errors import ConfigError
from shapeverse_warp.rl.distributed import DistributedContext
from shapeverse_warp.rl.networks import ActorCritic
from shapeverse_warp.rl.storage import RolloutStorage


@dataclass
class PPOConfig:
    """Every PPO hyperparameter (the schema of the hydra ``ppo`` group).

    Attributes:
        num_steps_per_env: rollout length per env per iteration (batch = num_steps_per_env · num_envs).
        num_learning_epochs: passes over the rollout per iteration.
        num_mini_batches: minibatches per pass.
        learning_rate: Adam learning rate at the start (and always, with the "fixed" schedule).
        schedule: "adaptive" (lr from KL) or "fixed".
        desired_kl: target KL(π_old‖π_new) per minibatch of the adaptive schedule.
        min_learning_rate: lower bound of the adaptive lr.
        max_learning_rate: upper bound of the adaptive lr.
        gamma: discount factor.
        lam: GAE λ.
        clip_param: ε of the clipped surrogate and of the value clipping.
        use_clipped_value_loss: clip the value update around the rollout's value estimates.
        value_loss_coef: weight of the value loss.
        entropy_coef: weight of the entropy bonus.
        max_grad_norm: global gradient-norm clip.
        advantage_normalization: "batch" (zero mean, unit std over the whole rollout of this rank),
            "minibatch" (per minibatch) or "none".
        bootstrap_time_outs: add γ·V(s_reached) to the reward of steps cut by the time limit.
        init_noise_std: initial σ of the Gaussian policy (action units).
        actor_hidden_dims: hidden widths of the policy mean MLP.
        critic_hidden_dims: hidden widths of the value MLP.
        activation: hidden activation ("elu", "relu", "tanh", "silu").
        normalize_observations: use the running observation normalizer.
        obs_clip: normalized observations are clipped to [−obs_clip, obs_clip].
        max_kl: KL early stop per iteration (None: off); see the module docstring.
    """

    num_steps_per_env: int = 24
    num_learning_epochs: int = 5
    num_mini_batches: int = 4
    learning_rate: float = 3e-4
    schedule: str = "adaptive"
    desired_kl: float = 0.01
    min_learning_rate: float = 1e-5
    max_learning_rate: float = 1e-2
    gamma: float = 0.99
    lam: float = 0.95
    clip_param: float = 0.2
    use_clipped_value_loss: bool = True
    value_loss_coef: float = 1.0
    entropy_coef: float = 0.0
    max_grad_norm: float = 1.0
    advantage_normalization: str = "batch"
    bootstrap_time_outs: bool = True
    init_noise_std: float = 0.3
    actor_hidden_dims: list[int] = field(default_factory=lambda: [512, 256, 128])
    critic_hidden_dims: list[int] = field(default_factory=lambda: [512, 256, 128])
    activation: str = "elu"
    normalize_observations: bool = True
    obs_clip: float = 5.0
    max_kl: float | None = None

    def validate(self) -> PPOConfig:
        """Raises ConfigError naming the first field that is out of range; returns self."""
        def bad(name, why):
            raise ConfigError(f"ppo.{name}: {why}, got {getattr(self, name)!r}")

        for name in ("num_steps_per_env", "num_learning_epochs", "num_mini_batches"):
            if int(getattr(self, name)) < 1:
                bad(name, "must be >= 1")
        for name in ("learning_rate", "min_learning_rate", "max_learning_rate", "clip_param",
                     "init_noise_std", "obs_clip", "max_grad_norm"):
            if not float(getattr(self, name)) > 0.0:
                bad(name, "must be > 0")
        if not self.min_learning_rate <= self.max_learning_rate:
            bad("min_learning_rate", f"must be <= max_learning_rate ({self.max_learning_rate})")
        if self.schedule not in ("adaptive", "fixed"):
            bad("schedule", "must be 'adaptive' or 'fixed'")
        if self.schedule == "adaptive" and not self.desired_kl > 0.0:
            bad("desired_kl", "must be > 0 with the adaptive schedule")
        if not 0.0 <= self.gamma <= 1.0:
            bad("gamma", "must be in [0, 1]")
        if not 0.0 <= self.lam <= 1.0:
            bad("lam", "must be in [0, 1]")
        if self.advantage_normalization not in ("batch", "minibatch", "none"):
            bad("advantage_normalization", "must be 'batch', 'minibatch' or 'none'")
        for name in ("value_loss_coef", "entropy_coef"):
            if float(getattr(self, name)) < 0.0:
                bad(name, "must be >= 0")
        if self.max_kl is not None and not float(self.max_kl) > 0.0:
            bad("max_kl", "must be > 0 or null")
        if not self.actor_hidden_dims or not self.critic_hidden_dims:
            name = "actor_hidden_dims" if not self.actor_hidden_dims else "critic_hidden_dims"
            bad(name, "must not be empty")
        return self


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
        self.optimizer = torch.optim.Adam(actor_critic.parameters(), lr=self.learning_rate)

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
