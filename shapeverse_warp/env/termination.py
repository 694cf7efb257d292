"""The imitation task's termination: why an episode ends (``TERMINATION_CAUSES``), its parameters per body,
and the launches (``kernels/termination.py``)."""

from __future__ import annotations

import numpy as np
import warp as wp

from shapeverse_warp.body import skeleton
from shapeverse_warp.body.character import BodyBatch
from shapeverse_warp.kernels import termination as kterm
from shapeverse_warp.kernels.structs import filled
from shapeverse_warp.kernels.termination import TERMINATION_CAUSES
from shapeverse_warp.settings import EnvConfig

__all__ = ["TERMINATION_CAUSES", "Termination"]


class Termination:
    """Termination parameters of ``env_count`` envs and the launches that end episodes.

    Args:
        cfg: the env settings (fall fractions, contact height, tracking threshold, time limit, velocity bound,
            early termination).
        env_count: number of envs N.
        device: Warp device.

    Attributes:
        model: the kernel's :class:`~shapeverse_warp.kernels.termination.TerminationModel` (rebuilt by
            :meth:`set_bodies`).
    """

    def __init__(self, cfg: EnvConfig, env_count: int, device=None):
        self.cfg = cfg
        self.env_count = int(env_count)
        self.device = wp.get_device(device)
        self._is_foot = wp.array([int(b in skeleton.FOOT_BODIES) for b in skeleton.BODY_NAMES], dtype=int,
                                 device=self.device)

    def set_bodies(self, bodies: BodyBatch) -> None:
        """Each body's standing height and capsules."""
        dev, f32 = self.device, np.float32
        self._standing_height = wp.array(bodies.height().astype(f32), dtype=float, device=dev)
        self._capsule_center = wp.array(bodies.capsule_center.astype(f32), dtype=wp.vec3, device=dev)
        self._capsule_axis = wp.array(bodies.capsule_axis.astype(f32), dtype=wp.vec3, device=dev)
        self._capsule_half = wp.array(bodies.capsule_half_length.astype(f32), dtype=float, device=dev)
        self._capsule_radius = wp.array(bodies.capsule_radius.astype(f32), dtype=float, device=dev)
        cfg = self.cfg
        self.model = filled(
            kterm.TerminationModel, standing_height=self._standing_height, pelvis_fraction=cfg.pelvis_fraction,
            head_fraction=cfg.head_fraction, head_index=skeleton.body_index("head"),
            contact_height=cfg.contact_height, is_foot=self._is_foot, capsule_center=self._capsule_center,
            capsule_axis=self._capsule_axis, capsule_half_length=self._capsule_half,
            capsule_radius=self._capsule_radius, tracking_threshold=cfg.tracking_threshold,
            max_episode_length=cfg.max_episode_length, velocity_bound=cfg.velocity_bound,
            enable_early_termination=cfg.early_termination)

    def launch(self, character, reference, episode_length: wp.array, done_out: wp.array, time_out_out: wp.array,
               cause_out: wp.array) -> None:
        """Done flags, time-outs and cause codes (N,) of the state reached (``character``) against the reference
        (``reference.body_pos``) after ``episode_length`` frames."""
        wp.launch(kterm.termination_kernel, dim=self.env_count,
                  inputs=[self.model, character.body_pos, character.body_quat, character.body_lin_vel,
                          character.body_ang_vel, reference.body_pos, episode_length],
                  outputs=[done_out, time_out_out, cause_out], device=self.device)

    def sanitize(self, cause: wp.array, terms_out: wp.array, reward_out: wp.array, final_obs_out: wp.array) -> None:
        """Zero the reward, terms and final observation of the envs that ended invalid."""
        wp.launch(kterm.sanitize_invalid_kernel, dim=self.env_count, inputs=[cause],
                  outputs=[terms_out, reward_out, final_obs_out], device=self.device)
