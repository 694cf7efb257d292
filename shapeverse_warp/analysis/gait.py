"""Gait analysis of one character of a :class:`~shapeverse_warp.io.rollout.Rollout` (pure NumPy).

Definitions (``docs/REPORT_FORMAT.md`` has the full list):

* One contact rule for simulated rollouts and kinematic clips alike (``CONTACT_RULE`` "geometry",
  :mod:`shapeverse_warp.analysis.foot_contact`): a foot is
  in contact when its ankle or its toe body is, and a foot body touches while the bottom of one of its
  capsule's end spheres (the heel, the front of the foot, the toe) is within ``on_height`` of the foot's
  floor (its lowest such point over the frames before the first termination), with hysteresis (contact
  ends only above ``off_height``), starting only where that bit of the foot moves slower than
  ``contact_speed`` (a swinging heel or toe passing low is not down). So heel strike is found when the
  heel lands, not at foot-flat. Without capsule geometry: ankle and toe joint heights, each against its
  own minimum. The simulator's flags (``Rollout.foot_contact``: capsule bottom below 1 cm, no
  hysteresis) are used only with ``contact_rule="flags"`` (the former rule for rollouts).
* Double support: per left cycle, the fraction of its frames in which both feet are in contact.
* Heel strike: first frame of a contact run; toe-off: first frame of the following swing.
* Gait cycle: left heel strike to the next left heel strike, resampled to 101 points (0..100 %).
* Knee flexion [deg], 0 = straight, positive = flexion: from ``joint_q`` of the knee (rotation about the
  hinge axis +Y) when present, else the signed angle between the thigh (hip -> knee) and the shank
  (knee -> ankle), negative when the bend is about the thigh frame's -Y axis (hyperextension).
* Normalized root COM displacement: pelvis height minus its mean over the cycle, divided by the standing
  pelvis height of that body (``BodyBatch.joint_offset[n, 0, 2]``): a dimensionless fraction, comparable
  across body sizes (reported in % of standing pelvis height).
* Step: from one foot's heel strike to the next heel strike of the other foot; step length and width are
  the forward and lateral components (heading frame at the second strike) of the vector from the first
  foot's ankle at its strike to the second foot's ankle at its strike.
* Heading frame at a frame t: horizontal direction of pelvis travel over ``heading_window`` seconds around
  t (pelvis facing direction when the character barely moves); lateral = heading rotated +90° about Z.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from shapeverse_warp.analysis._common import alive_mask, check_array, hinge_angle
from shapeverse_warp.analysis.foot_contact import CONTACT_RULE, SIDES, contact_events, foot_stance
from shapeverse_warp.body.skeleton import body_index
from shapeverse_warp.errors import AnalysisError
from shapeverse_warp.io.rollout import termination_frames
from shapeverse_warp.maths import quat_rotate

CYCLE_SAMPLES = 101
"""Points per normalized gait cycle (0, 1, ..., 100 % of the cycle)."""

LOADING_RESPONSE = (0.0, 20.0)
"""Window of the cycle [%] where the loading-response knee flexion peak is searched."""
SWING = (50.0, 100.0)
"""Window of the cycle [%] where the swing knee flexion peak is searched."""


# ------------------------------------------------------------------------------------------- kinematics


def knee_flexion(rollout, character: int = 0, side: str = "left") -> np.ndarray:
    """Knee flexion angle per frame [deg], 0 = straight, positive = flexion, shape (T,).

    From ``rollout.joint_q`` (the knee's local rotation, hinge about +Y) when present; otherwise from body
    positions (see the module docstring).
    """
    knee = body_index(f"{side}_knee")
    if rollout.joint_q is not None:
        q = check_array("joint_q", rollout.joint_q, (rollout.frame_count, rollout.character_count, None), 4)
        return np.degrees(hinge_angle(q[:, character, knee], np.array([0.0, 1.0, 0.0])))
    hip, ankle = body_index(f"{side}_hip"), body_index(f"{side}_ankle")
    pos = rollout.body_pos[:, character].astype(np.float64)
    thigh = pos[:, knee] - pos[:, hip]
    shank = pos[:, ankle] - pos[:, knee]
    lateral = quat_rotate(rollout.body_quat[:, character, hip], np.array([0.0, 1.0, 0.0]))
    cross = np.cross(thigh, shank)
    # Magnitude: the 3-D angle between the bones; sign: hyperextension bends about -Y of the thigh frame.
    sign = np.where(np.einsum("ti,ti->t", cross, lateral) < 0.0, -1.0, 1.0)
    sin_part = sign * np.linalg.norm(cross, axis=1)
    cos_part = np.einsum("ti,ti->t", thigh, shank)
    return np.degrees(np.arctan2(sin_part, cos_part))


def whole_body_com(body_pos: np.ndarray, body_quat: np.ndarray, mass: np.ndarray, com: np.ndarray) -> np.ndarray:
    """Whole-body centre of mass [m].

    Args:
        body_pos: body frame positions [m], shape (..., B, 3).
        body_quat: body frame orientations (x, y, z, w), shape (..., B, 4).
        mass: body masses [kg], shape (B,).
        com: each body's COM in its own frame [m] (the capsule centre for capsules), shape (B, 3).

    Returns:
        Σ m_b (p_b + R_b c_b) / Σ m_b, shape (..., 3).
    """
    mass = np.asarray(mass, dtype=np.float64)
    world = np.asarray(body_pos, dtype=np.float64) + quat_rotate(body_quat, com)
    return np.einsum("...bi,b->...i", world, mass) / mass.sum()


def standing_pelvis_height(bodies, character: int = 0) -> float:
    """Pelvis joint height when standing at rest [m] (the root's ``joint_offset`` z)."""
    return float(bodies.joint_offset[character, 0, 2])


def heading_directions(pelvis_pos: np.ndarray, pelvis_quat: np.ndarray, fps: float, window: float = 1.0):
    """Unit horizontal heading per frame, shape (T, 2): travel direction over ``window`` seconds around t.

    Falls back to the pelvis facing direction (its +X axis) where the pelvis moves less than 1 cm.
    """
    t_count = pelvis_pos.shape[0]
    half = max(1, int(round(0.5 * window * fps)))
    lo = np.clip(np.arange(t_count) - half, 0, t_count - 1)
    hi = np.clip(np.arange(t_count) + half, 0, t_count - 1)
    travel = pelvis_pos[hi, :2] - pelvis_pos[lo, :2]
    facing = quat_rotate(pelvis_quat, np.array([1.0, 0.0, 0.0]))[:, :2]
    dist = np.linalg.norm(travel, axis=1, keepdims=True)
    direction = np.where(dist > 0.01, travel / np.maximum(dist, 1e-12), facing)
    norm = np.linalg.norm(direction, axis=1, keepdims=True)
    return direction / np.maximum(norm, 1e-12)


def resample_cycle(signal: np.ndarray, start: int, end: int, samples: int = CYCLE_SAMPLES) -> np.ndarray:
    """Linear resampling of ``signal[start..end]`` (both included) to ``samples`` points over 0..100 %."""
    frames = np.arange(start, end + 1, dtype=np.float64)
    where = np.linspace(start, end, samples)
    return np.interp(where, frames, np.asarray(signal, dtype=np.float64)[start : end + 1])


# -------------------------------------------------------------------------------------------- analysis


def _mean_sd(values) -> tuple[float, float, int]:
    v = np.asarray([x for x in values if np.isfinite(x)], dtype=np.float64)
    if v.size == 0:
        return float("nan"), float("nan"), 0
    sd = float(np.std(v, ddof=1)) if v.size > 1 else float("nan")
    return float(np.mean(v)), sd, int(v.size)


def _window_max(curve: np.ndarray, window: tuple[float, float]) -> tuple[float, float]:
    pct = np.linspace(0.0, 100.0, curve.shape[-1])
    sel = (pct >= window[0]) & (pct <= window[1])
    i = int(np.argmax(curve[sel]))
    return float(curve[sel][i]), float(pct[sel][i])


@dataclass
class GaitResult:
    """Gait analysis of one character.

    Attributes:
        fps: frame rate [Hz].
        contact_source: "geometry" (foot capsules at the floor, the default rule for every rollout),
            "height" (ankle and toe joint heights, without capsule geometry) or "contact" (the
            simulator's flags, ``contact_rule="flags"``).
        contact: contact flags per side, each shape (T,), bool.
        heel_strikes / toe_offs: event frames per side (within the analysed frames).
        cycles: (start, end) frames of each complete left cycle (heel strike to next heel strike).
        knee_deg: left-knee flexion per frame [deg], shape (T,).
        knee_curves: left-knee flexion per cycle [deg], shape (C, 101).
        root_curves: normalized pelvis vertical displacement per cycle [fraction of standing pelvis
            height], shape (C, 101).
        com_curves: normalized whole-body COM vertical displacement, same normalization, shape (C, 101).
        per_cycle: per-cycle parameter values, name -> list (one value per cycle or per step).
        summary: name -> {"mean", "sd", "n"} across cycles (or steps).
        frame_count: frames in the rollout (T).
        termination_frame: first frame flagged in ``Rollout.done``, -1 when the character never terminates.
        skip_seconds: the settling period [s] no cycle may overlap.
        cycle_seconds: (min, max) duration of a kept cycle [s].
        rejected_cycle_seconds: durations [s] of left heel strike pairs (all frames valid) discarded for
            being outside ``cycle_seconds``.
        rollout_count: how many rollouts the cycles come from (> 1 for :func:`pool_gait`).
        cycle_rollouts: for a pooled result, the rollout (index) of each cycle; None for one rollout.
    """

    fps: float
    contact_source: str
    contact: dict
    heel_strikes: dict
    toe_offs: dict
    cycles: list
    knee_deg: np.ndarray
    knee_curves: np.ndarray
    root_curves: np.ndarray
    com_curves: np.ndarray
    per_cycle: dict = field(default_factory=dict)
    summary: dict = field(default_factory=dict)
    frame_count: int = 0
    termination_frame: int = -1
    skip_seconds: float = 0.0
    cycle_seconds: tuple = (0.3, 3.0)
    rejected_cycle_seconds: list = field(default_factory=list)
    rollout_count: int = 1
    cycle_rollouts: list | None = None

    @property
    def cycle_count(self) -> int:
        """Number of complete left gait cycles analysed."""
        return len(self.cycles)

    @property
    def terminated_at(self) -> float | None:
        """Time of the termination frame [s] (frame / fps), None when the character never terminates."""
        return None if self.termination_frame < 0 else self.termination_frame / self.fps

    def _end_clause(self) -> str:
        if self.termination_frame >= 0:
            return f"terminated at {self.termination_frame / self.fps:.2f} s"
        return f"the rollout ended at {self.frame_count / self.fps:.2f} s"

    def no_cycle_reason(self) -> str | None:
        """Why there is no complete gait cycle (one sentence, starting "no complete gait cycle: "), or None.

        In order: a termination before the settling period ended; a rollout no longer than the settling
        period; no / only one left heel strike in the analysed frames (with what the left foot did);
        left heel strike pairs whose durations are all outside :attr:`cycle_seconds`.
        """
        if self.cycle_count:
            return None
        prefix = "no complete gait cycle: "
        skip = self.skip_seconds
        skip_frames = int(round(skip * self.fps))
        k = self.termination_frame
        if 0 <= k < skip_frames:
            return f"{prefix}terminated at {k / self.fps:.2f} s, before the {skip:g} s settling period ended"
        if skip_frames >= self.frame_count:
            return (
                f"{prefix}the rollout ({self.frame_count / self.fps:.2f} s) is not longer than the "
                f"{skip:g} s settling period"
            )
        after = f"after the {skip:g} s settling period" if skip > 0 else "in the rollout"
        strikes = np.asarray(self.heel_strikes.get("left", []))
        if strikes.size == 0:
            end = k + 1 if k >= 0 else self.frame_count
            left = np.asarray(self.contact.get("left", np.zeros(0, bool)))[skip_frames:end]
            foot = ""
            if left.size and left.all():
                foot = "; the left foot stayed on the ground"
            elif left.size and not left.any():
                foot = "; the left foot never touched the ground"
            return f"{prefix}no left heel strike {after} ({self._end_clause()}){foot}"
        if strikes.size == 1:
            return (
                f"{prefix}only one left heel strike {after} (at {strikes[0] / self.fps:.2f} s; "
                f"{self._end_clause()})"
            )
        lo, hi = self.cycle_seconds
        durations = ", ".join(f"{d:.2f}" for d in self.rejected_cycle_seconds[:6])
        return (
            f"{prefix}{strikes.size} left heel strikes {after}, but no pair {lo:g}–{hi:g} s apart "
            f"(durations {durations} s)"
        )

    def mean(self, name: str) -> float:
        """Mean of a summary parameter (NaN when absent)."""
        return self.summary.get(name, {}).get("mean", float("nan"))


def analyze_gait(
    rollout,
    character: int = 0,
    skip_seconds: float = 0.0,
    on_height: float = 0.02,
    off_height: float = 0.04,
    min_contact_frames: int = 3,
    contact_speed: float = 1.0,
    min_cycle_seconds: float = 0.3,
    max_cycle_seconds: float = 3.0,
    heading_window: float = 1.0,
    contact_rule: str = CONTACT_RULE,
) -> GaitResult:
    """Gait events, normalized cycles and spatio-temporal parameters of one character.

    Args:
        rollout: the :class:`~shapeverse_warp.io.rollout.Rollout`.
        character: which of its N characters.
        skip_seconds: settling period at the start that no cycle may overlap [s].
        on_height, off_height: foot-height hysteresis thresholds [m] (only without contact flags).
        min_contact_frames: contact runs and gaps shorter than this are treated as noise.
        contact_speed: a foot point moving this fast or faster is not on the ground [m/s] (only without
            contact flags; :func:`foot_stance`).
        min_cycle_seconds, max_cycle_seconds: cycles outside this duration are discarded [s].
        heading_window: window of the travel direction that defines the heading frame [s].
        contact_rule: "geometry" (default: foot capsules, for simulated and kinematic rollouts alike) or
            "flags" (the simulator's flags when recorded); :func:`foot_stance`.

    Frames after the first termination (``rollout.done``) are excluded from every cycle.

    Returns:
        A :class:`GaitResult`; with fewer than two left heel strikes it has no cycles and NaN summaries.
    """
    t_count, n_count = rollout.frame_count, rollout.character_count
    if not 0 <= character < n_count:
        raise AnalysisError(f"rollout: character {character} out of range (N = {n_count})")
    check_array("body_pos", rollout.body_pos, (t_count, n_count, None), 3)
    fps = float(rollout.fps)
    if not fps > 0:
        raise AnalysisError(f"rollout: field 'fps' must be > 0, got {rollout.fps}")
    valid = alive_mask(rollout.done, t_count, n_count)[:, character]
    valid[: int(round(skip_seconds * fps))] = False

    contact, source = foot_stance(rollout, character, on_height, off_height, min_contact_frames, contact_speed,
                                    contact_rule)
    events = {side: contact_events(contact[side]) for side in SIDES}
    strikes = {side: events[side][0][valid[events[side][0]]] for side in SIDES}
    offs = {side: events[side][1][valid[events[side][1]]] for side in SIDES}

    pelvis = rollout.body_pos[:, character, 0].astype(np.float64)
    heading = heading_directions(pelvis, rollout.body_quat[:, character, 0], fps, heading_window)
    lateral = np.stack([-heading[:, 1], heading[:, 0]], axis=1)
    ankle = {side: rollout.body_pos[:, character, body_index(f"{side}_ankle")].astype(np.float64) for side in SIDES}
    knee = knee_flexion(rollout, character, "left")
    bodies = rollout.bodies
    com = whole_body_com(
        rollout.body_pos[:, character],
        rollout.body_quat[:, character],
        bodies.mass[character],
        bodies.com[character],
    )
    pelvis_height = standing_pelvis_height(bodies, character)
    if not pelvis_height > 0:
        raise AnalysisError(f"bodies: field 'joint_offset' pelvis height must be > 0, got {pelvis_height}")

    def cycle_ok(start, end):
        duration = (end - start) / fps
        return min_cycle_seconds <= duration <= max_cycle_seconds and bool(valid[start : end + 1].all())

    # Stride-wise parameters per side (stance fraction, stride length and time).
    per = {k: [] for k in ("stance_fraction", "stride_time", "stride_length", "step_width", "step_length",
                           "double_support_fraction")}
    per["speed"] = []
    cycles = []
    rejected = []
    for side in SIDES:
        hs = strikes[side]
        for start, end in zip(hs[:-1], hs[1:]):
            if not cycle_ok(start, end):
                if side == "left" and valid[start : end + 1].all():
                    rejected.append(float((end - start) / fps))
                continue
            if side == "left":
                cycles.append((int(start), int(end)))
                both = contact["left"][start:end] & contact["right"][start:end]
                per["double_support_fraction"].append(float(both.mean()))
            offs_in = offs[side][(offs[side] > start) & (offs[side] <= end)]
            if offs_in.size:
                per["stance_fraction"].append((offs_in[0] - start) / (end - start))
            per["stride_time"].append((end - start) / fps)
            per["stride_length"].append(float(np.linalg.norm(ankle[side][end, :2] - ankle[side][start, :2])))
            if side == "left":
                per["speed"].append(float(np.linalg.norm(pelvis[end, :2] - pelvis[start, :2])) * fps / (end - start))

    # Step-wise parameters at every valid heel strike: foot that strikes relative to the other foot.
    merged = sorted([(int(f), side) for side in SIDES for f in strikes[side]])
    step_times = []
    for (f0, s0), (f1, s1) in zip(merged[:-1], merged[1:]):
        if s0 != s1 and valid[f0 : f1 + 1].all() and min_cycle_seconds / 2 <= (f1 - f0) / fps <= max_cycle_seconds / 2:
            step_times.append((f1 - f0) / fps)
    for (prev_frame, prev_side), (frame, side) in zip(merged[:-1], merged[1:]):
        if prev_side == side or not valid[prev_frame : frame + 1].all():
            continue
        # Striking foot at its heel strike relative to the other foot where it landed (its previous strike).
        delta = ankle[side][frame, :2] - ankle[prev_side][prev_frame, :2]
        per["step_length"].append(float(delta @ heading[frame]))
        per["step_width"].append(float(abs(delta @ lateral[frame])))

    knee_curves, root_curves, com_curves = [], [], []
    for start, end in cycles:
        knee_curves.append(resample_cycle(knee, start, end))
        root = resample_cycle(pelvis[:, 2], start, end)
        root_curves.append((root - root.mean()) / pelvis_height)
        c = resample_cycle(com[:, 2], start, end)
        com_curves.append((c - c.mean()) / pelvis_height)
    knee_curves = np.array(knee_curves).reshape(-1, CYCLE_SAMPLES)
    root_curves = np.array(root_curves).reshape(-1, CYCLE_SAMPLES)
    com_curves = np.array(com_curves).reshape(-1, CYCLE_SAMPLES)

    per["knee_heel_contact_deg"] = [float(c[0]) for c in knee_curves]
    lr = [_window_max(c, LOADING_RESPONSE) for c in knee_curves]
    sw = [_window_max(c, SWING) for c in knee_curves]
    per["knee_loading_peak_deg"] = [v for v, _ in lr]
    per["knee_swing_peak_deg"] = [v for v, _ in sw]
    per["knee_swing_peak_pct"] = [p for _, p in sw]
    per["knee_range_deg"] = [float(c.max() - c.min()) for c in knee_curves]
    per["root_excursion"] = [float(c.max() - c.min()) for c in root_curves]
    per["com_excursion"] = [float(c.max() - c.min()) for c in com_curves]
    per["step_time"] = step_times
    per["cadence"] = [60.0 / s for s in step_times]

    summary = summarize(per)

    return GaitResult(
        fps=fps,
        contact_source=source,
        contact=contact,
        heel_strikes=strikes,
        toe_offs=offs,
        cycles=cycles,
        knee_deg=knee,
        knee_curves=knee_curves,
        root_curves=root_curves,
        com_curves=com_curves,
        per_cycle=per,
        summary=summary,
        frame_count=int(t_count),
        termination_frame=int(termination_frames(rollout.done, t_count, n_count)[character]),
        skip_seconds=float(skip_seconds),
        cycle_seconds=(float(min_cycle_seconds), float(max_cycle_seconds)),
        rejected_cycle_seconds=rejected,
    )


def summarize(per_cycle: dict) -> dict:
    """``{name: {"mean", "sd", "n"}}`` of per-cycle (or per-step) values; sd with ddof = 1 (NaN for n < 2).

    The cadence is 60 / mean step time [steps/min] (the per-step mean of 60 / step time is biased), its sd
    60 · sd(step time) / mean(step time)² (first-order propagation).
    """
    summary = {}
    for name, values in per_cycle.items():
        mean, sd, n = _mean_sd(values)
        summary[name] = {"mean": mean, "sd": sd, "n": n}
    st = summary.get("step_time")
    if st is not None:
        summary["cadence"] = {
            "mean": 60.0 / st["mean"] if st["n"] else float("nan"),
            "sd": 60.0 * st["sd"] / st["mean"] ** 2 if st["n"] > 1 else float("nan"),
            "n": st["n"],
        }
    return summary


def pool_gait(results: list[GaitResult]) -> GaitResult:
    """One GaitResult from the rollouts of one body from several start phases: every cycle and step of
    every rollout, with the summary recomputed over all of them (mean ± sd across the pooled cycles).

    Per-frame fields (``contact``, ``heel_strikes``, ``toe_offs``, ``knee_deg``, ``frame_count``,
    ``termination_frame``) and the reason for a missing cycle are the first rollout's; ``cycles`` holds the
    (start, end) frames of every pooled cycle in its own rollout, ``cycle_rollouts`` which rollout each came
    from (an index into ``results``).
    """
    if not results:
        raise AnalysisError("pool_gait: no gait results given")
    first = results[0]
    if len(results) == 1:
        return first
    keys = list(dict.fromkeys(k for r in results for k in r.per_cycle))
    per = {k: [v for r in results for v in r.per_cycle.get(k, [])] for k in keys}

    def stack(name):
        return np.concatenate([np.asarray(getattr(r, name)).reshape(-1, CYCLE_SAMPLES) for r in results])

    return GaitResult(
        fps=first.fps,
        contact_source=first.contact_source,
        contact=first.contact,
        heel_strikes=first.heel_strikes,
        toe_offs=first.toe_offs,
        cycles=[c for r in results for c in r.cycles],
        knee_deg=first.knee_deg,
        knee_curves=stack("knee_curves"),
        root_curves=stack("root_curves"),
        com_curves=stack("com_curves"),
        per_cycle=per,
        summary=summarize(per),
        frame_count=first.frame_count,
        termination_frame=first.termination_frame,
        skip_seconds=first.skip_seconds,
        cycle_seconds=first.cycle_seconds,
        rejected_cycle_seconds=[d for r in results for d in r.rejected_cycle_seconds],
        rollout_count=len(results),
        cycle_rollouts=[k for k, r in enumerate(results) for _ in r.cycles],
    )


def phase_lag_percent(curves: np.ndarray, reference_curves: np.ndarray) -> float:
    """How far a body's mean knee curve lags the reference's [% of the gait cycle]: the circular shift s
    (−50 ≤ s < 50) that maximizes the correlation of body(t) with reference(t − s). Positive: the body's
    flexion comes later in its cycle than the reference's. NaN without a complete cycle on either side.

    Both inputs: knee curves per cycle (C, 101), 0..100 % (the last sample repeats the first phase).
    """
    curves, reference_curves = np.asarray(curves, dtype=float), np.asarray(reference_curves, dtype=float)
    if curves.ndim != 2 or reference_curves.ndim != 2 or not len(curves) or not len(reference_curves):
        return float("nan")
    body = curves.mean(axis=0)[:-1]
    ref = reference_curves.mean(axis=0)[:-1]
    body, ref = body - body.mean(), ref - ref.mean()
    n = len(body)
    shifts = np.arange(-n // 2, n - n // 2)
    scores = [float(np.dot(body, np.roll(ref, s))) for s in shifts]
    return float(shifts[int(np.argmax(scores))] * 100.0 / n)


def phase_lag_per_cycle(curves: np.ndarray, reference_curves: np.ndarray) -> list[float]:
    """:func:`phase_lag_percent` of each cycle's knee curve (one row of ``curves``) behind the reference's
    mean curve [% of the cycle]: the values whose mean ± sd the report gives. Empty without cycles."""
    curves = np.asarray(curves, dtype=float)
    if curves.ndim != 2 or not len(curves):
        return []
    return [phase_lag_percent(curve[None], reference_curves) for curve in curves]


__all__ = [
    "CYCLE_SAMPLES",
    "GaitResult",
    "analyze_gait",
    "heading_directions",
    "knee_flexion",
    "phase_lag_percent",
    "phase_lag_per_cycle",
    "pool_gait",
    "resample_cycle",
    "standing_pelvis_height",
    "summarize",
    "whole_body_com",
]
