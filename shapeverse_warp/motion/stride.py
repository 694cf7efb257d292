"""The stride pace: a reference walk whose stride shortens as the pace slows, not only its clock.

With ``env.timing: free`` the policy chooses the clip rate ρ. Under ``env.pace: time_warp`` the clip is only
played faster or slower: cadence follows ρ, every joint angle and the step length stay the clip's, and speed
is ρ times the clip's. People do not walk slower that way: at a slower chosen speed they take both fewer and
shorter steps, with smaller joint excursions (less knee flexion in loading and in swing, Lelas et al., Gait
Posture 17:106, 2003). Across preferred speed-step length combinations step length grows as ``v^0.42``
(Grieve's data, Kuo, J Biomech Eng 123:264, 2001), so cadence grows as ``v^0.58``.

``env.pace: stride`` keeps ρ as the cadence ratio and sets the stride ratio ``s = ρ^(e / (1 − e))`` with
``e = env.step_length_exponent`` (0.42: ``s = ρ^0.724``), so speed is ``ρ s`` times the clip's. The reference
of stride ``s`` is the clip with

* each joint's excursion scaled by ``s`` about a pivot: ``q_s = p · exp(s · log(p⁻¹ q))``, the pivot ``p``
  the joint's mean rotation over the cycle, except the knees, whose pivot is full extension (their flexion
  in loading and swing shrinks toward straight, as measured at slower speeds);
* the root's ground-plane sway scaled by ``s`` about the clip's mean line and its drift following the
  progress ``P`` (clip seconds covered at full stride, ``dP/dt = ρ s``): ``x_s = s (x − v̄ t) + v̄ P``, v̄ the
  clip's mean ground velocity; the height as in the clip.

For a constant ``s`` (``P = s t``) this is the clip with its excursions and root track scaled by ``s``;
stance feet stay planted to first order in the excursion. Only straight looping clips can be paced this
way (a turning clip has no mean line); :func:`check_straight` refuses the others.

The kernel side is ``stride_scaled_rot`` / ``stride_scaled_root`` in ``kernels/retarget.py``; this module
computes the per-table pivots and mean velocities and holds the host versions the tests compare with.
Quaternions x, y, z, w.
"""

from __future__ import annotations

import numpy as np

from shapeverse_warp import maths
from shapeverse_warp.body import skeleton

# Joints whose stride pivot is full extension (the rest pose), not their cycle mean.
REST_PIVOT_JOINTS = ("left_knee", "right_knee")
# A looping clip turning less than this per cycle [rad] counts as straight.
STRAIGHT_YAW = 0.05


def stride_exponent(step_length_exponent: float) -> float:
    """κ of ``s = ρ^κ``: step length ∝ v^e and cadence ∝ v^(1 − e) give κ = e / (1 − e)."""
    e = float(step_length_exponent)
    if not 0.0 <= e < 1.0:
        raise ValueError(f"env.step_length_exponent: expected a value in [0, 1), got {step_length_exponent!r}")
    return e / (1.0 - e)


def stride_of_rate(rate, step_length_exponent: float = 0.42):
    """Stride ratio ``s = ρ^κ`` of clip rate (cadence ratio) ``rate``."""
    return np.power(np.asarray(rate, dtype=np.float64), stride_exponent(step_length_exponent))


def mean_rotation(joint_rot: np.ndarray) -> np.ndarray:
    """Chordal mean of unit quaternions along axis 0 (hemisphere-aligned to the first), shape (..., 4)."""
    q = np.asarray(joint_rot, dtype=np.float64)
    sign = np.where(np.sum(q * q[:1], axis=-1, keepdims=True) < 0.0, -1.0, 1.0)
    return maths.quat_normalize(np.sum(sign * q, axis=0))


def stride_pivots(joint_rot: np.ndarray, loop: bool = True) -> np.ndarray:
    """Pivot rotation per table and bone, shape (T, B, 4), of clip tables ``joint_rot`` (T, F, B, 4): the mean
    over one cycle (a looping table's last frame repeats its first and is left out), full extension (the
    identity) for :data:`REST_PIVOT_JOINTS`."""
    tables = np.asarray(joint_rot, dtype=np.float64)
    frames = tables[:, :-1] if loop and tables.shape[1] > 1 else tables
    pivots = np.stack([mean_rotation(t) for t in frames])
    for name in REST_PIVOT_JOINTS:
        pivots[:, skeleton.body_index(name)] = (0.0, 0.0, 0.0, 1.0)
    return pivots


def stride_velocities(root_pos: np.ndarray, fps: float) -> np.ndarray:
    """Mean ground-plane velocity per table [m per clip second], shape (T, 3) (z = 0), of root tables
    ``root_pos`` (T, F, 3): the drift from the first frame to the last over the cycle's duration."""
    tables = np.asarray(root_pos, dtype=np.float64)
    duration = (tables.shape[1] - 1) / float(fps)
    velocity = (tables[:, -1] - tables[:, 0]) / max(duration, 1e-9)
    velocity[:, 2] = 0.0
    return velocity


def scale_rotation(q, pivot, stride):
    """Host version of ``stride_scaled_rot``: ``pivot · exp(s · log(pivot⁻¹ q))``, broadcasting."""
    q = np.asarray(q, dtype=np.float64)
    pivot = np.broadcast_to(np.asarray(pivot, dtype=np.float64), q.shape)
    relative = maths.quat_to_rotvec(maths.quat_mul(maths.quat_conj(pivot), q))
    return maths.quat_mul(pivot, maths.quat_from_rotvec(np.asarray(stride)[..., None] * relative))


def scale_root(root, t, progress, stride, velocity):
    """Host version of ``stride_scaled_root``: ground-plane ``s (x − v̄ t) + v̄ P``, z unchanged."""
    root = np.asarray(root, dtype=np.float64)
    t, progress, stride = (np.asarray(x, dtype=np.float64)[..., None] for x in (t, progress, stride))
    velocity = np.asarray(velocity, dtype=np.float64)
    out = stride * (root - velocity * t) + velocity * progress
    out[..., 2] = root[..., 2]
    return out


def check_straight(name: str, loop: bool, cycle_yaw: float, source: str = "env.pace") -> None:
    """Refuses a clip the stride pace cannot scale: one that does not loop or turns per cycle."""
    if not loop:
        raise ValueError(f"{source}=stride: clip {name!r} does not loop (the stride pace needs a straight "
                         "looping walk or run; use env.pace=time_warp)")
    if abs(float(cycle_yaw)) > STRAIGHT_YAW:
        raise ValueError(f"{source}=stride: clip {name!r} turns {np.degrees(cycle_yaw):.1f}° per cycle (the "
                         "stride pace needs a straight looping clip; use env.pace=time_warp)")
