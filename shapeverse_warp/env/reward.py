"""The imitation task's reward: its terms (one named column each), θ per env, the weights and scales, and the
one launch per step (``kernels/reward.py``; the forms are documented there and in docs/REWARD.md).

A reward change lands here (parameters, θ) and in ``kernels/reward.py`` with its twin
``kernels/twins/reward.py``; its settings are ``RewardConfig``'s.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from shapeverse_warp.body import skeleton
from shapeverse_warp.body.character import BodyBatch
from shapeverse_warp.body.strength import STRENGTH_JOINT
from shapeverse_warp.errors import ConfigError
from shapeverse_warp.kernels import reset as kreset
from shapeverse_warp.kernels import reward as kreward
from shapeverse_warp.kernels.reward import REWARD_COLUMN, REWARD_TERMS
from shapeverse_warp.kernels.structs import filled
from shapeverse_warp.settings import RewardConfig

__all__ = ["REWARD_COLUMN", "REWARD_TERMS", "Reward", "theta_of"]


def theta_of(betas: np.ndarray, base_betas: np.ndarray, cfg: RewardConfig,
             strength: np.ndarray | None = None) -> np.ndarray:
    """θ per body; 0 for the base body itself. ``reward.theta_mode``: ``similar``, from the shape distance to the
    base body; ``need``, from the girth above the base body's and the strength deficit (``strength``: FFM/(M·L)
    relative to the base body, (N,), from :func:`shapeverse_warp.body.strength.relative_strength`)."""
    base_betas = np.asarray(base_betas, dtype=np.float64)
    if cfg.theta_mode == "similar":
        k = min(betas.shape[1], len(base_betas))
        distance = np.linalg.norm(betas[:, :k] - base_betas[None, :k], axis=1)
        return np.minimum(cfg.theta_max, cfg.theta_scale * distance).astype(np.float32)
    if strength is None:
        raise ValueError("theta_of: the need θ needs each body's relative strength")
    girth = np.maximum(0.0, betas[:, 1] - base_betas[1]) if betas.shape[1] > 1 else np.zeros(len(betas))
    deficit = np.maximum(0.0, 1.0 - np.asarray(strength, dtype=np.float64))
    need = girth + cfg.theta_strength_scale * deficit
    return np.minimum(cfg.theta_max, cfg.theta_scale * need).astype(np.float32)


class Reward:
    """Reward parameters and θ of ``env_count`` envs, and the launch that writes every term.

    Args:
        cfg: the reward settings (weights, scales, energy and effort forms, feet, timing, θ sampling).
        env_count: number of envs N.
        torque_limit: τ_max per joint [N m], (N, B) (the env's ``PDControl.torque_limit``, held).
        device: Warp device.

    Attributes:
        theta: this episode's θ per env, (N,) (drawn at each reset).
        shape_theta: each body's θ from its shape, (N,).
        theta_np: a host copy of ``shape_theta``.
        theta_probability: probability of a uniform θ draw at a reset (the θ-conditioned mode).
        model: the kernel's :class:`~shapeverse_warp.kernels.reward.RewardModel` (rebuilt by :meth:`set_bodies`).
    """

    def __init__(self, cfg: RewardConfig, env_count: int, torque_limit: wp.array, device=None):
        self.cfg = cfg
        self.env_count = int(env_count)
        self.device = wp.get_device(device)
        self.theta_probability = float(cfg.theta_sample_probability)
        self._torque_limit = torque_limit
        weights = cfg.joint_weights()
        self._joint_weight = wp.array(
            np.array([0.0 if STRENGTH_JOINT[name] is None else weights[STRENGTH_JOINT[name]]
                      for name in skeleton.BODY_NAMES], dtype=np.float32), dtype=float, device=self.device)
        self._end_effectors = wp.array([skeleton.body_index(b) for b in skeleton.END_EFFECTORS], dtype=int,
                                       device=self.device)

    def set_bodies(self, bodies: BodyBatch, theta: np.ndarray, body_mass: wp.array, body_com: wp.array) -> None:
        """The bodies' subtree masses and θ; ``body_mass`` [kg] (N, B) and ``body_com`` [m] (N, B) are the
        simulator's (held, not copied)."""
        dev = self.device
        self.theta_np = np.asarray(theta, dtype=np.float32)
        self.shape_theta = wp.array(self.theta_np, dtype=float, device=dev)
        self.theta = wp.array(self.theta_np, dtype=float, device=dev)
        self._subtree_mass = wp.array(bodies.subtree_mass.astype(np.float32), dtype=float, device=dev)
        cfg = self.cfg
        weights = np.asarray(cfg.weights, dtype=np.float32)
        scales = np.asarray(cfg.scales, dtype=np.float32)
        self.model = filled(
            kreward.RewardModel, **dict(zip(kreward.IMITATION_WEIGHTS, weights, strict=True)),
            **dict(zip(kreward.IMITATION_SCALES, scales, strict=True)), energy_k=cfg.energy_k,
            effort_mode=cfg.energy == "effort", effort_k=cfg.effort_k, feet_mode=cfg.feet == "heading",
            lateral_freedom=cfg.lateral_freedom, timing_scale=cfg.timing_scale,
            effort_per_metre=cfg.effort_per == "metre", timing_theta=cfg.timing_theta,
            subtree_mass=self._subtree_mass, body_mass=body_mass, body_com=body_com,
            end_effectors=self._end_effectors, torque_limit=self._torque_limit, joint_weight=self._joint_weight)

    def set_theta(self, theta) -> None:
        """Fixes θ per env (a scalar or one value per env) in place of the shape mapping, with no sampling at
        resets."""
        values = np.broadcast_to(np.asarray(theta, dtype=np.float32), (self.env_count,)).copy()
        if not np.all((values >= 0.0) & (values <= 1.0)):
            raise ConfigError(f"theta: must lie in [0, 1], got {theta}")
        self.theta_np = values
        self.shape_theta.assign(values)
        self.theta.assign(values)
        self.theta_probability = 0.0

    def reset(self, mask: wp.array, seed: int, step_counter: wp.array) -> None:
        """θ of the new episode of the masked envs (the shape θ, or a draw in the θ-conditioned mode)."""
        wp.launch(kreset.reset_theta_kernel, dim=self.env_count,
                  inputs=[int(seed), self.theta_probability, self.shape_theta, mask, step_counter],
                  outputs=[self.theta], device=self.device)

    def launch(self, rate: wp.array, stride: wp.array, character, torque: wp.array, reference, terms_out: wp.array,
               reward_out: wp.array) -> None:
        """Every term of every env into ``terms_out`` (N, len(REWARD_TERMS)) and the total into ``reward_out``
        (N,). ``character``: the ``CharacterState`` reached; ``torque`` [N m] (N, B); ``reference``: the
        ``ReferenceState`` at the same clip time; ``rate``: each env's clip rate this frame; ``stride``: its
        stride ratio (1 unless the stride pace), so the reference covers ρ·s of the clip's distance per second."""
        wp.launch(kreward.reward_kernel, dim=self.env_count,
                  inputs=[self.model, self.theta, rate, stride, character.body_pos, character.body_quat,
                          character.body_ang_vel, character.local_q, character.local_ang_vel, torque,
                          reference.body_pos, reference.body_quat, reference.body_ang_vel, reference.joint_q,
                          reference.joint_ang_vel],
                  outputs=[terms_out, reward_out], device=self.device)
