"""The report's verdicts on a run's bodies: the highest-BMI body against the comparison body for each literature
direction (:func:`literature_comparison`, :func:`literature_summary`) and the same numbers for the smallest
bodies (:func:`small_bodies`). The rules (directions, margins, verdicts, intervals) are
:mod:`~shapeverse_warp.analysis.verdicts`'.
"""

from __future__ import annotations

import math

import numpy as np

from shapeverse_warp.analysis.body_analysis import BodyAnalysis
from shapeverse_warp.analysis.report_text import fmt_pm, gait_note
from shapeverse_warp.analysis.verdicts import (
    HOLDS_BY_MARGIN,
    LITERATURE_DIRECTIONS,
    LITERATURE_MARGINS,
    NOT_MEASURABLE,
    SAME_SIGN,
    difference_interval,
    verdict,
    verdict_markdown,
)
from shapeverse_warp.analysis.verdicts import margin_amount as _margin_amount
from shapeverse_warp.analysis.verdicts import margin_text as _margin_text
from shapeverse_warp.errors import AnalysisError

# key -> (word when high - low has the literature's sign, word for the opposite sign) for other bodies.
_DIRECTION_WORDS = {
    "slower": ("slower", "faster"),
    "wider_steps": ("wider", "narrower"),
    "longer_stance": ("longer", "shorter"),
    "less_knee_flexion_loading": ("less flexion", "more flexion"),
}



def choose_comparison(analyses: list[BodyAnalysis], base: str | None = None):
    """(high, low): the highest-BMI body and the body it is compared with.

    The comparison body is ``base`` when given, else a body whose preset is "base", else the lowest-BMI body;
    if that is the highest-BMI body itself, the lowest-BMI body. None when fewer than two bodies have a BMI.
    """
    with_bmi = [a for a in analyses if np.isfinite(a.meta.get("bmi", np.nan))]
    if len(with_bmi) < 2:
        return None
    high = max(with_bmi, key=lambda a: a.meta["bmi"])
    low = min(with_bmi, key=lambda a: a.meta["bmi"])
    chosen = None
    if base is not None:
        chosen = next((a for a in with_bmi if a.name == base), None)
        if chosen is None:
            raise AnalysisError(f"write_report: base body {base!r} not among {[a.name for a in analyses]}")
    else:
        chosen = next((a for a in with_bmi if str(a.meta.get("preset", "")).lower() == "base"), None)
    if chosen is None or chosen is high:
        chosen = low
    if chosen is high:
        return None
    return high, chosen


def literature_comparison(analyses: list[BodyAnalysis], base: str | None = None) -> list[dict]:
    """For each literature direction, the highest-BMI body against the comparison body
    (:func:`choose_comparison`): its verdict and the numbers.

    ``status`` is one of the three verdicts (:func:`~shapeverse_warp.analysis.verdicts.verdict`: "holds by
    margin", "same sign inside the noise", "does not hold") or "not measurable"; ``margin_status`` is the
    same. "holds by margin" needs the acceptance ``margin`` (``LITERATURE_MARGINS``: threshold, unit;
    ``margin_amount`` is the measured amount in that unit) and the difference's 95 % ``interval`` wholly on the
    literature's side of zero: Welch's interval of the two bodies' per-start-phase means when both were
    rolled out from several start phases (``interval_over`` "start phases"), else of their per-cycle values
    ("cycles"). ``holds_by_margin`` (bool) says whether it is the first; the speed item has the
    ``relative_difference`` (high - low) / low.
    """
    pair = choose_comparison(analyses, base)
    out = []
    for key, param, sign, statement, unit, scale, digits in LITERATURE_DIRECTIONS:
        threshold, m_unit, _, _, word = LITERATURE_MARGINS[key]
        item = {
            "key": key,
            "statement": statement,
            "parameter": param,
            "unit": unit,
            "margin": {"threshold": threshold, "unit": m_unit, "text": f"≥ {threshold:g} {m_unit} {word}"},
            "holds_by_margin": False,
            "margin_status": NOT_MEASURABLE,
        }
        if pair is None:
            item.update(
                status=NOT_MEASURABLE,
                text=f"{statement}: {NOT_MEASURABLE} (fewer than two bodies with different BMI).",
            )
            out.append(item)
            continue
        high, low = pair
        if high.meta["bmi"] <= low.meta["bmi"]:
            item.update(status=NOT_MEASURABLE, text=f"{statement}: {NOT_MEASURABLE} (the bodies have the same BMI).")
            out.append(item)
            continue
        hs, ls = high.gait.summary.get(param, {}), low.gait.summary.get(param, {})
        h_mean, l_mean = hs.get("mean", float("nan")), ls.get("mean", float("nan"))
        desc_h, desc_l = (
            f"{a.name} (BMI {a.meta['bmi']:.1f}): {fmt_pm(a.gait.summary, param, digits, scale)} {unit}"
            for a in (high, low)
        )
        item.update(
            high=high.name,
            low=low.name,
            high_value=h_mean,
            low_value=l_mean,
            high_sd=hs.get("sd"),
            low_sd=ls.get("sd"),
        )
        if not (np.isfinite(h_mean) and np.isfinite(l_mean)):
            why = [
                f"{a.name}: {gait_note(a.gait, param) or 'no value'}"
                for a, m in ((high, h_mean), (low, l_mean))
                if not np.isfinite(m)
            ]
            item.update(
                status=NOT_MEASURABLE,
                difference=float("nan"),
                reasons=why,
                text=f"{statement}: {NOT_MEASURABLE} ({desc_h}; {desc_l}; {'; '.join(why)}).",
            )
            out.append(item)
            continue
        diff = h_mean - l_mean
        sds = [s for s in (hs.get("sd"), ls.get("sd")) if s is not None and np.isfinite(s)]
        note = ""
        if sds:
            pooled = math.sqrt(sum(s * s for s in sds) / len(sds))
            item["pooled_sd"] = pooled
            if abs(diff) <= pooled:
                note = f"; the difference is within the cycle-to-cycle sd ({pooled * scale:.{digits}f} {unit})"
        over, (h_values, l_values) = _difference_samples(high, low, param)
        spread = difference_interval(h_values, l_values)
        interval = (spread["low"], spread["high"])
        amount = _margin_amount(key, h_mean, l_mean)
        status = verdict(key, sign, amount, interval)
        if key == "slower":
            item["relative_difference"] = diff / l_mean if l_mean != 0 else float("nan")
        ci = ("no interval" if not np.isfinite(spread["low"]) else
              f"95 % interval over {over} [{spread['low'] * scale:+.{digits}f}, {spread['high'] * scale:+.{digits}f}]"
              f" {unit}")
        item.update(
            status=status,
            difference=diff,
            difference_sd=spread["sd"],
            interval=list(interval),
            interval_over=over,
            margin_amount=amount,
            holds_by_margin=status == HOLDS_BY_MARGIN,
            margin_status=status,
            text=f"{statement}: {verdict_markdown(status)} — {desc_h} vs {desc_l}; difference "
            f"{diff * scale:+.{digits}f} {unit}{note}; {ci}; margin {_margin_text(key, amount)}.",
        )
        out.append(item)
    return out


def _difference_samples(high: BodyAnalysis, low: BodyAnalysis, param: str) -> tuple[str, tuple]:
    """("start phases", (per-phase means of high, of low)) when both bodies have several start-phase
    rollouts, else ("cycles", (per-cycle values of high, of low)): the samples of the difference's interval."""
    if high.phase_gaits and low.phase_gaits:
        return "start phases", tuple(np.array([g.mean(param) for g in a.phase_gaits]) for a in (high, low))
    return "cycles", tuple(np.asarray(a.gait.per_cycle.get(param, []), dtype=np.float64) for a in (high, low))


def literature_summary(comparison: list[dict]) -> dict:
    """How many literature directions hold by margin: ``{held_by_margin, held, same_sign, directions, high, low,
    text}``; ``held`` counts the directions with the literature's sign (by margin or inside the noise),
    ``same_sign`` those inside the noise."""
    k = sum(bool(item.get("holds_by_margin")) for item in comparison)
    same = sum(item.get("status") == SAME_SIGN for item in comparison)
    held = k + same
    high = next((item["high"] for item in comparison if "high" in item), None)
    low = next((item["low"] for item in comparison if "low" in item), None)
    who = f"{high} vs {low}" if high is not None else NOT_MEASURABLE
    return {
        "held_by_margin": k,
        "held": held,
        "same_sign": same,
        "directions": len(comparison),
        "high": high,
        "low": low,
        "text": f"{k} of {len(comparison)} directions hold by margin, {same} same sign inside the noise "
        f"(heaviest vs base: {who}).",
    }


def small_bodies(analyses: list[BodyAnalysis], base: str | None = None) -> dict:
    """The literature numbers of the smallest bodies against the comparison body (no pass/fail).

    The smallest bodies are, among the bodies other than the comparison body and the highest-BMI body
    (:func:`choose_comparison`) that are lighter-built (lower BMI) or shorter than the comparison body, the
    one with the lowest BMI and the one with the lowest standing height (one body when the same).

    Returns:
        ``{"base": name | None, "bodies": [{"body", "why": [..], "bmi", "height_m", "items": [{key,
        parameter, unit, body_value, base_value, difference, margin_amount, margin_unit, direction,
        [relative_difference]}], "text"}], "note": str | None}``. ``direction`` is the literature's word
        ("slower", "wider", "longer", "less flexion") when the difference has the sign the literature gives
        for heavier walkers, the opposite word otherwise, "same" for 0 and "not measurable" without values.
    """
    pair = choose_comparison(analyses, base)
    if pair is None:
        return {"base": None, "bodies": [], "note": "no comparison body (fewer than two bodies with a BMI)"}
    high, low = pair
    lb, lh = low.meta["bmi"], low.meta.get("height_m", float("nan"))
    smaller = [
        a
        for a in analyses
        if a is not high and a is not low and np.isfinite(a.meta.get("bmi", np.nan))
        and (a.meta["bmi"] < lb or a.meta.get("height_m", np.inf) < lh)
    ]
    if not smaller:
        return {"base": low.name, "bodies": [], "note": f"no body has a lower BMI or height than {low.name}"}
    picks: dict[str, list[str]] = {}
    for why, key in (("lowest BMI", "bmi"), ("smallest height", "height_m")):
        values = [a for a in smaller if np.isfinite(a.meta.get(key, np.nan))]
        if values:
            picks.setdefault(min(values, key=lambda a: a.meta[key]).name, []).append(why)
    rows = []
    for a in analyses:
        if a.name not in picks:
            continue
        items, parts = [], []
        for key, param, sign, _, unit, scale, digits in LITERATURE_DIRECTIONS:
            _, m_unit, _, short, _ = LITERATURE_MARGINS[key]
            b_mean = a.gait.summary.get(param, {}).get("mean", float("nan"))
            l_mean = low.gait.summary.get(param, {}).get("mean", float("nan"))
            item = {"key": key, "parameter": param, "unit": unit, "body_value": b_mean, "base_value": l_mean,
                    "margin_unit": m_unit}
            label = param.replace("_deg", "").replace("_", " ")
            if np.isfinite(b_mean) and np.isfinite(l_mean):
                diff = b_mean - l_mean
                amount = _margin_amount(key, b_mean, l_mean)
                words = _DIRECTION_WORDS[key]
                direction = "same" if diff == 0 else words[0] if diff * sign > 0 else words[1]
                item.update(difference=diff, margin_amount=amount, direction=direction)
                if key == "slower":
                    item["relative_difference"] = diff / l_mean if l_mean != 0 else float("nan")
                    parts.append(f"{label} {diff * scale:+.{digits}f} {unit} ({amount:+.1f} %, {direction})")
                else:
                    gap = "" if short == "°" else " "
                    parts.append(f"{label} {amount:+.1f}{gap}{short} ({direction})")
            else:
                item.update(difference=float("nan"), margin_amount=float("nan"), direction=NOT_MEASURABLE)
                parts.append(f"{label} {NOT_MEASURABLE}")
            items.append(item)
        head = (f"{a.name} (BMI {a.meta['bmi']:.1f}, {a.meta.get('height_m', float('nan')):.2f} m; "
                f"{', '.join(picks[a.name])}) vs {low.name}")
        rows.append({"body": a.name, "why": picks[a.name], "bmi": a.meta["bmi"], "height_m": a.meta.get("height_m"),
                     "items": items, "text": f"{head}: " + "; ".join(parts) + "."})
    return {"base": low.name, "bodies": rows, "note": None}

