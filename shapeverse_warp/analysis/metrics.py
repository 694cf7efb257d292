"""Tracking and effort metrics per character of a :class:`~shapeverse_warp.io.rollout.Rollout` (NumPy).

Every metric is computed over the frames of the first episode of each character (frames up to and
including its first termination; :func:`shapeverse_warp.analysis._common.alive_mask`). Definitions, units
and normalizations are listed in ``docs/REPORT_FORMAT.md``.
"""

from __future__ import annotations

import numpy as np

from shapeverse_warp.analysis._common import GRAVITY, alive_mask, check_array
from shapeverse_warp.analysis.gait import whole_body_com
from shapeverse_warp.body.skeleton import END_EFFECTORS, body_index
from shapeverse_warp.errors import AnalysisError
from shapeverse_warp.io.rollout import termination_frames

END_EFFECTOR_INDEX = np.array([body_index(name) for name in END_EFFECTORS], dtype=np.int64)


def _masked_mean(values: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Mean over axis 0 of values (T, N) where mask (T, N); NaN for a character with no frame."""
    count = mask.sum(axis=0)
    total = np.where(mask, values, 0.0).sum(axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(count > 0, total / np.maximum(count, 1), np.nan)


def success(rollout) -> np.ndarray:
    """1.0 for each character that never terminates over the rollout, else 0.0, shape (N,).

    ``rollout.done`` flags terminations (falls, tracking failure), not time limits; without it every
    character counts as successful.
    """
    if rollout.done is None:
        return np.ones(rollout.character_count)
    done = check_array("done", rollout.done, (rollout.frame_count, rollout.character_count))
    return (~done.astype(bool).any(axis=0)).astype(np.float64)


def success_rate(rollouts) -> np.ndarray:
    """Fraction of rollouts (same characters in each) in which each character never terminates, shape (N,)."""
    rollouts = list(rollouts)
    if not rollouts:
        raise AnalysisError("success_rate: no rollouts given")
    counts = {r.character_count for r in rollouts}
    if len(counts) != 1:
        raise AnalysisError(f"success_rate: rollouts have different character counts {sorted(counts)}")
    return np.mean([success(r) for r in rollouts], axis=0)


def _reference(rollout, field: str = "reference_pos"):
    ref = getattr(rollout, field)
    if ref is None:
        return None
    return check_array(
        field, ref, rollout.body_pos.shape[:3], rollout.body_pos.shape[3] if field == "reference_pos" else 4
    )


def mpjpe(rollout, root_relative: bool = False) -> np.ndarray:
    """Mean per-joint position error against ``reference_pos`` [mm], shape (N,).

    Mean over valid frames and all B body frames of ‖p - p_ref‖. Root-relative: both poses have their own
    pelvis position subtracted first. NaN when the rollout has no reference.
    """
    ref = _reference(rollout)
    if ref is None:
        return np.full(rollout.character_count, np.nan)
    pos = rollout.body_pos.astype(np.float64)
    ref = ref.astype(np.float64)
    if root_relative:
        pos = pos - pos[:, :, :1]
        ref = ref - ref[:, :, :1]
    err = np.linalg.norm(pos - ref, axis=-1).mean(axis=-1)  # (T, N)
    return 1000.0 * _masked_mean(err, alive_mask(rollout.done, *err.shape))


def end_effector_error(rollout) -> np.ndarray:
    """Mean global position error of the hands and feet (``skeleton.END_EFFECTORS``) [mm], shape (N,)."""
    ref = _reference(rollout)
    if ref is None:
        return np.full(rollout.character_count, np.nan)
    idx = END_EFFECTOR_INDEX
    err = np.linalg.norm(rollout.body_pos[:, :, idx].astype(np.float64) - ref[:, :, idx], axis=-1).mean(axis=-1)
    return 1000.0 * _masked_mean(err, alive_mask(rollout.done, *err.shape))


def com_trajectory(body_pos: np.ndarray, body_quat: np.ndarray, bodies) -> np.ndarray:
    """Whole-body COM of every character [m], shape (T, N, 3), from body masses and their COMs."""
    return np.stack(
        [whole_body_com(body_pos[:, n], body_quat[:, n], bodies.mass[n], bodies.com[n]) for n in range(bodies.count)],
        axis=1,
    )


def com_error(rollout) -> np.ndarray:
    """Mean distance between the simulated and the reference whole-body COM [mm], shape (N,).

    Needs ``reference_pos`` and ``reference_quat`` (the COM of a body sits off its joint); NaN otherwise.
    """
    ref = _reference(rollout)
    ref_q = _reference(rollout, "reference_quat")
    if ref is None or ref_q is None:
        return np.full(rollout.character_count, np.nan)
    sim = com_trajectory(rollout.body_pos, rollout.body_quat, rollout.bodies)
    target = com_trajectory(ref, ref_q, rollout.bodies)
    err = np.linalg.norm(sim - target, axis=-1)
    return 1000.0 * _masked_mean(err, alive_mask(rollout.done, *err.shape))


def _effort_arrays(rollout):
    tau = check_array("torque", rollout.torque, rollout.body_pos.shape[:3], 3).astype(np.float64)
    omega = None
    if rollout.joint_velocity is not None:
        omega = check_array("joint_velocity", rollout.joint_velocity, rollout.body_pos.shape[:3], 3)
        omega = omega.astype(np.float64)
    return tau, omega


def mean_torque_squared(rollout) -> np.ndarray:
    """Mean over valid frames of Σ_joints ‖τ_j‖² [N² m²], shape (N,); NaN without torques."""
    if rollout.torque is None:
        return np.full(rollout.character_count, np.nan)
    tau, _ = _effort_arrays(rollout)
    per_frame = (tau**2).sum(axis=(-1, -2))
    return _masked_mean(per_frame, alive_mask(rollout.done, *per_frame.shape))


def joint_power(rollout) -> np.ndarray | None:
    """Mechanical power per frame Σ_joints |τ_j · ω_j| [W], shape (T, N); None without τ or ω."""
    if rollout.torque is None or rollout.joint_velocity is None:
        return None
    tau, omega = _effort_arrays(rollout)
    return np.abs(np.einsum("tnbi,tnbi->tnb", tau, omega)).sum(axis=-1)


def mean_power(rollout) -> np.ndarray:
    """Mean mechanical power over valid frames [W], shape (N,); NaN without τ or ω."""
    power = joint_power(rollout)
    if power is None:
        return np.full(rollout.character_count, np.nan)
    return _masked_mean(power, alive_mask(rollout.done, *power.shape))


def energy(rollout) -> np.ndarray:
    """Positive mechanical work Σ_t Σ_j |τ_j · ω_j| Δt over valid frames [J], shape (N,)."""
    power = joint_power(rollout)
    if power is None:
        return np.full(rollout.character_count, np.nan)
    mask = alive_mask(rollout.done, *power.shape)
    return np.where(mask, power, 0.0).sum(axis=0) / float(rollout.fps)


def distance_travelled(rollout) -> np.ndarray:
    """Horizontal pelvis path length over valid frames [m], shape (N,)."""
    step = np.linalg.norm(np.diff(rollout.body_pos[:, :, 0, :2].astype(np.float64), axis=0), axis=-1)  # (T-1, N)
    mask = alive_mask(rollout.done, *rollout.body_pos.shape[:2])
    both = mask[1:] & mask[:-1]
    return np.where(both, step, 0.0).sum(axis=0)


def cost_of_transport(rollout, gravity: float = GRAVITY) -> np.ndarray:
    """Cost of transport E / (M g d), dimensionless, shape (N,).

    E: :func:`energy` [J], M: total body mass [kg], d: :func:`distance_travelled` [m]. NaN when the
    character does not move (d < 1 cm) or effort is not recorded.
    """
    e = energy(rollout)
    d = distance_travelled(rollout)
    m = rollout.bodies.total_mass
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(d > 0.01, e / (m * gravity * np.maximum(d, 1e-12)), np.nan)


def tracking_metrics(rollout) -> list[dict]:
    """Every metric of this module for each character: a list of N dicts (JSON-ready floats)."""
    columns = {
        "success": success(rollout),
        "mpjpe_mm": mpjpe(rollout),
        "mpjpe_root_relative_mm": mpjpe(rollout, root_relative=True),
        "end_effector_error_mm": end_effector_error(rollout),
        "com_error_mm": com_error(rollout),
        "mean_torque_sq_n2m2": mean_torque_squared(rollout),
        "mean_power_w": mean_power(rollout),
        "energy_j": energy(rollout),
        "distance_m": distance_travelled(rollout),
        "cost_of_transport": cost_of_transport(rollout),
    }
    if rollout.done is not None:
        check_array("done", rollout.done, (rollout.frame_count, rollout.character_count))
    first = termination_frames(rollout.done, rollout.frame_count, rollout.character_count)
    columns["termination_frame"] = np.where(first >= 0, first, np.nan)
    columns["duration_s"] = np.where(first >= 0, first, rollout.frame_count) / float(rollout.fps)
    return [{k: float(v[n]) for k, v in columns.items()} for n in range(rollout.character_count)]
