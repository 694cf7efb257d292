"""Build the shipped shape space (shapeverse_warp/body/data/shape_space_v1.npz) from a seeded anny population.

For each gender, a population of adults is drawn from anny's phenotype space (seeded, so the output is
reproducible), each body is fitted with capsules (:mod:`shapeverse_warp.body.anny_fit`), and every capsule
parameter is regressed on (stature, BMI) standardised by the reference adult distribution stored in the
file (β0 = stature z-score, β1 = log-BMI z-score). Residual principal components give β2…. Held-out RMS
errors are printed and stored in the file's metadata.

Usage: python scripts/build_shape_space.py [--out PATH] [--train 300] [--test 60] [--seed 20231113]
Needs anny, torch and trimesh (the dev extra). Runtime here: see docs/BODY.md.
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np

from shapeverse_warp.body import shape_space as ss
from shapeverse_warp.body.anny_fit import fit_anny

# anny phenotype ranges per gender (anny units). Adults (age ≈ 0.8); height ranges chosen to give
# stature ≈ 1.40–1.98 m; weight up with muscle down reaches BMI ≈ 40 (women need weight > 1, which
# anny allows with extrapolate_phenotypes=True).
PHENOTYPE_RANGES = {
    "male": dict(gender=(0.0, 0.0), age=(0.77, 0.83), height=(0.07, 0.58), weight=(0.0, 1.0),
                 muscle=(0.0, 0.8), proportions=(0.35, 0.65)),
    "female": dict(gender=(1.0, 1.0), age=(0.77, 0.83), height=(0.16, 0.66), weight=(0.0, 1.3),
                   muscle=(0.0, 0.7), proportions=(0.35, 0.65)),
}
STATURE_RANGE = (1.40, 2.00)
BMI_RANGE = (15.0, 44.0)
RESIDUAL_COMPONENTS = 4
MASS_SCALE_FOR_PCA = 0.01
"""Residual PCA weights masses by this [m/kg] so that 1 kg counts like 1 cm."""


def sample_population(gender: str, count: int, rng: np.random.Generator) -> list:
    """Draw phenotypes, fit them, keep those inside the stature/BMI ranges; returns CapsuleFits."""
    ranges = PHENOTYPE_RANGES[gender]
    fits = []
    while len(fits) < count:
        batch = 32
        phen = {k: rng.uniform(lo, hi, batch) for k, (lo, hi) in ranges.items()}
        for fit in fit_anny(phen):
            bmi = fit.total_mass / fit.height**2
            if STATURE_RANGE[0] <= fit.height <= STATURE_RANGE[1] and BMI_RANGE[0] <= bmi <= BMI_RANGE[1]:
                fits.append(fit)
    return fits[:count]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=ss.DEFAULT_PATH)
    parser.add_argument("--train", type=int, default=300, help="bodies per gender to fit the regression")
    parser.add_argument("--test", type=int, default=60, help="held-out bodies per gender")
    parser.add_argument("--seed", type=int, default=20231113)
    args = parser.parse_args(argv)
    start = time.time()
    rng = np.random.default_rng(args.seed)
    coef = {}
    residuals = []
    report = {}
    ranges = {}
    for gender in ("male", "female"):
        fits = sample_population(gender, args.train + args.test, rng)
        params = np.stack([ss.flatten_fit(f) for f in fits])
        betas = np.stack([ss.betas_of(gender, f.height, f.total_mass) for f in fits])
        train, test = slice(0, args.train), slice(args.train, None)
        features = ss.features(betas[:, 0], betas[:, 1])
        w, *_ = np.linalg.lstsq(features[train], params[train], rcond=None)
        coef[gender] = w
        residuals.append(params[train] - features[train] @ w)
        pred = features[test] @ w
        report[gender] = ss.error_report(pred, params[test])
        report[gender]["train_rms"] = ss.error_report(features[train] @ w, params[train])
        heights = np.array([f.height for f in fits])
        bmis = np.array([f.total_mass / f.height**2 for f in fits])
        ranges[gender] = dict(height_m=[float(heights.min()), float(heights.max())],
                              bmi=[float(bmis.min()), float(bmis.max())],
                              hull_over_mesh=float(np.mean([f.hull_volume.sum() / f.mesh_volume for f in fits])))
        print(gender, json.dumps(report[gender]["heldout"] if "heldout" in report[gender] else report[gender]))
    coef["neutral"] = 0.5 * (coef["male"] + coef["female"])

    res = np.concatenate(residuals)
    weight = ss.pca_weights()
    _, sing, vt = np.linalg.svd(res * weight, full_matrices=False)
    scores_std = sing[:RESIDUAL_COMPONENTS] / np.sqrt(res.shape[0] - 1)
    components = (vt[:RESIDUAL_COMPONENTS] * scores_std[:, None]) / weight  # β_k = 1 is one std of PC k
    explained = (sing**2 / np.sum(sing**2))[:RESIDUAL_COMPONENTS]

    meta = {
        "version": ss.FORMAT_VERSION,
        "source": "anny (rig game_engine, topology anny), seeded population, scripts/build_shape_space.py",
        "seed": args.seed,
        "train_per_gender": args.train,
        "test_per_gender": args.test,
        "density_kg_m3": ss.DENSITY_KG_M3,
        "phenotype_ranges": PHENOTYPE_RANGES,
        "population_ranges": ranges,
        "heldout_error": report,
        "residual_explained_fraction": [float(x) for x in explained],
        "build_seconds": round(time.time() - start, 1),
    }
    ss.save(args.out, coef, components, meta)
    print(f"wrote {args.out} in {time.time() - start:.0f} s; residual PCs explain {np.round(explained, 3)}")
    return 0


if __name__ == "__main__":
    os.environ.setdefault("WARP_QUIET", "1")
    raise SystemExit(main())
