"""The BMI sweep within sex (``export.body_set=bmi_sweep``, :mod:`shapeverse_warp.body.sets`): how each gait
metric changes with BMI at one stature per sex, and the literature directions judged on BMI 40 against BMI
19 of the same sex and height.

Per body and start phase, a metric's value is that rollout's mean over its gait cycles (steps for step width;
:func:`~shapeverse_warp.analysis.gait.analyze_gait` with the one contact rule ``foot_contact.CONTACT_RULE``); a body's
value is the mean of its per-phase values, its sd their sd (ddof = 1). Per sex and metric:

* **slope per 10 BMI**: ordinary least squares of the per-phase values of all the sex's bodies (6 BMI × 9 start
  phases = 54 points when every rollout has cycles) on the body's BMI, × 10, with the 95 % t-interval
  (n − 2 degrees of freedom; :func:`~shapeverse_warp.analysis.verdicts.ols_slope`);
* **BMI 40 − BMI 19**: the difference of the two bodies' values, with its sd sqrt(s₄₀²/n₄₀ + s₁₉²/n₁₉)
  (:func:`~shapeverse_warp.analysis.verdicts.difference_interval`).

Metrics (:data:`SWEEP_METRICS`): speed, speed as a Froude number v / sqrt(g L) (L: hip-joint height at rest,
:func:`~shapeverse_warp.body.strength.leg_length`), step width, step width minus the body's own retargeted
reference's (the ``reference_pos`` the rollout recorded, analysed by the same rule), step width ÷ hip-joint
width (the lateral distance of the two hip joints at rest), stance, double support, knee loading-response
peak, cadence.

Literature directions (:data:`~shapeverse_warp.analysis.verdicts.LITERATURE_DIRECTIONS`): per sex, BMI 40
against BMI 19, in three states (:func:`~shapeverse_warp.analysis.verdicts.verdict`): "holds by margin" needs
the acceptance margin and the slope's interval wholly on the literature's side of zero.
"""

from __future__ import annotations

import math

import numpy as np

from shapeverse_warp.analysis._common import GRAVITY
from shapeverse_warp.analysis.verdicts import (
    HOLDS_BY_MARGIN,
    LITERATURE_DIRECTIONS,
    LITERATURE_MARGINS,
    NOT_MEASURABLE,
    difference_interval,
    margin_amount,
    margin_text,
    ols_slope,
    verdict,
    verdict_markdown,
)
from shapeverse_warp.body.sets import SWEEP_HIGH_BMI, SWEEP_LOW_BMI

PER_BMI = 10.0
"""Slopes are given per this many BMI units."""

BMI_MATCH = 0.5
"""A body stands for a sweep BMI value when its own BMI is within this of it [kg/m²]."""

KNEE_CURVE_FACTOR = 3.0
"""Figure 2's acceptance: the BMI-19 and BMI-40 knee loading peaks differ by more than this many within-body
sds (cycle-to-cycle)."""


def _gait_value(param):
    return lambda gait, meta, own: gait.mean(param)


def _froude(gait, meta, own):
    leg = meta.get("leg_length_m", float("nan"))
    return gait.mean("speed") / math.sqrt(GRAVITY * leg) if leg and leg > 0 else float("nan")


def _width_vs_own(gait, meta, own):
    return gait.mean("step_width") - own if own is not None and np.isfinite(own) else float("nan")


def _width_over_hips(gait, meta, own):
    hips = meta.get("hip_joint_width_m", float("nan"))
    return gait.mean("step_width") / hips if hips and hips > 0 else float("nan")


# (key, label, unit, scale, digits, value(per-phase GaitResult, body meta, own reference step width [m]))
SWEEP_METRICS = (
    ("speed", "speed", "m/s", 1.0, 3, _gait_value("speed")),
    ("froude", "speed as Froude number v/√(gL)", "1", 1.0, 3, _froude),
    ("step_width", "step width", "cm", 100.0, 1, _gait_value("step_width")),
    ("step_width_minus_own_reference", "step width − own reference's", "cm", 100.0, 1, _width_vs_own),
    ("step_width_over_hip_width", "step width ÷ hip-joint width", "1", 1.0, 3, _width_over_hips),
    ("stance_fraction", "stance", "% cycle", 100.0, 1, _gait_value("stance_fraction")),
    ("double_support_fraction", "double support", "% cycle", 100.0, 1, _gait_value("double_support_fraction")),
    ("knee_loading_peak_deg", "knee loading-response peak", "°", 1.0, 1, _gait_value("knee_loading_peak_deg")),
    ("cadence", "cadence", "steps/min", 1.0, 1, _gait_value("cadence")),
)
"""The sweep's metrics, in the units report.md prints (value × scale)."""


def _phase_values(analysis, fn) -> np.ndarray:
    gaits = analysis.phase_gaits or [analysis.gait]
    own = analysis.own_reference.mean("step_width") if analysis.own_reference is not None else None
    return np.array([fn(g, analysis.meta, own) for g in gaits], dtype=np.float64)


def _nearest(bodies: list, bmi: float):
    best = min(bodies, key=lambda a: abs(a.meta["bmi"] - bmi), default=None)
    return best if best is not None and abs(best.meta["bmi"] - bmi) <= BMI_MATCH else None


def _summary(values: np.ndarray) -> dict:
    finite = values[np.isfinite(values)]
    return {"mean": float(finite.mean()) if finite.size else float("nan"),
            "sd": float(finite.std(ddof=1)) if finite.size > 1 else float("nan"), "n": int(finite.size),
            "per_phase": [float(v) for v in values]}


def sweep_sex(analyses: list, sex: str) -> dict:
    """The sweep of one sex: its bodies (rising BMI), each metric's slope and BMI-40 − BMI-19 difference, and
    the four literature directions with their verdicts (module docstring)."""
    bodies = sorted([a for a in analyses if a.meta.get("gender") == sex and np.isfinite(a.meta.get("bmi", np.nan))],
                    key=lambda a: a.meta["bmi"])
    low, high = _nearest(bodies, SWEEP_LOW_BMI), _nearest(bodies, SWEEP_HIGH_BMI)
    rows = [{"body": a.name, "bmi": float(a.meta["bmi"]), "height_m": float(a.meta.get("height_m", np.nan)),
             "success_rate": a.tracking.get("success_rate", a.tracking.get("success")),
             "own_reference_step_width_m": (a.own_reference.mean("step_width") if a.own_reference is not None
                                            else float("nan")),
             "metrics": {key: _summary(_phase_values(a, fn)) for key, *_, fn in SWEEP_METRICS}} for a in bodies]
    metrics = {}
    for key, label, unit, scale, digits, fn in SWEEP_METRICS:
        xs = np.concatenate([np.full(len(r["metrics"][key]["per_phase"]), r["bmi"]) for r in rows]) if rows else []
        ys = np.concatenate([r["metrics"][key]["per_phase"] for r in rows]) if rows else []
        fit = ols_slope(xs, ys)
        item = {"label": label, "unit": unit, "scale": scale, "digits": digits,
                "slope_per_10_bmi": PER_BMI * fit["slope"], "slope_low": PER_BMI * fit["low"],
                "slope_high": PER_BMI * fit["high"], "slope_se": PER_BMI * fit["se"], "n": fit["n"], "df": fit["df"]}
        if low is not None and high is not None:
            diff = difference_interval(_phase_values(high, fn), _phase_values(low, fn))
            item.update(difference=diff["difference"], difference_sd=diff["sd"], low_value=diff["mean_low"],
                        high_value=diff["mean_high"], low_sd=diff["sd_low"], high_sd=diff["sd_high"])
        metrics[key] = item
    directions = []
    for key, param, sign, statement, unit, scale, digits in LITERATURE_DIRECTIONS:
        m = metrics[param]
        item = {"key": key, "statement": statement, "parameter": param, "sign": sign,
                "margin": {"threshold": LITERATURE_MARGINS[key][0], "unit": LITERATURE_MARGINS[key][1]},
                "low": None if low is None else low.name, "high": None if high is None else high.name}
        if low is None or high is None or not (np.isfinite(m.get("low_value", np.nan))
                                               and np.isfinite(m.get("high_value", np.nan))):
            item.update(status=NOT_MEASURABLE, holds_by_margin=False,
                        text=f"{statement}: {NOT_MEASURABLE} (no BMI-{SWEEP_LOW_BMI:g} and BMI-{SWEEP_HIGH_BMI:g} "
                        f"{sex} bodies with values)")
            directions.append(item)
            continue
        amount = margin_amount(key, m["high_value"], m["low_value"])
        interval = (m["slope_low"], m["slope_high"])
        status = verdict(key, sign, amount, interval)
        item.update(difference=m["difference"], difference_sd=m["difference_sd"], margin_amount=amount,
                    slope_per_10_bmi=m["slope_per_10_bmi"], slope_low=m["slope_low"], slope_high=m["slope_high"],
                    status=status, holds_by_margin=status == HOLDS_BY_MARGIN,
                    text=(f"{statement}: {verdict_markdown(status)} — {high.name} vs {low.name}: "
                          f"{_pm(m['difference'], m['difference_sd'], scale, digits)} {unit} "
                          f"({margin_text(key, amount)}); slope {_ci(m, scale, digits)} {unit} per {PER_BMI:g} BMI"))
        directions.append(item)
    knee = None
    if low is not None and high is not None:
        lo_s, hi_s = low.gait.summary["knee_loading_peak_deg"], high.gait.summary["knee_loading_peak_deg"]
        sds = [s for s in (lo_s.get("sd"), hi_s.get("sd")) if s is not None and np.isfinite(s)]
        within = math.sqrt(sum(s * s for s in sds) / len(sds)) if sds else float("nan")
        gap = hi_s.get("mean", np.nan) - lo_s.get("mean", np.nan)
        knee = {"low": low.name, "high": high.name, "difference_deg": gap, "within_body_sd_deg": within,
                "ratio": abs(gap) / within if within and np.isfinite(within) and within > 0 else float("nan"),
                "factor": KNEE_CURVE_FACTOR}
    held = sum(bool(d.get("holds_by_margin")) for d in directions)
    return {"sex": sex, "height_m": float(np.mean([r["height_m"] for r in rows])) if rows else float("nan"),
            "bodies": rows, "low": None if low is None else low.name, "high": None if high is None else high.name,
            "metrics": metrics, "directions": directions, "knee_curves": knee, "held_by_margin": held,
            "text": f"{held} of {len(directions)} directions hold by margin"}


def bmi_sweep(analyses: list) -> dict:
    """The sweep of every sex present (female, then male): ``{"sexes": {sex: sweep_sex(...)}, "figure_bodies":
    [names], "summary": {sex: text}}``; ``figure_bodies``: the BMI-19 and BMI-40 bodies of each sex, the
    curves of the sweep's Figure 2."""
    sexes = [s for s in ("female", "male", "neutral") if any(a.meta.get("gender") == s for a in analyses)]
    out = {sex: sweep_sex(analyses, sex) for sex in sexes}
    figure = [name for sex in sexes for name in (out[sex]["low"], out[sex]["high"]) if name is not None]
    return {"sexes": out, "figure_bodies": figure, "low_bmi": SWEEP_LOW_BMI, "high_bmi": SWEEP_HIGH_BMI,
            "per_bmi": PER_BMI, "summary": {sex: out[sex]["text"] for sex in sexes}}


def _num(value, scale, digits) -> str:
    return "–" if value is None or not np.isfinite(value) else f"{value * scale:+.{digits}f}"


def _pm(value, sd, scale, digits) -> str:
    if value is None or not np.isfinite(value):
        return "–"
    if sd is not None and np.isfinite(sd) and 0.0 < abs(sd * scale) < 0.5 * 10.0**-digits:
        digits += 1  # an sd that would print as 0: one more digit for both
    spread = f" ± {sd * scale:.{digits}f}" if sd is not None and np.isfinite(sd) else ""
    return f"{value * scale:+.{digits}f}" + spread


def _ci(m: dict, scale: float, digits: int) -> str:
    slope = m.get("slope_per_10_bmi")
    if slope is None or not np.isfinite(slope):
        return "–"
    d = digits + 1
    lo, hi = m.get("slope_low"), m.get("slope_high")
    ci = f" [{lo * scale:+.{d}f}, {hi * scale:+.{d}f}]" if lo is not None and np.isfinite(lo) else ""
    return f"{slope * scale:+.{d}f}{ci}"


def _cell(summary: dict, scale, digits) -> str:
    if not np.isfinite(summary["mean"]):
        return "–"
    sd = summary["sd"]
    return f"{summary['mean'] * scale:.{digits}f}" + (f" ± {sd * scale:.{digits}f}" if np.isfinite(sd) else "")


def markdown_section(sweep: dict, phases: int) -> list[str]:
    """The report's "BMI sweep within sex" section (lines)."""
    lo, hi = f"{sweep['low_bmi']:g}", f"{sweep['high_bmi']:g}"
    lines = [
        "## BMI sweep within sex",
        "",
        f"Each sex at one stature, BMI swept; every body rolled out from {phases} start phases. A body's value is "
        "the mean ± sd over its start phases of each rollout's mean over its cycles; **slope per 10 BMI**: least "
        "squares over the per-phase values of all the sex's bodies, with its 95 % t-interval; "
        f"**BMI {hi} − {lo}**: the difference of the two bodies' values ± its sd (sqrt(s₁²/n₁ + s₂²/n₂)). Contacts "
        "for stance and double support by the one rule for rollouts and clips (foot capsules at the floor, "
        "`docs/REPORT_FORMAT.md`). Froude number: v/√(gL), L the hip-joint height at rest; own reference: the "
        "body's retargeted clip as the rollout recorded it; hip-joint width: the lateral distance of the hip "
        "joints at rest.",
        "",
    ]
    for sex, s in sweep["sexes"].items():
        rows = s["bodies"]
        lines += [f"### {sex.capitalize()}, {s['height_m']:.2f} m", ""]
        lines.append("| metric | " + " | ".join(f"{r['body']} (BMI {r['bmi']:.1f})" for r in rows)
                     + f" | slope per 10 BMI [95 % CI] | BMI {hi} − {lo} |")
        lines.append("|" + "---|" * (len(rows) + 3))
        success = " | ".join("–" if r["success_rate"] is None else f"{r['success_rate']:.2f}" for r in rows)
        lines.append(f"| success | {success} | | |")
        for key, label, unit, scale, digits, _ in SWEEP_METRICS:
            m = s["metrics"][key]
            cells = " | ".join(_cell(r["metrics"][key], scale, digits) for r in rows)
            lines.append(f"| {label} [{unit}] | {cells} | {_ci(m, scale, digits)} | "
                         f"{_pm(m.get('difference'), m.get('difference_sd'), scale, digits)} |")
        lines.append("")
    lines += [
        f"### Literature directions within sex (BMI {hi} against BMI {lo}, same sex and height)",
        "",
        "Three verdicts: **holds by margin** (the acceptance margin — speed ≥ 5 % lower, step width ≥ 2 cm "
        "wider, stance ≥ 2 points longer, knee loading peak ≥ 3° lower — and the slope's 95 % interval wholly on "
        "the literature's side of zero), same sign inside the noise (the literature's sign, below the margin or "
        "with an interval reaching zero), does not hold (the opposite sign).",
        "",
        f"| sex | direction | BMI {hi} − {lo} (margin) | slope per 10 BMI [95 % CI] | verdict |",
        "|---|---|---|---|---|",
    ]
    for sex, s in sweep["sexes"].items():
        for d in s["directions"]:
            key, param = d["key"], d["parameter"]
            m = s["metrics"][param]
            scale, digits, unit = m["scale"], m["digits"], m["unit"]
            amount = d.get("margin_amount")
            diff = (f"{_pm(d.get('difference'), d.get('difference_sd'), scale, digits)} {unit}"
                    + ("" if amount is None else f" ({margin_text(key, amount)})"))
            lines.append(f"| {sex} | {d['statement']} | {diff} | {_ci(m, scale, digits)} {unit} | "
                         f"{verdict_markdown(d['status'])} |")
    lines.append("")
    for sex, s in sweep["sexes"].items():
        lines.append(f"- {sex}: {s['text']}.")
    lines.append("")
    for sex, s in sweep["sexes"].items():
        k = s["knee_curves"]
        if k is not None and np.isfinite(k["ratio"]):
            lines.append(
                f"- Figure 2, {sex}: knee loading peak {k['high']} − {k['low']} {k['difference_deg']:+.1f}° "
                "(pooled cycles) against a "
                f"within-body (cycle-to-cycle) sd of {k['within_body_sd_deg']:.1f}°: {k['ratio']:.1f}× "
                f"({'more' if k['ratio'] > k['factor'] else 'not more'} than {k['factor']:g}×; "
                f"{'lower, the literature' if k['difference_deg'] < 0 else 'not lower, against the literature'}'s "
                "direction).")
    lines.append("")
    return lines


__all__ = ["BMI_MATCH", "KNEE_CURVE_FACTOR", "PER_BMI", "SWEEP_METRICS", "bmi_sweep", "markdown_section",
           "sweep_sex"]
