"""Small helpers shared by the analysis modules: quaternion maths, validity masks (atomic writes are
:mod:`shapeverse_warp.atomic`'s)."""

from __future__ import annotations

import numpy as np

from shapeverse_warp.errors import AnalysisError
from shapeverse_warp.maths import quat_twist_angle

GRAVITY = 9.81
"""Standard gravity [m/s^2] used by the cost of transport."""




def hinge_angle(quat: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """Signed rotation angle [rad] of quaternions (x, y, z, w) about a unit axis, in [-pi, pi].

    Exact for rotations about ``axis``; for others it is the twist component about ``axis``.
    """
    return quat_twist_angle(np.asarray(quat, dtype=np.float64), np.asarray(axis, dtype=np.float64))


def alive_mask(done: np.ndarray | None, frame_count: int, character_count: int) -> np.ndarray:
    """Frames that belong to the first episode: t <= first termination, shape (T, N), bool.

    The terminating frame itself is kept (it is the failure state); later frames are dropped because after
    a termination the environment may have reset the character.
    """
    if done is None:
        return np.ones((frame_count, character_count), dtype=bool)
    d = np.asarray(done).astype(bool)
    before = np.cumsum(d, axis=0) - d  # terminations strictly before t
    return before == 0


def check_array(name: str, value, shape_prefix: tuple, last: int | None = None, where: str = "rollout"):
    """Validate an array field: leading dims ``shape_prefix`` (None = any), optional last dim, finite.

    Raises:
        AnalysisError: naming ``where``, the field and the offending shape or value.
    """
    arr = np.asarray(value)
    ok = arr.ndim >= len(shape_prefix) and all(s is None or arr.shape[i] == s for i, s in enumerate(shape_prefix))
    if ok and last is not None:
        ok = arr.shape[-1] == last
    if not ok:
        want = tuple("*" if s is None else s for s in shape_prefix) + ((last,) if last is not None else ())
        raise AnalysisError(f"{where}: field {name!r} has shape {arr.shape}, expected {want}")
    if arr.dtype.kind == "f" and not np.all(np.isfinite(arr)):
        bad = np.argwhere(~np.isfinite(arr))[0]
        raise AnalysisError(f"{where}: field {name!r} has a non-finite value at index {tuple(int(i) for i in bad)}")
    return arr
