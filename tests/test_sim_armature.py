"""Optional armature floor scaled with the PD stiffness: written per world and joint, and the solver has it."""

import numpy as np
import pytest
from bodies import make_bodies

from shapeverse_warp.sim.world import CharacterWorlds, SimConfig


def test_armature_floor_scales_with_kp_per_world():
    bodies = make_bodies([0.9, 1.15], [1.0, 1.3])
    cfg = SimConfig(armature=0.02, armature_kp_dt2=20.0)
    worlds = CharacterWorlds(bodies, cfg, device="cpu")
    kp = worlds.kp.numpy()
    dt = worlds.sim_dt
    want = np.maximum(0.02, 20.0 * kp * dt**2)  # (N, B): one value per joint, repeated over its DOFs
    armature = worlds.model.joint_armature.numpy().reshape(worlds.world_count, worlds.dof_count)
    dof_start = worlds.dof_start.numpy()
    for b in range(1, worlds.body_count):
        width = 3 if worlds.joint_types_np[b] == 1 else 1
        np.testing.assert_allclose(armature[:, dof_start[b]:dof_start[b] + width], want[:, b:b + 1].repeat(width, 1),
                                   rtol=1e-6)
    # The heavier, taller body carries more mass per joint, so its gains and armature floors are larger.
    assert armature[1, 6:].sum() > armature[0, 6:].sum()
    # The solver holds the same per-world values (MuJoCo DOF order may differ: compare sorted).
    solver_armature = worlds.solver.mjw_model.dof_armature.numpy()
    assert solver_armature.shape[0] == worlds.world_count
    for w in range(worlds.world_count):
        np.testing.assert_allclose(np.sort(solver_armature[w]), np.sort(armature[w]), rtol=1e-5, atol=1e-7)


def test_armature_floor_off_by_default():
    worlds = CharacterWorlds(make_bodies([1.0]), SimConfig(), device="cpu")
    armature = worlds.model.joint_armature.numpy()[6:]
    assert armature == pytest.approx(np.full_like(armature, 0.02))
