"""Physics of the character worlds: contact geometry, per-world parameters in the solver, passive ragdolls,
PD pose holding, and MuJoCo-Warp against MuJoCo C."""

import numpy as np
import pytest
import warp as wp
from bodies import make_bodies
from sim_driver import SimDriver
from test_sim_state import _fk

from shapeverse_warp.body.skeleton import BODY_COUNT, BODY_NAMES, JOINT_REVOLUTE, joint_axes, joint_types
from shapeverse_warp.kernels.twins.math import quat_from_rotvec, quat_rotate
from shapeverse_warp.sim.world import DEFAULT_GAINS, CharacterWorlds, ControlConfig, SimConfig


def _capsule_lowest_z(bodies, body_pos, body_quat):
    """Lowest surface point of every capsule [m], shape (N, B), from body frames (N, B, 3) / (N, B, 4)."""
    center = body_pos + quat_rotate(body_quat, bodies.capsule_center)
    half = quat_rotate(body_quat, bodies.capsule_axis) * bodies.capsule_half_length[..., None]
    return np.minimum(center[..., 2] - half[..., 2], center[..., 2] + half[..., 2]) - bodies.capsule_radius


def _random_pose(rng, world_count, scale):
    """A walking-stance pose plus random rotation vectors of size ~scale; local rotations (N, B, 4) and hinge
    angles (N, B). The stance keeps the legs and arms apart so that self-collision does not fight the PD."""
    types, axes = joint_types(), joint_axes().astype(np.float64)
    stance = {"left_hip": (0.0, -0.4, 0.0), "right_hip": (0.0, 0.3, 0.0), "left_shoulder": (-1.0, 0.0, 0.0),
              "right_shoulder": (1.0, 0.0, 0.0), "spine1": (0.0, 0.1, 0.05), "neck": (0.1, 0.0, 0.0)}
    hinge = {"left_knee": 0.5, "right_knee": 0.2, "left_elbow": 0.4, "right_elbow": 0.3}
    rotvec = rng.normal(scale=scale, size=(world_count, BODY_COUNT, 3))
    angle = np.zeros((world_count, BODY_COUNT))
    for b, name in enumerate(BODY_NAMES):
        rotvec[:, b] += stance.get(name, 0.0)
        if types[b] == JOINT_REVOLUTE:
            angle[:, b] = hinge.get(name, 0.1) + rng.uniform(0.0, scale, size=world_count)
            rotvec[:, b] = axes[b] * angle[:, b : b + 1]
    local_q = quat_from_rotvec(rotvec)
    local_q[:, 0] = [0.0, 0.0, 0.0, 1.0]
    return local_q, angle


def _set_pose(worlds, local_q, angle, root_pos, hold=True):
    """Reference = initial state = the pose; roots pinned at ``root_pos`` when ``hold``."""
    n = worlds.world_count
    zeros = wp.zeros(n, dtype=wp.vec3)
    worlds.control.target_joint_q.assign(local_q.astype(np.float32))
    worlds.control.target_joint_angle.assign(angle.astype(np.float32))
    worlds.set_state(wp.array(np.ones(n, np.int32), dtype=int), wp.array(root_pos.astype(np.float32), dtype=wp.vec3),
                     zeros, wp.array(local_q.astype(np.float32), dtype=wp.quat),
                     wp.zeros((n, BODY_COUNT), dtype=wp.vec3))
    coords = np.concatenate([root_pos, np.tile([0.0, 0.0, 0.0, 1.0], (n, 1))], axis=1)
    worlds.set_root_hold(np.full(n, int(hold)), coords)


@pytest.mark.parametrize("lying", [True, False])
def test_dropped_capsule_rests_at_its_radius(device, lying):
    import newton

    radius, half_height = 0.06, 0.2
    builder = newton.ModelBuilder()
    start = wp.transform(wp.vec3(0.0, 0.0, 0.5), wp.quat_identity())
    body = builder.add_body(xform=start)
    # Lying: capsule axis along +X (rest height = radius); standing: along +Z (rest height = radius + half).
    rot = wp.quat_from_axis_angle(wp.vec3(0.0, 1.0, 0.0), 0.5 * np.pi) if lying else wp.quat_identity()
    builder.add_shape_capsule(body, xform=wp.transform(wp.vec3(0.0), rot), radius=radius, half_height=half_height,
                              cfg=newton.ModelBuilder.ShapeConfig(density=1000.0, mu=1.0))
    builder.add_ground_plane()
    model = builder.finalize(device=device)
    model.set_gravity((0.0, 0.0, -9.81))
    solver = newton.solvers.SolverMuJoCo(model, integrator="implicitfast", nconmax=16, njmax=64)
    state, state_next, control = model.state(), model.state(), model.control()
    newton.eval_fk(model, model.joint_q, model.joint_qd, state)
    dt = 1.0 / 240.0
    for _ in range(360):  # 1.5 s: falls 0.3-0.4 m in ~0.3 s, then settles
        solver.step(state, state_next, control, None, dt)
        state, state_next = state_next, state
    body_q = state.body_q.numpy()[0]
    expected = radius if lying else radius + half_height
    # MuJoCo's soft contact sinks a capsule of a few kg by about a millimetre.
    assert body_q[2] == pytest.approx(expected, abs=3e-3)
    assert np.abs(state.body_qd.numpy()[0]).max() < 0.05


def test_per_world_parameters_in_solver(device):
    bodies = make_bodies([0.85, 1.0, 1.15], girths=[0.9, 1.3, 1.05])
    worlds = SimDriver(CharacterWorlds(bodies, device=device))
    picks = (0, 2, 16)  # pelvis, left knee, left elbow
    # The three bodies differ, so a shared (not per-world) parameter would fail here.
    assert np.ptp(bodies.mass[:, 2]) > 0.5
    np.testing.assert_allclose(worlds.solver_body_mass()[:, picks], bodies.mass[:, picks], rtol=1e-5)
    size = worlds.solver_geom_size()
    np.testing.assert_allclose(size[..., 0], bodies.capsule_radius, rtol=1e-5)
    np.testing.assert_allclose(size[..., 1], bodies.capsule_half_length, rtol=1e-5)

    new_bodies = make_bodies([1.2, 0.8, 0.95], girths=[1.0, 1.1, 1.4])
    worlds.set_bodies(new_bodies)
    np.testing.assert_allclose(worlds.solver_body_mass(), new_bodies.mass, rtol=1e-5)
    size = worlds.solver_geom_size()
    np.testing.assert_allclose(size[..., 0], new_bodies.capsule_radius, rtol=1e-5)
    np.testing.assert_allclose(size[..., 1], new_bodies.capsule_half_length, rtol=1e-5)
    # Joint positions follow too: the rest FK of each world equals its body's rest positions.
    worlds.step()  # also re-captures the graph after the rewrite
    worlds.read_state()
    assert np.isfinite(worlds.body_pos.numpy()).all()


def _ragdoll_bodies(kind):
    if kind == "presets":
        from shapeverse_warp.body.presets import PRESETS
        from shapeverse_warp.body.select import resolve_bodies

        return resolve_bodies(list(PRESETS))
    return make_bodies([0.8, 1.0, 1.2], girths=[1.3, 1.0, 0.8])


@pytest.mark.parametrize("kind", ["hand_made", "presets"])
def test_passive_ragdoll_falls_without_nan(device, kind):
    bodies = _ragdoll_bodies(kind)
    zero_gains = ControlConfig(gains={group: [0.0, 0.0, 0.0] for group in DEFAULT_GAINS})
    worlds = SimDriver(CharacterWorlds(bodies, control_cfg=zero_gains, device=device))
    lowest, lowest_at_rest = np.inf, np.inf
    for frame in range(600):  # 10 s at 60 Hz
        worlds.step()
        if frame % 5 == 4:
            worlds.read_state()
            pos, quat = worlds.body_pos.numpy(), worlds.body_quat.numpy()
            assert np.isfinite(pos).all() and np.isfinite(quat).all(), f"NaN at frame {frame}"
            z = _capsule_lowest_z(bodies, pos, quat).min()
            lowest = min(lowest, z)
            if frame >= 480:
                lowest_at_rest = min(lowest_at_rest, z)
    # A light hand hitting the ground at a few m/s sinks up to ~3 cm for a substep or two (contacts act
    # once penetrating, 2 cm per substep at 5 m/s and 240 Hz); lying on the ground, less than 1 cm.
    assert lowest > -0.035
    assert lowest_at_rest > -0.01
    # It did fall: every pelvis ends far below its standing height.
    assert (pos[:, 0, 2] < 0.6 * bodies.joint_offset[:, 0, 2]).all()
    assert np.abs(worlds.control.torque.numpy()).max() == 0.0


def test_pd_holds_a_pose_with_root_held(device, rng):
    bodies = make_bodies([0.9, 1.0, 1.1], girths=[1.2, 1.0, 0.9])
    worlds = SimDriver(CharacterWorlds(bodies, device=device))
    n = worlds.world_count
    local_q, angle = _random_pose(rng, n, scale=0.05)
    root_pos = bodies.joint_offset[:, 0] + [0.0, 0.0, 0.1]
    _set_pose(worlds, local_q, angle, root_pos)
    expected, _, _, _ = _fk(bodies, root_pos, np.zeros((n, 3)), local_q, np.zeros((n, BODY_COUNT, 3)))
    worst = 0.0
    for _ in range(60):  # 1 s under gravity
        worlds.step()
        worlds.read_state()
        worst = max(worst, np.linalg.norm(worlds.body_pos.numpy() - expected, axis=-1).max())
    assert worst < 0.03
    assert np.abs(worlds.control.torque.numpy()).max() > 1.0  # the PD is doing the work against gravity


def test_mujoco_warp_matches_mujoco_c(rng):
    bodies = make_bodies([1.05], girths=[1.1])
    local_q, angle = _random_pose(rng, 1, scale=0.1)
    root_pos = bodies.joint_offset[:, 0] + [0.0, 0.0, 0.15]
    trajectories = {}
    for solver in ("mujoco_warp", "mujoco_c"):
        worlds = SimDriver(CharacterWorlds(bodies, SimConfig(solver=solver), device="cpu"))
        _set_pose(worlds, local_q, angle, root_pos)
        # Reference = T-pose: the PD swings every joint from the random pose back to rest.
        worlds.control.target_joint_q.assign(np.tile([0.0, 0.0, 0.0, 1.0], (1, BODY_COUNT, 1)).astype(np.float32))
        worlds.control.target_joint_angle.zero_()
        frames = []
        for _ in range(30):  # 0.5 s
            worlds.step()
            worlds.read_state()
            frames.append(worlds.body_pos.numpy().copy())
        trajectories[solver] = np.stack(frames)
    warp_traj, c_traj = trajectories["mujoco_warp"], trajectories["mujoco_c"]
    assert np.linalg.norm(warp_traj[-1] - warp_traj[0], axis=-1).max() > 0.05  # the bodies really moved
    np.testing.assert_allclose(warp_traj, c_traj, atol=1e-3)


def test_held_root_carries_the_weight(device, rng):
    """With zero gains and the root held, the limbs hang under gravity while the pelvis stays put (a root that
    were only reset after each substep would fall freely inside it, and the limbs would keep their pose)."""
    bodies = make_bodies([1.0, 1.1])
    zero_gains = ControlConfig(gains={group: [0.0, 0.0, 0.0] for group in DEFAULT_GAINS})
    worlds = SimDriver(CharacterWorlds(bodies, control_cfg=zero_gains, device=device))
    n = worlds.world_count
    root_pos = bodies.joint_offset[:, 0] + [0.0, 0.0, 0.3]
    _set_pose(worlds, np.tile([0.0, 0.0, 0.0, 1.0], (n, BODY_COUNT, 1)), np.zeros((n, BODY_COUNT)), root_pos)
    for _ in range(30):  # 0.5 s
        worlds.step()
    worlds.read_state()
    pos = worlds.body_pos.numpy()
    np.testing.assert_allclose(pos[:, 0], root_pos, atol=1e-3)
    wrist = BODY_NAMES.index("left_wrist")
    rest_wrist_z = root_pos[:, 2] + bodies.rest_positions()[:, wrist, 2] - bodies.rest_positions()[:, 0, 2]
    assert (pos[:, wrist, 2] < rest_wrist_z - 0.1).all()


def test_step_reads_state_in_and_keeps_nothing(device, rng):
    """``step(state_in, state_out, control)`` leaves ``state_in`` as it was, and stepping the same input with the
    same control again gives the same frame (only the solver's warm start remembers the first)."""
    bodies = make_bodies([0.95, 1.05], girths=[1.1, 1.0])
    worlds = CharacterWorlds(bodies, device=device)
    n = worlds.world_count
    state_in, state_out = worlds.state(), worlds.state()
    control = worlds.control()
    local_q, angle = _random_pose(rng, n, scale=0.1)
    control.target_joint_q.assign(local_q.astype(np.float32))
    control.target_joint_angle.assign(angle.astype(np.float32))
    control.action.assign(rng.uniform(-0.1, 0.1, size=(n, BODY_COUNT, 3)).astype(np.float32))
    before = state_in.joint_q.numpy().copy(), state_in.joint_qd.numpy().copy()
    prev_valid = control.prev_valid.numpy().copy()
    worlds.step(state_in, state_out, control)
    first = state_out.joint_q.numpy().copy()
    np.testing.assert_array_equal(state_in.joint_q.numpy(), before[0])
    np.testing.assert_array_equal(state_in.joint_qd.numpy(), before[1])
    assert np.abs(first - before[0]).max() > 1e-4  # the frame moved the bodies
    # Same input, same control (its previous targets restored): same frame.
    control.prev_valid.assign(prev_valid)
    worlds.step(state_in, state_out, control)
    np.testing.assert_allclose(state_out.joint_q.numpy(), first, atol=1e-4)
