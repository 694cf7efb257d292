"""The imitation task's observation: its layout as named blocks (``kernels/observation.py`` documents each),
the body-shape state, and the launches that write the rows of every env or of the masked envs only.

An observation change lands here (blocks, columns) and in ``kernels/observation.py`` with its twin
``kernels/twins/observation.py``.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from shapeverse_warp.body.character import BodyBatch
from shapeverse_warp.kernels import observation as kobs

__all__ = ["Observation", "policy_sizes", "shape_features", "shape_state"]


def shape_state(bodies: BodyBatch, mean: np.ndarray, std: np.ndarray) -> np.ndarray:
    """Body-shape state s_b: capsule lengths and radii per body, normalized, shape (N, 2B)."""
    return ((shape_features(bodies) - mean) / std).astype(np.float32)


def shape_features(bodies: BodyBatch) -> np.ndarray:
    """Raw capsule lengths (2·half-length + 2·radius) and radii [m], shape (N, 2B)."""
    length = 2.0 * bodies.capsule_half_length + 2.0 * bodies.capsule_radius
    return np.concatenate([length, bodies.capsule_radius], axis=1)


class Observation:
    """The observation layout of ``env_count`` envs and its launches.

    Args:
        env_count: number of envs N.
        body_count: bodies per character B.
        observe_theta: append the env's θ after the base blocks.
        future_frames: frame offsets k of the future reference blocks (after θ), in order.
        device: Warp device.

    Attributes:
        blocks: (name, floats) of every block in column order: those of
            :func:`~shapeverse_warp.kernels.observation.observation_blocks`, then ``theta``, then per future
            frame k the reference blocks named ``future<k>/<block>``.
        columns: the column range of each named block.
        size: floats per env.
        theta_column: θ's column (None unless observed).
        future_columns: first column of each future frame's reference block.
        shape_size: floats of the body-shape state (2B).
    """

    def __init__(self, env_count: int, body_count: int, observe_theta: bool, future_frames, device=None):
        self.env_count = int(env_count)
        self.body_count = int(body_count)
        self.device = wp.get_device(device)
        self.shape_size = 2 * self.body_count
        self.future_frames = tuple(int(k) for k in future_frames)
        base = kobs.observation_size(self.body_count, self.shape_size)
        blocks = list(kobs.observation_blocks(self.body_count, self.shape_size))
        self.theta_column = base if observe_theta else None
        if observe_theta:
            blocks.append(("theta", 1))
        start = base + int(bool(observe_theta))
        block = kobs.reference_block_size(self.body_count)
        # After θ: earlier layouts keep their columns, and a warm start pads the new ones with zero weights.
        self.future_columns = tuple(start + i * block for i in range(len(self.future_frames)))
        for k in self.future_frames:
            blocks += [(f"future{k}/{name}", size) for name, size in kobs.reference_blocks(self.body_count)]
        self.blocks = tuple(blocks)
        self.columns = kobs.block_columns(self.blocks)
        self.size = sum(size for _, size in self.blocks)

    def set_bodies(self, bodies: BodyBatch, shape_mean: np.ndarray, shape_std: np.ndarray) -> None:
        """The bodies' normalized shape state (N, 2B)."""
        self.shape_state = wp.array(shape_state(bodies, shape_mean, shape_std), dtype=float, device=self.device)

    def launch(self, obs_out: wp.array, mask: wp.array, character, reference, future_references, theta: wp.array,
               clip_duration: wp.array, ref_time: wp.array) -> None:
        """The rows of the envs where ``mask`` (N,) is nonzero: the base blocks from ``character`` (the
        ``CharacterState``) and ``reference`` (the next frame's ``ReferenceState``), θ, and one reference block
        per future frame from ``future_references`` (in ``future_frames`` order); ``clip_duration`` [s] and
        ``ref_time`` [s] per env give the phase."""
        dev, n = self.device, self.env_count
        wp.launch(kobs.observation_kernel, dim=n,
                  inputs=[self.shape_state, mask, clip_duration, character.body_pos, character.body_quat,
                          character.body_lin_vel, character.body_ang_vel, character.local_q, character.local_ang_vel,
                          reference.body_pos, reference.body_quat, reference.joint_q, ref_time],
                  outputs=[obs_out], device=dev)
        if self.theta_column is not None:
            wp.launch(kobs.theta_observation_kernel, dim=n, inputs=[self.theta_column, mask, theta],
                      outputs=[obs_out], device=dev)
        for column, ref in zip(self.future_columns, future_references, strict=True):
            wp.launch(kobs.future_reference_kernel, dim=n,
                      inputs=[column, mask, character.body_pos, character.body_quat, character.local_q,
                              ref.body_pos, ref.body_quat, ref.joint_q],
                      outputs=[obs_out], device=dev)


def policy_sizes(env_cfg, sim_cfg) -> tuple[int, int]:
    """(observations, actions) per env of the imitation env these settings build, computed without building
    it: the :class:`Observation` layout (θ when ``env_cfg.observe_theta``, one reference block per future
    frame) and one action per joint degree of freedom (3 for a ball joint, 1 for a hinge, as simulated with
    ``sim_cfg.revolute_as_spherical``) plus the clip rate of ``env.timing: free``. A checkpoint is compared
    against it before any env is built."""
    from shapeverse_warp.body import skeleton

    body_count = skeleton.BODY_COUNT
    observations = (kobs.observation_size(body_count, 2 * body_count) + int(bool(env_cfg.observe_theta))
                    + len(tuple(env_cfg.future_frames)) * kobs.reference_block_size(body_count))
    widths = {skeleton.JOINT_SPHERICAL: 3, skeleton.JOINT_REVOLUTE: 1}
    types = skeleton.joint_types(bool(sim_cfg.revolute_as_spherical))
    actions = sum(widths.get(int(t), 0) for t in types) + int(env_cfg.timing == "free")
    return observations, actions
