"""`Rollout`: per-frame body trajectories of a batch of characters, the input of USD export and analysis."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from shapeverse_warp.body.character import BodyBatch


@dataclass
class Rollout:
    """Trajectories of N characters over T frames (policy rollout, or a retargeted reference alone).

    Attributes:
        fps: frame rate [Hz] (the policy rate, 60 by default).
        bodies: the characters' bodies (N of them).
        body_pos: world position of each body frame (its joint) [m], shape (T, N, B, 3). Simulated
            positions, without any display offset.
        body_quat: world orientation of each body frame, quaternions x, y, z, w, shape (T, N, B, 4).
        clip_name: name of the reference clip ("walk", "run" or a file stem).
        theta: θ per character (weight of the energy reward), shape (N,).
        reference_pos: optional retargeted reference body positions [m], shape (T, N, B, 3).
        reference_quat: optional reference orientations (x, y, z, w), shape (T, N, B, 4).
        joint_q: optional local joint rotations (x, y, z, w) per body, shape (T, N, B, 4).
        foot_contact: optional ground-contact flag per foot body, shape (T, N, 4) in
            ``skeleton.FOOT_BODIES`` order.
        torque: optional joint torques [N m], shape (T, N, B, 3) (hinges use the axis component).
        joint_velocity: optional joint angular velocities [rad/s], shape (T, N, B, 3).
        reward_terms: optional per-frame reward terms, name -> array of shape (T, N).
        done: optional per-frame flag, shape (T, N): the character has terminated (fall, contact, tracking
            failure or invalid state) at or before this frame; a time limit is not a termination.
    """

    fps: float
    bodies: BodyBatch
    body_pos: np.ndarray
    body_quat: np.ndarray
    clip_name: str = "walk"
    theta: np.ndarray | None = None
    reference_pos: np.ndarray | None = None
    reference_quat: np.ndarray | None = None
    joint_q: np.ndarray | None = None
    foot_contact: np.ndarray | None = None
    torque: np.ndarray | None = None
    joint_velocity: np.ndarray | None = None
    reward_terms: dict[str, np.ndarray] = field(default_factory=dict)
    done: np.ndarray | None = None

    def __post_init__(self):
        t, n = self.body_pos.shape[:2]
        if n != self.bodies.count:
            raise ValueError(f"Rollout.body_pos: {n} characters but bodies has {self.bodies.count}")
        if self.body_quat.shape[:3] != self.body_pos.shape[:3] or self.body_quat.shape[3] != 4:
            raise ValueError(f"Rollout.body_quat: shape {self.body_quat.shape} does not match body_pos")
        if self.theta is None:
            self.theta = np.zeros(n, dtype=np.float32)

    @property
    def frame_count(self) -> int:
        """Number of frames T."""
        return self.body_pos.shape[0]

    @property
    def character_count(self) -> int:
        """Number of characters N."""
        return self.body_pos.shape[1]
