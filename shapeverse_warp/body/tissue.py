"""Geometry adjustments of fitted bodies: straight legs, hips abducted by girth, thigh soft tissue, per-body
rest-overlap removal.

The capsule fit copies two things from the mesh that the simulation does not want:

* The mesh's leg splay. The fitted rest pose has the knees 3-4 cm and the ankles 7-9 cm further out than the hips; the
  reference clip's joint rotations are applied to this skeleton unchanged, so every body walks with the splay
  added to its step width (21-25 cm instead of the ~8-13 cm of adult walking).
* Rest-pose contacts, handled per batch. ``body.collision.rest_overlap_pairs`` switches a pair's self-collision
  off for the whole batch when it overlaps at rest in any body, so one heavy body turns thigh-thigh contact
  off in every world. Shrinking the two capsules of that one body to a small rest gap instead keeps the
  pair on everywhere.

Thigh soft tissue adds what a convex-hull capsule under-represents on heavy bodies: thighs that touch as soon
as the hip adducts; the hip abduction turns a heavy body's legs outward at rest, the girth between the thighs
holding the knees apart, so its reference steps wider too (the fitted hip joints move together as BMI rises).
:func:`adjust_geometry` does all four, each optional, on a copy of the batch.
"""

from __future__ import annotations

import numpy as np

from shapeverse_warp.body.character import BodyBatch
from shapeverse_warp.body.collision import self_collision_pairs
from shapeverse_warp.body.skeleton import BODY_NAMES, body_index
from shapeverse_warp.geometry import segment_distance

__all__ = ["adjust_geometry"]

_SIDES = ("left", "right")
_MIN_RADIUS_FRACTION = 0.5
"""A rest-overlap shrink never takes a radius below this fraction of the radius the caller passed in."""
_TOL = 1e-12
"""Shrink [m] below which a pair counts as resolved: rounding must not keep the loop going."""


def _rotation_to_sagittal(v: np.ndarray) -> np.ndarray:
    """Rotations about x taking each segment vector into the x-z plane, pointing down: (N, 3) -> (N, 3, 3).

    R v = (v_x, 0, -hypot(v_y, v_z)): length and sagittal component kept, lateral component removed.
    """
    vy, vz = v[:, 1], v[:, 2]
    length = np.hypot(vy, vz)
    safe = np.where(length > 1e-12, length, 1.0)
    # cos θ = -v_z/L, sin θ = -v_y/L solves (R v)_y = 0, (R v)_z = -L; a zero-length y-z part keeps identity.
    c = np.where(length > 1e-12, -vz / safe, 1.0)
    s = np.where(length > 1e-12, -vy / safe, 0.0)
    rot = np.zeros((len(v), 3, 3))
    rot[:, 0, 0] = 1.0
    rot[:, 1, 1], rot[:, 1, 2] = c, -s
    rot[:, 2, 1], rot[:, 2, 2] = s, c
    return rot


def _capsule_segments(bodies: BodyBatch) -> tuple[np.ndarray, np.ndarray]:
    """World end points of every capsule's axis segment at rest [m], each (N, B, 3)."""
    center = bodies.rest_positions() + bodies.capsule_center
    half = bodies.capsule_axis * bodies.capsule_half_length[..., None]
    return center - half, center + half


def _lowest_point(bodies: BodyBatch) -> np.ndarray:
    """z of the lowest capsule point at rest [m], (N,)."""
    return bodies._capsule_z_extent()[0]


def _rotation_about_x(angle: np.ndarray) -> np.ndarray:
    """Rotations by ``angle`` [rad] about the x axis, (N,) -> (N, 3, 3)."""
    c, s = np.cos(angle), np.sin(angle)
    rot = np.zeros((len(angle), 3, 3))
    rot[:, 0, 0] = 1.0
    rot[:, 1, 1], rot[:, 1, 2] = c, -s
    rot[:, 2, 1], rot[:, 2, 2] = s, c
    return rot


def _turn_segment(out: BodyBatch, seg: str, child: str, rot: np.ndarray) -> np.ndarray:
    """Turn the rigid segment ``seg`` about its own joint by ``rot`` (N, 3, 3), in place: its geometry (capsule
    centre and axis, COM, inertia I' = R I Rᵀ) and the offset of its ``child``'s joint. All body frames are
    world-aligned at rest, so turning the body-frame vectors by R is the same as turning the segment about its
    joint. Returns the child's joint offset before the turn, (N, 3)."""
    b, k = body_index(seg), body_index(child)
    before = out.joint_offset[:, k].copy()
    out.joint_offset[:, k] = np.einsum("nij,nj->ni", rot, before)
    out.capsule_center[:, b] = np.einsum("nij,nj->ni", rot, out.capsule_center[:, b])
    out.capsule_axis[:, b] = np.einsum("nij,nj->ni", rot, out.capsule_axis[:, b])
    out.com[:, b] = np.einsum("nij,nj->ni", rot, out.com[:, b])
    out.inertia[:, b] = np.einsum("nij,njk,nlk->nil", rot, out.inertia[:, b], rot)
    return before


def _leg_segments(side: str) -> tuple[tuple[str, str], tuple[str, str]]:
    """(segment body, child body) of the thigh and the shank of one side."""
    return (f"{side}_hip", f"{side}_knee"), (f"{side}_knee", f"{side}_ankle")


def _straighten_legs(out: BodyBatch, entries: list[dict]) -> None:
    """Remove the frontal-plane splay of both legs of every body, in place (see :func:`adjust_geometry`)."""
    for side in _SIDES:
        # (segment body whose geometry turns, child whose joint offset is the segment vector)
        for seg, child in _leg_segments(side):
            rot = _rotation_to_sagittal(out.joint_offset[:, body_index(child)])
            before = _turn_segment(out, seg, child, rot)
            for n, entry in enumerate(entries):
                entry["straighten"].append({
                    "segment": seg,
                    "lateral_removed_m": float(before[n, 1]),
                    "angle_deg": float(np.degrees(np.arctan2(rot[n, 2, 1], rot[n, 1, 1]))),
                })
    # Foot and toe keep their own geometry (the sole stays flat); their offsets are relative to the ankle, so
    # they are carried along without change. The straightened legs are longer in z (the lateral part of each
    # segment went into z), so the root is re-lowered to put the lowest capsule point back on z = 0.
    _stand_on_ground(out, entries)


def _stand_on_ground(out: BodyBatch, entries: list[dict]) -> None:
    """Move the root so the lowest capsule point is on z = 0, in place (recorded in ``root_dz_m``)."""
    low = _lowest_point(out)
    out.joint_offset[:, 0, 2] -= low
    for n, entry in enumerate(entries):
        entry["root_dz_m"] += float(-low[n])


def _abduct_hips(out: BodyBatch, degrees_per_bmi: float, bmi: np.ndarray, bmi_threshold: float,
                 entries: list[dict]) -> None:
    """Turn each whole leg outward about its hip joint by ``degrees_per_bmi · max(0, BMI − bmi_threshold)``, in
    place (see :func:`adjust_geometry`)."""
    angle = np.radians(degrees_per_bmi * np.maximum(0.0, bmi - bmi_threshold))
    for side, sign in zip(_SIDES, (1.0, -1.0), strict=True):
        # The left leg lies at +y: a positive turn about x takes a downward segment towards +y (outward); the
        # right leg turns the other way. The hip's joint does not move; the knee (its offset in the thigh) and
        # the ankle (its offset in the shank) go out with the rigid leg, the foot and toe carried along flat.
        rot = _rotation_about_x(sign * angle)
        thigh, shank = _leg_segments(side)
        _turn_segment(out, *thigh, rot)
        _turn_segment(out, *shank, rot)
    for n, entry in enumerate(entries):
        entry["hip_abduction_deg"] = float(np.degrees(angle[n]))
    _stand_on_ground(out, entries)


def _add_thigh_tissue(out: BodyBatch, thigh_tissue: float, bmi: np.ndarray, bmi_threshold: float,
                      entries: list[dict]) -> None:
    """Grow the thigh capsule radii with BMI, in place (see :func:`adjust_geometry`)."""
    added = thigh_tissue * np.maximum(0.0, bmi - bmi_threshold)
    for side in _SIDES:
        out.capsule_radius[:, body_index(f"{side}_hip")] += added
    for n, entry in enumerate(entries):
        entry["thigh_tissue_m"] = float(added[n])


def _mirror_groups(pairs) -> list[list[int]]:
    """Indices into ``pairs`` grouped with their left-right mirror image (a pair alone if it has none)."""
    def mirror(b):
        name = BODY_NAMES[b]
        swapped = name.replace("left_", "\0").replace("right_", "left_").replace("\0", "right_")
        return body_index(swapped)

    where = {tuple(sorted(pair)): k for k, pair in enumerate(pairs)}
    groups, seen = [], set()
    for k, (i, j) in enumerate(pairs):
        if k in seen:
            continue
        other = where.get(tuple(sorted((mirror(i), mirror(j)))), k)
        group = sorted({k, other})
        seen.update(group)
        groups.append(group)
    return groups


def _resolve_rest_overlap(out: BodyBatch, original_radius: np.ndarray, pairs, gap: float,
                          entries: list[dict]) -> None:
    """Shrink the radii of pairs closer than ``gap`` at rest, per body, in place (see :func:`adjust_geometry`)."""
    pairs = [(int(i), int(j)) for i, j in pairs]
    if not pairs:
        return
    first = np.array([i for i, _ in pairs])
    second = np.array([j for _, j in pairs])
    groups = _mirror_groups(pairs)
    ends_a, ends_b = _capsule_segments(out)  # radii do not move the axes: computed once
    dist = np.stack([segment_distance(ends_a[:, i], ends_b[:, i], ends_a[:, j], ends_b[:, j]) for i, j in pairs],
                    axis=1)  # (N, P)
    radius = out.capsule_radius.astype(np.float64)
    floor = _MIN_RADIUS_FRACTION * original_radius
    for n in np.flatnonzero((dist - radius[:, first] - radius[:, second] < gap).any(axis=1)):
        r = radius[n]
        given_up = set()
        # Largest overlap first, re-measured after every step: shrinking heavy thighs apart often clears the
        # thigh-shank pairs too, which shrinking every pair at once would shrink for nothing. A pair and its
        # mirror image go together (each body taking the larger of their shrinks), so left and right stay alike.
        while True:
            need = 0.5 * (gap - (dist[n] - r[first] - r[second]))  # shrink per radius, (P,)
            open_groups = [g for g in groups if any(need[k] > _TOL and k not in given_up for k in g)]
            if not open_groups:
                break
            group = max(open_groups, key=lambda g: max(need[k] for k in g if k not in given_up))
            shrink = {}
            for k in group:
                if need[k] <= _TOL or k in given_up:
                    continue
                i, j = pairs[k]
                record = {"pair": (BODY_NAMES[i], BODY_NAMES[j]), "gap_before_m": float(gap - 2.0 * need[k]),
                          "shrink_each_m": float(need[k])}
                if r[i] - need[k] < floor[n, i] or r[j] - need[k] < floor[n, j]:
                    # More than half a radius would go: not a fit artefact to trim but a real overlap. Left as it
                    # is (the batch filter then switches the pair off) and reported.
                    given_up.add(k)
                    entries[n]["unresolved"].append(record)
                    continue
                entries[n]["shrink"].append(record)
                shrink[i] = max(shrink.get(i, 0.0), need[k])
                shrink[j] = max(shrink.get(j, 0.0), need[k])
            for b, amount in shrink.items():
                r[b] -= amount
    out.capsule_radius[:] = radius


def adjust_geometry(bodies: BodyBatch, *, thigh_tissue: float = 0.0, bmi_threshold: float = 22.0,
                    straighten_legs: bool = False, hip_abduction: float = 0.0, resolve_rest_overlap: bool = False,
                    pairs: list[tuple[int, int]] | None = None, gap: float = 0.012,
                    report: dict | None = None) -> BodyBatch:
    """A copy of ``bodies`` with straightened legs, thigh soft tissue and per-body rest overlaps removed.

    The steps run in this order, each only when asked for:

    1. ``straighten_legs``: each thigh (``*_hip`` body) and shank (``*_knee`` body) turns about the world x
       axis, about its own joint, until its segment (hip→knee, knee→ankle joint offset) lies in the x-z
       plane: segment length and sagittal (x) component kept, lateral (y) component gone. Its capsule
       centre and axis, COM and inertia (I' = R I Rᵀ) turn with it; foot and toe are carried along
       unturned (flat soles). Masses are unchanged. Knees and ankles end directly below the hips
       (same |y|), and the root joint offset's z is recomputed so the lowest capsule point is on z = 0.
    2. ``hip_abduction`` > 0: each whole leg (thigh, shank, and the foot and toe carried along flat) turns
       outward about its hip joint, about the world x axis, by ``hip_abduction * max(0, BMI - bmi_threshold)``
       degrees: the soft tissue between heavy thighs holds the knees apart at rest. The rest pose is the
       zero of every joint angle, so the reference clip played on this skeleton (the retargeted reference,
       :func:`shapeverse_warp.motion.retarget`) steps wider by about 2 · leg length · sin(angle) as well. The
       root is lowered again so the lowest capsule point is on z = 0.
    3. ``thigh_tissue`` > 0: both thigh capsule radii grow by
       ``thigh_tissue * max(0, BMI - bmi_threshold)``. Mass and inertia are unchanged: the tissue is already
       in the fitted mass, only the collision capsule grows.
    4. ``resolve_rest_overlap``: for each pair of ``pairs`` whose capsules' surface distance at rest
       (axis-segment distance - r_i - r_j) is below ``gap`` in body n, both radii of body n alone shrink
       by the same amount so that the distance becomes ``gap``. Pairs are handled largest overlap first and
       re-measured after each (a shrink often clears other pairs of the same body); a pair and its
       left-right mirror image are handled together, each body taking the larger shrink, so the mirror
       pair may end slightly wider than ``gap``. No radius goes below half the radius passed in; a pair
       that would need more is left unchanged and reported as unresolved.

    BMI = total mass / height² with the height of :meth:`BodyBatch.height` after step 1, the same value for
    steps 2 and 3. The lowest capsule point keeps its height through steps 3 and 4 (the root is moved if a radius change
    moved it). With every step off the result equals the input.

    Args:
        bodies: the batch to adjust; not modified.
        thigh_tissue: soft-tissue radius added per BMI unit above the threshold [m per kg/m²]; 0 = none.
        bmi_threshold: BMI below which no tissue is added [kg/m²].
        straighten_legs: remove the legs' frontal-plane splay (step 1).
        hip_abduction: rest abduction of each leg per BMI unit above the threshold [degrees per kg/m²]; 0 = none
            (step 2).
        resolve_rest_overlap: shrink capsules that touch at rest, per body (step 4).
        pairs: body-index pairs checked in step 4; default ``body.collision.self_collision_pairs("limbs")``.
        gap: surface distance step 4 leaves between the capsules of a pair [m]. Above the 1 cm margin of
            ``body.collision.rest_overlap_pairs``, so that filter no longer switches the resolved pairs off.
        report: optional dict, filled in place: ``report["bodies"]`` is one dict per body with its
            ``name``, ``straighten`` (per segment: ``lateral_removed_m`` [m], ``angle_deg``),
            ``root_dz_m`` [m], ``bmi`` [kg/m²], ``hip_abduction_deg`` (each leg's rest abduction [°]),
            ``thigh_tissue_m`` (radius added per thigh [m]),
            ``shrink`` and ``unresolved`` (per pair: ``pair`` names, ``gap_before_m`` [m],
            ``shrink_each_m`` [m]); ``report["unresolved"]`` lists (body name, pair names) left overlapping.

    Returns:
        A new :class:`BodyBatch`.

    Raises:
        ValueError: a negative ``thigh_tissue``, ``hip_abduction`` or ``gap``.
    """
    if thigh_tissue < 0.0:
        raise ValueError(f"thigh_tissue: expected >= 0 m per BMI unit, got {thigh_tissue}")
    if hip_abduction < 0.0:
        raise ValueError(f"hip_abduction: expected >= 0 degrees per BMI unit, got {hip_abduction}")
    if gap < 0.0:
        raise ValueError(f"gap: expected >= 0 m, got {gap}")
    out = bodies.select(slice(None))  # a deep copy: every array copied
    original_radius = bodies.capsule_radius.astype(np.float64)
    entries = [{"name": name, "straighten": [], "root_dz_m": 0.0, "bmi": None, "hip_abduction_deg": 0.0,
                "thigh_tissue_m": 0.0, "shrink": [], "unresolved": []} for name in out.names]

    if straighten_legs:
        _straighten_legs(out, entries)
    bmi = out.total_mass / out.height() ** 2
    for n, entry in enumerate(entries):
        entry["bmi"] = float(bmi[n])
    if hip_abduction > 0.0:
        _abduct_hips(out, hip_abduction, bmi, bmi_threshold, entries)
    low_before = _lowest_point(out)
    if thigh_tissue > 0.0:
        _add_thigh_tissue(out, thigh_tissue, bmi, bmi_threshold, entries)
    if resolve_rest_overlap:
        if pairs is None:
            pairs = self_collision_pairs("limbs")
        _resolve_rest_overlap(out, original_radius, pairs, gap, entries)
    if thigh_tissue > 0.0 or resolve_rest_overlap:
        # A radius change at the lowest capsule (a foot) would lift or sink the standing body.
        shift = _lowest_point(out) - low_before
        out.joint_offset[:, 0, 2] -= shift
        for n, entry in enumerate(entries):
            entry["root_dz_m"] += float(-shift[n])

    if report is not None:
        report["bodies"] = entries
        report["unresolved"] = [(e["name"], rec["pair"]) for e in entries for rec in e["unresolved"]]
    return out
