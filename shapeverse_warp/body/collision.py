"""Which body pairs of one character may collide with each other: the pair sets of ``sim.self_collision_pairs``
and the pairs whose capsules overlap in the rest pose (excluded from self-collision).

Host NumPy on the skeleton and a :class:`~shapeverse_warp.body.character.BodyBatch`; the simulation
(``sim/world``) and the rest-pose tissue fit (``body/tissue``) both read them from here.
"""

from __future__ import annotations

import numpy as np

from shapeverse_warp.body.character import BodyBatch
from shapeverse_warp.body.skeleton import BODY_COUNT, BODY_PARENTS, SKELETON
from shapeverse_warp.errors import ConfigError
from shapeverse_warp.geometry import segment_distance

_ARM_BODIES = ("shoulder", "elbow", "wrist")
_LEG_BODIES = ("hip", "knee", "ankle", "toe")
_TRUNK_AND_THIGHS = ("pelvis", "spine1", "spine2", "spine3", "left_hip", "right_hip")
SELF_COLLISION_PAIR_SETS = ("all", "limbs")


def self_collision_pairs(kind: str = "all") -> list[tuple[int, int]]:
    """Body pairs (i < j) of one character that may collide, before the rest-overlap filter.

    ``all``: every pair that is not parent and child. ``limbs``: only the pairs that touch in human motion —
    each upper arm, forearm and hand against the pelvis, spine and both thighs, and every body of one leg
    against every body of the other (hands against the head, arm against arm, feet against the trunk are not
    checked).
    """
    if kind not in SELF_COLLISION_PAIR_SETS:
        raise ConfigError(f"sim.self_collision_pairs: expected one of {list(SELF_COLLISION_PAIR_SETS)}, got {kind!r}")
    non_adjacent = [(i, j) for i in range(BODY_COUNT) for j in range(i + 1, BODY_COUNT)
                    if BODY_PARENTS[j] != i and BODY_PARENTS[i] != j]
    if kind == "all":
        return non_adjacent
    index = {spec.name: k for k, spec in enumerate(SKELETON)}
    arms = [index[f"{side}_{part}"] for side in ("left", "right") for part in _ARM_BODIES]
    trunk = [index[name] for name in _TRUNK_AND_THIGHS]
    left_leg = [index[f"left_{part}"] for part in _LEG_BODIES]
    right_leg = [index[f"right_{part}"] for part in _LEG_BODIES]
    wanted = {tuple(sorted((a, t))) for a in arms for t in trunk}
    wanted |= {tuple(sorted((a, b))) for a in left_leg for b in right_leg}
    return [pair for pair in non_adjacent if pair in wanted]


def rest_overlap_pairs(bodies: BodyBatch, margin: float = 0.01) -> list[tuple[int, int]]:
    """Body pairs (not parent-child) whose capsules overlap in the rest pose in any character.

    Those pairs are excluded from self-collision: at rest they would push each other apart forever.
    """
    pos = bodies.rest_positions()
    center = pos + bodies.capsule_center
    half = bodies.capsule_axis * bodies.capsule_half_length[..., None]
    ends_a, ends_b = center - half, center + half
    pairs = set()
    t = np.linspace(0.0, 1.0, 33)
    # Sampled points along every capsule axis, (N, B, 33, 3); all characters of a pair at once.
    samples = ends_a[:, :, None] + (ends_b - ends_a)[:, :, None] * t[None, None, :, None]
    for i in range(BODY_COUNT):
        for j in range(i + 1, BODY_COUNT):
            if BODY_PARENTS[j] == i or BODY_PARENTS[i] == j:
                continue
            reach = bodies.capsule_radius[:, i] + bodies.capsule_radius[:, j] + margin
            # The exact distance bounds the sampled one from below: only characters it cannot rule out
            # are sampled (same result as sampling all, far cheaper for thousands of bodies).
            exact = segment_distance(ends_a[:, i], ends_b[:, i], ends_a[:, j], ends_b[:, j])
            candidates = np.flatnonzero(exact < reach)
            for start in range(0, len(candidates), 1024):
                sel = candidates[start:start + 1024]
                a, b = samples[sel, i], samples[sel, j]
                gap = np.sqrt(np.min(np.sum((a[:, :, None] - b[:, None]) ** 2, axis=-1), axis=(1, 2)))
                if np.any(gap < reach[sel]):
                    pairs.add((i, j))
                    break
    return sorted(pairs)
