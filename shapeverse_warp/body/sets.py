"""Named evaluation sets of bodies (``export.body_set``): body specs that an evaluation rolls out instead of
the experiment's ``body.bodies``.

``bmi_sweep``: BMI swept within each sex at one stature per sex, so that a difference between two of its
bodies is one of build alone (not of sex, hip width or leg length). Statures: women 1.63 m, men 1.76 m, the
heights of the BMI sweep in issue 34, 1 cm above the shape space's reference statures (``REFERENCE_STATS``
in :mod:`~shapeverse_warp.body.shape_space`: women 1.62 m, men 1.75 m, round figures typical of adult
surveys); BMI 19, 25, 30, 35, 40, 45 kg/m² (normal weight to class III obesity, the top of the supported
16–45). Mass = BMI · height². Names ``f163_bmi19`` … ``m176_bmi45``.

Pure data: nothing here builds a body (:func:`~shapeverse_warp.body.select.resolve_bodies` does).
"""

from __future__ import annotations

from shapeverse_warp.errors import BodyError

SWEEP_HEIGHTS = {"female": 1.63, "male": 1.76}
"""Stature of the sweep per sex [m] (the module docstring gives the source)."""

SWEEP_BMIS = (19.0, 25.0, 30.0, 35.0, 40.0, 45.0)
"""The sweep's BMI values [kg/m²]."""

SWEEP_LOW_BMI = 19.0
SWEEP_HIGH_BMI = 40.0
"""The two BMI values whose difference the sweep's literature verdicts judge (and Figure 2 shows)."""


def sweep_name(gender: str, height: float, bmi: float) -> str:
    """``f163_bmi19``: sex initial, stature in cm, BMI."""
    return f"{gender[0]}{round(100 * height):d}_bmi{bmi:g}"


def bmi_sweep_specs(heights: dict | None = None, bmis=SWEEP_BMIS) -> list[dict]:
    """The ``bmi_sweep`` body specs: women first, then men, each in rising BMI; ``{height, mass, gender,
    name}`` with mass = BMI · height² [kg] (rounded to 1 g)."""
    heights = SWEEP_HEIGHTS if heights is None else heights
    return [{"height": float(h), "mass": round(float(b) * float(h) ** 2, 3), "gender": g,
             "name": sweep_name(g, float(h), float(b))}
            for g, h in heights.items() for b in bmis]


BODY_SETS = {"bmi_sweep": bmi_sweep_specs}
"""``export.body_set`` name -> function returning the set's body specs."""


def body_set_specs(name: str) -> list[dict]:
    """The body specs of the named set; BodyError naming the sets for an unknown one."""
    if name not in BODY_SETS:
        raise BodyError(f"export.body_set: {name!r} is not one of {', '.join(BODY_SETS)}")
    return BODY_SETS[name]()


SHOWN_BODIES = 6
"""The most bodies a picture of a set shows (the preview, Figure 2): ``export.preview_bodies``' default."""


def spanning_subset(names, genders, heights, bmis, limit: int = SHOWN_BODIES) -> tuple[list[int], dict]:
    """At most ``limit`` bodies that span a set, for a picture that cannot show them all: per sex (in the order
    the sexes first appear) the lowest and the highest BMI, then the shortest and the tallest of all, then the
    body farthest (height in 10 cm, BMI in 5 kg/m² steps) from those already chosen, until ``limit``.

    Returns:
        (indices into the set, ascending; index -> the reasons it was chosen, e.g. ["lowest BMI (female)"]).
        Every body when the set has at most ``limit`` (or ``limit`` <= 0), with no reasons.
    """
    import math

    count = len(names)
    if limit <= 0 or count <= limit:
        return list(range(count)), {}
    heights = [float(h) for h in heights]
    bmis = [float(b) for b in bmis]
    reasons: dict[int, list] = {}

    def take(index: int, why: str) -> None:
        if index in reasons or len(reasons) < limit:
            reasons.setdefault(index, []).append(why)

    for sex in dict.fromkeys(str(g) for g in genders):
        members = [i for i in range(count) if str(genders[i]) == sex and math.isfinite(bmis[i])]
        if members:
            take(min(members, key=lambda i: bmis[i]), f"lowest BMI ({sex})")
            take(max(members, key=lambda i: bmis[i]), f"highest BMI ({sex})")
    sized = [i for i in range(count) if math.isfinite(heights[i])]
    if sized:
        take(min(sized, key=lambda i: heights[i]), "shortest")
        take(max(sized, key=lambda i: heights[i]), "tallest")

    def point(i: int) -> tuple[float, float]:
        height, bmi = heights[i], bmis[i]
        return (height / 0.10 if math.isfinite(height) else 0.0, bmi / 5.0 if math.isfinite(bmi) else 0.0)

    while len(reasons) < limit:
        rest = [i for i in range(count) if i not in reasons]
        chosen = [point(i) for i in reasons] or [point(rest[0])]
        far = max(rest, key=lambda i: min(math.dist(point(i), c) for c in chosen))
        reasons[far] = ["farthest from the others"]
    return sorted(reasons), reasons


_KINDS = ("lowest BMI of each sex", "highest BMI of each sex", "shortest", "tallest", "farthest from the others")


def subset_words(shown: list[int], reasons: dict[int, list], count: int) -> str:
    """``6 of 55 bodies (lowest BMI of each sex, highest BMI of each sex, shortest, tallest)``: what a picture
    of a :func:`spanning_subset` shows."""
    given = {why.split(" (")[0] + (" of each sex" if " (" in why else "") for i in shown for why in reasons.get(i, [])}
    kinds = [kind for kind in _KINDS if kind in given]
    return f"{len(shown)} of {count} bodies" + (f" ({', '.join(kinds)})" if kinds else "")


__all__ = ["BODY_SETS", "SHOWN_BODIES", "SWEEP_BMIS", "SWEEP_HEIGHTS", "SWEEP_HIGH_BMI", "SWEEP_LOW_BMI",
           "body_set_specs", "bmi_sweep_specs", "spanning_subset", "subset_words", "sweep_name"]
