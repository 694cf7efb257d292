"""kernels/sim_state.py against its NumPy twin, and a set_state -> read_state round trip through Newton."""

import numpy as np
import pytest
import warp as wp
from bodies import make_bodies
from layouts import layout_struct, newton_layout

from shapeverse_warp.body.skeleton import BODY_COUNT, BODY_PARENTS, JOINT_REVOLUTE, joint_axes, joint_types
from shapeverse_warp.kernels import sim_state as ks
from shapeverse_warp.kernels.twins import sim_state as rs
from shapeverse_warp.kernels.twins.math import quat_from_axis_angle, quat_mul, quat_rotate

ATOL = 2e-5


def _layout():
    """The skeleton's types and axes with Newton's per-world layout (``layouts.newton_layout``)."""
    types = joint_types()
    return (types, joint_axes(), *newton_layout(types))


def _unit_quats(rng, shape):
    q = rng.normal(size=(*shape, 4))
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def _sign_align(q, ref):
    """q and -q are one rotation: flip q to the hemisphere of ref."""
    return np.where(np.sum(q * ref, axis=-1, keepdims=True) < 0, -q, q)


def test_set_joint_state_matches_twin(device, rng):
    types, axes, cs, ds, cc, dc = _layout()
    world_count = 3
    mask = np.array([1, 0, 1], dtype=np.int32)
    root_com = rng.normal(scale=0.05, size=(world_count, 3))
    root_pos = rng.normal(size=(world_count, 3))
    root_vel = rng.normal(size=(world_count, 3))
    local_q = _unit_quats(rng, (world_count, BODY_COUNT))
    local_w = rng.normal(size=(world_count, BODY_COUNT, 3))
    # Poison: masked worlds start NaN (every coordinate must be written), unmasked random (must survive).
    q0 = rng.normal(size=world_count * cc)
    qd0 = rng.normal(size=world_count * dc)
    for w in np.flatnonzero(mask):
        q0[w * cc:(w + 1) * cc] = np.nan
        qd0[w * dc:(w + 1) * dc] = np.nan
    joint_q = wp.array(q0.astype(np.float32), dtype=float)
    joint_qd = wp.array(qd0.astype(np.float32), dtype=float)
    wp.launch(ks.set_joint_state_kernel, dim=(world_count, BODY_COUNT), inputs=[
        layout_struct(types, cs, ds, cc, dc, axes), wp.array(root_com.astype(np.float32), dtype=wp.vec3),
        wp.array(mask, dtype=int),
        wp.array(root_pos.astype(np.float32), dtype=wp.vec3), wp.array(root_vel.astype(np.float32), dtype=wp.vec3),
        wp.array(local_q.astype(np.float32), dtype=wp.quat), wp.array(local_w.astype(np.float32), dtype=wp.vec3),
    ], outputs=[joint_q, joint_qd])
    ref_q, ref_qd = rs.set_joint_state(types, axes, cs, ds, cc, dc, root_com, mask, root_pos, root_vel, local_q,
                                       local_w, q0, qd0)
    got_q, got_qd = joint_q.numpy(), joint_qd.numpy()
    assert np.isfinite(got_q[:cc]).all() and np.isfinite(got_qd[:dc]).all()
    np.testing.assert_allclose(got_q, ref_q, atol=ATOL)
    np.testing.assert_allclose(got_qd, ref_qd, atol=ATOL)


def test_get_body_state_matches_twin(device, rng):
    types, axes, cs, ds, cc, dc = _layout()
    world_count = 3
    world_mask = np.array([1, 0, 1], dtype=np.int32)
    body_com = rng.normal(scale=0.1, size=(1, BODY_COUNT, 3))  # (1, B): shared by every world
    body_q = np.concatenate([rng.normal(size=(world_count * BODY_COUNT, 3)),
                             _unit_quats(rng, (world_count * BODY_COUNT,))], axis=1)
    body_qd = rng.normal(size=(world_count * BODY_COUNT, 6))
    joint_q = rng.normal(size=world_count * cc)  # ball quaternions unnormalized on purpose
    joint_qd = rng.normal(size=world_count * dc)
    outs = [wp.array(np.full((world_count, BODY_COUNT, k), np.nan, np.float32), dtype=t)
            for k, t in ((3, wp.vec3), (4, wp.quat), (3, wp.vec3), (3, wp.vec3), (4, wp.quat), (3, wp.vec3))]
    wp.launch(ks.get_body_state_kernel, dim=(world_count, BODY_COUNT), inputs=[
        layout_struct(types, cs, ds, cc, dc, axes), wp.array(body_com.astype(np.float32), dtype=wp.vec3),
        wp.array(world_mask, dtype=int),
        wp.array(body_q.astype(np.float32), dtype=wp.transform),
        wp.array(body_qd.astype(np.float32), dtype=wp.spatial_vector),
        wp.array(joint_q.astype(np.float32), dtype=float), wp.array(joint_qd.astype(np.float32), dtype=float),
    ], outputs=outs)
    ref = rs.get_body_state(types, axes, cs, ds, cc, dc, body_com, body_q, body_qd, joint_q, joint_qd)
    on = world_mask != 0
    for got, want in zip(outs, ref):
        np.testing.assert_allclose(got.numpy()[on], want[on], atol=ATOL)
        assert np.isnan(got.numpy()[~on]).all()  # a masked-out world is left as it was


def test_hold_root_matches_twin(device, rng):
    types, axes, cs, ds, cc, dc = _layout()
    world_count = 4
    mask = np.array([0, 1, 1, 0], dtype=np.int32)
    coords = rng.normal(size=(world_count, 7))
    q0, qd0 = rng.normal(size=world_count * cc), rng.normal(size=world_count * dc)
    for w in np.flatnonzero(mask):
        q0[w * cc:w * cc + 7] = np.nan
        qd0[w * dc:w * dc + 6] = np.nan
    joint_q = wp.array(q0.astype(np.float32), dtype=float)
    joint_qd = wp.array(qd0.astype(np.float32), dtype=float)
    wp.launch(ks.hold_root_kernel, dim=world_count, inputs=[
        layout_struct(types, cs, ds, cc, dc, axes), wp.array(mask, dtype=int),
        wp.array(coords.astype(np.float32), dtype=float)],
        outputs=[joint_q, joint_qd])
    ref_q, ref_qd = rs.hold_root(cc, dc, mask, coords, q0, qd0)
    assert np.isfinite(joint_q.numpy()).all() and np.isfinite(joint_qd.numpy()).all()
    np.testing.assert_allclose(joint_q.numpy(), ref_q, atol=ATOL)
    np.testing.assert_allclose(joint_qd.numpy(), ref_qd, atol=ATOL)


def _fk(bodies, root_pos, root_vel, local_q, local_w):
    """Independent forward kinematics of frame origins: positions, rotations, origin velocities, world ω."""
    n = bodies.count
    pos = np.zeros((n, BODY_COUNT, 3))
    rot = np.zeros((n, BODY_COUNT, 4))
    vel = np.zeros((n, BODY_COUNT, 3))
    omega = np.zeros((n, BODY_COUNT, 3))
    pos[:, 0], rot[:, 0], vel[:, 0], omega[:, 0] = root_pos, local_q[:, 0], root_vel, local_w[:, 0]
    for b in range(1, BODY_COUNT):
        p = BODY_PARENTS[b]
        arm = quat_rotate(rot[:, p], bodies.joint_offset[:, b])
        pos[:, b] = pos[:, p] + arm
        rot[:, b] = quat_mul(rot[:, p], local_q[:, b])
        vel[:, b] = vel[:, p] + np.cross(omega[:, p], arm)
        omega[:, b] = omega[:, p] + quat_rotate(rot[:, p], local_w[:, b])  # joint ω is in the parent frame
    return pos, rot, vel, omega


@pytest.mark.parametrize("masked", [False, True])
def test_set_state_read_state_round_trip(device, rng, masked):
    from sim_driver import SimDriver

    from shapeverse_warp.sim.world import CharacterWorlds

    bodies = make_bodies([0.9, 1.1], girths=[1.2, 0.9])
    worlds = SimDriver(CharacterWorlds(bodies, device=device))
    n = worlds.world_count
    types, axes = joint_types(), joint_axes().astype(np.float64)
    local_q = _unit_quats(rng, (n, BODY_COUNT))
    local_w = rng.normal(scale=2.0, size=(n, BODY_COUNT, 3))
    for b in np.flatnonzero(types == JOINT_REVOLUTE):  # hinges hold only rotations about their axis
        angle = rng.uniform(-1.0, 1.0, size=n)
        local_q[:, b] = quat_from_axis_angle(np.broadcast_to(axes[b], (n, 3)), angle)
        local_w[:, b] = axes[b] * rng.normal(size=(n, 1))
    root_pos = rng.normal(size=(n, 3)) + [0.0, 0.0, 1.0]
    root_vel = rng.normal(size=(n, 3))
    mask = np.array([1, 0] if masked else [1, 1], dtype=np.int32)
    worlds.read_state()
    before = {k: getattr(worlds, k).numpy().copy() for k in ("body_pos", "local_q")}
    worlds.set_state(wp.array(mask, dtype=int), wp.array(root_pos.astype(np.float32), dtype=wp.vec3),
                     wp.array(root_vel.astype(np.float32), dtype=wp.vec3),
                     wp.array(local_q.astype(np.float32), dtype=wp.quat),
                     wp.array(local_w.astype(np.float32), dtype=wp.vec3))
    worlds.read_state()
    pos, rot, vel, omega = _fk(bodies, root_pos, root_vel, local_q, local_w)
    sel = np.flatnonzero(mask)
    got_q = worlds.local_q.numpy()[sel]
    np.testing.assert_allclose(_sign_align(got_q, local_q[sel]), local_q[sel], atol=1e-4)
    np.testing.assert_allclose(worlds.local_ang_vel.numpy()[sel], local_w[sel], atol=1e-4)
    np.testing.assert_allclose(worlds.body_pos.numpy()[sel], pos[sel], atol=1e-4)
    np.testing.assert_allclose(_sign_align(worlds.body_quat.numpy()[sel], rot[sel]), rot[sel], atol=1e-4)
    # The root's origin velocity comes back through Newton's COM velocity and the COM offset conversion.
    np.testing.assert_allclose(worlds.body_lin_vel.numpy()[sel], vel[sel], atol=1e-3)
    np.testing.assert_allclose(worlds.body_ang_vel.numpy()[sel], omega[sel], atol=1e-3)
    for w in np.flatnonzero(mask == 0):  # unmasked worlds keep their state
        np.testing.assert_allclose(worlds.body_pos.numpy()[w], before["body_pos"][w], atol=1e-6)
        np.testing.assert_allclose(worlds.local_q.numpy()[w], before["local_q"][w], atol=1e-6)
