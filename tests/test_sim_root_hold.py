"""Root hold: a held root gets the large armature in the solver, per world, and gives it back on release; with
the hold, a walk on the legs does not rock the pelvis into the spine."""

import numpy as np
from bodies import make_bodies
from sim_driver import SimDriver

from shapeverse_warp.sim.world import HELD_ROOT_ARMATURE, CharacterWorlds, SimConfig


def _solver_root_armature(worlds):
    """The six root-DOF armatures of every world as MuJoCo-Warp holds them (the free joint's DOFs come first)."""
    return worlds.solver.mjw_model.dof_armature.numpy().reshape(worlds.world_count, -1)[:, :6]


def test_held_root_armature_is_per_world_and_released():
    bodies = make_bodies([0.9, 1.15, 1.0], [1.0, 1.3, 1.1])
    worlds = SimDriver(CharacterWorlds(bodies, SimConfig(armature=0.02), device="cpu"))
    builder_root = _solver_root_armature(worlds).copy()
    assert np.all(builder_root < 1.0)
    joints_before = worlds.solver.mjw_model.dof_armature.numpy().reshape(worlds.world_count, -1)[:, 6:].copy()

    worlds.set_root_hold(np.array([1, 0, 1]))
    held = _solver_root_armature(worlds)
    np.testing.assert_allclose(held[[0, 2]], HELD_ROOT_ARMATURE, rtol=1e-6)
    np.testing.assert_allclose(held[1], builder_root[1], rtol=1e-6)
    # The joints' own armature is untouched.
    np.testing.assert_allclose(worlds.solver.mjw_model.dof_armature.numpy().reshape(worlds.world_count, -1)[:, 6:],
                               joints_before, rtol=1e-6)

    worlds.set_root_hold(np.zeros(3))
    np.testing.assert_allclose(_solver_root_armature(worlds), builder_root, rtol=1e-6)


def _spine_drift_with_swinging_legs(monkeypatch, root_armature):
    """Root held, gravity off, upper body targeted at rest, both hips swinging ±40° at 1.5 Hz (opposite
    phase, as in a walk); returns the largest angle [deg] of spine1-3 away from rest over 1 s."""
    import newton
    import warp as wp

    import shapeverse_warp.sim.world as world
    from shapeverse_warp.body.skeleton import BODY_COUNT, BODY_NAMES

    monkeypatch.setattr(world, "HELD_ROOT_ARMATURE", root_armature)
    bodies = make_bodies([1.0])
    worlds = SimDriver(CharacterWorlds(bodies, device="cpu"))
    worlds.model.set_gravity((0.0, 0.0, 0.0))
    worlds.solver.notify_model_changed(newton.ModelFlags.MODEL_PROPERTIES)
    root = bodies.joint_offset[:, 0] + [0.0, 0.0, 0.5]
    identity = np.tile([0.0, 0.0, 0.0, 1.0], (1, BODY_COUNT, 1)).astype(np.float32)
    worlds.set_state(wp.ones(1, dtype=int), wp.array(root.astype(np.float32), dtype=wp.vec3),
                     wp.zeros(1, dtype=wp.vec3), wp.array(identity, dtype=wp.quat),
                     wp.zeros((1, BODY_COUNT), dtype=wp.vec3))
    worlds.set_root_hold(np.ones(1), np.concatenate([root, [[0.0, 0.0, 0.0, 1.0]]], axis=1))
    hips = [BODY_NAMES.index("left_hip"), BODY_NAMES.index("right_hip")]
    spine = [BODY_NAMES.index(name) for name in ("spine1", "spine2", "spine3")]
    amplitude, omega = np.deg2rad(40.0), 2.0 * np.pi * 1.5
    drift = 0.0
    for frame in range(60):
        t = (frame + 1) / 60.0
        target, velocity = identity.copy(), np.zeros((1, BODY_COUNT, 3), np.float32)
        for hip, sign in zip(hips, (1.0, -1.0)):
            angle = sign * amplitude * np.sin(omega * t)
            target[0, hip] = [0.0, np.sin(angle / 2), 0.0, np.cos(angle / 2)]  # pitch about +Y (left axis)
            velocity[0, hip, 1] = sign * amplitude * omega * np.cos(omega * t)
        worlds.control.target_joint_q.assign(target)
        worlds.control.target_joint_vel.assign(velocity)
        worlds.step()
        worlds.read_state()
        w = np.abs(worlds.local_q.numpy()[0, spine, 3]).clip(0.0, 1.0)
        drift = max(drift, float(np.degrees(2.0 * np.arccos(w)).max()))
    return drift


def test_swinging_legs_leave_the_spine_alone_when_the_root_is_held(monkeypatch):
    # Measured: 0.0 deg with the held-root armature, 4.5 deg with the weld alone (the pelvis rocks inside each
    # substep).
    assert _spine_drift_with_swinging_legs(monkeypatch, HELD_ROOT_ARMATURE) < 1.0


def test_the_weld_alone_lets_the_legs_rock_the_spine(monkeypatch):
    """The oracle for the test above: without the armature (Newton's kinematic weld only) the spine drifts."""
    assert _spine_drift_with_swinging_legs(monkeypatch, 0.0) > 3.0
