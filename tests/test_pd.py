"""PD torque kernel: against its NumPy twin, and one PD hinge in Newton against the closed-form
second-order response."""

import numpy as np
import pytest
import warp as wp
from layouts import layout_struct, newton_layout

from shapeverse_warp.body.skeleton import BODY_COUNT, JOINT_FREE, JOINT_REVOLUTE, JOINT_SPHERICAL, joint_types
from shapeverse_warp.kernels import pd as kpd
from shapeverse_warp.kernels.twins import pd as rpd

HINGE_AXES = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, 1.0]])
"""Joint axes of the two-joint layouts below (the PD kernel reads none: hinge angles are coordinates)."""


def _unit_quats(rng, shape):
    q = rng.normal(size=(*shape, 4))
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


@pytest.mark.parametrize("clamp_total", [0, 1])
@pytest.mark.parametrize("tracking", [False, True])
@pytest.mark.parametrize("damping_in_solver", [0, 1])
def test_pd_kernel_matches_twin(device, rng, damping_in_solver, tracking, clamp_total):
    types = joint_types()
    cs, ds, cc, dc = newton_layout(types)
    world_count = 3
    joint_q = rng.normal(size=world_count * cc)
    for w in range(world_count):
        for b in range(BODY_COUNT):
            if types[b] in (JOINT_SPHERICAL, JOINT_FREE):
                start = w * cc + cs[b] + (3 if types[b] == JOINT_FREE else 0)
                joint_q[start:start + 4] = _unit_quats(rng, ())
    joint_qd = rng.normal(scale=3.0, size=world_count * dc)
    ref_q = _unit_quats(rng, (world_count, BODY_COUNT))
    ref_angle = rng.uniform(-1.5, 1.5, size=(world_count, BODY_COUNT))
    action = rng.uniform(-0.5, 0.5, size=(world_count, BODY_COUNT, 3))
    kp = rng.uniform(100.0, 1000.0, size=(world_count, BODY_COUNT))
    kd = rng.uniform(10.0, 100.0, size=(1, BODY_COUNT))  # one row shared by every world
    limit = rng.uniform(50.0, 800.0, size=(world_count, BODY_COUNT))  # some torques clip, some do not
    joint_f = wp.array(np.full(world_count * dc, np.nan, np.float32), dtype=float)
    torque = wp.array(np.full((world_count, BODY_COUNT, 3), np.nan, np.float32), dtype=wp.vec3)
    f32 = np.float32
    ref_vel = rng.normal(scale=2.0, size=(world_count, BODY_COUNT, 3))
    if not tracking:
        ref_vel[:] = 0.0
    inputs = [
        layout_struct(types, cs, ds, cc, dc), wp.array(kp.astype(f32), dtype=float),
        wp.array(kd.astype(f32), dtype=float),
        wp.array(limit.astype(f32), dtype=float), damping_in_solver, clamp_total,
        wp.array(joint_q.astype(f32), dtype=float), wp.array(joint_qd.astype(f32), dtype=float),
        wp.array(ref_q.astype(f32), dtype=wp.quat), wp.array(ref_angle.astype(f32), dtype=float),
    ]
    # Tracking: mid-frame blend, the previous frame's reference valid in two worlds of three.
    blend, frame_dt = (0.25, 1.0 / 60.0) if tracking else (1.0, 1.0 / 60.0)
    prev = (_unit_quats(rng, (world_count, BODY_COUNT)), rng.uniform(-1.5, 1.5, size=(world_count, BODY_COUNT)),
            rng.normal(scale=2.0, size=(world_count, BODY_COUNT, 3)), np.array([1, 0, 1] if tracking else [0, 0, 0]))
    inputs.append(wp.array(ref_vel.astype(f32), dtype=wp.vec3))
    inputs += [wp.array(prev[0].astype(f32), dtype=wp.quat), wp.array(prev[1].astype(f32), dtype=float),
               wp.array(prev[2].astype(f32), dtype=wp.vec3), wp.array(prev[3].astype(np.int32), dtype=int),
               blend, frame_dt]
    # Tight limits on some joints (random targets fall outside them), none on the others.
    lower = np.where(rng.uniform(size=(BODY_COUNT, 3)) < 0.5, -0.3, -1.0e6)
    upper = np.where(rng.uniform(size=(BODY_COUNT, 3)) < 0.5, 0.3, 1.0e6)
    inputs += [wp.array(lower.astype(f32), dtype=wp.vec3), wp.array(upper.astype(f32), dtype=wp.vec3)]
    feedforward = rng.normal(scale=50.0, size=(world_count, BODY_COUNT, 3))
    inputs.append(wp.array(feedforward.astype(f32), dtype=wp.vec3))
    inputs.append(wp.array(action.astype(f32), dtype=wp.vec3))
    wp.launch(kpd.pd_torque_kernel, dim=(world_count, BODY_COUNT), inputs=inputs, outputs=[joint_f, torque])
    want_f, want_tau = rpd.pd_torque(types, cs, ds, cc, dc, kp, kd, limit, damping_in_solver, joint_q, joint_qd,
                                     ref_q, ref_angle, action, ref_vel, prev, blend, frame_dt, (lower, upper),
                                     feedforward, clamp_total)
    got_f, got_tau = joint_f.numpy(), torque.numpy()
    assert np.isfinite(got_f).all() and np.isfinite(got_tau).all()
    np.testing.assert_allclose(got_f, want_f, rtol=1e-4, atol=2e-3)
    np.testing.assert_allclose(got_tau, want_tau, rtol=1e-4, atol=2e-3)
    # Some springs clip at their limit: without limits the twin's answer differs.
    free_f, _ = rpd.pd_torque(types, cs, ds, cc, dc, kp, kd, np.full_like(limit, 1e9), damping_in_solver, joint_q,
                              joint_qd, ref_q, ref_angle, action, ref_vel, prev, blend, frame_dt, (lower, upper),
                              feedforward, clamp_total)
    assert not np.allclose(free_f, want_f)
    if clamp_total:
        # The whole torque stays inside the limit, per axis; the spring-only clamp lets the damping exceed it.
        assert np.all(np.abs(got_tau) <= limit[..., None] * (1 + 1e-5) + 1e-3)
        _, spring_only_tau = rpd.pd_torque(types, cs, ds, cc, dc, kp, kd, limit, damping_in_solver, joint_q,
                                           joint_qd, ref_q, ref_angle, action, ref_vel, prev, blend, frame_dt,
                                           (lower, upper), feedforward, 0)
        assert np.any(np.abs(spring_only_tau) > limit[..., None] * 1.01)
    # Some targets are clamped into their limits: without limits the twin's answer differs.
    unlimited_f, _ = rpd.pd_torque(types, cs, ds, cc, dc, kp, kd, limit, damping_in_solver, joint_q, joint_qd,
                                   ref_q, ref_angle, action, ref_vel, prev, blend, frame_dt, None, feedforward,
                                   clamp_total)
    assert not np.allclose(unlimited_f, want_f)


@pytest.mark.parametrize("previous_valid", [True, False])
def test_reference_target_travels_through_the_frame(device, previous_valid):
    """A reference turning at a constant rate ω about one axis: at blend α the target is where the reference
    was (1 − α)·frame_dt before the frame's end, both by interpolating from the previous frame's reference
    and, after a reset (previous one not valid), by moving the frame-end reference back along its velocity.
    A joint sitting exactly there at the reference's rate feels no torque; against the frame-end target
    (α = 1) the spring pulls it ahead by kp·ω·(1 − α)·frame_dt."""
    omega, angle, frame_dt, blend, kp = 3.0, 0.7, 1.0 / 60.0, 0.25, 500.0
    earlier = angle - omega * (1.0 - blend) * frame_dt
    axis = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
    types = np.array([JOINT_SPHERICAL, JOINT_REVOLUTE], np.int32)
    cs, ds, cc, dc = np.array([0, 4], np.int32), np.array([0, 3], np.int32), 5, 4

    def rotation(a):
        return np.r_[np.sin(a / 2) * axis, np.cos(a / 2)]

    def array(values, dtype=float):
        return wp.array(np.asarray(values, np.float32), dtype=dtype, device=device)

    velocity = [[omega * axis, [omega, 0.0, 0.0]]]
    previous_angle = angle - omega * frame_dt
    torques = []
    for b in (blend, 1.0):
        torque = wp.zeros((1, 2), dtype=wp.vec3, device=device)
        wp.launch(kpd.pd_torque_kernel, dim=(1, 2), device=device,
                  outputs=[wp.zeros(dc, dtype=float, device=device), torque], inputs=[
                      layout_struct(types, cs, ds, cc, dc, axes=HINGE_AXES, device=device), array([[kp, kp]]),
                      array([[50.0, 50.0]]),
                      array([[1.0e4, 1.0e4]]), 0, 0,
                      array(np.r_[rotation(earlier), earlier]), array(np.r_[omega * axis, omega]),
                      array([[rotation(angle), [0, 0, 0, 1]]], wp.quat), array([[0.0, angle]]),
                      array(velocity, wp.vec3),
                      array([[rotation(previous_angle), [0, 0, 0, 1]]], wp.quat), array([[0.0, previous_angle]]),
                      array(velocity, wp.vec3), wp.array([int(previous_valid)], dtype=int, device=device),
                      b, frame_dt, array(np.full((2, 3), -1.0e6), wp.vec3), array(np.full((2, 3), 1.0e6), wp.vec3),
                      wp.zeros((1, 2), dtype=wp.vec3, device=device), wp.zeros((1, 2), dtype=wp.vec3, device=device)])
        torques.append(torque.numpy()[0])
    np.testing.assert_allclose(torques[0], 0.0, atol=5e-3)
    np.testing.assert_allclose(np.linalg.norm(torques[1], axis=1), kp * omega * (1.0 - blend) * frame_dt, rtol=1e-3)


def _step_response(t, theta_target, omega_n, zeta):
    """Closed-form response of I θ'' + kd θ' + kp θ = kp θ* from rest at 0 (underdamped)."""
    omega_d = omega_n * np.sqrt(1.0 - zeta**2)
    decay = np.exp(-zeta * omega_n * t)
    return theta_target * (1.0 - decay * (np.cos(omega_d * t) + zeta / np.sqrt(1.0 - zeta**2) * np.sin(omega_d * t)))


def _hinge(device, inertia_zz: float, armature: float, solver_damping: float):
    """One body on a z hinge from the world, no gravity, in MuJoCo-Warp: (model, solver)."""
    import newton

    builder = newton.ModelBuilder()
    link = builder.add_link(mass=1.0, com=wp.vec3(0.0), inertia=wp.mat33(0.08, 0, 0, 0, 0.08, 0, 0, 0, inertia_zz),
                            lock_inertia=True)
    joint = builder.add_joint_revolute(-1, link, axis=wp.vec3(0.0, 0.0, 1.0), limit_lower=-10.0, limit_upper=10.0,
                                       armature=armature)
    builder.add_articulation([joint])
    model = builder.finalize(device=device)
    model.set_gravity((0.0, 0.0, 0.0))
    model.joint_damping.assign(np.array([solver_damping], np.float32))
    return model, newton.solvers.SolverMuJoCo(model, integrator="implicitfast")


@pytest.mark.parametrize("damping_in_solver", [0, 1])
def test_pd_hinge_step_response_matches_closed_form(device, damping_in_solver):

    inertia_zz, armature = 0.05, 0.02  # [kg m^2]; MuJoCo adds armature to the joint's inertia
    inertia = inertia_zz + armature
    kp, zeta = 7.0, 0.3
    kd = 2.0 * zeta * np.sqrt(kp * inertia)  # 0.42 N m s/rad
    omega_n = np.sqrt(kp / inertia)  # 10 rad/s
    theta_target, dt, duration = 0.5, 1.0e-3, 2.0

    model, solver = _hinge(device, inertia_zz, armature, kd if damping_in_solver else 0.0)
    state, state_next, control = model.state(), model.state(), model.control()

    one = {"dtype": float}
    inputs = [layout_struct([JOINT_REVOLUTE], [0], [0], 1, 1, axes=HINGE_AXES[1:]), wp.array([[kp]], **one),
              wp.array([[kd]], **one), wp.array([[1.0e3]], **one), damping_in_solver, 0]
    ref_q = wp.array(np.array([[[0.0, 0.0, 0.0, 1.0]]], np.float32), dtype=wp.quat)
    ref_angle = wp.array([[theta_target - 0.1]], **one)
    action = wp.array(np.array([[[0.1, 0.0, 0.0]]], np.float32), dtype=wp.vec3)  # target = reference + action
    ref_vel = wp.zeros((1, 1), dtype=wp.vec3)  # a step target: damping toward rest
    no_previous = wp.zeros(1, dtype=int)
    no_limit_lower = wp.array(np.full((1, 3), -1.0e6, np.float32), dtype=wp.vec3)
    no_limit_upper = wp.array(np.full((1, 3), 1.0e6, np.float32), dtype=wp.vec3)
    torque = wp.zeros((1, 1), dtype=wp.vec3)
    steps = int(round(duration / dt))
    angle = np.zeros(steps + 1)
    for k in range(steps):
        wp.launch(kpd.pd_torque_kernel, dim=(1, 1),
                  inputs=[*inputs, state.joint_q, state.joint_qd, ref_q, ref_angle, ref_vel, ref_q, ref_angle,
                          ref_vel, no_previous, 1.0, dt, no_limit_lower, no_limit_upper, ref_vel, action],
                  outputs=[control.joint_f, torque])
        solver.step(state, state_next, control, None, dt)
        state, state_next = state_next, state
        angle[k + 1] = state.joint_q.numpy()[0]
    t = np.arange(steps + 1) * dt
    expected = _step_response(t, theta_target, omega_n, zeta)
    # Whole trajectory: within 2 % of the step (zero-order-hold torque and Euler integration cost O(ωn dt)).
    np.testing.assert_allclose(angle, expected, atol=0.02 * theta_target)
    # Overshoot and 2 % settling time as the gains predict.
    overshoot = angle.max() / theta_target - 1.0
    predicted_overshoot = np.exp(-zeta * np.pi / np.sqrt(1.0 - zeta**2))  # 0.372
    assert overshoot == pytest.approx(predicted_overshoot, abs=0.03)
    assert t[np.argmax(angle)] == pytest.approx(np.pi / (omega_n * np.sqrt(1 - zeta**2)), abs=0.01)
    outside = np.flatnonzero(np.abs(angle - theta_target) > 0.02 * theta_target)
    settle = t[outside[-1] + 1] if len(outside) else 0.0
    settle_expected = t[np.flatnonzero(np.abs(expected - theta_target) > 0.02 * theta_target)[-1] + 1]
    assert settle == pytest.approx(settle_expected, rel=0.15)


def test_targets_beyond_the_joint_limits_are_clamped(device):
    """An action pushing a hip beyond its abduction limit (x: ±60°) and a knee beyond full extension (−5°)
    gives the torque of a target exactly at the limit: kp times the distance from the joint to the limit."""
    from shapeverse_warp.body.skeleton import BODY_NAMES, joint_limits

    hip, knee, kp = BODY_NAMES.index("left_hip"), BODY_NAMES.index("left_knee"), 400.0
    lower, upper = joint_limits()
    types = np.array([JOINT_SPHERICAL, JOINT_REVOLUTE], np.int32)
    cs, ds, cc, dc = np.array([0, 4], np.int32), np.array([0, 3], np.int32), 5, 4

    def array(values, dtype=float):
        return wp.array(np.asarray(values, np.float32), dtype=dtype, device=device)

    torque = wp.zeros((1, 2), dtype=wp.vec3, device=device)
    identity = [[[0, 0, 0, 1], [0, 0, 0, 1]]]
    wp.launch(kpd.pd_torque_kernel, dim=(1, 2), device=device,
              outputs=[wp.zeros(dc, dtype=float, device=device), torque], inputs=[
                  layout_struct(types, cs, ds, cc, dc, axes=HINGE_AXES, device=device), array([[kp, kp]]),
                  array([[40.0, 40.0]]),
                  array([[1.0e4, 1.0e4]]), 1, 0, array([0, 0, 0, 1, 0]), array([0, 0, 0, 0]),
                  array(identity, wp.quat), array([[0.0, 0.0]]), wp.zeros((1, 2), dtype=wp.vec3, device=device),
                  array(identity, wp.quat), array([[0.0, 0.0]]), wp.zeros((1, 2), dtype=wp.vec3, device=device),
                  wp.zeros(1, dtype=int, device=device), 1.0, 1.0 / 60.0,
                  array(lower[[hip, knee]], wp.vec3), array(upper[[hip, knee]], wp.vec3),
                  wp.zeros((1, 2), dtype=wp.vec3, device=device),
                  array([[[1.5, 0.0, 0.0], [-0.5, 0.0, 0.0]]], wp.vec3)])  # 86° abduction, 29° hyperextension
    got = torque.numpy()[0]
    np.testing.assert_allclose(got[0], [kp * np.deg2rad(60.0), 0.0, 0.0], rtol=1e-4, atol=1e-3)
    np.testing.assert_allclose(got[1, 0], kp * np.deg2rad(-5.0), rtol=1e-4)


@pytest.mark.parametrize("damping_in_solver", [0, 1])
def test_total_torque_clamp_holds_a_saturated_hinge_at_its_limit(device, damping_in_solver):
    """A hinge far from its target with a torque limit well below kp·e: with the total clamp the joint feels
    ±limit whatever its speed (a constant torque, so from rest it accelerates at limit / I), where the
    spring-only clamp adds the damping on top. Closed form: θ(t) = ½ (limit / I) t² while saturated. With the
    damping left to the implicit solver the kernel adds kd·ω_t and the solver takes kd·ω_(t+dt): implicit Euler
    then gives exactly ω' = ω + dt·limit / (I + dt·kd), the limit acting on an inertia larger by dt·kd (a lag
    of kd·Δω per substep, which vanishes when the saturated joint holds a load at constant speed)."""

    inertia_zz, armature = 0.05, 0.02
    inertia = inertia_zz + armature
    kp, kd, limit, dt = 500.0, 5.0, 2.0, 1.0e-3
    model, solver = _hinge(device, inertia_zz, armature, kd if damping_in_solver else 0.0)
    one = {"dtype": float}
    zeros3 = wp.zeros((1, 1), dtype=wp.vec3)
    identity = wp.array(np.array([[[0.0, 0.0, 0.0, 1.0]]], np.float32), dtype=wp.quat)
    target = wp.array([[3.0]], **one)  # 3 rad away: kp·e = 1500 N m against a 2 N m limit
    angles = {}
    for clamp_total in (1, 0):
        state, state_next, control = model.state(), model.state(), model.control()
        torque = wp.zeros((1, 1), dtype=wp.vec3)
        reported = []
        for _ in range(300):
            wp.launch(kpd.pd_torque_kernel, dim=(1, 1), inputs=[
                layout_struct([JOINT_REVOLUTE], [0], [0], 1, 1, axes=HINGE_AXES[1:]), wp.array([[kp]], **one),
                wp.array([[kd]], **one), wp.array([[limit]], **one), damping_in_solver,
                clamp_total, state.joint_q, state.joint_qd, identity, target, zeros3, identity, target, zeros3,
                wp.zeros(1, dtype=int), 1.0, dt, wp.array(np.full((1, 3), -1e6, np.float32), dtype=wp.vec3),
                wp.array(np.full((1, 3), 1e6, np.float32), dtype=wp.vec3), zeros3, zeros3],
                outputs=[control.joint_f, torque])
            reported.append(torque.numpy()[0, 0, 0])
            solver.step(state, state_next, control, None, dt)
            state, state_next = state_next, state
        angles[clamp_total] = state.joint_q.numpy()[0]
        if clamp_total:
            np.testing.assert_allclose(reported, limit, rtol=1e-5)
    t = 300 * dt
    effective = inertia + (dt * kd if damping_in_solver else 0.0)
    np.testing.assert_allclose(angles[1], 0.5 * limit / effective * t * t, rtol=0.01)  # 1.29 / 1.20 rad
    assert angles[0] < 0.8 * angles[1]  # the unclamped damping brakes the spring-only joint
