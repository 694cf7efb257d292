"""The text of ``report.md`` (:func:`markdown`): the tables of bodies, tracking, gait, norms and joint effort, the
figures' captions and the literature directions, from the analyses (:mod:`~shapeverse_warp.analysis.body_analysis`)
and verdicts (:mod:`~shapeverse_warp.analysis.comparison`) it is given; and the cells and notes that
``metrics.json`` shares with it. Nothing here computes a verdict or writes a file.
"""

from __future__ import annotations

import numpy as np

from shapeverse_warp.analysis import effort as joint_effort_module
from shapeverse_warp.analysis import norms
from shapeverse_warp.analysis.body_analysis import BodyAnalysis
from shapeverse_warp.analysis.gait import GaitResult
from shapeverse_warp.analysis.reference_walk import MOCAP_WALK, MOCAP_WALK_LABEL

GAIT_FIGURE = "gait_cycle.png"
BMI_FIGURE = "gait_vs_bmi.png"
REPORT_FILE = "report.md"
METRICS_FILE = "metrics.json"


def _mocap_note(mocap: dict) -> str:
    what = " (CMU subject 35, trial 01)" if mocap["clip"] == MOCAP_WALK else ""
    return f"`{mocap['clip']}`{what} retargeted to {mocap['body']}"



def _fmt(value, digits=1, scale=1.0) -> str:
    if value is None or not np.isfinite(value):
        return "–"
    return f"{value * scale:.{digits}f}"


def fmt_pm(summary: dict, key: str, digits=1, scale=1.0) -> str:
    item = summary.get(key, {})
    mean, sd = item.get("mean", float("nan")), item.get("sd", float("nan"))
    if not np.isfinite(mean):
        return "–"
    return f"{mean * scale:.{digits}f} ± {sd * scale:.{digits}f}" if np.isfinite(sd) else f"{mean * scale:.{digits}f}"



_GAIT_COLUMNS = (
    ("cycles", None, 0, 1.0),
    ("speed [m/s]", "speed", 2, 1.0),
    ("cadence [steps/min]", "cadence", 1, 1.0),
    ("stride length [m]", "stride_length", 2, 1.0),
    ("step length [m]", "step_length", 2, 1.0),
    ("step width [cm]", "step_width", 1, 100.0),
    ("stance [% cycle]", "stance_fraction", 1, 100.0),
    ("knee at heel contact [°]", "knee_heel_contact_deg", 1, 1.0),
    ("knee loading peak [°]", "knee_loading_peak_deg", 1, 1.0),
    ("knee swing peak [°]", "knee_swing_peak_deg", 1, 1.0),
    ("root excursion [% pelvis h]", "root_excursion", 2, 100.0),
    ("knee phase lag [% cycle]", "knee_phase_lag", 0, 1.0),
)


_FLAGS = {"below": " ↓", "above": " ↑"}
"""Marks of a gait-table mean below / above the normal adult range (:mod:`~shapeverse_warp.analysis.norms`)."""


def _gait_cells(gait: GaitResult) -> list[str]:
    cells = []
    status = norms.status_of(gait.summary)
    for _, key, digits, scale in _GAIT_COLUMNS:
        if key is None:
            cells.append(str(gait.cycle_count))
            continue
        cell = fmt_pm(gait.summary, key, digits, scale)
        cells.append(cell + _FLAGS.get(status.get(key), ""))
    return cells


def _range_text(norm, scale: float) -> str:
    return f"{norm.low * scale:g}–{norm.high * scale:g}"


def _normal_cells() -> list[str]:
    """The gait table's "normal adult" row: each column's range, "–" where there is no population norm."""
    cells = []
    for _, key, _, scale in _GAIT_COLUMNS:
        norm = norms.NORMS.get(key)
        cells.append(_range_text(norm, scale) if norm is not None else "–")
    return cells


def outside_norms(gait: GaitResult) -> list[dict]:
    """The parameters whose mean lies outside the normal adult range: ``[{parameter, label, value, low,
    high, unit, scale, status}]`` in the gait table's order and units."""
    status = norms.status_of(gait.summary)
    out = []
    for label, key, digits, scale in _GAIT_COLUMNS:
        if key in norms.NORMS and status.get(key) in ("below", "above"):
            norm = norms.NORMS[key]
            name, _, unit = label.partition(" [")
            out.append({"parameter": key, "label": name, "unit": unit.rstrip("]"), "scale": scale,
                        "digits": digits, "value": gait.mean(key), "low": norm.low, "high": norm.high,
                        "status": status[key]})
    return out


def _outside_text(item: dict) -> str:
    norm = norms.NORMS[item["parameter"]]
    unit = item["unit"].replace("% cycle", "%")
    gap = "" if unit == "°" else " "
    return (f"{item['label']} {item['value'] * item['scale']:.{item['digits']}f}{gap}{unit} ({item['status']} "
            f"{_range_text(norm, item['scale'])}{gap}{unit})")


def pooled_words(analyses: list[BodyAnalysis]) -> str:
    phases = max((a.gait.rollout_count for a in analyses), default=1)
    return f" of {phases} start-phase rollouts" if phases > 1 else ""


def _cadence_text(analyses: list[BodyAnalysis], ref_gait: GaitResult | None) -> str | None:
    """Whether the bodies step at the reference clip's cadence (within 3 %), or how far they spread."""
    values = [(a.name, a.gait.mean("cadence")) for a in analyses if np.isfinite(a.gait.mean("cadence"))]
    ref = ref_gait.mean("cadence") if ref_gait is not None else float("nan")
    if not values or not np.isfinite(ref):
        return None
    low, high = min(values, key=lambda v: v[1]), max(values, key=lambda v: v[1])
    if all(abs(v - ref) <= 0.03 * ref for _, v in values):
        return (f"Every body steps at the reference clip's cadence ({ref:.1f} steps/min; bodies "
                f"{low[1]:.1f}–{high[1]:.1f}, all within 3 %): the cadence is the clip's, played at the rate the "
                "policy chooses, not one each body finds for its build.")
    return (f"Cadence spreads from {low[1]:.1f} ({low[0]}) to {high[1]:.1f} steps/min ({high[0]}) against the "
            f"reference clip's {ref:.1f} steps/min.")


def _norm_lines(analyses: list[BodyAnalysis], ref_gait: GaitResult | None, mocap: dict | None = None) -> list[str]:
    mocap_gait = None if mocap is None else mocap["gait"]
    lines = [
        "## Against normal adult walking",
        "",
        "Normal ranges of healthy adults walking over ground at a comfortable speed; in the gait table ↓ / ↑ "
        "mark a mean below / above the range. They describe people of ordinary stature and build, so they say "
        "where a walk lies against people, not what a body of another size should do (stride length scales "
        "with stature; the BMI effects are the literature directions below). Knee angles are sagittal flexion "
        "of the simulated hinge, the reference's from the retargeted clip."
        + ("" if mocap is None else f" *{MOCAP_WALK_LABEL}*: {_mocap_note(mocap)}, analysed as the reference "
           "clip is (contacts from the foot geometry), the same numbers beside a recorded adult walk."),
        "",
        "| parameter | normal adult | what | sources | reference clip | "
        + ("" if mocap is None else f"{MOCAP_WALK_LABEL} | ") + "bodies below | bodies above |",
        "|---|---|---|---|---|" + ("" if mocap is None else "---|") + "---|---|",
    ]
    for label, key, digits, scale in _GAIT_COLUMNS:
        norm = norms.NORMS.get(key)
        if norm is None:
            continue
        ref_cell = "–"
        if ref_gait is not None:
            status = norm.status(ref_gait.mean(key))
            ref_cell = fmt_pm(ref_gait.summary, key, digits, scale)
            ref_cell += f" ({status})" if status else ""
        mocap_cell = ""
        if mocap_gait is not None:
            status = norm.status(mocap_gait.mean(key))
            mocap_cell = fmt_pm(mocap_gait.summary, key, digits, scale) + (f" ({status})" if status else "") + " | "
        below = [a.name for a in analyses if norm.status(a.gait.mean(key)) == "below"]
        above = [a.name for a in analyses if norm.status(a.gait.mean(key)) == "above"]
        lines.append(f"| {label} | {_range_text(norm, scale)} | {norm.what} | {'; '.join(norm.sources)} | "
                     f"{ref_cell} | {mocap_cell}{', '.join(below) or '–'} | {', '.join(above) or '–'} |")
    lines.append("")
    if ref_gait is not None:
        outside = outside_norms(ref_gait)
        if outside:
            lines += [
                f"**The reference clip itself lies outside {len(outside)} of {len(norms.NORMS)} normal ranges:** "
                + "; ".join(_outside_text(item) for item in outside)
                + ". The bodies imitate it, so the same deviations in them come from the clip, not the simulation.",
                "",
            ]
        elif ref_gait.cycle_count:
            lines += ["The reference clip lies inside every normal range it has a value for.", ""]
    if mocap_gait is not None and mocap_gait.cycle_count:
        outside = outside_norms(mocap_gait)
        lines += [f"The {MOCAP_WALK_LABEL} lies outside {len(outside)} of {len(norms.NORMS)} normal ranges"
                  + (": " + "; ".join(_outside_text(item) for item in outside) if outside else "") + ".", ""]
    cadence = _cadence_text(analyses, ref_gait)
    if cadence:
        lines += [cadence, ""]
    lines += ["Sources:", ""]
    used = list(dict.fromkeys(src for n in norms.NORMS.values() for src in n.sources))
    lines += [f"- {short}: {norms.SOURCES[short]}." for short in used]
    return lines + [""]


# Why a parameter has no value although the body has complete cycles.
_MISSING_WITH_CYCLES = {
    "stance_fraction": "no toe-off inside a stride",
    "cadence": "no left/right step of {lo:g}–{hi:g} s in the analysed frames",
    "step_time": "no left/right step of {lo:g}–{hi:g} s in the analysed frames",
    "step_length": "no left heel strike followed by a right one (or the reverse) in the analysed frames",
    "step_width": "no left heel strike followed by a right one (or the reverse) in the analysed frames",
}


def gait_note(gait: GaitResult, param: str) -> str | None:
    """Why ``param`` has no value for this body (None when it has one)."""
    if np.isfinite(gait.summary.get(param, {}).get("mean", float("nan"))):
        return None
    reason = gait.no_cycle_reason()
    if reason:
        return reason
    lo, hi = gait.cycle_seconds
    return _MISSING_WITH_CYCLES.get(param, "no value in the analysed cycles").format(lo=lo / 2, hi=hi / 2)


def gait_notes(gait: GaitResult) -> list[str]:
    """One line per reason a cell of the gait table is empty: the missing cycle, or each missing column."""
    reason = gait.no_cycle_reason()
    if reason:
        return [reason]
    notes = []
    for label, key, _, _ in _GAIT_COLUMNS:
        if key is not None:
            note = gait_note(gait, key)
            if note:
                notes.append(f"{label.split(' [')[0]}: {note}")
    return notes


def _duration_cell(a: BodyAnalysis) -> str:
    t = a.tracking
    if "phase_durations_s" in t:
        ended = sum(t["phase_terminated"])
        count = len(t["phase_durations_s"])
        if not ended:
            return f"{max(t['phase_durations_s']):.2f} (all {count} full)"
        return f"{min(t['phase_durations_s']):.2f} (shortest; {ended} of {count} terminated)"
    frame = t.get("termination_frame", float("nan"))
    if np.isfinite(frame):
        return f"{t['duration_s']:.2f} (terminated at frame {int(frame)})"
    return f"{t['duration_s']:.2f} (full)"


def _success_cell(a: BodyAnalysis) -> str:
    t = a.tracking
    if "success_rate" in t:
        phases = t.get("start_phases")
        return f"{t['success_rate']:.2f}" + (f" ({round(t['success_rate'] * phases)}/{phases})" if phases else "")
    return _fmt(t["success"], 0)


def _success_text(analyses: list[BodyAnalysis]) -> str:
    with_rate = [a for a in analyses if "success_rate" in a.tracking]
    if with_rate:
        phases = sorted({a.tracking["start_phases"] for a in with_rate if a.tracking.get("start_phases")})
        over = (
            f"over {phases[0]} start phases of the clip"
            if len(phases) == 1
            else f"over {phases[0]}–{phases[-1]} start phases of the clip"
            if phases
            else "over several start phases of the clip"
        )
        text = (
            f"**success** is the fraction of rollouts, {over}, that the body walked without terminating "
            "(in parentheses: successful / started)"
        )
        if len(with_rate) < len(analyses):
            text += "; for the bodies without it, 1 = this rollout ran its full length, 0 = it terminated"
        return text + "."
    return (
        "**success** is 1 when this rollout ran its full length without a termination (fall, contact or "
        "tracking failure), else 0."
    )


def _termination_text(analyses: list[BodyAnalysis]) -> str:
    pooled = [a for a in analyses if "phase_durations_s" in a.tracking]
    if pooled:
        longest = max(max(a.tracking["phase_durations_s"]) for a in pooled)
        stopped = [a for a in pooled if any(a.tracking["phase_terminated"])]
        if not stopped:
            return f"No rollout terminated: every body walked all its {longest:.2f} s rollouts."
        items = ", ".join(
            f"{a.name} {sum(a.tracking['phase_terminated'])} of {len(a.tracking['phase_terminated'])} (at "
            + ", ".join(f"{d:.2f}" for d, ended in zip(a.tracking["phase_durations_s"], a.tracking["phase_terminated"])
                        if ended)
            + " s)"
            for a in stopped
        )
        return (f"Rollouts that terminated before the end of the {longest:.2f} s: {items}. Their values cover "
                "only the frames up to the termination.")
    stopped = [a for a in analyses if np.isfinite(a.tracking.get("termination_frame", float("nan")))]
    longest = max(a.gait.frame_count / a.gait.fps for a in analyses)
    if not stopped:
        return f"No body terminated during the {longest:.2f} s rollout."
    items = ", ".join(f"{a.name} at {a.tracking['duration_s']:.2f} s" for a in stopped)
    head = f"{len(stopped)} of {len(analyses)} bodies terminated before the end of the {longest:.2f} s rollout"
    return f"{head}: {items}. Their metrics cover only the frames up to the termination."


def effort_header(analyses: list[BodyAnalysis]) -> dict:
    """``metrics.json`` → ``joint_effort``: whether any body has it, the threshold, and the note when not."""
    available = [a for a in analyses if a.effort and a.effort.get("available")]
    note = None
    if not available:
        notes = [a.effort["note"] for a in analyses if a.effort and a.effort.get("note")]
        note = notes[0] if notes else joint_effort_module.NO_LIMIT_NOTE
    return {
        "available": bool(available),
        "at_limit": joint_effort_module.AT_LIMIT,
        "bodies": [a.name for a in available],
        "note": note,
    }


_EFFORT_COLUMNS = ("hip", "knee", "ankle")


def _effort_cell(group: dict | None) -> str:
    if not group or not np.isfinite(group.get("frames_at_limit_fraction", np.nan)):
        return "–"
    return f"{100.0 * group['frames_at_limit_fraction']:.1f} % / {group['peak_torque_over_limit']:.2f}"


def _effort_lines(analyses: list[BodyAnalysis]) -> list[str]:
    header = effort_header(analyses)
    lines = ["## Joint effort", ""]
    if not header["available"]:
        return lines + [header["note"], ""]
    if any(a.gait.rollout_count > 1 for a in analyses):
        lines += ["From the rollout from clip time 0.", ""]
    lines += [
        f"Per cell: % of the body's live frames (before its first termination) in which some torque component "
        f"of the joint is at its limit (|τ_k| ≥ {header['at_limit']:g} · limit) / peak |τ_k| / limit; left and "
        "right merged (the larger of the two). **most at limit**: the actuated joint with the largest share of "
        "frames at the limit. **peak ‖τ‖/(M g L)**: the largest joint torque over body weight × leg length "
        "(hip height at rest).",
        "",
        "| body | live frames | " + " | ".join(_EFFORT_COLUMNS) + " | most at limit | peak ‖τ‖/(M g L) |",
        "|" + "---|" * (len(_EFFORT_COLUMNS) + 4),
    ]
    for a in analyses:
        e = a.effort
        if not e or not e.get("available"):
            lines.append(f"| {a.name} | – | " + " | ".join("–" for _ in _EFFORT_COLUMNS) + " | – | – |")
            continue
        joints = {n: j for n, j in e["joints"].items() if np.isfinite(j["frames_at_limit_fraction"])}
        most = max(joints, key=lambda n: joints[n]["frames_at_limit_fraction"]) if joints else None
        strongest = max(joints, key=lambda n: joints[n]["peak_torque_over_mgl"]) if joints else None
        most_cell = "–" if most is None else f"{most} {100.0 * joints[most]['frames_at_limit_fraction']:.1f} %"
        mgl_cell = "–" if strongest is None else f"{joints[strongest]['peak_torque_over_mgl']:.3f} ({strongest})"
        lines.append(
            f"| {a.name} | {e['live_frames']} | "
            + " | ".join(_effort_cell(e["groups"].get(g)) for g in _EFFORT_COLUMNS)
            + f" | {most_cell} | {mgl_cell} |"
        )
    missing = [a.name for a in analyses if not a.effort or not a.effort.get("available")]
    if missing:
        lines += ["", f"No torque limits or torques recorded for: {', '.join(missing)}."]
    return lines + [""]


def _small_lines(small: dict) -> list[str]:
    lines = ["### Small bodies against base", ""]
    if not small["bodies"]:
        return lines + [f"Not computed: {small['note']}.", ""]
    lines += [
        f"The same four numbers for the smallest bodies against {small['base']}, small body minus "
        f"{small['base']} (no pass/fail; in parentheses the direction: \"faster\" = the small body walks "
        "faster than it):",
        "",
    ]
    return lines + [f"- {row['text']}" for row in small["bodies"]] + [""]


def _tcell(t: dict, key: str, digits: int) -> str:
    """A tracking cell: mean ± sd over the start phases when the body has them, else the one value."""
    sd = t.get(f"{key}_sd", float("nan"))
    if np.isfinite(t.get(key, float("nan"))) and np.isfinite(sd):
        return f"{t[key]:.{digits}f} ± {sd:.{digits}f}"
    return _fmt(t[key], digits)


def _intro(analyses: list[BodyAnalysis], skip_seconds: float) -> str:
    phases = max((a.gait.rollout_count for a in analyses), default=1)
    text = (
        f"{len(analyses)} bodies. Gait cycles run from a left heel strike to the next; the first "
        f"{skip_seconds:g} s of each rollout and every frame after a termination are excluded. "
    )
    if phases > 1:
        text += (
            f"Each body was rolled out from {phases} start phases of the clip (clip time 0 and "
            f"{phases - 1} seeded random phases): the gait values are mean ± sd across the cycles (steps for "
            f"step length/width) of all {phases} rollouts, the tracking values mean ± sd across the rollouts "
            "(the MPJPE from clip time 0 beside them), the joint effort is the rollout from clip time 0's. "
        )
    else:
        text += "Values are mean ± sd across cycles (steps for step length/width). "
    return text + "Definitions: `docs/REPORT_FORMAT.md`."


def _mpjpe_text(analyses: list[BodyAnalysis]) -> str:
    if any("mpjpe_clip_time_0_mm" in a.tracking for a in analyses):
        phases = max(a.tracking.get("start_phases", 1) for a in analyses)
        return (
            f" **MPJPE** is the mean ± sd over the {phases} start-phase rollouts of each rollout's mean per-joint "
            "position error (the figure `evaluation.json` and the log line give); **MPJPE clip time 0** is the "
            "rollout from clip time 0 alone (the one the stage, preview and effort show). The other tracking "
            "columns are mean ± sd over the same rollouts."
        )
    return " **MPJPE**: this rollout's mean per-joint position error."


def markdown(title, analyses, ref_gait, ref_meta, comparison, skip_seconds, summary, small, mocap=None,
             sweep=None, shown=None) -> str:
    """``report.md``: ``comparison``, ``summary`` and ``small`` are the verdicts of
    :mod:`~shapeverse_warp.analysis.comparison` on ``analyses``; ``shown``: (words, names) of the bodies
    Figure 2 draws when it cannot draw them all (None: every body)."""
    clip_time_0 = any("mpjpe_clip_time_0_mm" in a.tracking for a in analyses)
    lines = [f"# {title}", ""]
    lines += [
        _intro(analyses, skip_seconds),
        "",
        _termination_text(analyses),
        "",
        "## Bodies and tracking",
        "",
        "**rollout [s]**: time simulated until the body terminated (frame / fps), or the full length"
        + (" (over its start-phase rollouts: the full length, or the shortest)" if clip_time_0 else "")
        + ". "
        + _success_text(analyses)
        + _mpjpe_text(analyses),
        "",
        "| body | preset | height [m] | mass [kg] | BMI [kg/m²] | θ | rollout [s] | success | MPJPE [mm] "
        + ("| MPJPE clip time 0 [mm] " if clip_time_0 else "")
        + "| root-rel. MPJPE [mm] "
        "| end-eff. err [mm] | COM err [mm] | mean Σ‖τ‖² [N²m²] | mean power [W] | energy [J] | CoT |",
        "|" + "---|" * (17 if clip_time_0 else 16),
    ]
    for a in analyses:
        m, t = a.meta, a.tracking
        lines.append(
            f"| {a.name} | {m.get('preset', '')} | {_fmt(m['height_m'], 3)} | {_fmt(m['mass_kg'], 1)} | "
            f"{_fmt(m['bmi'], 1)} | {_fmt(m['theta'], 2)} | {_duration_cell(a)} | {_success_cell(a)} | "
            f"{_tcell(t, 'mpjpe_mm', 1)} | "
            + (f"{_fmt(t.get('mpjpe_clip_time_0_mm'), 1)} | " if clip_time_0 else "")
            + f"{_tcell(t, 'mpjpe_root_relative_mm', 1)} | {_tcell(t, 'end_effector_error_mm', 1)} | "
            f"{_tcell(t, 'com_error_mm', 1)} | {_tcell(t, 'mean_torque_sq_n2m2', 0)} | "
            f"{_tcell(t, 'mean_power_w', 1)} | "
            f"{_tcell(t, 'energy_j', 1)} | {_tcell(t, 'cost_of_transport', 3)} |"
        )
    lines += ["", "## Gait parameters", ""]
    without = [a for a in analyses if not a.gait.cycle_count]
    if without:
        lines += [
            f"{len(without)} of {len(analyses)} bodies have no complete gait cycle"
            + (" (none has one)" if len(without) == len(analyses) else "")
            + "; the last column says why a row is empty.",
            "",
        ]
    lines.append("| body | BMI | " + " | ".join(c[0] for c in _GAIT_COLUMNS) + " | note |")
    lines.append("|" + "---|" * (len(_GAIT_COLUMNS) + 3))
    lines.append("| *normal adult* | – | " + " | ".join(_normal_cells()) + " | ranges and sources: "
                 "*Against normal adult walking* below; ↓ / ↑ below / above |")
    for a in analyses:
        note = "; ".join(gait_notes(a.gait))
        lines.append(
            f"| {a.name} | {_fmt(a.meta['bmi'], 1)} | " + " | ".join(_gait_cells(a.gait)) + f" | {note} |"
        )
    if ref_gait is not None:
        note = "; ".join(gait_notes(ref_gait))
        lines.append(
            f"| reference | {_fmt(ref_meta['bmi'], 1)} | " + " | ".join(_gait_cells(ref_gait)) + f" | {note} |"
        )
    if mocap is not None:
        note = "; ".join([_mocap_note(mocap)] + gait_notes(mocap["gait"]))
        lines.append(f"| *{MOCAP_WALK_LABEL}* | – | " + " | ".join(_gait_cells(mocap["gait"])) + f" | {note} |")
    sources = sorted({a.gait.contact_source for a in analyses})
    lines += [
        "",
        f'Gait events from: {", ".join(sources)} ("contact" = simulated foot contacts, "geometry" = foot '
        'capsules at the floor, "height" = foot joint heights).',
        "",
    ]
    lines += _norm_lines(analyses, ref_gait, mocap)
    lines += _effort_lines(analyses)
    lines += [
        "## Figures",
        "",
        f"![Figure 2: normalized root COM displacement and knee flexion over one gait cycle]({GAIT_FIGURE})",
        "",
        "Left: pelvis height minus its cycle mean, in % of the body's standing pelvis height. "
        "Right: left-knee "
        "flexion (0° = straight). Reference dashed; grey boxes: normal walking (loading-response peak "
        f"{_range_text(norms.NORMS['knee_loading_peak_deg'], 1.0)}° at "
        f"{norms.LOADING_RESPONSE_PCT[0]:g}–{norms.LOADING_RESPONSE_PCT[1]:g} % of the cycle, swing peak "
        f"{_range_text(norms.NORMS['knee_swing_peak_deg'], 1.0)}° at "
        f"{norms.SWING_PEAK_PCT[0]:g}–{norms.SWING_PEAK_PCT[1]:g} %; Perry & Burnfield 2010)."
        + (f" Curves: mean ± sd over the cycles{pooled_words(analyses)}." if pooled_words(analyses) else "")
        + ("" if sweep is None else f" BMI sweep: the curves of {', '.join(sweep['figure_bodies'])} (BMI "
           f"{sweep['low_bmi']:g} and {sweep['high_bmi']:g} of each sex); the other bodies' mean curves are in "
           "`metrics.json`.")
        + ("" if shown is None else f" The curves of {shown[0]}: {', '.join(shown[1])}; the other bodies' mean "
           "curves are in `metrics.json`."),
        "",
        f"![Step width and stance fraction vs BMI]({BMI_FIGURE})",
        "",
    ]
    if without:
        lines += [
            "Bodies without a complete gait cycle have no curve in Figure 2 (legend: \"no complete cycle\") and "
            "are marked × at the bottom of the BMI axes: " + ", ".join(a.name for a in without) + ".",
            "",
        ]
    if sweep is not None:
        from shapeverse_warp.analysis.bmi_sweep import markdown_section

        phases = max((a.gait.rollout_count for a in analyses), default=1)
        lines += markdown_section(sweep, phases)
        lines += [
            "## Literature directions (Browning & Kram 2007; MacLean et al. 2016)",
            "",
            "Judged within sex in the BMI sweep above (the highest-BMI body against the lowest would be a pair "
            "across sexes; `metrics.json` → `literature` still holds that comparison).",
            "",
        ]
        return "\n".join(lines)
    lines += [
        "## Literature directions (Browning & Kram 2007; MacLean et al. 2016)",
        "",
    ]
    if comparison and "high" in comparison[0]:
        lines.append(
            f"Computed by comparing the highest-BMI body ({comparison[0]['high']}) with {comparison[0]['low']}."
        )
        lines.append("")
    lines += [
        f"{summary['text']} Three verdicts: **holds by margin** (the acceptance margin — speed ≥ 5 % lower, "
        "step width ≥ 2 cm wider, stance ≥ 2 percentage points longer, knee loading-response peak flexion ≥ 3° "
        "lower — and the difference's 95 % interval wholly on the literature's side of zero), same sign inside "
        "the noise (the literature's sign, below the margin or with an interval reaching zero), does not hold "
        "(the opposite sign).",
        "",
    ]
    for item in comparison:
        lines.append(f"- {item['text']}")
    lines.append("")
    lines += _small_lines(small)
    return "\n".join(lines)
