"""PD joint torques from reference pose + policy action.

Targets: spherical joints ``q_target = exp(Δ) * q_ref`` (Δ an axis-angle offset [rad] in the parent frame);
revolute joints ``θ_target = θ_ref + Δ`` (Δ scalar [rad] about the hinge axis).

Torque: ``τ = kp · e + kd · (ω_ref − ω)`` (damping toward the reference joint velocity: without it the joint
lags a moving reference by about ``kd/kp · ω_ref``, 0.1 s times the joint speed with the anchor gains), where, for
spherical joints, ``e`` is the rotation vector of
``q_target · q⁻¹`` (parent frame) and ``ω`` the joint angular velocity in the parent frame (Newton's ball
``joint_qd`` convention); revolute joints use the scalar angle error. The spring part is limited per
axis to ``±torque_limit``.

Damping can be left to the solver (``damping_in_solver = 1``): MuJoCo's implicit integrator then applies
``−kd·ω`` as joint damping (stable for any kd, where an explicit kd above ``0.5·I/dt`` diverges), the kernel
writes only the spring part to ``joint_f``, and still reports the total ``τ`` for the energy reward.

Per-world layout: joint coordinates and DOFs of world ``w`` start at ``w * coord_count`` and
``w * dof_count``; inside a world, body ``b``'s joint starts at ``coord_start[b]`` / ``dof_start[b]``.
Body 0 is the free root: it is not actuated (its six DOFs get zero force).
"""

import warp as wp

from shapeverse_warp.kernels.math import quat_conj, quat_from_rotvec, quat_to_rotvec

wp.set_module_options({"enable_backward": False})

JOINT_FREE = wp.constant(0)
JOINT_SPHERICAL = wp.constant(1)
JOINT_REVOLUTE = wp.constant(2)


@wp.func
def clamp_vec3(v: wp.vec3, limit: float) -> wp.vec3:
    """Clamp each component of ``v`` to [-limit, limit]."""
    return wp.vec3(wp.clamp(v[0], -limit, limit), wp.clamp(v[1], -limit, limit), wp.clamp(v[2], -limit, limit))


@wp.func
def spherical_error(q: wp.quat, q_target: wp.quat) -> wp.vec3:
    """Rotation vector of ``q_target · q⁻¹`` [rad], in the parent frame."""
    return quat_to_rotvec(q_target * quat_conj(q))


@wp.func
def pd_joint_torque(
    world: int,
    body: int,
    joint_type: wp.array(dtype=int),
    coord_start: wp.array(dtype=int),
    dof_start: wp.array(dtype=int),
    coord_count: int,
    dof_count: int,
    kp: wp.array2d(dtype=float),
    kd: wp.array2d(dtype=float),
    torque_limit: wp.array2d(dtype=float),
    damping_in_solver: int,
    joint_q: wp.array(dtype=float),
    joint_qd: wp.array(dtype=float),
    ref_joint_q: wp.array2d(dtype=wp.quat),
    ref_joint_angle: wp.array2d(dtype=float),
    ref_vel: wp.vec3,
    action: wp.array2d(dtype=wp.vec3),
    joint_f_out: wp.array(dtype=float),
    torque_out: wp.array2d(dtype=wp.vec3),
):
    """PD torque of one joint; ``ref_vel`` is the reference joint velocity the damping tracks (parent
    frame [rad/s]; hinges use its x component). The ``kd * ref_vel`` feed-forward is always explicit: it
    does not depend on the state, so it cannot destabilize the step."""
    jtype = joint_type[body]
    qs = world * coord_count + coord_start[body]
    ds = world * dof_count + dof_start[body]
    gain_p = kp[world % kp.shape[0], body]
    gain_d = kd[world % kd.shape[0], body]
    limit = torque_limit[world % torque_limit.shape[0], body]
    if jtype == JOINT_SPHERICAL:
        q = wp.quat(joint_q[qs + 0], joint_q[qs + 1], joint_q[qs + 2], joint_q[qs + 3])
        omega = wp.vec3(joint_qd[ds + 0], joint_qd[ds + 1], joint_qd[ds + 2])
        q_target = quat_from_rotvec(action[world, body]) * ref_joint_q[world, body]
        spring = clamp_vec3(gain_p * spherical_error(q, q_target), limit) + gain_d * ref_vel
        tau = spring - gain_d * omega
        applied = tau
        if damping_in_solver != 0:
            applied = spring
        for k in range(3):
            joint_f_out[ds + k] = applied[k]
        torque_out[world, body] = tau
    elif jtype == JOINT_REVOLUTE:
        angle_target = ref_joint_angle[world, body] + action[world, body][0]
        hinge_spring = wp.clamp(gain_p * (angle_target - joint_q[qs]), -limit, limit) + gain_d * ref_vel[0]
        hinge_tau = hinge_spring - gain_d * joint_qd[ds]
        hinge_applied = hinge_tau
        if damping_in_solver != 0:
            hinge_applied = hinge_spring
        joint_f_out[ds] = hinge_applied
        torque_out[world, body] = wp.vec3(hinge_tau, 0.0, 0.0)
    else:
        for k in range(6):
            joint_f_out[ds + k] = 0.0
        torque_out[world, body] = wp.vec3(0.0, 0.0, 0.0)


@wp.kernel
def pd_torque_kernel(
    # Model:
    joint_type: wp.array(dtype=int),
    coord_start: wp.array(dtype=int),
    dof_start: wp.array(dtype=int),
    coord_count: int,
    dof_count: int,
    kp: wp.array2d(dtype=float),
    kd: wp.array2d(dtype=float),
    torque_limit: wp.array2d(dtype=float),
    damping_in_solver: int,
    # State in:
    joint_q: wp.array(dtype=float),
    joint_qd: wp.array(dtype=float),
    ref_joint_q: wp.array2d(dtype=wp.quat),
    ref_joint_angle: wp.array2d(dtype=float),
    ref_joint_vel: wp.array2d(dtype=wp.vec3),
    action: wp.array2d(dtype=wp.vec3),
    # Out:
    joint_f_out: wp.array(dtype=float),
    torque_out: wp.array2d(dtype=wp.vec3),
):
    """PD toward the target pose with damping toward the reference joint velocity ``ref_joint_vel``
    (N, B) [rad/s]: ``τ = kp·e + kd·(ω_ref − ω)`` (zero ``ref_joint_vel``: plain PD, damping toward rest)."""
    world, body = wp.tid()
    pd_joint_torque(world, body, joint_type, coord_start, dof_start, coord_count, dof_count, kp, kd, torque_limit,
                    damping_in_solver, joint_q, joint_qd, ref_joint_q, ref_joint_angle, ref_joint_vel[world, body],
                    action, joint_f_out, torque_out)
