"""Self-collision pair sets and contact capacity: which capsule pairs of one character collide, that the
engine honours the choice, and that the capacity sized to the pairs changes nothing but memory."""

import dataclasses

import numpy as np
import pytest
from sim_driver import SimDriver

from shapeverse_warp.body.collision import rest_overlap_pairs, self_collision_pairs
from shapeverse_warp.body.presets import PRESETS
from shapeverse_warp.body.select import resolve_bodies
from shapeverse_warp.body.skeleton import BODY_NAMES, BODY_PARENTS
from shapeverse_warp.errors import ConfigError
from shapeverse_warp.sim.world import (
    CAPACITY,
    DEFAULT_GAINS,
    CharacterWorlds,
    ControlConfig,
    SimConfig,
)

ARM = {f"{side}_{part}" for side in ("left", "right") for part in ("shoulder", "elbow", "wrist")}
TRUNK = {"pelvis", "spine1", "spine2", "spine3", "left_hip", "right_hip"}
LEFT_LEG = {"left_hip", "left_knee", "left_ankle", "left_toe"}
RIGHT_LEG = {"right_hip", "right_knee", "right_ankle", "right_toe"}


def _names(pairs):
    return {frozenset((BODY_NAMES[i], BODY_NAMES[j])) for i, j in pairs}


def test_limbs_are_arms_against_trunk_and_leg_against_leg():
    expected = {frozenset((a, t)) for a in ARM for t in TRUNK}
    expected |= {frozenset((a, b)) for a in LEFT_LEG for b in RIGHT_LEG}
    expected = {pair for pair in expected if len(pair) == 2}
    parent_child = {frozenset((BODY_NAMES[b], BODY_NAMES[p])) for b, p in enumerate(BODY_PARENTS) if p >= 0}
    assert _names(self_collision_pairs("limbs")) == expected - parent_child
    # 6 arm bodies x 6 trunk bodies + 4 x 4 leg bodies; none of them is a parent-child pair.
    assert len(self_collision_pairs("limbs")) == 6 * 6 + 4 * 4
    every = _names(self_collision_pairs("all"))
    assert every.isdisjoint(parent_child) and len(every) == 22 * 21 // 2 - 21
    assert _names(self_collision_pairs("limbs")) <= every
    for absent in (("left_wrist", "head"), ("left_wrist", "right_wrist"), ("left_toe", "spine3")):
        assert frozenset(absent) not in _names(self_collision_pairs("limbs"))
    with pytest.raises(ConfigError, match="sim.self_collision_pairs"):
        self_collision_pairs("arms")


def _fall(pairs, frames=90, **capacity):
    """The presets with zero gains fall from the rest pose; returns (self-contact body pairs seen, final body
    positions, the solver's data)."""
    bodies = resolve_bodies(list(PRESETS))
    zero = ControlConfig(gains={group: [0.0, 0.0, 0.0] for group in DEFAULT_GAINS})
    cfg = dataclasses.replace(SimConfig(), self_collision_pairs=pairs, **capacity)
    worlds = SimDriver(CharacterWorlds(bodies, cfg, zero, device="cpu"))
    shape_body = worlds.model.shape_body.numpy()
    geom_shape = worlds.solver.mjc_geom_to_newton_shape.numpy()
    data = worlds.solver.mjw_data
    seen = set()
    for _ in range(frames):
        worlds.step()
        count = int(data.nacon.numpy()[0])
        geoms, world_of = data.contact.geom.numpy()[:count], data.contact.worldid.numpy()[:count]
        for (g0, g1), w in zip(geoms, world_of):
            b0, b1 = shape_body[geom_shape[w, g0]], shape_body[geom_shape[w, g1]]
            if b0 >= 0 and b1 >= 0:
                seen.add(tuple(sorted((int(b0) % 22, int(b1) % 22))))
    worlds.read_state()
    return seen, worlds.body_pos.numpy(), data


def test_engine_collides_only_the_chosen_pairs():
    limbs = set(self_collision_pairs("limbs"))
    seen_limbs, _, _ = _fall("limbs")
    seen_all, _, _ = _fall("all")
    rest = set(rest_overlap_pairs(resolve_bodies(list(PRESETS))))
    # Falling bodies fold onto themselves: with every pair checked, some pairs outside the limbs set touch;
    # with the limbs set, only its pairs do, and never a pair that overlaps at rest.
    assert seen_all - limbs, "no self-contact outside the limbs set: the fall does not test the filter"
    assert seen_limbs <= limbs - rest, _names(seen_limbs - limbs)
    assert seen_all.isdisjoint(rest)


def test_capacity_sized_to_the_pairs_changes_nothing():
    """Default capacity (CAPACITY["limbs"]) against four times more: the same fall to the last bit."""
    _, pos, data = _fall("limbs")
    _, pos_large, data_large = _fall("limbs", nconmax=256, njmax=512)
    assert data.njmax == CAPACITY["limbs"][1] and data_large.njmax == 512
    np.testing.assert_array_equal(pos, pos_large)
