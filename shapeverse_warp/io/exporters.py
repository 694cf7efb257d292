"""Exporters: what an environment calls each frame to record a rollout, with or without I/O.

An env holds one :class:`Exporter`. :class:`NullExporter` does nothing (the default: training runs
without I/O); :class:`UsdExporter` accumulates frames on the host and writes a USD stage (and optionally
a preview PNG) at :meth:`Exporter.end`.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from pathlib import Path

import numpy as np

from shapeverse_warp.body.character import BodyBatch
from shapeverse_warp.errors import ExportError
from shapeverse_warp.io.rollout import Rollout


def to_numpy(value) -> np.ndarray:
    """Host copy of a NumPy, Warp (``.numpy()``) or torch (``.detach().cpu()``) array."""
    if hasattr(value, "detach"):
        value = value.detach().cpu().numpy()
    elif hasattr(value, "numpy") and not isinstance(value, np.ndarray):
        value = value.numpy()
    return np.array(value, copy=True)


class Exporter(ABC):
    """Interface every exporter implements; calls come in the order begin, record*, end."""

    @abstractmethod
    def begin(self, bodies: BodyBatch, fps: float, clip_name: str = "walk", theta=None) -> None:
        """Start a rollout of ``bodies`` (N characters) at ``fps`` [Hz]; θ per character, shape (N,)."""

    @abstractmethod
    def record(
        self,
        body_pos,
        body_quat,
        reward_terms: dict | None = None,
        reference_pos=None,
        reference_quat=None,
        done=None,
    ) -> None:
        """Record one frame.

        Args:
            body_pos: body frame positions [m], shape (N, B, 3).
            body_quat: body frame orientations x, y, z, w, shape (N, B, 4).
            reward_terms: optional name -> per-character value, shape (N,).
            reference_pos: optional reference body positions [m], shape (N, B, 3).
            reference_quat: optional reference orientations x, y, z, w, shape (N, B, 4).
            done: optional termination flags, shape (N,).
        """

    @abstractmethod
    def end(self) -> Path | None:
        """Finish the rollout; returns the written file, or None when nothing is written."""


class NullExporter(Exporter):
    """Records nothing and writes nothing, so an env runs without I/O."""

    def begin(self, bodies, fps, clip_name="walk", theta=None) -> None:
        return None

    def record(
        self, body_pos, body_quat, reward_terms=None, reference_pos=None, reference_quat=None, done=None
    ):
        return None

    def end(self) -> Path | None:
        return None


class UsdExporter(Exporter):
    """Accumulates frames and writes them with :func:`~shapeverse_warp.io.usd.write_usd` at ``end()``.

    Args:
        path: output stage (.usda, .usdc or .usd).
        preview_png: optional path of a preview filmstrip drawn from the same rollout.
        max_frames: frames kept at most (later ones are ignored), so a long run cannot exhaust memory.
        **usd_options: passed to ``write_usd`` (``character_spacing_m``, ``ghost``, ``names``,
            ``metadata``, ``progress``).
    """

    def __init__(self, path, *, preview_png=None, max_frames: int = 100_000, **usd_options):
        self.path = Path(path)
        self.preview_png = None if preview_png is None else Path(preview_png)
        self.max_frames = int(max_frames)
        self.usd_options = usd_options
        self._bodies = None
        self._frames: list[dict] = []

    @property
    def frame_count(self) -> int:
        """Frames recorded so far."""
        return len(self._frames)

    def begin(self, bodies, fps, clip_name="walk", theta=None) -> None:
        self._bodies = bodies
        self._fps = float(fps)
        self._clip_name = str(clip_name)
        self._theta = None if theta is None else to_numpy(theta).astype(np.float32)
        self._frames = []

    def record(
        self, body_pos, body_quat, reward_terms=None, reference_pos=None, reference_quat=None, done=None
    ):
        if self._bodies is None:
            raise ExportError(f"{self.path}: UsdExporter.record called before begin")
        if len(self._frames) >= self.max_frames:
            return
        frame = {"body_pos": to_numpy(body_pos), "body_quat": to_numpy(body_quat)}
        if frame["body_pos"].shape != (self._bodies.count, self._bodies.capsule_radius.shape[1], 3):
            raise ExportError(
                f"{self.path}: record body_pos shape {frame['body_pos'].shape} does not match bodies"
            )
        frame["reward_terms"] = {k: to_numpy(v).reshape(-1) for k, v in (reward_terms or {}).items()}
        frame["reference_pos"] = None if reference_pos is None else to_numpy(reference_pos)
        frame["reference_quat"] = None if reference_quat is None else to_numpy(reference_quat)
        frame["done"] = None if done is None else to_numpy(done).reshape(-1)
        self._frames.append(frame)

    def rollout(self) -> Rollout:
        """The frames recorded so far as a :class:`Rollout`."""
        if self._bodies is None or not self._frames:
            raise ExportError(f"{self.path}: no frames recorded")
        frames = self._frames

        def stack(key):
            values = [f[key] for f in frames]
            return None if any(v is None for v in values) else np.stack(values)

        terms = {}
        for key in frames[0]["reward_terms"]:
            if all(key in f["reward_terms"] for f in frames):
                terms[key] = np.stack([f["reward_terms"][key] for f in frames])
        return Rollout(
            fps=self._fps,
            bodies=self._bodies,
            body_pos=stack("body_pos"),
            body_quat=stack("body_quat"),
            clip_name=self._clip_name,
            theta=self._theta,
            reference_pos=stack("reference_pos"),
            reference_quat=stack("reference_quat"),
            reward_terms=terms,
            done=stack("done"),
        )

    def end(self) -> Path | None:
        from shapeverse_warp.io.usd import write_usd

        rollout = self.rollout()
        written = write_usd(rollout, self.path, **self.usd_options)
        if self.preview_png is not None:
            from shapeverse_warp.io.preview import write_preview_png

            write_preview_png(rollout, self.preview_png, names=self.usd_options.get("names"))
        self._frames = []
        return written
