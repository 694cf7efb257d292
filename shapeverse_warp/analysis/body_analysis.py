"""What the report says about each body: its tracking over the start phases, its pooled gait, its joint effort
and its own reference, and the gait of the reference and of the comparison walk (:func:`analyze_run`).

The judging (:mod:`~shapeverse_warp.analysis.comparison`), the text (:mod:`~shapeverse_warp.analysis.report_text`)
and the files (:mod:`~shapeverse_warp.analysis.report`) read the :class:`BodyAnalysis` this module makes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from shapeverse_warp.analysis import effort as joint_effort_module
from shapeverse_warp.analysis import reference_walk
from shapeverse_warp.analysis.gait import GaitResult, analyze_gait, phase_lag_per_cycle, pool_gait, summarize
from shapeverse_warp.analysis.metrics import tracking_metrics
from shapeverse_warp.body.skeleton import BODY_NAMES
from shapeverse_warp.body.strength import leg_length
from shapeverse_warp.errors import AnalysisError
from shapeverse_warp.io.rollout import Rollout


@dataclass
class BodyAnalysis:
    """Everything the report says about one body."""

    name: str
    meta: dict
    tracking: dict
    gait: GaitResult
    effort: dict | None = None
    """Joint effort (:func:`~shapeverse_warp.analysis.effort.joint_effort`); None without torque limits."""
    phase_gaits: list[GaitResult] | None = None
    """The gait of each start-phase rollout (``gait`` pools them); None for a body with one rollout."""
    own_reference: GaitResult | None = None
    """The gait of the body's own retargeted reference as its rollout recorded it (``reference_pos``), by the
    same contact rule; None when the rollout has no reference."""


def entries(rollouts) -> list[tuple[str, Rollout, int]]:
    if isinstance(rollouts, Rollout):
        names = list(rollouts.bodies.names)
        return [(names[i], rollouts, i) for i in range(rollouts.character_count)]
    if not isinstance(rollouts, dict) or not rollouts:
        raise AnalysisError(f"write_report: rollouts must be a Rollout or a non-empty dict, got {type(rollouts)}")
    out = []
    for key, rollout in rollouts.items():
        if not isinstance(rollout, Rollout):
            raise AnalysisError(f"write_report: rollouts[{key!r}] is {type(rollout).__name__}, not a Rollout")
        if rollout.character_count == 1:
            out.append((str(key), rollout, 0))
        else:
            out.extend((f"{key}/{rollout.bodies.names[i]}", rollout, i) for i in range(rollout.character_count))
    names = [n for n, _, _ in out]
    if len(set(names)) != len(names):
        raise AnalysisError(f"write_report: body names are not unique: {names}")
    return out


def _default_meta(name: str, rollout: Rollout, index: int) -> dict:
    bodies = rollout.bodies
    height = float(bodies.height()[index])
    mass = float(bodies.total_mass[index])
    one = bodies.select([index])
    rest = one.rest_positions()[0]
    hips = rest[BODY_NAMES.index("left_hip")] - rest[BODY_NAMES.index("right_hip")]
    return {
        "preset": str(bodies.names[index]) if bodies.names else name,
        "gender": str(bodies.gender[index]),
        "height_m": height,
        "mass_kg": mass,
        "bmi": mass / height**2 if height > 0 else float("nan"),
        "theta": float(np.asarray(rollout.theta)[index]),
        "betas": [float(b) for b in bodies.betas[index]],
        "leg_length_m": float(leg_length(one)[0]),
        "hip_joint_width_m": float(abs(hips[1])),
    }


_META_ALIASES = {"height": "height_m", "mass": "mass_kg", "BMI": "bmi", "θ": "theta", "preset_name": "preset"}


def _merge_meta(base: dict, given: dict | None) -> dict:
    out = dict(base)
    for k, v in (given or {}).items():
        out[_META_ALIASES.get(k, k)] = v
    if "bmi" not in (given or {}) and "BMI" not in (given or {}) and out.get("height_m"):
        out["bmi"] = float(out["mass_kg"]) / float(out["height_m"]) ** 2
    return out


def reference_from_rollout(rollout: Rollout, index: int = 0) -> Rollout | None:
    """A one-character Rollout of the reference motion stored in ``rollout.reference_pos`` (None if absent).

    Without ``reference_quat`` the orientations are the identity (knee flexion is then signed in the world
    +Y axis, exact for sagittal walking along +X). No contact flags: contacts come from the foot capsules'
    geometry (:func:`~shapeverse_warp.analysis.foot_contact.foot_stance`), with the feet at their rest pitch when
    the orientations are the identity.
    """
    if rollout.reference_pos is None:
        return None
    pos = np.asarray(rollout.reference_pos)[:, index : index + 1]
    if rollout.reference_quat is not None:
        quat = np.asarray(rollout.reference_quat)[:, index : index + 1]
    else:
        quat = np.zeros(pos.shape[:3] + (4,))
        quat[..., 3] = 1.0
    return Rollout(
        fps=rollout.fps,
        bodies=rollout.bodies.select([index]),
        body_pos=pos,
        body_quat=quat,
        clip_name=rollout.clip_name,
    )


def reference_body(rollouts, reference_rollout: Rollout | None, analyses, start_phases) -> tuple:
    """(one-body BodyBatch, fps [Hz]) of the reference the report analyses: ``reference_rollout``'s first
    character, else the body whose preset is "base" (else the first), as :func:`analyze_run` picks it."""
    if reference_rollout is not None:
        return reference_rollout.bodies.select([0]), float(reference_rollout.fps)
    groups = _phase_groups(rollouts, start_phases)
    pick = next((i for i, a in enumerate(analyses) if str(a.meta.get("preset", "")).lower() == "base"), 0)
    _, rollout, indices = groups[pick]
    return rollout.bodies.select([indices[0]]), float(rollout.fps)


def comparison_gait(clip, body_fps: tuple, ref_gait: GaitResult | None = None, **gait_options) -> dict:
    """The gait of ``clip`` itself on the reference's body (``body_fps``: :func:`reference_body`), computed
    now (:func:`~shapeverse_warp.analysis.reference_walk.clip_gait`), with its knee phase lag behind the
    reference's mean curve; ``{"clip", "body", "fps", "gait"}``."""
    from shapeverse_warp.motion.clip import MotionClip

    bodies, fps = body_fps
    gait = reference_walk.clip_gait(clip, bodies, 0, fps=fps, **gait_options)
    if ref_gait is not None:
        lags = phase_lag_per_cycle(gait.knee_curves, ref_gait.knee_curves)
        gait.per_cycle["knee_phase_lag"] = lags
        gait.summary["knee_phase_lag"] = summarize({"knee_phase_lag": lags})["knee_phase_lag"]
    name = clip.name if isinstance(clip, MotionClip) else str(clip)
    return {"clip": name, "body": str(bodies.names[0]), "fps": fps, "gait": gait}



PHASE_AVERAGED = (
    "mpjpe_mm",
    "mpjpe_root_relative_mm",
    "end_effector_error_mm",
    "com_error_mm",
    "mean_torque_sq_n2m2",
    "mean_power_w",
    "energy_j",
    "distance_m",
    "cost_of_transport",
)
"""Tracking metrics that a body analysed over several start phases reports as the mean (and ``<key>_sd``, the
sd over the phases, ddof = 1) of its per-rollout values."""


def _phase_groups(rollouts, start_phases) -> list[tuple[str, Rollout, list[int]]]:
    """(name, rollout, character indices, one per start phase) per body. Without ``start_phases`` every
    character of :func:`entries` is a body with one rollout; with P start phases, ``rollouts`` is one Rollout
    of B × P characters laid out as character i = (phase i div B, body i mod B)."""
    if start_phases is None or len(start_phases) <= 1:
        return [(name, rollout, [index]) for name, rollout, index in entries(rollouts)]
    if not isinstance(rollouts, Rollout):
        raise AnalysisError("write_report: start_phases needs one Rollout of every body at every phase, "
                            f"got {type(rollouts).__name__}")
    phase_count = len(start_phases)
    if rollouts.character_count % phase_count:
        raise AnalysisError(f"write_report: {rollouts.character_count} characters are not {phase_count} start "
                            "phases of the same bodies")
    body_count = rollouts.character_count // phase_count
    names = list(rollouts.bodies.names)[:body_count]
    if len(set(names)) != len(names):
        raise AnalysisError(f"write_report: body names are not unique: {names}")
    return [(names[b], rollouts, [b + k * body_count for k in range(phase_count)]) for b in range(body_count)]


def _phase_tracking(per_phase: list[dict], start_phases) -> dict:
    """The tracking of one body over its start-phase rollouts: the first rollout's (its duration and
    termination), :data:`PHASE_AVERAGED` as mean and sd over the phases, the MPJPE of the first rollout as
    ``mpjpe_clip_time_0_mm`` when it starts at clip time 0, success over the phases and each rollout's
    duration."""
    tracking = dict(per_phase[0])
    if len(per_phase) == 1:
        return tracking
    for key in PHASE_AVERAGED:
        values = np.array([t[key] for t in per_phase], dtype=np.float64)
        finite = values[np.isfinite(values)]
        tracking[key] = float(finite.mean()) if finite.size else float("nan")
        tracking[f"{key}_sd"] = float(finite.std(ddof=1)) if finite.size > 1 else float("nan")
    if float(start_phases[0]) == 0.0:
        tracking["mpjpe_clip_time_0_mm"] = float(per_phase[0]["mpjpe_mm"])
    tracking["success_rate"] = float(np.mean([t["success"] for t in per_phase]))
    tracking["start_phases"] = len(per_phase)
    tracking["phase_durations_s"] = [float(t["duration_s"]) for t in per_phase]
    tracking["phase_terminated"] = [bool(np.isfinite(t["termination_frame"])) for t in per_phase]
    return tracking


def _own_reference_gait(rollout: Rollout, indices: list[int], skip_seconds: float, gait_options: dict):
    """The gait of a body's own retargeted reference (:func:`reference_from_rollout`) from the first of its
    rollouts that never terminated (else the first, up to its termination); None without ``reference_pos``."""
    if rollout.reference_pos is None:
        return None
    done = rollout.done
    alive = [i for i in indices if done is None or not np.asarray(done)[:, i].any()]
    index = alive[0] if alive else indices[0]
    reference = reference_from_rollout(rollout, index)
    if done is not None:
        reference.done = np.asarray(done)[:, index : index + 1].copy()
    return analyze_gait(reference, 0, skip_seconds=skip_seconds, **gait_options)


def analyze_run(
    rollouts,
    reference_rollout: Rollout | None = None,
    metadata: dict | None = None,
    skip_seconds: float = 0.0,
    start_phases=None,
    progress: bool = False,
    **gait_options,
):
    """Analyse every body and the reference (``progress``: a bar over the bodies on stderr).

    With ``start_phases`` (P fractions of the clip, the first normally 0 = clip time 0), ``rollouts`` is one
    Rollout of B bodies × P phases (character i = phase i div B, body i mod B, as the evaluation lays them
    out): each body's gait pools the cycles of all its rollouts (:func:`~shapeverse_warp.analysis.gait.pool_gait`),
    its tracking averages :data:`PHASE_AVERAGED` over them (:func:`_phase_tracking`) and its joint effort is
    the first rollout's.

    Returns:
        (list of BodyAnalysis, reference GaitResult or None, reference metadata or None).
    """
    from shapeverse_warp.progress import bar

    metadata = metadata or {}
    analyses = []
    groups = _phase_groups(rollouts, start_phases)
    tracked = {}  # id(rollout) -> its tracking_metrics: once per rollout, not once per body
    for name, rollout, indices in bar(groups, desc="report: gait of each body", unit="body",
                                      disable=len(groups) < 2 or not progress):
        index = indices[0]
        meta = _merge_meta(_default_meta(name, rollout, index), metadata.get(name))
        if id(rollout) not in tracked:
            tracked[id(rollout)] = tracking_metrics(rollout)
        all_tracking = tracked[id(rollout)]
        tracking = _phase_tracking([all_tracking[i] for i in indices], start_phases)
        for key in ("success_rate", "start_phases"):
            if meta.get(key) is not None:
                tracking[key] = float(meta[key]) if key == "success_rate" else int(meta[key])
        phase_gaits = [analyze_gait(rollout, i, skip_seconds=skip_seconds, **gait_options) for i in indices]
        gait = pool_gait(phase_gaits)
        effort = joint_effort_module.joint_effort(rollout, index)
        own = _own_reference_gait(rollout, indices, skip_seconds, gait_options)
        analyses.append(BodyAnalysis(name, meta, tracking, gait, effort,
                                     phase_gaits=phase_gaits if len(indices) > 1 else None, own_reference=own))
    if reference_rollout is None:
        # The base body's own retargeted reference (the first body when none is called "base").
        pick = next((i for i, a in enumerate(analyses) if str(a.meta.get("preset", "")).lower() == "base"), 0)
        reference_rollout = reference_from_rollout(groups[pick][1], groups[pick][2][0])
    ref_gait, ref_meta = None, None
    if reference_rollout is not None:
        ref_meta = _default_meta("reference", reference_rollout, 0)
        ref_meta.update(metadata.get("reference", {}))
        ref_gait = analyze_gait(reference_rollout, 0, skip_seconds=skip_seconds, **gait_options)
        # Phase lag of each cycle's knee curve behind the reference's mean curve (the reference's own ≈ 0).
        for gait in [a.gait for a in analyses] + [ref_gait]:
            lags = phase_lag_per_cycle(gait.knee_curves, ref_gait.knee_curves)
            gait.per_cycle["knee_phase_lag"] = lags
            gait.summary["knee_phase_lag"] = summarize({"knee_phase_lag": lags})["knee_phase_lag"]
    return analyses, ref_gait, ref_meta


