"""Named bodies for the paper's five actors.

Each preset is a β and a gender; ``height_m``, ``mass_kg`` and ``bmi`` are what the shipped shape space
gives for it (:meth:`BodyBatch.height` and total mass; a test checks them to 1 cm / 1 kg). The βs were
solved with :func:`~shapeverse_warp.body.measure.betas_from_measurements` for round targets and rounded.

====== ====== ================ ======== ======= =====
name   gender betas            height m mass kg BMI
====== ====== ================ ======== ======= =====
base   male   (0.000, -0.143)  1.750    70.0    22.9
small_1 female (-1.000, -1.239) 1.550    44.0    18.3
small_2 male   (-0.667, -1.319) 1.700    52.0    18.0
large_1 female (0.429, 2.230)   1.650    100.0   36.7
large_2 male   (1.733, 2.108)   1.880    125.0   35.4
====== ====== ================ ======== ======= =====
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Preset:
    """A named body.

    Attributes:
        name: preset name.
        betas: shape parameters (β0 stature, β1 girth), population std devs.
        gender: "male", "female" or "neutral".
        height_m: standing height of the resulting body [m].
        mass_kg: total mass of the resulting body [kg].
        bmi: mass / height² [kg/m²].
    """

    name: str
    betas: tuple[float, ...]
    gender: str
    height_m: float
    mass_kg: float
    bmi: float


PRESETS: dict[str, Preset] = {
    p.name: p
    for p in (
        Preset("base", (0.0, -0.143), "male", 1.750, 70.0, 22.9),
        Preset("small_1", (-1.0, -1.239), "female", 1.550, 44.0, 18.3),
        Preset("small_2", (-0.667, -1.319), "male", 1.700, 52.0, 18.0),
        Preset("large_1", (0.429, 2.230), "female", 1.650, 100.0, 36.7),
        Preset("large_2", (1.733, 2.108), "male", 1.880, 125.0, 35.4),
    )
}
"""The five actors: base (average build), two slim (BMI ≈ 18) and two heavy (BMI ≈ 35–37) bodies."""
