"""Gravity compensation: the kernel against its NumPy twin, and a held character whose soft PD sags under
gravity holds its pose once the feed-forward carries the weight."""

import numpy as np
import pytest
import warp as wp
from bodies import make_bodies
from layouts import layout_struct
from sim_driver import SimDriver
from test_sim import _random_pose, _set_pose
from test_sim_state import _fk

from shapeverse_warp.body.skeleton import BODY_COUNT, BODY_PARENTS, joint_axes, joint_types
from shapeverse_warp.kernels import pd as kpd
from shapeverse_warp.kernels.twins import pd as rpd
from shapeverse_warp.sim.tracking import scaled_gains
from shapeverse_warp.sim.world import CharacterWorlds, ControlConfig


def test_gravity_compensation_kernel_matches_twin(device, rng):
    bodies = make_bodies([0.9, 1.2], girths=[1.0, 1.3])
    n = bodies.count
    pos = rng.normal(size=(n, BODY_COUNT, 3))
    quat = rng.normal(size=(n, BODY_COUNT, 4))
    quat /= np.linalg.norm(quat, axis=-1, keepdims=True)
    subtree = np.zeros((BODY_COUNT, BODY_COUNT), np.int32)
    for i in range(BODY_COUNT):
        j = i
        while j >= 0:
            subtree[j, i] = 1
            j = BODY_PARENTS[j]
    parents = np.maximum(BODY_PARENTS, 0).astype(np.int32)
    gravity = (0.0, 0.0, -9.81)
    out = wp.zeros((n, BODY_COUNT), dtype=wp.vec3, device=device)
    body_q = np.concatenate([pos, quat], axis=-1).reshape(-1, 7).astype(np.float32)
    wp.launch(kpd.gravity_compensation_kernel, dim=(n, BODY_COUNT), device=device, outputs=[out], inputs=[
        layout_struct(joint_types(), device=device), wp.array(parents, dtype=int, device=device),
        wp.array(subtree, dtype=int, device=device),
        wp.array(bodies.mass.astype(np.float32), dtype=float, device=device),
        wp.array(bodies.com.astype(np.float32), dtype=wp.vec3, device=device), wp.vec3(*gravity),
        wp.array(body_q, dtype=wp.transform, device=device)])
    want = rpd.gravity_compensation(joint_types(), joint_axes(), parents, subtree, bodies.mass, bodies.com, gravity,
                                    pos, quat)
    np.testing.assert_allclose(out.numpy(), want, rtol=1e-4, atol=1e-3)
    assert np.abs(want[:, 1:]).max() > 10.0  # real torques, not a vacuous comparison


@pytest.mark.parametrize("compensate", [True, False])
def test_soft_pd_holds_a_pose_with_gravity_compensation(device, rng, compensate):
    """Anchor gains x0.1 and the root held: without the feed-forward the limbs sag by several cm within 1 s;
    with it the pose holds within 1 cm (the feed-forward is exact for a held root)."""
    bodies = make_bodies([0.95, 1.1], girths=[1.0, 1.2])
    control = ControlConfig(gains=scaled_gains(0.1), gravity_compensation=compensate)
    worlds = SimDriver(CharacterWorlds(bodies, control_cfg=control, device=device))
    n = worlds.world_count
    local_q, angle = _random_pose(rng, n, scale=0.05)
    root_pos = bodies.joint_offset[:, 0] + [0.0, 0.0, 0.2]
    _set_pose(worlds, local_q, angle, root_pos)
    expected, _, _, _ = _fk(bodies, root_pos, np.zeros((n, 3)), local_q, np.zeros((n, BODY_COUNT, 3)))
    worst = 0.0
    for _ in range(60):
        worlds.step()
        worlds.read_state()
        worst = max(worst, float(np.linalg.norm(worlds.body_pos.numpy() - expected, axis=-1).max()))
    if compensate:
        assert worst < 0.01
    else:
        assert worst > 0.03
