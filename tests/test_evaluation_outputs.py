"""What the evaluation outputs say about bodies that terminate or never complete a gait cycle.

Synthetic rollouts with known termination frames and footstep schedules (``test_analysis.synthetic_walk``:
left heel strikes at frames k * stride_frames, 60 Hz, exact with ``contact_rule="flags"``), real pxr stages,
and the ``shapeverse usd summary`` command run as a subprocess.
"""

import json
import subprocess
import sys

import numpy as np
import pytest
from matplotlib import image
from test_analysis import make_bodies, synthetic_walk
from test_usd_export import make_rollout

from shapeverse_warp.analysis import gait, plots
from shapeverse_warp.analysis.plots import plot_gait_cycle, plot_vs_bmi
from shapeverse_warp.analysis.report import NOT_MEASURABLE, write_report
from shapeverse_warp.io.preview import write_preview_png
from shapeverse_warp.io.usd import write_usd
from shapeverse_warp.io.usd_read import read_stage_summary, read_usd_capsules

FPS = 60.0


def _walk(name, girth=1.0, frames=240, done_at=None, **params):
    walk = synthetic_walk(make_bodies(girth_scale=(girth,), names=[name]), frames=frames, **params)
    walk.reference_pos = walk.body_pos + np.array([0.0, 0.0, 0.01])
    walk.reference_quat = walk.body_quat.copy()
    walk.done = np.zeros((frames, 1), dtype=bool)
    if done_at is not None:
        walk.done[done_at:, 0] = True  # the evaluation's flags stay set after the termination
    return walk


def _row(text, name, section="## Gait parameters"):
    part = text[text.index(section) :]
    return next(line for line in part.splitlines() if line.startswith(f"| {name} |"))


# ------------------------------------------------------------------------------------------ gait reasons


def test_reason_terminated_during_settling():
    result = gait.analyze_gait(_walk("a", done_at=24), skip_seconds=1.0)
    assert result.cycle_count == 0 and result.termination_frame == 24
    assert result.terminated_at == pytest.approx(24 / FPS)
    assert result.no_cycle_reason() == (
        "no complete gait cycle: terminated at 0.40 s, before the 1 s settling period ended"
    )


def test_reason_only_one_left_heel_strike():
    # Left strikes at 60, 120, ...; settling 0.5 s (30 frames); terminated at frame 100: only the strike at 60.
    result = gait.analyze_gait(_walk("a", done_at=100), skip_seconds=0.5, contact_rule="flags")
    np.testing.assert_array_equal(result.heel_strikes["left"], [60])
    assert result.no_cycle_reason() == (
        "no complete gait cycle: only one left heel strike after the 0.5 s settling period "
        "(at 1.00 s; terminated at 1.67 s)"
    )


def test_reason_feet_never_leave_the_ground():
    walk = _walk("a")
    walk.foot_contact[:] = True
    reason = gait.analyze_gait(walk, skip_seconds=1.0, contact_rule="flags").no_cycle_reason()
    assert reason.startswith("no complete gait cycle: no left heel strike after the 1 s settling period")
    assert "the rollout ended at 4.00 s" in reason and "left foot stayed on the ground" in reason


def test_reason_cycles_out_of_duration_range():
    # Strides of 12 frames = 0.2 s, shorter than the 0.3 s minimum.
    walk = _walk("a", frames=120, stride_frames=12, stance_frames=7)
    result = gait.analyze_gait(walk)
    assert result.cycle_count == 0
    assert "left heel strikes in the rollout, but no pair 0.3–3 s apart (durations 0.20" in result.no_cycle_reason()
    assert gait.analyze_gait(_walk("b")).no_cycle_reason() is None


# ------------------------------------------------------------------------------------------------ report


def test_report_states_duration_and_why_rows_are_empty(tmp_path):
    rollouts = {
        "base": _walk("base"),
        "fallen": _walk("fallen", girth=1.3, done_at=24),
        "late": _walk("late", girth=1.1, done_at=100),
    }
    text = write_report(tmp_path, rollouts, skip_seconds=1.0, contact_rule="flags").read_text()
    data = json.loads((tmp_path / "metrics.json").read_text())

    # Durations: 240 frames at 60 Hz = 4.00 s in full; frame 24 -> 0.40 s; frame 100 -> 1.67 s.
    assert "| 4.00 (full) | 1 |" in _row(text, "base", "## Bodies")
    assert "| 0.40 (terminated at frame 24) | 0 |" in _row(text, "fallen", "## Bodies")
    assert "| 1.67 (terminated at frame 100) | 0 |" in _row(text, "late", "## Bodies")
    assert "2 of 3 bodies terminated before the end of the 4.00 s rollout: fallen at 0.40 s, late at 1.67 s" in text
    tracking = data["bodies"]["fallen"]["tracking"]
    assert tracking["duration_s"] == pytest.approx(0.4) and tracking["termination_frame"] == 24
    assert data["bodies"]["base"]["tracking"]["termination_frame"] is None
    assert data["bodies"]["base"]["tracking"]["duration_s"] == pytest.approx(4.0)

    # Gait rows: the walking body has cycles and no note; the others say why they are empty.
    assert _row(text, "base").endswith("|  |")
    assert _row(text, "fallen").endswith(
        "| no complete gait cycle: terminated at 0.40 s, before the 1 s settling period ended |"
    )
    assert "only one left heel strike after the 1 s settling period" in _row(text, "late")
    assert "2 of 3 bodies have no complete gait cycle" in text
    assert "marked × at the bottom of the BMI axes: fallen, late." in text
    assert data["bodies"]["fallen"]["gait"]["no_cycle_reason"].startswith("no complete gait cycle: terminated")
    assert data["bodies"]["base"]["gait"]["no_cycle_reason"] is None

    # The highest-BMI body (fallen) has no cycle: every direction is not measurable, and says why.
    statuses = {item["status"] for item in data["literature"]}
    assert statuses == {NOT_MEASURABLE}
    assert "fallen: no complete gait cycle: terminated at 0.40 s" in data["literature"][0]["text"]


def test_report_success_rate_over_start_phases(tmp_path):
    rollouts = {"base": _walk("base"), "large": _walk("large", girth=1.3, done_at=150)}
    metadata = {
        "base": {"success_rate": 1.0, "start_phases": 8},
        "large": {"success_rate": 0.375, "start_phases": 8},
    }
    text = write_report(tmp_path, rollouts, metadata=metadata, skip_seconds=1.0).read_text()
    data = json.loads((tmp_path / "metrics.json").read_text())
    assert "| 1.00 (8/8) |" in _row(text, "base", "## Bodies")
    assert "| 0.38 (3/8) |" in _row(text, "large", "## Bodies")
    assert "over 8 start phases of the clip" in text
    assert data["bodies"]["large"]["tracking"]["success_rate"] == pytest.approx(0.375)
    assert data["bodies"]["large"]["tracking"]["start_phases"] == 8
    assert data["bodies"]["large"]["tracking"]["success"] == 0.0  # this rollout itself terminated


def test_report_without_success_rate_explains_success(tmp_path):
    text = write_report(tmp_path, {"base": _walk("base")}).read_text()
    assert "**success** is 1 when this rollout ran its full length" in text
    assert "No body terminated during the 4.00 s rollout." in text


# ------------------------------------------------------------------------------------------------- plots


@pytest.fixture
def captured(monkeypatch):
    """The matplotlib figures the plot functions save (written too)."""
    figures = []
    save = plots._save

    def keep(fig, path):
        figures.append(fig)
        return save(fig, path)

    monkeypatch.setattr(plots, "_save", keep)
    return figures


def _texts(fig):
    return [t.get_text() for ax in fig.axes for t in ax.texts]


def test_gait_plot_lists_bodies_without_cycle(tmp_path, captured):
    results = {
        "base": gait.analyze_gait(_walk("base")),
        "fallen": gait.analyze_gait(_walk("fallen", done_at=24), skip_seconds=1.0),
    }
    plot_gait_cycle(tmp_path / "g.png", results)
    knee = captured[0].axes[1]
    labels = [t.get_text() for t in knee.get_legend().get_texts()]
    assert labels == ["base (n=2)", "fallen: no complete cycle"]  # strikes at 60, 120, 180
    assert not any("no body has" in t for t in _texts(captured[0]))


def test_gait_plot_says_when_no_body_has_a_cycle(tmp_path, captured):
    results = {
        name: gait.analyze_gait(_walk(name, done_at=24), skip_seconds=1.0) for name in ("a", "b")
    }
    path = plot_gait_cycle(tmp_path / "g.png", results)
    texts = _texts(captured[0])
    assert sum("no body has a complete gait cycle" in t for t in texts) == 2  # both axes
    assert any("a: terminated at 0.40 s, before the 1 s settling period ended" in t for t in texts)
    assert image.imread(path)[..., :3].std() > 0.05


def test_bmi_plot_axis_covers_bodies_without_values(tmp_path, captured):
    nan = float("nan")
    rows = [
        {"name": "base", "bmi": 22.0, "cycles": 3, "step_width_m": 0.2, "step_width_sd": 0.01,
         "stance_fraction": 0.6, "stance_fraction_sd": 0.01},
        {"name": "heavy", "bmi": 41.0, "cycles": 0, "step_width_m": nan, "step_width_sd": nan,
         "stance_fraction": nan, "stance_fraction_sd": nan},
    ]  # fmt: skip
    plot_vs_bmi(tmp_path / "b.png", rows)
    for ax in captured[0].axes:
        lo, hi = ax.get_xlim()
        assert lo < 22.0 and hi > 41.0
        assert "heavy (no cycle)" in [t.get_text() for t in ax.texts]
    captured.clear()
    plot_vs_bmi(tmp_path / "c.png", [rows[1]])
    assert _texts(captured[0]).count("no body has a complete gait cycle") == 2
    assert all(ax.get_xlim()[0] < 41.0 < ax.get_xlim()[1] for ax in captured[0].axes)


# ----------------------------------------------------------------------------------------------- preview


ORANGE = np.array([1.0, 0.498, 0.055])  # colour of character 1, named small_1 (PRESET_COLORS["small_1"])


def _small_1_second(rollout):
    """``rollout`` with its character 1 called small_1, whose fixed colour is orange."""
    rollout.bodies.names[1] = "small_1"
    return rollout


def _orange_pixels(img) -> int:
    rgb = img[..., :3]
    return int(np.sum((rgb[..., 0] > 0.6) & (rgb[..., 1] > 0.25) & (rgb[..., 1] < 0.6) & (rgb[..., 2] < 0.2)))


def _panels(path):
    """Left and right panel of a two-panel filmstrip (legend row at the bottom cut off)."""
    img = image.imread(path)
    body = img[: int(0.85 * img.shape[0])]
    half = body.shape[1] // 2
    return body[:, :half], body[:, half:]


@pytest.fixture(scope="module")
def terminating():
    rollout = make_rollout(count=3, frame_count=20)
    rollout.done = np.zeros((20, 3), dtype=bool)
    rollout.done[8:, 1] = True  # character 1 terminates at frame 8 (30 Hz: 0.27 s)
    return _small_1_second(rollout)


def test_preview_marks_panels_after_termination(tmp_path, terminating):
    clean = _small_1_second(make_rollout(count=3, frame_count=20))  # the same motion, no termination
    write_preview_png(clean, tmp_path / "clean.png", frames=[0, 15])
    write_preview_png(terminating, tmp_path / "term.png", frames=[0, 15])
    clean_before, clean_after = _panels(tmp_path / "clean.png")
    before, after = _panels(tmp_path / "term.png")
    # Before the termination character 1 is drawn in its colour in both; after it, only without done.
    assert _orange_pixels(clean_before) > 500 and _orange_pixels(before) > 500
    assert _orange_pixels(clean_after) > 500
    assert _orange_pixels(after) < 20


def test_preview_from_stage_marks_termination(tmp_path, terminating, monkeypatch):
    stage = write_usd(terminating, tmp_path / "t.usdc", progress=False)
    segments = read_usd_capsules(stage, [0, 15])
    np.testing.assert_array_equal(segments.termination_frames, [-1, 8, -1])
    # The frozen pose is the stage's pose at frame 8.
    at8 = read_usd_capsules(stage, [8])
    np.testing.assert_allclose(segments.final_endpoints[1], at8.endpoints[0, 1], atol=1e-5)

    from matplotlib.axes import Axes

    labels = []
    original = Axes.text

    def record(self, x, y, s, *args, **kwargs):
        labels.append(s)
        return original(self, x, y, s, *args, **kwargs)

    monkeypatch.setattr(Axes, "text", record)
    write_preview_png(stage, tmp_path / "stage.png", frames=[0, 15])
    assert labels == ["terminated at\n0.27 s"]  # one label, in the panel after frame 8
    _, after = _panels(tmp_path / "stage.png")
    assert _orange_pixels(after) < 20


# --------------------------------------------------------------------------------------------- usd stage


def test_stage_summary_reads_termination(tmp_path, terminating):
    stage = write_usd(terminating, tmp_path / "t.usda", progress=False)
    chars = read_stage_summary(stage)["characters"]
    assert [c["termination_frame"] for c in chars] == [-1, 8, -1]
    assert [c["frame_count"] for c in chars] == [20, 20, 20]
    np.testing.assert_array_equal(chars[1]["done"], terminating.done[:, 1])


def test_usd_summary_command_on_written_stage(tmp_path, terminating):
    stage = write_usd(terminating, tmp_path / "eval.usdc", progress=False, metadata={"checkpoint": "model_3.pt"})
    out = tmp_path / "summary.json"
    proc = subprocess.run(
        [sys.executable, "-m", "shapeverse_warp", "usd", "summary", str(stage), "--json", str(out)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    assert "3 characters, 20 frames at 30 Hz" in lines[0]
    assert 'checkpoint: "model_3.pt"' in lines
    rows = [line for line in lines if line.startswith(("size ", "small_1"))]  # "size 0", "small_1", "size 0"
    assert len(rows) == 3
    heights = terminating.bodies.height()
    for n, row in enumerate(rows):
        assert f"{heights[n]:.3f}" in row and f"{terminating.bodies.total_mass[n]:.1f}" in row
        assert f"{terminating.theta[n]:.2f}" in row and " 20 " in row
    assert rows[1].endswith("at 0.27 s (frame 8)")
    assert rows[0].endswith("  no") and rows[2].endswith("  no")
    summary = json.loads(out.read_text())
    assert [c["termination_frame"] for c in summary["characters"]] == [None, 8, None]
    assert summary["characters"][1]["terminated_at_s"] == pytest.approx(8 / 30)
    assert summary["characters"][0]["height_m"] == pytest.approx(heights[0], abs=1e-5)


def test_re_evaluation_removes_outputs_it_does_not_rewrite(tmp_path):
    """Evaluating again into the same directory with the USD and the θ study off leaves no earlier stage or
    sweep behind; what the new evaluation writes again (preview, report) is left for it to overwrite."""
    from pathlib import Path

    from hydra import compose, initialize_config_dir

    from shapeverse_warp.config import register, run_settings
    from shapeverse_warp.evaluation import _remove_stale_outputs

    conf = Path(__file__).resolve().parent.parent / "conf"
    register()
    with initialize_config_dir(config_dir=str(conf), version_base=None):
        cfg = run_settings(compose(config_name="config", overrides=["export.usd=false", "train.device=cpu"]))
    earlier = ["rollout.usdc", "preview.png", "report.md", "theta_sweep.json", "theta_sweep.png",
               "gait_cycle_theta_0.png", "gait_cycle_theta_1.png", "metrics.json", "policy.pt"]
    for name in earlier:
        (tmp_path / name).write_text("earlier")
    assert cfg.export.usd_path == "rollout.usdc" and not list(cfg.export.theta_sweep)
    removed = {path.name for path in _remove_stale_outputs(tmp_path, cfg)}
    assert removed == {"rollout.usdc", "theta_sweep.json", "theta_sweep.png", "gait_cycle_theta_0.png",
                       "gait_cycle_theta_1.png"}
    assert sorted(path.name for path in tmp_path.iterdir()) == ["metrics.json", "policy.pt", "preview.png",
                                                               "report.md"]
