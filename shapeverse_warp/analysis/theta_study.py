"""The θ study: how each body's gait and effort change with θ, the weight of the energy reward.

Evaluation (``export.theta_sweep=[0, 0.25, ...]``) rolls every body out at each θ (θ set for all bodies
alike; meaningful for a θ-conditioned policy, which observes θ) and hands the per-θ analyses here. Outputs:

* ``theta_sweep.json`` — a list of rows, one per (body, θ): ``body``, ``theta``, ``success`` (fraction of
  start phases without termination), ``mpjpe_mm``, ``cost_of_transport``, ``mean_power_w``,
  ``knee_loading_peak_deg``, ``knee_swing_peak_deg``, ``step_width_cm``, ``stance_percent``,
  ``root_excursion_percent``, ``knee_phase_lag_percent`` (gait values from the rollout at clip time 0;
  null without a complete cycle);
* ``theta_sweep.png`` — those metrics against θ, one line per body; ``gait_cycle_theta_<θ>.png`` — Figure 2
  (pelvis displacement, knee flexion over a cycle) at the lowest and highest θ of the sweep;
* a report section stating, for every literature direction (highest-BMI body against the base body at
  the same θ), at which θ it holds by margin, with the numbers — or that no θ does; below the table, the
  *mocap adult walk* row (:func:`comparison_row`: the embedded CMU walk's own gait on the reference's body,
  θ-independent) when the evaluation passes one.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from shapeverse_warp.analysis.verdicts import HOLDS_BY_MARGIN, SAME_SIGN
from shapeverse_warp.atomic import atomic_write_text

SWEEP_FILE = "theta_sweep.json"
SWEEP_FIGURE = "theta_sweep.png"

# (row key, label, source, key in source, scale)
METRICS = (
    ("success", "success [fraction of starts]", "table", "success_rate", 1.0),
    ("mpjpe_mm", "MPJPE [mm]", "table", "mpjpe_mm", 1.0),
    ("cost_of_transport", "cost of transport", "tracking", "cost_of_transport", 1.0),
    ("mean_power_w", "mean power [W]", "tracking", "mean_power_w", 1.0),
    ("knee_loading_peak_deg", "knee loading peak [°]", "gait", "knee_loading_peak_deg", 1.0),
    ("knee_swing_peak_deg", "knee swing peak [°]", "gait", "knee_swing_peak_deg", 1.0),
    ("step_width_cm", "step width [cm]", "gait", "step_width", 100.0),
    ("stance_percent", "stance [% cycle]", "gait", "stance_fraction", 100.0),
    ("root_excursion_percent", "root excursion [% pelvis h]", "gait", "root_excursion", 100.0),
    ("knee_phase_lag_percent", "knee phase lag [% cycle]", "gait", "knee_phase_lag", 1.0),
)


def _finite(value) -> float | None:
    if value is None:
        return None
    value = float(value)
    return value if math.isfinite(value) else None


def sweep_rows(theta: float, analyses, table: dict) -> list[dict]:
    """Rows of one θ: ``analyses`` (report BodyAnalysis list, rollout from clip time 0) and ``table``
    (evaluation per-body table over start phases)."""
    rows = []
    for a in analyses:
        row = {"body": a.name, "theta": float(theta)}
        for key, _, source, field, scale in METRICS:
            if source == "table":
                value = table[a.name][field]
            elif source == "tracking":
                value = a.tracking.get(field)
            else:
                value = a.gait.summary.get(field, {}).get("mean")
            value = _finite(value)
            row[key] = None if value is None else value * scale
        rows.append(row)
    return rows


def comparison_row(label: str, gait) -> dict:
    """A θ-study table row of a clip's own gait (:func:`~shapeverse_warp.analysis.body_analysis.comparison_gait`):
    the gait metrics of :data:`METRICS`, None for the table and tracking ones (no policy)."""
    row = {"body": label, "theta": None}
    for key, _, source, field, scale in METRICS:
        value = _finite(gait.summary.get(field, {}).get("mean")) if source == "gait" else None
        row[key] = None if value is None else value * scale
    return row


def literature_by_theta(comparisons: dict[float, list[dict]]) -> list[dict]:
    """Per literature direction: the θ values at which it holds by margin (``holds_at``), those at which it has
    the literature's sign inside the noise (``same_sign_at``), and the numbers at every θ."""
    keys = next(iter(comparisons.values()))
    out = []
    for index, item in enumerate(keys):
        per_theta = [{"theta": theta, **items[index]} for theta, items in sorted(comparisons.items())]
        holds = [p["theta"] for p in per_theta if p.get("status") == HOLDS_BY_MARGIN]
        same = [p["theta"] for p in per_theta if p.get("status") == SAME_SIGN]
        out.append({"key": item["key"], "statement": item["statement"], "holds_at": holds, "same_sign_at": same,
                    "per_theta": per_theta})
    return out


def markdown_section(rows: list[dict], literature: list[dict], observes_theta: bool,
                     figures: dict[float, str] | None = None, comparison: dict | None = None) -> str:
    """The report section of the θ study (``figures``: θ -> file name of a Figure-2 plot at that θ;
    ``comparison``: a :func:`comparison_row`, printed below the bodies' rows)."""
    thetas = sorted({r["theta"] for r in rows})
    lines = ["## θ study", ""]
    if not observes_theta:
        lines += ["The policy does not observe θ: every θ gives the same actions and the same rollout. Use a "
                  "θ-conditioned policy (e.g. `checkpoint=pretrained:walk_theta`).", ""]
    lines += [f"Every body rolled out at θ = {', '.join(f'{t:g}' for t in thetas)} (θ set for all bodies alike); "
              f"metrics per row in `{SWEEP_FILE}`, curves in `{SWEEP_FIGURE}`.", "",
              f"![metrics against θ]({SWEEP_FIGURE})", ""]
    for theta, name in sorted((figures or {}).items()):
        lines += [f"![Figure 2 at θ = {theta:g}: pelvis displacement and knee flexion over a gait cycle]({name})", ""]
    lines += ["| body | θ | success | MPJPE [mm] | CoT | power [W] | knee loading [°] | knee swing [°] "
              "| step width [cm] | stance [%] | root exc. [%] | knee lag [%] |",
              "|" + "---|" * 12]

    def cell(value, digits):
        return "–" if value is None else f"{value:.{digits}f}"

    for r in rows + ([comparison] if comparison else []):
        theta = "–" if r["theta"] is None else f"{r['theta']:g}"
        body = r["body"] if r is not comparison else f"*{r['body']}*"
        lines.append(
            f"| {body} | {theta} | {cell(r['success'], 2)} | {cell(r['mpjpe_mm'], 1)} | "
            f"{cell(r['cost_of_transport'], 3)} | {cell(r['mean_power_w'], 1)} | "
            f"{cell(r['knee_loading_peak_deg'], 1)} | {cell(r['knee_swing_peak_deg'], 1)} | "
            f"{cell(r['step_width_cm'], 1)} | {cell(r['stance_percent'], 1)} | "
            f"{cell(r['root_excursion_percent'], 2)} | {cell(r['knee_phase_lag_percent'], 0)} |")
    lines += ["", "Literature directions at each θ (highest-BMI body against the base body, both at that θ):", ""]
    for item in literature:
        where = (f"**{HOLDS_BY_MARGIN}** at θ = {', '.join(f'{t:g}' for t in item['holds_at'])}"
                 if item["holds_at"] else "no θ makes it hold by margin")
        if item.get("same_sign_at"):
            where += f"; {SAME_SIGN} at θ = {', '.join(f'{t:g}' for t in item['same_sign_at'])}"
        lines.append(f"- {item['statement']}: {where}.")
        for p in item["per_theta"]:
            lines.append(f"  - θ = {p['theta']:g}: {p['text']}")
    lines.append("")
    return "\n".join(lines)


def plot_sweep(path: Path, rows: list[dict]) -> Path:
    """``theta_sweep.png``: one panel per metric, x = θ, one line per body."""
    from shapeverse_warp.analysis.plots import _save, plt
    from shapeverse_warp.colors import body_color

    bodies = list(dict.fromkeys(r["body"] for r in rows))
    fig, axes = plt.subplots(2, 5, figsize=(20, 8), constrained_layout=True)
    for ax, (key, label, *_rest) in zip(axes.ravel(), METRICS):
        for body in bodies:
            pts = [(r["theta"], r[key]) for r in rows if r["body"] == body and r[key] is not None]
            if pts:
                x, y = zip(*pts)
                ax.plot(x, y, marker="o", label=body, color=body_color(body))
        ax.set_xlabel("θ")
        ax.set_title(label, fontsize=10)
        ax.grid(alpha=0.3)
        if not ax.lines:
            ax.text(0.5, 0.5, "no value at any θ", ha="center", va="center", transform=ax.transAxes)
    axes.ravel()[0].legend(fontsize=8)
    fig.suptitle("Gait and effort against θ (energy-reward weight)")
    return _save(fig, Path(path))


def write_theta_study(out_dir: Path, rows: list[dict], comparisons: dict[float, list[dict]],
                      observes_theta: bool, figures: dict[float, str] | None = None,
                      comparison: dict | None = None) -> tuple[list[Path], str]:
    """Writes ``theta_sweep.json`` and ``theta_sweep.png``; returns their paths and the report section
    (``comparison``: a :func:`comparison_row` for the section's table, not in the JSON or the figure)."""
    out_dir = Path(out_dir)
    literature = literature_by_theta(comparisons)
    clean = json.loads(json.dumps(rows, allow_nan=True).replace("NaN", "null"))
    json_path = atomic_write_text(out_dir / SWEEP_FILE, json.dumps(clean, indent=2, allow_nan=False) + "\n")
    png_path = plot_sweep(out_dir / SWEEP_FIGURE, rows)
    return [json_path, png_path], markdown_section(rows, literature, observes_theta, figures, comparison)


__all__ = ["comparison_row", "write_theta_study", "sweep_rows", "literature_by_theta", "markdown_section", "np"]
