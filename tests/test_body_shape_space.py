"""Shape space behaviour: monotonic β, presets, non-degenerate capsules, measurements, errors, CLI."""

import json

import numpy as np
import pytest

from shapeverse_warp.body.measure import betas_from_measurements
from shapeverse_warp.body.presets import PRESETS
from shapeverse_warp.body.select import bodies_from_args, resolve_bodies
from shapeverse_warp.body.shape_space import BETA_LIMIT, BETA_RANGE, GENDERS, ShapeSpace, bodies_from_betas
from shapeverse_warp.errors import BodyError


@pytest.mark.parametrize("gender", GENDERS)
def test_height_grows_with_beta0_and_mass_bmi_with_beta1(gender):
    grid = np.linspace(-3.0, 3.0, 13)
    tall = bodies_from_betas(np.stack([grid, np.full_like(grid, 0.5)], 1), gender=gender)
    assert np.all(np.diff(tall.height()) > 0.0)
    wide = bodies_from_betas(np.stack([np.full_like(grid, -0.5), grid], 1), gender=gender)
    bmi = wide.total_mass / wide.height() ** 2
    assert np.all(np.diff(wide.total_mass) > 0.0)
    assert np.all(np.diff(bmi) > 0.0)


def test_beta_units_follow_reference_stats():
    space = ShapeSpace.load()
    for g, gender in enumerate(GENDERS):
        mu_h, sd_h, bmi_med, sd_ln = space.stats[g]
        body = bodies_from_betas([1.0, 1.0], gender=gender)
        # β0 = 1 is one std above the mean stature; β1 = 1 multiplies the median BMI by exp(σ).
        assert abs(body.height()[0] - (mu_h + sd_h)) < 0.01
        assert abs(body.total_mass[0] / body.height()[0] ** 2 / (bmi_med * np.exp(sd_ln)) - 1.0) < 0.04


def test_neutral_is_mean_of_male_and_female():
    betas = np.array([[0.7, -1.2], [-2.0, 2.5]])
    m, f, n = (bodies_from_betas(betas, gender=g) for g in ("male", "female", "neutral"))
    np.testing.assert_allclose(n.capsule_radius, 0.5 * (m.capsule_radius + f.capsule_radius), atol=1e-6)
    np.testing.assert_allclose(n.mass, 0.5 * (m.mass + f.mass), rtol=1e-5)


@pytest.mark.parametrize("name", sorted(PRESETS))
def test_presets_hit_documented_height_and_mass(name):
    preset = PRESETS[name]
    body = resolve_bodies([name])
    assert body.names == [name] and body.gender == [preset.gender]
    assert abs(body.height()[0] - preset.height_m) < 0.01
    assert abs(body.total_mass[0] - preset.mass_kg) < 1.0
    assert abs(body.total_mass[0] / body.height()[0] ** 2 - preset.bmi) < 0.5


def test_presets_span_the_paper_range():
    bmi = {k: p.bmi for k, p in PRESETS.items()}
    assert 20 < bmi["base"] < 25 and abs(PRESETS["base"].height_m - 1.75) < 0.03
    assert all(17 < bmi[k] < 19 for k in ("small_1", "small_2"))
    assert all(34 < bmi[k] < 41 for k in ("large_1", "large_2"))


def test_capsules_not_degenerate_in_supported_range():
    grid = np.linspace(-BETA_LIMIT, BETA_LIMIT, 7)
    b0, b1 = np.meshgrid(grid, grid)
    betas = np.stack([b0.ravel(), b1.ravel()], 1)
    space = ShapeSpace.load()
    for gender in GENDERS:
        for extra in (0.0, BETA_LIMIT, -BETA_LIMIT):
            full = np.concatenate([betas, np.full((len(betas), space.beta_count - 2), extra)], 1)
            body = space.bodies_from_betas(full, gender=gender)
            assert np.all(body.capsule_radius > 0.008)
            assert np.all(2 * body.capsule_half_length + 2 * body.capsule_radius > 0.02)
            assert np.all(body.mass > 0.02)
            eig = np.linalg.eigvalsh(body.inertia)
            assert np.all(eig > 0.0)
            assert np.all((body.height() > 1.3) & (body.height() < 2.1))


@pytest.mark.parametrize("gender", GENDERS)
def test_wide_box_is_sane_and_reaches_adult_range(gender):
    """Over the whole supported box (β0, β1 in BETA_RANGE) capsules stay non-degenerate and height / BMI
    grow with β0 / β1; stature 1.45-2.05 m x BMI 16-45 is reachable, and resolve_bodies warns only outside
    the fitted population."""
    import warnings

    from shapeverse_warp.errors import ShapeExtrapolationWarning

    (low0, high0), (low1, high1) = BETA_RANGE
    b0, b1 = np.meshgrid(np.linspace(low0, high0, 23), np.linspace(low1, high1, 15), indexing="ij")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ShapeExtrapolationWarning)
        body = bodies_from_betas(np.stack([b0.ravel(), b1.ravel()], 1), gender=gender)
    assert np.all(body.capsule_radius > 0.008) and np.all(body.mass > 0.02)
    assert np.all(np.linalg.eigvalsh(body.inertia) > 0.0)
    height = body.height().reshape(b0.shape)
    bmi = (body.total_mass / body.height() ** 2).reshape(b0.shape)
    assert np.all(np.diff(height, axis=0) > 0.0) and np.all(np.diff(bmi, axis=1) > 0.0)
    for stature in (1.45, 2.05):
        for target_bmi in (16.0, 45.0):
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                beta = betas_from_measurements(stature, target_bmi * stature**2, gender=gender)
                reached = resolve_bodies([{"betas": beta.tolist(), "gender": gender}])
            assert abs(reached.height()[0] - stature) < 2e-3
            # 2.05 m and BMI 45 lie beyond every fitted population (men 1.44-1.99 m, women BMI <= 39.4).
            warned = any(issubclass(w.category, ShapeExtrapolationWarning) for w in caught)
            assert warned == (stature > 2.0 or target_bmi > 40.0)
    with warnings.catch_warnings():
        warnings.simplefilter("error", ShapeExtrapolationWarning)
        resolve_bodies([{"height": 1.70, "mass": 65.0, "gender": gender}])


@pytest.mark.parametrize("gender", GENDERS)
def test_measurements_round_trip(gender):
    for height, mass in ((1.72, 105.0), (1.60, 50.0), (1.80, 80.0)):
        beta = betas_from_measurements(height, mass, gender=gender)
        body = bodies_from_betas(beta, gender=gender)
        assert abs(body.height()[0] - height) < 0.002
        assert abs(body.total_mass[0] - mass) < 0.1
    beta = betas_from_measurements(1.7, bmi=30.0, gender=gender)
    body = bodies_from_betas(beta, gender=gender)
    assert abs(body.total_mass[0] / body.height()[0] ** 2 - 30.0) < 0.1


@pytest.mark.parametrize(
    "kwargs,field",
    [
        (dict(height_m=2.6, mass_kg=80.0), "height"),
        (dict(height_m=1.7, mass_kg=300.0), "height/mass"),
        (dict(height_m=1.7, mass_kg=20.0), "height/mass"),
        (dict(height_m=-1.0, mass_kg=70.0), "height"),
        (dict(height_m=1.7, mass_kg=float("nan")), "mass"),
        (dict(height_m=1.7), "mass"),
        (dict(height_m=1.7, mass_kg=70.0, gender="other"), "gender"),
    ],
)
def test_unreachable_measurements_raise(kwargs, field):
    with pytest.raises(BodyError, match=field):
        betas_from_measurements(**kwargs)


@pytest.mark.parametrize(
    "betas,needle",
    [([0.0, float("nan")], "nan"), ([float("inf"), 0.0], "inf"), ([0.5], "length 1"),
     ([0.0] * 9, "length 9"), ([0.0, 4.5], "4.5"), ([[0.0, 0.0], [-5.0, 0.0]], "betas\\[1\\]\\[0\\]"),
     ([0.0, 0.0, 3.5], "betas\\[0\\]\\[2\\]: 3.5")],
)
def test_bad_betas_raise(betas, needle):
    with pytest.raises(BodyError, match=needle):
        bodies_from_betas(betas)


def test_bad_specs_raise():
    with pytest.raises(BodyError, match="huge"):
        resolve_bodies(["huge"])
    with pytest.raises(BodyError, match="colour"):
        resolve_bodies([{"preset": "base", "colour": "red"}])
    with pytest.raises(BodyError, match="gender"):
        bodies_from_betas([0.0, 0.0], gender="robot")


def test_resolve_mixed_specs():
    batch = resolve_bodies(["large_2", {"betas": [0.5, 2.0]}, {"height": 1.72, "mass": 105, "name": "a"},
                            {"betas": "0.1,0.2,0.5", "gender": "female"}])
    assert batch.count == 4
    assert batch.names[0] == "large_2" and batch.names[2] == "a"
    assert batch.gender == ["male", "neutral", "neutral", "female"]
    assert batch.betas.shape == (4, 3) and batch.betas[0, 2] == 0.0
    assert abs(batch.height()[2] - 1.72) < 0.002 and abs(batch.total_mass[2] - 105) < 0.1


def test_cli_json(tmp_path, capsys):
    from shapeverse_warp.cli import main

    out = tmp_path / "sub" / "out.json"
    assert main(["body", "--height", "1.72", "--mass", "105", "--json", str(out)]) == 0
    doc = json.loads(out.read_text())
    assert {"betas", "height_m", "mass_kg", "bmi", "bodies"} <= set(doc)
    assert abs(doc["height_m"] - 1.72) < 0.002 and abs(doc["mass_kg"] - 105) < 0.1
    assert len(doc["bodies"]) == 22
    assert {"name", "parent", "joint_type", "length_m", "radius_m", "mass_kg", "com_m", "inertia_kgm2"} <= set(
        doc["bodies"][0])
    assert "BMI" in capsys.readouterr().out
    assert main(["body", "--preset", "large_1"]) == 0
    assert main(["body", "--betas", "0.5,2.0", "--gender", "male"]) == 0
    assert main(["body", "--betas", "0.5,nan"]) == 2
    assert "betas" in capsys.readouterr().err
    assert main(["body", "--height", "1.72"]) == 2
    assert main(["body", "--preset", "nobody"]) == 2


def test_bodies_from_args_default_is_base():
    import argparse

    from shapeverse_warp.body.select import add_body_arguments

    parser = argparse.ArgumentParser()
    add_body_arguments(parser)
    body = bodies_from_args(parser.parse_args([]))
    assert body.names == ["base"]
    body = bodies_from_args(parser.parse_args(["--preset", "small_1", "--gender", "neutral"]))
    assert body.gender == ["neutral"]
