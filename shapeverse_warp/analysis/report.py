"""The biomechanics report of a run: ``report.md``, ``metrics.json`` and the two PNG figures.

:func:`write_report` analyses every body (tracking metrics, gait), the reference clip, plots Figure 2 and
step width / stance fraction against BMI, and states for each literature direction (Browning & Kram 2007;
MacLean et al. 2016) whether it holds in this run, and whether by the project's margin, computed from the
numbers; the same numbers for the smallest bodies; and, when the rollout records torque limits, how often
each joint's torque sits at its limit (:mod:`shapeverse_warp.analysis.effort`). The layout is documented in
``docs/REPORT_FORMAT.md``.

The work is in rooms: the analysis of each body (:mod:`~shapeverse_warp.analysis.body_analysis`), the verdicts
(:mod:`~shapeverse_warp.analysis.comparison`, by the rules of :mod:`~shapeverse_warp.analysis.verdicts`) and the
text (:mod:`~shapeverse_warp.analysis.report_text`); this module puts them together and writes the files.
"""

from __future__ import annotations

import json
import logging
import math
from pathlib import Path

import numpy as np

from shapeverse_warp.analysis import norms
from shapeverse_warp.analysis.body_analysis import (
    analyze_run,
    comparison_gait,
    entries,
    reference_body,
)
from shapeverse_warp.analysis.comparison import literature_comparison, literature_summary, small_bodies
from shapeverse_warp.analysis.gait import GaitResult
from shapeverse_warp.analysis.plots import plot_gait_cycle, plot_vs_bmi
from shapeverse_warp.analysis.reference_walk import MOCAP_WALK, MOCAP_WALK_LABEL
from shapeverse_warp.analysis.report_text import (
    BMI_FIGURE,
    GAIT_FIGURE,
    METRICS_FILE,
    REPORT_FILE,
    effort_header,
    gait_notes,
    markdown,
    outside_norms,
    pooled_words,
)
from shapeverse_warp.analysis.verdicts import (  # noqa: F401 (the report's verdicts, importable from here)
    DOES_NOT_HOLD,
    HOLDS_BY_MARGIN,
    NOT_MEASURABLE,
    SAME_SIGN,
)
from shapeverse_warp.atomic import atomic_write_text
from shapeverse_warp.body.sets import SHOWN_BODIES, spanning_subset, subset_words
from shapeverse_warp.errors import AnalysisError
from shapeverse_warp.io.rollout import Rollout
from shapeverse_warp.progress import heartbeat

log = logging.getLogger("shapeverse_warp")


def _gait_row(gait: GaitResult) -> dict:
    s = gait.summary
    return {
        "cycles": gait.cycle_count,
        "contact_source": gait.contact_source,
        "no_cycle_reason": gait.no_cycle_reason(),
        "notes": gait_notes(gait),
        **{f"{k}": s[k]["mean"] for k in s},
        **{f"{k}_sd": s[k]["sd"] for k in s},
    }


def _jsonable(value):
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return _jsonable(value.tolist())
    if isinstance(value, (np.floating, float)):
        return float(value) if math.isfinite(value) else None
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, (np.bool_,)):
        return bool(value)
    return value


def _mean_curve(curves: np.ndarray):
    return curves.mean(axis=0) if curves.shape[0] else None


def write_report(
    run_dir,
    rollouts,
    reference_rollout: Rollout | None = None,
    metadata: dict | None = None,
    base: str | None = None,
    skip_seconds: float = 0.0,
    title: str | None = None,
    start_phases=None,
    comparison_walk=MOCAP_WALK,
    body_set: str | None = None,
    progress: bool = False,
    shown_bodies: int = SHOWN_BODIES,
    **gait_options,
) -> Path:
    """Write ``report.md``, ``metrics.json``, ``gait_cycle.png`` and ``gait_vs_bmi.png`` in ``run_dir``
    (``progress``: a bar over the bodies analysed and a log line per figure).

    Args:
        run_dir: output folder (created).
        rollouts: one Rollout (each of its N characters is a body, named by ``bodies.names``) or a dict
            name -> Rollout (a Rollout with N > 1 characters gives bodies "name/body_name").
        reference_rollout: the retargeted reference clip (its first character is analysed); by default the
            ``reference_pos`` of the body whose preset is "base" (else the first body), when present.
        metadata: optional name -> {"height_m"/"height", "mass_kg"/"mass", "bmi", "theta", "preset", ...}
            overriding what is computed from the bodies; key "reference" for the reference.
        base: name of the body the highest-BMI body is compared with (default: preset "base", else the
            lowest-BMI body).
        skip_seconds: settling period excluded from gait cycles [s].
        title: report title (default: "Biomechanics report: <clip>").
        start_phases: the start phases [fraction of the clip] when ``rollouts`` is one Rollout of every body
            from each of them (character i = phase i div B, body i mod B; :func:`analyze_run`): gait and
            tracking are then over all of a body's rollouts, and the MPJPE of the first (clip time 0) is
            reported beside their mean.
        comparison_walk: a clip (embedded name or file) whose own gait, retargeted now to the reference's body
            (the body whose preset is "base", else the first; or ``reference_rollout``'s) and sampled at the
            reference's rate, is the "mocap adult walk" row and column beside the reference clip
            (:func:`comparison_gait`); default the embedded CMU walk ``walk_mocap``; None: none.
        body_set: the evaluation's named body set (``export.body_set``); "bmi_sweep" adds the sweep's section
            (:mod:`~shapeverse_warp.analysis.bmi_sweep`: slopes per 10 BMI, BMI 40 − 19, the literature
            directions judged within sex) to report.md and ``bmi_sweep`` to metrics.json, in place of the
            highest-BMI-against-base directions (a pair across sexes), and Figure 2 shows the BMI-19 and BMI-40
            bodies of each sex.
        shown_bodies: Figure 2 draws at most this many bodies (0: every body): for a larger set (and no
            ``body_set`` of its own choice) those that span it (:func:`~shapeverse_warp.body.sets.spanning_subset`),
            named in the figure's title and caption and in ``metrics.json`` → ``gait_cycle_bodies``.
        **gait_options: forwarded to :func:`~shapeverse_warp.analysis.gait.analyze_gait`.

    Returns:
        Path of ``report.md``.
    """
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    analyses, ref_gait, ref_meta = analyze_run(rollouts, reference_rollout, metadata, skip_seconds, start_phases,
                                               progress=progress, **gait_options)
    mocap = None
    if comparison_walk is not None:
        if progress:
            log.info("report: the comparison walk %s, retargeted to the reference's body", comparison_walk)
        with heartbeat("report: the comparison walk", disable=not progress):
            mocap = comparison_gait(comparison_walk,
                                    reference_body(rollouts, reference_rollout, analyses, start_phases),
                                    ref_gait, **gait_options)
    comparison = literature_comparison(analyses, base)
    summary = literature_summary(comparison)
    small = small_bodies(analyses, base)
    clip = entries(rollouts)[0][1].clip_name
    sweep = None
    if body_set == "bmi_sweep":
        from shapeverse_warp.analysis.bmi_sweep import bmi_sweep

        sweep = bmi_sweep(analyses)
    elif body_set is not None:
        raise AnalysisError(f"write_report: body_set {body_set!r} has no report section (known: bmi_sweep)")

    if progress:
        log.info("report: drawing %s and %s", GAIT_FIGURE, BMI_FIGURE)
    shown = None
    if sweep is None:
        figure_bodies, shown = figure_subset(analyses, shown_bodies)
        figure_what = "one gait cycle per body" if shown is None else f"one gait cycle of {shown}"
    else:
        figure_bodies = [a for a in analyses if a.name in sweep["figure_bodies"]]
        figure_what = f"BMI {sweep['low_bmi']:g} and BMI {sweep['high_bmi']:g} of each sex"
    with heartbeat("report: drawing the figures", disable=not progress):
        plot_gait_cycle(
            run_dir / GAIT_FIGURE,
            {a.name: a.gait for a in figure_bodies},
            ref_gait,
            title=f"{clip}: {figure_what} (mean ± sd over cycles{pooled_words(analyses)})",
        )
        bmi_rows = [{"name": a.name, "bmi": a.meta["bmi"], **_bmi_values(a.gait)} for a in analyses]
        ref_row = None if ref_gait is None else {"name": "reference", "bmi": ref_meta["bmi"], **_bmi_values(ref_gait)}
        plot_vs_bmi(run_dir / BMI_FIGURE, bmi_rows, ref_row)

    metrics = {
        "clip": clip,
        "skip_seconds": skip_seconds,
        "bodies": {
            a.name: {
                "meta": a.meta,
                "tracking": a.tracking,
                "gait": _gait_row(a.gait),
                "gait_summary": a.gait.summary,
                "norm_status": norms.status_of(a.gait.summary),
                "mean_knee_curve_deg": _mean_curve(a.gait.knee_curves),
                "mean_root_curve": _mean_curve(a.gait.root_curves),
                "mean_com_curve": _mean_curve(a.gait.com_curves),
                "joint_effort": a.effort,
            }
            for a in analyses
        },
        "joint_effort": effort_header(analyses),
        "reference": None
        if ref_gait is None
        else {
            "meta": ref_meta,
            "gait": _gait_row(ref_gait),
            "gait_summary": ref_gait.summary,
            "norm_status": norms.status_of(ref_gait.summary),
            "outside_norms": outside_norms(ref_gait),
            "mean_knee_curve_deg": _mean_curve(ref_gait.knee_curves),
            "mean_root_curve": _mean_curve(ref_gait.root_curves),
        },
        "mocap_walk": None if mocap is None else {
            "clip": mocap["clip"], "label": MOCAP_WALK_LABEL, "body": mocap["body"], "fps": mocap["fps"],
            "gait": _gait_row(mocap["gait"]),
            "gait_summary": mocap["gait"].summary,
            "norm_status": norms.status_of(mocap["gait"].summary),
            "outside_norms": outside_norms(mocap["gait"]),
            "mean_knee_curve_deg": _mean_curve(mocap["gait"].knee_curves),
        },
        "start_phases": None if start_phases is None else [float(p) for p in start_phases],
        "norms": {k: {"low": n.low, "high": n.high, "what": n.what, "sources": list(n.sources)}
                  for k, n in norms.NORMS.items()},
        "norm_sources": norms.SOURCES,
        "literature": comparison,
        "literature_summary": summary,
        "small_bodies": small,
        "bmi_sweep": sweep,
        "figures": {"gait_cycle": GAIT_FIGURE, "gait_vs_bmi": BMI_FIGURE},
        "gait_cycle_bodies": [a.name for a in figure_bodies],
    }
    atomic_write_text(run_dir / METRICS_FILE, json.dumps(_jsonable(metrics), indent=2, allow_nan=False) + "\n")

    text = markdown(title or f"Biomechanics report: {clip}", analyses, ref_gait, ref_meta, comparison, skip_seconds,
                    summary, small, mocap, sweep,
                    shown=None if shown is None else (shown, [a.name for a in figure_bodies]))
    return atomic_write_text(run_dir / REPORT_FILE, text)


def figure_subset(analyses: list, limit: int = SHOWN_BODIES) -> tuple[list, str | None]:
    """(the analyses a figure of one curve per body draws, what they are in words or None for every body): at
    most ``limit`` (0: every body), chosen to span the set (:func:`~shapeverse_warp.body.sets.spanning_subset`)."""
    picked, reasons = spanning_subset([a.name for a in analyses], [a.meta.get("gender", "") for a in analyses],
                                      [a.meta.get("height_m", float("nan")) for a in analyses],
                                      [a.meta.get("bmi", float("nan")) for a in analyses], limit)
    if len(picked) == len(analyses):
        return list(analyses), None
    return [analyses[i] for i in picked], subset_words(picked, reasons, len(analyses))


def _bmi_values(gait: GaitResult) -> dict:
    s = gait.summary
    return {
        "cycles": gait.cycle_count,
        "step_width_m": s["step_width"]["mean"],
        "step_width_sd": s["step_width"]["sd"],
        "stance_fraction": s["stance_fraction"]["mean"],
        "stance_fraction_sd": s["stance_fraction"]["sd"],
    }
