"""`MotionClip`: a motion on the canonical 22-body skeleton (host-side NumPy).

Conventions (see :mod:`shapeverse_warp.body.skeleton`): Z up, metres, the character faces +X with its left
along +Y; local joint rotations are relative to our T-pose rest (identity = rest); quaternions x, y, z, w.
Body 0 (pelvis) holds the root rotation in the world. ``root_pos`` is the world position of the pelvis joint.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from shapeverse_warp import maths as rm
from shapeverse_warp.body.skeleton import BODY_COUNT, BODY_NAMES, JOINT_REVOLUTE
from shapeverse_warp.motion import sampling

MIN_FRAMES = 2
"""Fewest frames of a clip to train on (:meth:`MotionClip.check_trainable`): one frame has no duration."""
MIN_POLICY_FRAMES = 2
"""Shortest clip duration to train on, in policy frames (1 / ``sim.fps``)."""


@dataclass
class MotionClip:
    """A reference motion on the canonical skeleton.

    Attributes:
        name: clip name ("walk", "run" or the file stem).
        fps: frame rate [Hz].
        joint_rot: local joint rotations (x, y, z, w) relative to the T-pose rest, shape (F, B, 4), B = 22;
            body 0 is the root rotation in the world.
        root_pos: world position of the pelvis joint [m], shape (F, 3), Z up.
        loop: whether the clip loops; looping clips repeat with root drift accumulated across cycles (the
            last frame is the first frame of the next cycle).
        source_leg_length: thigh + shank length of the source skeleton [m] (hip-knee plus knee-ankle
            distance), used to scale the root translation to other bodies.
        source_betas: optional shape parameters of the source actor (AMASS files), shape (K,).
        source_gender: optional gender of the source actor ("male", "female", "neutral").
        cycle_yaw: heading change per cycle of a looping clip [rad]; None: the root's heading change from
            the first frame to the last. Loaders of straight-line loops set 0 (the pelvis yaw of the last
            frame often differs from the first by gait-phase mismatch, which is not a turn).
        source_format: "deepmimic", "amass", "bvh" or "embedded".
        mapped_joints: source joint names that drive a canonical body (for ``motion info``).
        dropped_joints: source joint names that were folded into their parent or ignored.
        metadata: free-form provenance (file, licence, conversion).
        source_pos: optional world positions of the source's own joints [m], shape (F, B, 3), our axes (those of
            ``root_pos``, before any retargeting): row ``b`` is the file joint that drives body ``b`` by the
            file's own forward kinematics (NaN where none does). The ground-contact change report measures the
            retargeted bodies against it (``contact_report.change_report``). Not written by :meth:`to_npz`.
    """

    name: str
    fps: float
    joint_rot: np.ndarray
    root_pos: np.ndarray
    loop: bool = True
    source_leg_length: float = 0.83
    source_betas: np.ndarray | None = None
    source_gender: str | None = None
    cycle_yaw: float | None = None
    source_format: str = "unknown"
    mapped_joints: list[str] = field(default_factory=list)
    dropped_joints: list[str] = field(default_factory=list)
    metadata: dict = field(default_factory=dict)
    source_pos: np.ndarray | None = None

    def __post_init__(self):
        self.joint_rot = np.asarray(self.joint_rot, dtype=np.float64)
        self.root_pos = np.asarray(self.root_pos, dtype=np.float64)
        frames = self.joint_rot.shape[0]
        if self.joint_rot.shape != (frames, BODY_COUNT, 4):
            raise ValueError(f"MotionClip.joint_rot: expected shape (F, {BODY_COUNT}, 4), got {self.joint_rot.shape}")
        if self.root_pos.shape != (frames, 3):
            raise ValueError(f"MotionClip.root_pos: expected shape ({frames}, 3), got {self.root_pos.shape}")
        if frames < 1:
            raise ValueError("MotionClip: zero frames")
        if self.source_pos is not None:
            self.source_pos = np.asarray(self.source_pos, dtype=np.float32)
            if self.source_pos.shape != (frames, BODY_COUNT, 3):
                raise ValueError(f"MotionClip.source_pos: expected shape ({frames}, {BODY_COUNT}, 3), got "
                                 f"{self.source_pos.shape}")
        if not self.fps > 0.0 or not np.isfinite(self.fps):
            raise ValueError(f"MotionClip.fps: must be positive and finite, got {self.fps}")
        self.joint_rot = rm.quat_normalize(self.joint_rot)
        self.fps = float(self.fps)

    # --- validation ----------------------------------------------------------------------------------
    def check_trainable(self, source=None, frame_time: float | None = None) -> MotionClip:
        """Refuse a degenerate clip, one that would train on garbage; return the clip.

        A clip needs at least :data:`MIN_FRAMES` frames, a finite positive ``fps`` and a duration
        ``(F - 1) / fps`` that is finite and positive; with ``frame_time`` (the policy frame [s],
        1 / ``sim.fps``) the duration must span at least :data:`MIN_POLICY_FRAMES` policy frames. A
        looping clip's cycle (its duration, displacement and heading change) must be finite. The
        constructor accepts one-frame clips (a single pose for kinematics); loaders and the env builder
        call this.

        Args:
            source: the file or clip name the message names (default: ``metadata["file"]`` or the name).

        Raises:
            MotionFormatError: ``"<source>: <field>: <why>"``, one line.
        """
        from shapeverse_warp.errors import MotionFormatError

        where = source if source is not None else self.metadata.get("file", self.name)

        def fail(field_name: str, why: str) -> MotionFormatError:
            return MotionFormatError(f"{where}: {field_name}: {why}")

        frames = self.frame_count
        if frames < MIN_FRAMES:
            raise fail("frames", f"{frames} frame{'s' if frames != 1 else ''}; a motion clip needs at least "
                                 f"{MIN_FRAMES} (one frame has no duration and no velocities to imitate)")
        fps = float(self.fps)
        if not np.isfinite(fps) or fps <= 0.0:
            raise fail("fps", f"frame rate {fps:g} Hz must be positive and finite")
        duration = self.duration
        if not np.isfinite(duration) or duration <= 0.0:
            raise fail("duration", f"{duration:g} s ({frames} frames at {fps:g} Hz) must be positive and finite")
        if frame_time is not None and duration < MIN_POLICY_FRAMES * float(frame_time):
            policy = f"{MIN_POLICY_FRAMES} x {float(frame_time):.4g} s at sim.fps {1.0 / float(frame_time):g}"
            raise fail("duration", f"{duration:.4g} s ({frames} frames at {fps:g} Hz) is shorter than "
                                   f"{MIN_POLICY_FRAMES} policy frames ({policy})")
        if self.loop:
            if self.cycle_yaw is not None and not np.isfinite(self.cycle_yaw):
                raise fail("cycle_yaw", f"{self.cycle_yaw} rad is not finite (the heading change per cycle "
                                        "of a looping clip)")
            displacement = self.cycle_displacement()
            if not np.all(np.isfinite(displacement)):
                raise fail("root_pos", f"the cycle displacement {displacement[:2]} of a looping clip is not finite")
            heading = self.cycle_heading_change()
            if not np.isfinite(heading):
                raise fail("joint_rot", f"the heading change per cycle ({heading}) of a looping clip is not finite")
        return self

    # --- sizes ---------------------------------------------------------------------------------------
    @property
    def frame_count(self) -> int:
        """Number of frames F."""
        return self.joint_rot.shape[0]

    @property
    def duration(self) -> float:
        """Length of one cycle [s]: ``(F - 1) / fps``."""
        return (self.frame_count - 1) / self.fps

    @property
    def root_rot(self) -> np.ndarray:
        """Root rotation in the world (x, y, z, w), shape (F, 4)."""
        return self.joint_rot[:, 0]

    @property
    def body_names(self) -> tuple[str, ...]:
        return BODY_NAMES

    def cycle_displacement(self) -> np.ndarray:
        """Root displacement over one cycle in the ground plane [m], shape (3,) (z = 0)."""
        d = self.root_pos[-1] - self.root_pos[0]
        return np.array([d[0], d[1], 0.0])

    def cycle_heading_change(self) -> float:
        """Heading change of the root over one cycle [rad], in (-π, π]."""
        return sampling.cycle_parameters(self.root_pos, self.root_rot, self.cycle_yaw)[0]

    def mean_speed(self) -> float:
        """Mean ground speed over the clip [m/s] (cycle displacement / duration)."""
        return float(np.linalg.norm(self.cycle_displacement()) / self.duration) if self.duration > 0 else 0.0

    def path_length(self) -> float:
        """Length of the root's ground-plane path [m], the pelvis sway smoothed out
        (:func:`shapeverse_warp.motion.orient.path_length`)."""
        from shapeverse_warp.motion.orient import path_length

        return path_length(self.root_pos, self.fps)

    def path_speed(self) -> float:
        """Mean speed along the root's path [m/s] (a figure-8 walk has a mean speed, not only a net one)."""
        return self.path_length() / self.duration if self.duration > 0 else 0.0

    # --- sampling ------------------------------------------------------------------------------------
    def sample(self, times) -> tuple[np.ndarray, np.ndarray]:
        """Pose at arbitrary times [s]: (root_pos (S, 3) [m], joint_rot (S, B, 4)).

        Rotations are slerped and the root position lerped between frames; looping clips wrap around
        and accumulate the cycle's displacement and heading change; other clips clamp to [0, duration].
        """
        return sampling.sample_clip(self.joint_rot, self.root_pos, self.fps, self.loop, times, self.cycle_yaw)

    def velocities(self, times=None) -> tuple[np.ndarray, np.ndarray]:
        """Finite-difference velocities at ``times`` (default: every frame).

        Central differences over one frame interval (t ± 1/(2 fps)), clamped to the clip for non-looping
        clips. Returns (root linear velocity (S, 3) [m/s], joint angular velocity (S, B, 3) [rad/s]); the
        angular velocity of body ``b`` is the quaternion-log rate of its local rotation, expressed in the
        parent frame (the world for the root).
        """
        times = np.arange(self.frame_count) / self.fps if times is None else np.atleast_1d(times)
        half = 0.5 / self.fps
        lo, hi = times - half, times + half
        if not self.loop:
            lo, hi = np.clip(lo, 0.0, self.duration), np.clip(hi, 0.0, self.duration)
        dt = hi - lo
        p_lo, q_lo = self.sample(lo)
        p_hi, q_hi = self.sample(hi)
        safe = np.where(dt > 0.0, dt, 1.0)
        lin = np.where(dt[:, None] > 0.0, (p_hi - p_lo) / safe[:, None], 0.0)
        ang = rm.quat_to_rotvec(rm.quat_mul(q_hi, rm.quat_conj(q_lo))) / safe[:, None, None]
        ang = np.where(dt[:, None, None] > 0.0, ang, 0.0)
        return lin, ang

    # --- transforms ----------------------------------------------------------------------------------
    def project_hinges(self, joint_types=None, axes=None) -> MotionClip:
        """A copy where every revolute joint keeps only its twist about its hinge axis.

        The simulated character's knees, elbows and toes are hinges; a reference they cannot reach would
        make the pose reward unreachable. Args default to the skeleton's joint types and axes
        (``skeleton.joint_types()``, ``skeleton.joint_axes()``), shapes (B,) and (B, 3).
        """
        from shapeverse_warp.body import skeleton

        joint_types = skeleton.joint_types() if joint_types is None else np.asarray(joint_types)
        axes = skeleton.joint_axes() if axes is None else np.asarray(axes, dtype=np.float64)
        rot = self.joint_rot.copy()
        for b in np.flatnonzero(joint_types == JOINT_REVOLUTE):
            axis = axes[b] / np.linalg.norm(axes[b])
            angle = rm.quat_twist_angle(rot[:, b], axis)
            rot[:, b] = rm.quat_from_axis_angle(np.broadcast_to(axis, (len(angle), 3)), angle)
        return replace(self, joint_rot=rot)

    def close_loop(self) -> MotionClip:
        """A copy of a looping clip whose last frame equals its first, so the wrap has no jump.

        Mocap loops rarely close exactly (the embedded walk's right shoulder jumps 28° at the wrap, which
        finite differences turn into a 30 rad/s velocity spike). The mismatch Δ = log(q_0 q_{F-1}⁻¹) of
        every joint is spread linearly over the clip: q_i ← exp(i/(F-1) · Δ) q_i. The root's height and
        lateral offset are blended the same way; its forward progress (the cycle displacement) is kept.
        Non-looping clips are returned unchanged.
        """
        if not self.loop or self.frame_count < 3:
            return self
        rot = self.joint_rot
        weight = np.linspace(0.0, 1.0, self.frame_count)[:, None, None]
        delta = rm.quat_to_rotvec(rm.quat_mul(rot[0], rm.quat_conj(rot[-1])))  # (B, 3)
        closed = rm.quat_mul(rm.quat_from_rotvec(weight * delta[None]), rot)
        pos = self.root_pos.copy()
        # Height must return to its start; horizontal drift is the cycle displacement and stays.
        pos[:, 2] += weight[:, 0, 0] * (pos[0, 2] - pos[-1, 2])
        return replace(self, joint_rot=closed, root_pos=pos)

    def hinge_angles(self, body: str, axis=None) -> np.ndarray:
        """Signed twist angle [rad] per frame of one body's local rotation about its hinge axis."""
        from shapeverse_warp.body import skeleton

        b = skeleton.body_index(body)
        axis = skeleton.joint_axes()[b] if axis is None else np.asarray(axis, dtype=np.float64)
        return rm.quat_twist_angle(self.joint_rot[:, b], axis / np.linalg.norm(axis))

    def resample(self, fps: float) -> MotionClip:
        """The clip resampled at ``fps`` over the same duration (the last frame is kept)."""
        if self.frame_count < 2:
            return replace(self, fps=float(fps))
        count = int(round(self.duration * fps)) + 1
        times = np.linspace(0.0, self.duration, count)
        # Sample inside one cycle only: the last time equals the duration, which must give the last frame.
        pos, rot = sampling.sample_clip(self.joint_rot, self.root_pos, self.fps, False, times)
        source = None
        if self.source_pos is not None:  # linear between frames
            x = times * self.fps
            k = np.minimum(np.floor(x).astype(int), self.frame_count - 2)
            w = (x - k)[:, None, None]
            source = (1.0 - w) * self.source_pos[k] + w * self.source_pos[k + 1]
        return replace(self, fps=float(fps), joint_rot=rot, root_pos=pos, source_pos=source)

    # --- storage -------------------------------------------------------------------------------------
    def to_npz(self, path) -> None:
        """Write the clip as a compressed .npz (atomic)."""
        import json

        from shapeverse_warp.atomic import atomic_output

        arrays = {
            "format": np.array("shapeverse_motion_v1"),
            "name": np.array(self.name),
            "fps": np.array(self.fps),
            "loop": np.array(self.loop),
            "joint_rot": self.joint_rot.astype(np.float32),
            "root_pos": self.root_pos.astype(np.float32),
            "body_names": np.array(BODY_NAMES),
            "source_leg_length": np.array(self.source_leg_length),
            "source_format": np.array(self.source_format),
            "cycle_yaw": np.array(np.nan if self.cycle_yaw is None else self.cycle_yaw),
            "mapped_joints": np.array(self.mapped_joints, dtype=str),
            "dropped_joints": np.array(self.dropped_joints, dtype=str),
            "metadata": np.array(json.dumps(self.metadata, sort_keys=True)),
        }
        if self.source_betas is not None:
            arrays["source_betas"] = np.asarray(self.source_betas, dtype=np.float32)
        if self.source_gender is not None:
            arrays["source_gender"] = np.array(self.source_gender)
        with atomic_output(path, suffix=".npz") as tmp:
            with open(tmp, "wb") as handle:
                np.savez_compressed(handle, **arrays)
