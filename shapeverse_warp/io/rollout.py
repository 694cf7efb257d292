"""`Rollout`: per-frame body trajectories of a batch of characters, the input of USD export and analysis."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from shapeverse_warp.body.character import BodyBatch


class FrameCounts:
    """``frame_count`` (T) and ``character_count`` (N) of a record whose per-frame arrays, shaped (T, N, ...),
    include the one named by ``_counts_from``."""

    _counts_from = "body_pos"

    @property
    def frame_count(self) -> int:
        """Number of frames T."""
        return getattr(self, self._counts_from).shape[0]

    @property
    def character_count(self) -> int:
        """Number of characters N."""
        return getattr(self, self._counts_from).shape[1]


@dataclass
class Rollout(FrameCounts):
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
        torque_limit: optional joint torque limits [N m], shape (N, B), 0 for the root.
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
    torque_limit: np.ndarray | None = None

    def __post_init__(self):
        t, n = self.body_pos.shape[:2]
        if n != self.bodies.count:
            raise ValueError(f"Rollout.body_pos: {n} characters but bodies has {self.bodies.count}")
        if self.body_quat.shape[:3] != self.body_pos.shape[:3] or self.body_quat.shape[3] != 4:
            raise ValueError(f"Rollout.body_quat: shape {self.body_quat.shape} does not match body_pos")
        if self.theta is None:
            self.theta = np.zeros(n, dtype=np.float32)

    def termination_frames(self) -> np.ndarray:
        """First frame at which each character is flagged as terminated, -1 for none, shape (N,).

        See :func:`termination_frames`.
        """
        return termination_frames(self.done, self.frame_count, self.character_count)

    def select(self, index) -> Rollout:
        """The rollout of a subset of the characters (index: int array, slice or list), in that order."""
        idx = np.atleast_1d(np.arange(self.character_count)[index])

        def pick(array, axis=1):
            return None if array is None else np.take(np.asarray(array), idx, axis=axis)

        return Rollout(
            fps=self.fps, bodies=self.bodies.select(idx), body_pos=pick(self.body_pos),
            body_quat=pick(self.body_quat), clip_name=self.clip_name, theta=pick(self.theta, axis=0),
            reference_pos=pick(self.reference_pos), reference_quat=pick(self.reference_quat),
            joint_q=pick(self.joint_q), foot_contact=pick(self.foot_contact), torque=pick(self.torque),
            joint_velocity=pick(self.joint_velocity),
            reward_terms={k: pick(v) for k, v in self.reward_terms.items()}, done=pick(self.done),
            torque_limit=pick(self.torque_limit, axis=0),
        )


def termination_frames(done, frame_count: int, character_count: int) -> np.ndarray:
    """First frame flagged in ``done`` per character, -1 where the character never terminates.

    Args:
        done: per-frame termination flags, shape (T, N), or None (no character terminates).
        frame_count, character_count: T and N.

    Returns:
        int64 array of shape (N,). Frame ``k`` is the failure state itself (shown at ``k / fps`` s on the
        USD timeline and in the preview); frames after it may show a character the environment has reset.
    """
    if done is None:
        return np.full(character_count, -1, dtype=np.int64)
    d = np.asarray(done).astype(bool).reshape(frame_count, character_count)
    first = np.argmax(d, axis=0).astype(np.int64)
    return np.where(d.any(axis=0), first, -1)
