"""Figure-2-style gait plots (matplotlib, Agg backend), written atomically as PNG.

* :func:`plot_gait_cycle`: normalized root COM displacement (left) and left-knee flexion (right) over one
  gait cycle, mean curve per body with a ±sd band, the reference dashed, the normal-walking knee band shaded.
* :func:`plot_vs_bmi`: step width and stance fraction against BMI, one point per body (±sd), the reference
  marked with a star and a dotted line, the normal adult range shaded; bodies without a value are an x at the
  bottom of the axes. The bodies are named in one legend outside the axes (names beside the points overlap
  when BMIs are close, and a legend inside covers points).

Neither figure draws an empty axis as if it were fine: bodies without a complete gait cycle are named.
"""

from __future__ import annotations

import io
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from shapeverse_warp.analysis import norms  # noqa: E402
from shapeverse_warp.atomic import atomic_write_bytes  # noqa: E402
from shapeverse_warp.colors import PRESET_COLORS, body_color  # noqa: E402

NORMAL_LOADING_RESPONSE = {"pct": norms.LOADING_RESPONSE_PCT,
                           "deg": (norms.NORMS["knee_loading_peak_deg"].low, norms.NORMS["knee_loading_peak_deg"].high)}
"""Normal walking: 15–20° knee flexion in the loading response, 0–15 % of the cycle (Perry & Burnfield 2010)."""
NORMAL_SWING_PEAK = {"pct": norms.SWING_PEAK_PCT,
                     "deg": (norms.NORMS["knee_swing_peak_deg"].low, norms.NORMS["knee_swing_peak_deg"].high)}
"""Normal walking: ≈60° (55–65°) peak knee flexion in swing, 60–80 % of the cycle (Perry & Burnfield 2010)."""



def _save(fig, path: Path) -> Path:
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=110)
    plt.close(fig)
    return atomic_write_bytes(Path(path), buffer.getvalue())


def _curve(ax, pct, curves, label, color, dashed=False, scale=1.0):
    curves = np.asarray(curves, dtype=np.float64) * scale
    if curves.shape[0] == 0:
        return
    mean = curves.mean(axis=0)
    style = "--" if dashed else "-"
    ax.plot(pct, mean, style, color=color, lw=2.2 if dashed else 1.8, label=f"{label} (n={curves.shape[0]})")
    if curves.shape[0] > 1 and not dashed:
        sd = curves.std(axis=0, ddof=1)
        ax.fill_between(pct, mean - sd, mean + sd, color=color, alpha=0.15, lw=0)


MAX_REASON_LINES = 6
"""At most this many per-body reasons are written into an otherwise empty gait-cycle figure."""


def _short_reason(result) -> str:
    reason = result.no_cycle_reason() if hasattr(result, "no_cycle_reason") else None
    return (reason or "no complete gait cycle").removeprefix("no complete gait cycle: ")


def _wrap(text: str, width: int = 70) -> str:
    import textwrap

    return "\n  ".join(textwrap.wrap(text, width)) or text


def plot_gait_cycle(path, results: dict, reference=None, title: str | None = None) -> Path:
    """Write the Figure-2-style PNG.

    Args:
        path: output PNG path (parent folders created; written to a temp name, then renamed).
        results: body name -> :class:`~shapeverse_warp.analysis.gait.GaitResult`.
        reference: optional GaitResult of the reference clip (plotted black, dashed).
        title: optional figure title.

    A body without a complete cycle gets a dotted legend entry "name: no complete cycle" and no curve; when
    no body has one, both axes say so and the left one lists each body's reason
    (:meth:`~shapeverse_warp.analysis.gait.GaitResult.no_cycle_reason`).

    Returns:
        The path written.
    """
    pct = np.linspace(0.0, 100.0, 101)
    fig, (ax_root, ax_knee) = plt.subplots(1, 2, figsize=(12.0, 4.2))
    for ax in (ax_knee,):
        for band, name in ((NORMAL_LOADING_RESPONSE, "loading response"), (NORMAL_SWING_PEAK, "swing peak")):
            (x0, x1), (y0, y1) = band["pct"], band["deg"]
            ax.fill_between([x0, x1], y0, y1, color="0.6", alpha=0.35, lw=0)
            # Left-aligned just inside the box's left edge, above it: a label centred on a box at 0 % of
            # the cycle would run off the axes.
            ax.text(
                x0 + 1.0,
                y1 + 1.0,
                f"normal {name}",
                ha="left",
                va="bottom",
                fontsize=6.5,
                color="0.3",
                bbox={"facecolor": "white", "edgecolor": "none", "alpha": 0.7, "pad": 1.0},
            )
    missing = []  # (name, color, reason) of bodies without a complete cycle
    for name, result in results.items():
        color = body_color(name)
        if np.asarray(result.knee_curves).shape[0] == 0:
            missing.append((name, color, _short_reason(result)))
            continue
        _curve(ax_root, pct, result.root_curves, name, color, scale=100.0)
        _curve(ax_knee, pct, result.knee_curves, name, color)
    for name, color, _ in missing:
        # A legend entry without a curve: the body is listed, and says why it has none.
        ax_knee.plot([], [], ls=":", color=color, lw=1.8, label=f"{name}: no complete cycle")
    if results and len(missing) == len(results):
        lines = [f"{name}: {reason}" for name, _, reason in missing[:MAX_REASON_LINES]]
        if len(missing) > MAX_REASON_LINES:
            lines.append(f"... and {len(missing) - MAX_REASON_LINES} more (see report.md)")
        for ax in (ax_root, ax_knee):
            ax.text(
                0.5,
                0.62,
                f"no body has a complete gait cycle\n({len(missing)} bodies)",
                transform=ax.transAxes,
                ha="center",
                va="center",
                fontsize=11,
                color="0.25",
                bbox={"facecolor": "white", "edgecolor": "0.6", "alpha": 0.85},
            )
        ax_root.text(
            0.5,
            0.30,
            "\n".join(_wrap(line) for line in lines),
            transform=ax_root.transAxes,
            ha="center",
            va="center",
            fontsize=6.5,
            color="0.3",
        )
    if reference is not None:
        _curve(ax_root, pct, reference.root_curves, "reference", "k", dashed=True, scale=100.0)
        _curve(ax_knee, pct, reference.knee_curves, "reference", "k", dashed=True)
    ax_root.axhline(0.0, color="0.7", lw=0.8)
    ax_root.set_xlabel("gait cycle [%] (left heel strike to left heel strike)")
    ax_root.set_ylabel("root COM vertical displacement\n[% of standing pelvis height]")
    ax_root.set_title("Normalized root COM displacement")
    ax_knee.set_xlabel("gait cycle [%]")
    ax_knee.set_ylabel("left knee flexion [deg] (0 = straight)")
    ax_knee.set_title("Knee flexion")
    for ax in (ax_root, ax_knee):
        ax.set_xlim(0.0, 100.0)
        ax.grid(alpha=0.3)
    handles, labels = ax_knee.get_legend_handles_labels()
    right = 1.0
    if handles:
        # Outside the axes, right of the knee panel: a legend inside covers curves.
        many = len(handles) > 12
        ax_knee.legend(fontsize=6 if many else 7.5, loc="upper left", bbox_to_anchor=(1.02, 1.0),
                       ncol=2 if many else 1, borderaxespad=0.0)
        right = 0.76 if many else 0.86
    if title:
        fig.suptitle(title)
    fig.tight_layout(rect=(0.0, 0.0, right, 1.0))
    return _save(fig, path)


def plot_vs_bmi(path, rows: list[dict], reference: dict | None = None) -> Path:
    """Write step width and stance fraction against BMI.

    Args:
        path: output PNG path.
        rows: one dict per body with keys ``name``, ``bmi``, ``step_width_m``, ``step_width_sd``,
            ``stance_fraction``, ``stance_fraction_sd``, optionally ``cycles`` (the number of complete
            gait cycles, for the note on a body without a value).
        reference: optional dict with the same keys for the reference clip.

    The x axis covers the BMI of every body (and the reference). A body with a BMI but no value is marked
    with an x at the bottom of the axes (its name beside it); when no body has a value the axes say so.

    Returns:
        The path written.
    """
    from matplotlib.lines import Line2D

    fig, axes = plt.subplots(1, 2, figsize=(11.5, 4.0))
    markers = "osD^v"
    panels = (
        ("step_width_m", "step_width_sd", "step width [cm]", 100.0, norms.NORMS["step_width"]),
        ("stance_fraction", "stance_fraction_sd", "stance fraction [% of cycle]", 100.0,
         norms.NORMS["stance_fraction"]),
    )
    every = rows + ([reference] if reference else [])
    bmis = [float(r["bmi"]) for r in every if np.isfinite(r.get("bmi", np.nan))]
    for ax, (key, sd_key, label, scale, norm) in zip(axes, panels):
        missing, drawn = [], 0
        ax.axhspan(norm.low * scale, norm.high * scale, color="tab:green", alpha=0.12, lw=0,
                   label="normal adult range")
        for i, row in enumerate(rows):
            y, sd = row.get(key, np.nan), row.get(sd_key, np.nan)
            if not np.isfinite(row.get("bmi", np.nan)):
                continue
            if not np.isfinite(y):
                missing.append((row, body_color(row["name"])))
                continue
            drawn += 1
            err = sd * scale if np.isfinite(sd) else None
            ax.errorbar(
                row["bmi"],
                y * scale,
                yerr=err,
                fmt=markers[0] if row["name"] in PRESET_COLORS else markers[1 + i % (len(markers) - 1)],
                ms=7,
                capsize=3,
                color=body_color(row["name"]),
                label=row["name"],
            )

        if reference is not None and np.isfinite(reference.get(key, np.nan)):
            y = reference[key] * scale
            ax.axhline(y, color="k", ls=":", lw=1.0)
            if np.isfinite(reference.get("bmi", np.nan)):
                ax.plot(reference["bmi"], y, "*", color="k", ms=13, label="reference")
        along_axis = ax.get_xaxis_transform()  # x in data, y in axes fraction
        for k, (row, color) in enumerate(missing):
            ax.plot(row["bmi"], 0.04, "x", color=color, ms=8, mew=2, transform=along_axis, clip_on=False)
            ax.annotate(
                f"{row['name']} ({'no cycle' if row.get('cycles') == 0 else 'no value'})",
                (row["bmi"], 0.04),
                xycoords=along_axis,
                textcoords="offset points",
                xytext=(5, 3 + 8 * (k % 3)),
                fontsize=6.5,
                color="0.35",
            )
        if missing:
            ax.add_line(Line2D([], [], ls="", marker="x", color="0.3", mew=2, label="no value (x at the axis)"))
        if not drawn:
            no_cycle = rows and all(r.get("cycles") == 0 for r in rows)
            ax.text(
                0.5,
                0.7,
                "no body has a complete gait cycle" if no_cycle else "no body has a value",
                transform=ax.transAxes,
                ha="center",
                va="center",
                fontsize=10,
                color="0.25",
            )
            ax.set_yticks([])
        ax.set_xlabel("BMI [kg/m²]")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        ax.margins(y=0.25)
        if bmis:
            lo, hi = min(bmis), max(bmis)
            pad = max(1.0, 0.15 * (hi - lo))
            ax.set_xlim(lo - pad, hi + pad)
    axes[0].set_title("Step width vs BMI")
    axes[1].set_title("Stance fraction vs BMI")
    # One legend for both panels, outside the axes on the right (inside it covers points): every body once,
    # the reference, and the x mark when some body has no value.
    seen = {}
    for ax in axes:
        for handle, label in zip(*ax.get_legend_handles_labels()):
            seen.setdefault(label, handle)
    right = 1.0
    if seen:
        many = len(seen) > 12
        fig.legend(list(seen.values()), list(seen.keys()), loc="upper right", fontsize=6.5 if many else 8,
                   ncol=2 if many else 1, bbox_to_anchor=(0.995, 0.93))
        right = 0.77 if many else 0.83
    fig.tight_layout(rect=(0.0, 0.0, right, 1.0))
    return _save(fig, path)
