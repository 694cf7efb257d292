"""Drawing that stays bounded as the body set grows: the preview and Figure 2 show at most
``export.shown_bodies`` bodies, chosen to span the set, and the report draws its figures once per set.

Real drawing on small sizes (8 bodies, a few frames): which bodies a picture shows is read back from its pixels,
by each body's display colour (:func:`shapeverse_warp.colors.body_color`).
"""

import itertools
import json

import numpy as np
import pytest
from matplotlib import image
from PIL import Image
from test_analysis import make_bodies, synthetic_walk
from test_usd_export import make_rollout

from shapeverse_warp.analysis.report import write_report
from shapeverse_warp.body.sets import bmi_sweep_specs, spanning_subset, subset_words
from shapeverse_warp.colors import body_color
from shapeverse_warp.evaluation import write_previews

COUNT, LIMIT = 8, 3


def _distinct_names(count: int, apart: float = 0.25) -> list[str]:
    """``count`` body names whose display colours are pairwise ``apart`` (max channel difference) and far from
    the greys of the ground, the sky and a terminated body: a colour found in a picture names its body."""
    names = []
    for i in itertools.count():
        name = f"walker_{i}"
        color = np.array(body_color(name))
        if color.max() - color.min() < 0.25:  # greyish: the ground and terminated bodies are grey
            continue
        if all(np.abs(color - np.array(body_color(n))).max() >= apart for n in names):
            names.append(name)
        if len(names) == count:
            return names


def _pixels_of(rgb: np.ndarray, name: str, tolerance: float) -> int:
    return int((np.abs(rgb - np.array(body_color(name))).max(axis=-1) < tolerance).sum())


def test_spanning_subset_takes_each_sexs_ends_and_every_body_of_a_small_set():
    specs = bmi_sweep_specs()
    names = [s["name"] for s in specs]
    bmi = [s["mass"] / s["height"] ** 2 for s in specs]
    picked, reasons = spanning_subset(names, [s["gender"] for s in specs], [s["height"] for s in specs], bmi, 6)
    assert len(picked) == 6 and picked == sorted(picked)
    shown = {names[i] for i in picked}
    assert {"f163_bmi19", "f163_bmi45", "m176_bmi19", "m176_bmi45"} <= shown
    assert subset_words(picked, reasons, 12).startswith("6 of 12 bodies (lowest BMI of each sex, highest BMI")
    assert spanning_subset(names[:5], ["female"] * 5, [1.6] * 5, bmi[:5], 6) == ([0, 1, 2, 3, 4], {})
    assert spanning_subset(names, ["female"] * 12, [1.6] * 12, bmi, 0)[0] == list(range(12))


@pytest.fixture(scope="module")
def rollout():
    walk = make_rollout(count=COUNT, frame_count=12, seed=5)
    walk.bodies.names = _distinct_names(COUNT)
    return walk


def test_preview_draws_at_most_the_bound(tmp_path, rollout):
    names = list(rollout.bodies.names)
    table = {n: {"mpjpe_clip_time_0_mm": 50.0, "mpjpe_mm": 55.0} for n in names}
    outputs, shown = write_previews(rollout, table, 3, tmp_path, gif=True, limit=LIMIT)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["preview.gif", "preview.png"]
    assert set(outputs) == {"preview", "preview_gif"}
    assert len(shown) == LIMIT and set(shown) < set(names)
    hidden = [n for n in names if n not in shown]
    png = image.imread(tmp_path / "preview.png")[..., :3]
    gif = np.asarray(Image.open(tmp_path / "preview.gif").convert("RGB"), dtype=np.float64) / 255.0
    for rgb, tolerance in ((png, 0.03), (gif, 0.05)):
        for name in shown:
            assert _pixels_of(rgb, name, tolerance) > 100, f"{name} is not drawn"
        for name in hidden:
            assert _pixels_of(rgb, name, tolerance) < 10, f"{name} is drawn beyond the bound of {LIMIT}"
    # limit 0: every body, the same files
    _, every = write_previews(rollout, table, 3, tmp_path / "all", gif=False, limit=0)
    assert every == names
    png = image.imread(tmp_path / "all" / "preview.png")[..., :3]
    assert all(_pixels_of(png, name, 0.03) > 100 for name in names)


def _walkers(count: int):
    names = _distinct_names(count)
    bodies = make_bodies(length_scale=np.linspace(0.9, 1.15, count), girth_scale=np.linspace(0.85, 1.4, count)[::-1],
                         names=names)
    return synthetic_walk(bodies, frames=200), names


def test_report_draws_its_figures_once_per_set_and_figure_2_within_the_bound(tmp_path):
    walk, names = _walkers(COUNT)
    reference = synthetic_walk(make_bodies(), frames=200)
    written = {}
    for label, rollouts in (("two", walk.select([0, 1])), ("eight", walk)):
        write_report(tmp_path / label, rollouts, reference_rollout=reference, shown_bodies=LIMIT)
        written[label] = sorted(p.name for p in (tmp_path / label).iterdir())
    # One file per figure, whatever the number of bodies: nothing drawn per body.
    assert written["two"] == written["eight"] == ["gait_cycle.png", "gait_vs_bmi.png", "metrics.json", "report.md"]
    metrics = json.loads((tmp_path / "eight" / "metrics.json").read_text())
    shown = metrics["gait_cycle_bodies"]
    assert len(shown) == LIMIT and set(shown) < set(names) and list(metrics["bodies"]) == names
    figure = image.imread(tmp_path / "eight" / "gait_cycle.png")[..., :3]
    for name in names:
        drawn = _pixels_of(figure, name, 0.03)
        assert (drawn > 30) if name in shown else (drawn < 5), (name, drawn)
    text = (tmp_path / "eight" / "report.md").read_text()
    assert f"The curves of {LIMIT} of {COUNT} bodies" in text and all(f"| {n} |" in text for n in names)
    # Two bodies are within the bound: every body drawn, the caption says nothing of a subset.
    assert json.loads((tmp_path / "two" / "metrics.json").read_text())["gait_cycle_bodies"] == names[:2]
    assert "The curves of" not in (tmp_path / "two" / "report.md").read_text()
