"""PD joint torques from reference pose + policy action.

Targets: spherical joints ``q_target = exp(Δ) * q_ref`` (Δ an axis-angle offset [rad] in the parent frame);
revolute joints ``θ_target = θ_ref + Δ`` (Δ scalar [rad] about the hinge axis).

Within a policy frame the reference moves: the caller gives the reference for the frame's end (``ref_*``) and
keeps the previous frame's (``prev_*``, valid per world after the first frame of an episode); substep k of S
uses the blend ``α = (k + 1) / S`` — ``q_ref = slerp(q_prev, q_end, α)``, angles and velocities lerped — so the
target travels with the reference instead of jumping to the frame's end and waiting there (a held target
together with the ``kd·ω_ref`` feed-forward leaves every moving joint about half a frame behind, whatever the
gains). Where the previous reference is not valid (the frame after a reset) the frame-end reference is moved
back along its own velocity by ``(1 − α)·frame_dt``. ``α = 1`` holds the frame-end target for every substep.

The target (reference plus action) is clamped into the joint's limits: per component of its rotation vector
(parent frame) for spherical joints, the angle for revolute joints, so an action cannot command a pose outside
the anatomical range (the solver enforces only the hinge limits; MuJoCo ball joints get none from Newton).

Torque: ``τ = kp · e + kd · (ω_ref − ω)`` (damping toward the reference joint velocity: without it the joint
lags a moving reference by about ``kd/kp · ω_ref``, 0.1 s times the joint speed with the anchor gains), where, for
spherical joints, ``e`` is the rotation vector of
``q_target · q⁻¹`` (parent frame) and ``ω`` the joint angular velocity in the parent frame (Newton's ball
``joint_qd`` convention); revolute joints use the scalar angle error. The spring part is limited per
axis to ``±torque_limit``.

Damping can be left to the solver (``damping_in_solver = 1``): MuJoCo's implicit integrator then applies
``−kd·ω`` as joint damping (stable for any kd, where an explicit kd above ``0.5·I/dt`` diverges), the kernel
writes only the spring part to ``joint_f``, and still reports the total ``τ`` for the energy reward. With the
total clamped, ``joint_f`` carries ``clamp(τ) + kd·ω``, so that after the solver's ``−kd·ω`` the joint feels the
clamped total (to first order in the substep's change of ``ω``).

Per-world layout (``JointLayout``, kernels/structs.py): joint coordinates and DOFs of world ``w`` start at
``w * coord_count`` and ``w * dof_count``; inside a world, body ``b``'s joint starts at ``coord_start[b]`` /
``dof_start[b]``.
Body 0 is the free root: it is not actuated (its six DOFs get zero force).
"""

import warp as wp

from shapeverse_warp.kernels import joint_types
from shapeverse_warp.kernels.math import quat_conj, quat_from_rotvec, quat_slerp, quat_to_rotvec, quat_twist_angle
from shapeverse_warp.kernels.structs import JointLayout

wp.set_module_options({"enable_backward": False})

JOINT_FREE = wp.constant(joint_types.JOINT_FREE)
JOINT_SPHERICAL = wp.constant(joint_types.JOINT_SPHERICAL)
JOINT_REVOLUTE = wp.constant(joint_types.JOINT_REVOLUTE)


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
    layout: JointLayout,
    kp: wp.array2d(dtype=float),
    kd: wp.array2d(dtype=float),
    torque_limit: wp.array2d(dtype=float),
    damping_in_solver: int,
    clamp_total: int,
    joint_q: wp.array(dtype=float),
    joint_qd: wp.array(dtype=float),
    ref_q: wp.quat,
    ref_angle: float,
    ref_vel: wp.vec3,
    limit_lower: wp.vec3,
    limit_upper: wp.vec3,
    feedforward: wp.vec3,
    action: wp.array2d(dtype=wp.vec3),
    joint_f_out: wp.array(dtype=float),
    torque_out: wp.array2d(dtype=wp.vec3),
):
    """PD torque of one joint toward the reference ``ref_q`` (spherical) / ``ref_angle`` (revolute) plus the
    action; ``ref_vel`` is the reference joint velocity the damping tracks (parent frame [rad/s]; hinges use
    its x component), the target clamped to ``[limit_lower, limit_upper]`` (rotation-vector components, or the
    hinge angle in x), plus the state-independent ``feedforward`` torque (parent frame; hinges: x) inside the
    torque limit. The ``kd * ref_vel`` feed-forward is always explicit: it does not depend on the state,
    so it cannot destabilize the step."""
    jtype = layout.joint_type[body]
    qs = world * layout.coord_count + layout.coord_start[body]
    ds = world * layout.dof_count + layout.dof_start[body]
    gain_p = kp[world % kp.shape[0], body]
    gain_d = kd[world % kd.shape[0], body]
    limit = torque_limit[world % torque_limit.shape[0], body]
    if jtype == JOINT_SPHERICAL:
        q = wp.quat(joint_q[qs + 0], joint_q[qs + 1], joint_q[qs + 2], joint_q[qs + 3])
        omega = wp.vec3(joint_qd[ds + 0], joint_qd[ds + 1], joint_qd[ds + 2])
        target_rotvec = quat_to_rotvec(quat_from_rotvec(action[world, body]) * ref_q)
        q_target = quat_from_rotvec(wp.vec3(wp.clamp(target_rotvec[0], limit_lower[0], limit_upper[0]),
                                            wp.clamp(target_rotvec[1], limit_lower[1], limit_upper[1]),
                                            wp.clamp(target_rotvec[2], limit_lower[2], limit_upper[2])))
        push = gain_p * spherical_error(q, q_target) + feedforward
        tau = wp.vec3(0.0, 0.0, 0.0)
        spring = wp.vec3(0.0, 0.0, 0.0)
        if clamp_total != 0:
            tau = clamp_vec3(push + gain_d * (ref_vel - omega), limit)
            spring = tau + gain_d * omega
        else:
            spring = clamp_vec3(push, limit) + gain_d * ref_vel
            tau = spring - gain_d * omega
        applied = tau
        if damping_in_solver != 0:
            applied = spring
        for k in range(3):
            joint_f_out[ds + k] = applied[k]
        torque_out[world, body] = tau
    elif jtype == JOINT_REVOLUTE:
        angle_target = wp.clamp(ref_angle + action[world, body][0], limit_lower[0], limit_upper[0])
        hinge_push = gain_p * (angle_target - joint_q[qs]) + feedforward[0]
        hinge_tau = wp.float32(0.0)
        hinge_spring = wp.float32(0.0)
        if clamp_total != 0:
            hinge_tau = wp.clamp(hinge_push + gain_d * (ref_vel[0] - joint_qd[ds]), -limit, limit)
            hinge_spring = hinge_tau + gain_d * joint_qd[ds]
        else:
            hinge_spring = wp.clamp(hinge_push, -limit, limit) + gain_d * ref_vel[0]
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


@wp.func
def blended_reference(
    world: int,
    body: int,
    ref_joint_q: wp.array2d(dtype=wp.quat),
    ref_joint_angle: wp.array2d(dtype=float),
    ref_joint_vel: wp.array2d(dtype=wp.vec3),
    prev_joint_q: wp.array2d(dtype=wp.quat),
    prev_joint_angle: wp.array2d(dtype=float),
    prev_joint_vel: wp.array2d(dtype=wp.vec3),
    prev_valid: wp.array(dtype=int),
    blend: float,
    frame_dt: float,
):
    """The reference ``blend`` of the way from the previous frame's to this frame's (see the module doc)."""
    q_end = ref_joint_q[world, body]
    angle_end = ref_joint_angle[world, body]
    vel_end = ref_joint_vel[world, body]
    if prev_valid[world] != 0:
        q = quat_slerp(prev_joint_q[world, body], q_end, blend)
        angle = prev_joint_angle[world, body] + blend * (angle_end - prev_joint_angle[world, body])
        vel = prev_joint_vel[world, body] + blend * (vel_end - prev_joint_vel[world, body])
        return q, angle, vel
    back = (blend - 1.0) * frame_dt
    return quat_from_rotvec(vel_end * back) * q_end, angle_end + vel_end[0] * back, vel_end


@wp.kernel
def pd_torque_kernel(
    # Model:
    layout: JointLayout,
    kp: wp.array2d(dtype=float),
    kd: wp.array2d(dtype=float),
    torque_limit: wp.array2d(dtype=float),
    damping_in_solver: int,
    clamp_total: int,
    # State in:
    joint_q: wp.array(dtype=float),
    joint_qd: wp.array(dtype=float),
    ref_joint_q: wp.array2d(dtype=wp.quat),
    ref_joint_angle: wp.array2d(dtype=float),
    ref_joint_vel: wp.array2d(dtype=wp.vec3),
    prev_joint_q: wp.array2d(dtype=wp.quat),
    prev_joint_angle: wp.array2d(dtype=float),
    prev_joint_vel: wp.array2d(dtype=wp.vec3),
    prev_valid: wp.array(dtype=int),
    blend: float,
    frame_dt: float,
    limit_lower: wp.array(dtype=wp.vec3),
    limit_upper: wp.array(dtype=wp.vec3),
    feedforward: wp.array2d(dtype=wp.vec3),
    action: wp.array2d(dtype=wp.vec3),
    # Out:
    joint_f_out: wp.array(dtype=float),
    torque_out: wp.array2d(dtype=wp.vec3),
):
    """PD toward the reference (blended between the previous frame's and this frame's by ``blend``) plus the
    action, clamped into the joint limits (B,), with damping toward the reference joint velocity (N, B)
    [rad/s] and a feed-forward torque (N, B) (gravity compensation, or zeros):
    ``τ = clamp(kp·e + τ_ff) + kd·(ω_ref − ω)``, or with ``clamp_total`` ``τ = clamp(kp·e + τ_ff + kd·(ω_ref − ω))``
    (zero velocities: plain PD, damping toward rest)."""
    world, body = wp.tid()
    q_ref, angle_ref, vel_ref = blended_reference(world, body, ref_joint_q, ref_joint_angle, ref_joint_vel,
                                                  prev_joint_q, prev_joint_angle, prev_joint_vel, prev_valid, blend,
                                                  frame_dt)
    pd_joint_torque(world, body, layout, kp, kd, torque_limit, damping_in_solver, clamp_total, joint_q, joint_qd,
                    q_ref, angle_ref, vel_ref, limit_lower[body], limit_upper[body], feedforward[world, body], action,
                    joint_f_out, torque_out)


@wp.kernel
def advance_reference_kernel(
    ref_joint_q: wp.array2d(dtype=wp.quat),
    ref_joint_angle: wp.array2d(dtype=float),
    ref_joint_vel: wp.array2d(dtype=wp.vec3),
    # Out:
    prev_joint_q: wp.array2d(dtype=wp.quat),
    prev_joint_angle: wp.array2d(dtype=float),
    prev_joint_vel: wp.array2d(dtype=wp.vec3),
    prev_valid: wp.array(dtype=int),
):
    """At a frame's end: this frame's reference becomes the previous one, valid in every world."""
    world, body = wp.tid()
    prev_joint_q[world, body] = ref_joint_q[world, body]
    prev_joint_angle[world, body] = ref_joint_angle[world, body]
    prev_joint_vel[world, body] = ref_joint_vel[world, body]
    if body == 0:
        prev_valid[world] = 1


@wp.kernel
def invalidate_reference_kernel(world_mask: wp.array(dtype=int), prev_valid: wp.array(dtype=int)):
    """Forget the previous reference of the masked worlds (their state was just reset)."""
    world = wp.tid()
    if world_mask[world] != 0:
        prev_valid[world] = 0


@wp.kernel
def gravity_compensation_kernel(
    # Model:
    layout: JointLayout,
    parents: wp.array(dtype=int),
    subtree: wp.array2d(dtype=int),
    body_mass: wp.array2d(dtype=float),
    body_com: wp.array2d(dtype=wp.vec3),
    gravity: wp.vec3,
    # State in:
    body_q: wp.array(dtype=wp.transform),
    # Out:
    feedforward_out: wp.array2d(dtype=wp.vec3),
):
    """Joint torque that holds each joint's subtree against gravity in the current pose.

    For joint J (at the origin of its child body's frame), with m and c the mass and world COM of the bodies
    it carries (``subtree[J, i] = 1``): ``τ = −(c − p_J) × (m · gravity)``, the torque the joint must apply
    to its child side to cancel gravity's. Ball joints get it in the parent body's frame (the frame of
    ``joint_f``), hinges its component along the hinge axis (parent frame; in x); the root gets zero. Exact
    for a held root; with a free root it is the usual fixed-base approximation.
    """
    world, body = wp.tid()
    body_count = feedforward_out.shape[1]
    jtype = layout.joint_type[body]
    if jtype != JOINT_SPHERICAL and jtype != JOINT_REVOLUTE:
        feedforward_out[world, body] = wp.vec3(0.0, 0.0, 0.0)
        return
    base = world * body_count
    pivot = wp.transform_get_translation(body_q[base + body])
    mass = wp.float32(0.0)
    moment = wp.vec3(0.0, 0.0, 0.0)
    for i in range(body_count):
        if subtree[body, i] != 0:
            m = body_mass[world, i]
            mass += m
            moment += m * wp.transform_point(body_q[base + i], body_com[world, i])
    com = moment / wp.max(mass, 1.0e-12)
    tau_world = -wp.cross(com - pivot, mass * gravity)
    tau_parent = wp.quat_rotate_inv(wp.transform_get_rotation(body_q[base + parents[body]]), tau_world)
    if jtype == JOINT_SPHERICAL:
        feedforward_out[world, body] = tau_parent
    else:
        feedforward_out[world, body] = wp.vec3(wp.dot(tau_parent, layout.joint_axis[body]), 0.0, 0.0)


@wp.kernel
def reference_targets_kernel(
    # Model:
    layout: JointLayout,
    # State in:
    ref_local_q: wp.array2d(dtype=wp.quat),
    ref_local_ang_vel: wp.array2d(dtype=wp.vec3),
    # Out:
    target_q_out: wp.array2d(dtype=wp.quat),
    target_angle_out: wp.array2d(dtype=float),
    target_vel_out: wp.array2d(dtype=wp.vec3),
):
    """PD reference from the retargeted clip: local rotations, hinge twist angles [rad], and the joint
    velocities the damping tracks [rad/s] (parent frame; hinges: the axis component, stored in x)."""
    env, b = wp.tid()
    q = ref_local_q[env, b]
    w = ref_local_ang_vel[env, b]
    target_q_out[env, b] = q
    if layout.joint_type[b] == JOINT_REVOLUTE:
        axis = layout.joint_axis[b]
        target_angle_out[env, b] = quat_twist_angle(q, axis)
        target_vel_out[env, b] = wp.vec3(wp.dot(w, axis), 0.0, 0.0)
    else:
        target_angle_out[env, b] = 0.0
        target_vel_out[env, b] = w
