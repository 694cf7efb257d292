"""`MotionLibrary`: several clips retargeted to one batch of bodies, sampled per env on the device.

Usage::

    lib = MotionLibrary([load_motion("walk"), load_motion("run")], bodies, weights=[1, 1], device="cuda:0")
    lib.evaluate(times, state, env_clip=clip_per_env)     # one launch for every env, whatever its clip

Each clip is retargeted by its own :class:`~shapeverse_warp.motion.retarget.ReferenceMotion` (leg scale,
root lift and ground-contact tables per clip and body); the library then stacks every clip's tables into one
table array padded to the longest clip, with the frame rate, frame count, looping and cycle yaw per clip, so
the env step costs the same with one clip or many: one kernel launch, one table read per env. A library of
one clip is the same as its ``ReferenceMotion``.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from shapeverse_warp.body.character import BodyBatch
from shapeverse_warp.motion.clip import MotionClip
from shapeverse_warp.motion.retarget import ClipArrays, ReferenceMotion, ReferenceState, launch_evaluate


def clip_weights(weights, count: int, source: str = "motion.weights") -> np.ndarray:
    """Sampling probability per clip from ``weights`` (None: equal), normalised; a clear error naming
    ``source`` for a wrong length, a negative, non-finite or all-zero weight."""
    if weights is None:
        return np.full(count, 1.0 / count)
    try:
        w = np.asarray([float(x) for x in weights], dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{source}: expected a list of {count} numbers, got {weights!r}") from exc
    if w.shape != (count,):
        raise ValueError(f"{source}: {len(w)} weights for {count} clips (one weight per clip of motion.clips)")
    if not np.all(np.isfinite(w)) or np.any(w < 0.0) or w.sum() <= 0.0:
        raise ValueError(f"{source}: weights must be finite, non-negative and not all zero, got {list(weights)}")
    return w / w.sum()


def load_library(motion) -> tuple[list[MotionClip], list | None]:
    """The clips and weights a ``motion`` argument names: a clip name or path (one clip), a
    :class:`MotionClip` or a list of clips or names (equal weights), or the ``motion`` config group as a
    mapping, whose ``clips`` (a list of names or files, each loaded with the group's loader
    options) replace ``clip`` when given, with ``weights``."""
    from shapeverse_warp.motion.loaders import load_motion

    if isinstance(motion, MotionClip):
        return [motion], None
    if isinstance(motion, (list, tuple)):
        return [m if isinstance(m, MotionClip) else load_motion(m) for m in motion], None
    if hasattr(motion, "keys") and hasattr(motion, "get"):
        names = motion.get("clips")
        if names:
            options = {k: v for k, v in motion.items() if k not in ("clips", "weights")}
            return [load_motion({**options, "clip": name}) for name in names], motion.get("weights")
        if motion.get("weights") is not None:
            raise ValueError("motion.weights: given without motion.clips (weights choose between clips)")
    return [load_motion(motion)], None


def library_sources(motion, clips: list[MotionClip]) -> list[str]:
    """The file or embedded name each clip of :func:`load_library` came from, for messages."""
    if isinstance(motion, (list, tuple, MotionClip)):
        return [str(c.name) for c in clips]
    if hasattr(motion, "keys") and hasattr(motion, "get"):
        names = motion.get("clips") or [motion.get("clip", clips[0].name)]
        return [str(n) for n in names]
    return [str(motion)]


class MotionLibrary:
    """Clips retargeted to ``bodies`` on one device.

    Args:
        clips: the motions on the canonical skeleton (names must differ).
        bodies: the characters; env ``e`` uses body ``e % bodies.count``.
        weights: relative sampling weight per clip at reset (None: equal).
        device, joint_types, ground_contact: as for :class:`ReferenceMotion`, applied to every clip
            (ground_contact None: each clip's own setting).

    Attributes:
        references: the per-clip :class:`ReferenceMotion` (host helpers such as ``evaluate_times``).
        names: clip names; durations: one cycle per clip [s], shape (C,); probabilities: (C,).
        durations_wp, cumulative_wp: the durations and cumulative sampling probabilities on the device.
    """

    def __init__(self, clips: list[MotionClip], bodies: BodyBatch, weights=None, device=None, joint_types=None,
                 ground_contact=None):
        if not clips:
            raise ValueError("motion.clips: no clip given")
        names = [str(c.name) for c in clips]
        repeated = sorted({n for n in names if names.count(n) > 1})
        if repeated:
            raise ValueError(f"motion.clips: clip {repeated[0]!r} appears more than once")
        self.device = wp.get_device(device)
        self.bodies = bodies
        self.names = names
        self.probabilities = clip_weights(weights, len(clips))
        self.references = [ReferenceMotion(c, bodies, device=self.device, joint_types=joint_types,
                                           ground_contact=ground_contact) for c in clips]
        self.durations = np.array([r.duration for r in self.references], dtype=np.float64)
        d = self.device
        self.durations_wp = wp.array(self.durations.astype(np.float32), dtype=float, device=d)
        self.cumulative_wp = wp.array(np.cumsum(self.probabilities).astype(np.float32), dtype=float, device=d)
        self._arrays = self._stack() if len(clips) > 1 else self.references[0]._launch_arrays

    @property
    def count(self) -> int:
        """Number of clips."""
        return len(self.references)

    def index(self, name: str) -> int:
        """Clip index of ``name``."""
        try:
            return self.names.index(str(name))
        except ValueError:
            raise KeyError(f"clip {name!r} is not in the motion library ({', '.join(self.names)})") from None

    def allocate_state(self, env_count: int) -> ReferenceState:
        """A :class:`ReferenceState` for ``env_count`` envs on this device."""
        return ReferenceState.allocate(env_count, self.device)

    def evaluate(self, times: wp.array, out: ReferenceState, env_mask: wp.array | None = None,
                 env_clip: wp.array | None = None, stride: wp.array | None = None,
                 progress: wp.array | None = None) -> None:
        """Reference state of every env at its clip time ``times`` [s] in its clip ``env_clip`` (int,
        (env_count,); None: clip 0), written into ``out``; ``env_mask`` as for
        :meth:`ReferenceMotion.evaluate`; ``stride`` and ``progress`` (per env) give the stride pace
        (:mod:`.stride`). One launch, no host synchronisation (graph-capturable)."""
        launch_evaluate(self._arrays, times, out, env_clip, env_mask, stride, progress)

    def enable_stride_pace(self) -> None:
        """Prepares the stride pace (:mod:`.stride`): refuses a clip that does not loop or turns, then sets each
        clip's root lift per body and frame (:meth:`ReferenceMotion.set_stride_lift`)."""
        from shapeverse_warp.motion.stride import check_straight

        for ref in self.references:
            check_straight(ref.clip.name, ref.clip.loop, ref.cycle_yaw)
        for ref in self.references:
            ref.set_stride_lift()
        self._arrays = self._stack() if len(self.references) > 1 else self.references[0]._launch_arrays

    def _stack(self) -> ClipArrays:
        """Every clip's tables in one array padded (last frame repeated) to the longest clip."""
        refs = self.references
        rots = [r._clip_joint_rot.numpy() for r in refs]
        roots = [r._clip_root_pos.numpy() for r in refs]
        frames = max(x.shape[1] for x in rots)

        def pad(x):
            extra = frames - x.shape[1]
            return x if extra == 0 else np.concatenate([x, np.repeat(x[:, -1:], extra, axis=1)], axis=1)

        offsets = np.cumsum([0] + [x.shape[0] for x in rots[:-1]])
        d = self.device
        first = refs[0]._launch_arrays
        return ClipArrays(
            parents=first.parents,
            joint_offset=first.joint_offset,
            fps=wp.array([r.clip.fps for r in refs], dtype=float, device=d),
            frames=wp.array([r.clip.frame_count for r in refs], dtype=int, device=d),
            loop=wp.array([int(r.clip.loop) for r in refs], dtype=int, device=d),
            cycle_yaw=wp.array([r.cycle_yaw for r in refs], dtype=float, device=d),
            root_scale=wp.array(np.stack([r._root_scale.numpy() for r in refs]), dtype=float, device=d),
            root_lift=wp.array(np.stack([r._root_lift.numpy() for r in refs]), dtype=float, device=d),
            table_index=wp.array(np.stack([r.table_index + o for r, o in zip(refs, offsets)]).astype(np.int32),
                                 dtype=int, device=d),
            joint_rot=wp.array(np.concatenate([pad(x) for x in rots]), dtype=wp.quat, device=d),
            root_pos=wp.array(np.concatenate([pad(x) for x in roots]), dtype=wp.vec3, device=d),
            # Per reference, before padding: a padded table's repeated frames would bias its mean.
            stride_pivot=wp.array(np.concatenate([r._stride_pivot.numpy() for r in refs]), dtype=wp.quat, device=d),
            stride_velocity=wp.array(np.concatenate([r._stride_velocity.numpy() for r in refs]), dtype=wp.vec3,
                                     device=d),
            stride_lift=self._stacked_lift(frames),
        )

    def _stacked_lift(self, frames: int) -> wp.array:
        """Every clip's stride lift (Nb, F, G) padded to ``frames`` as (C, Nb, frames, G); (C, 1, 1, 1) zeros
        before :meth:`enable_stride_pace`."""
        lifts = [r._stride_lift.numpy()[0] for r in self.references]
        if any(x.shape[2] < 2 for x in lifts):
            return wp.zeros((len(lifts), 1, 1, 1), dtype=float, device=self.device)
        padded = [np.concatenate([x, np.repeat(x[:, -1:], frames - x.shape[1], axis=1)], axis=1) for x in lifts]
        return wp.array(np.stack(padded), dtype=float, device=self.device)
