"""NumPy twin of :mod:`shapeverse_warp.kernels.pd`."""

import numpy as np

from shapeverse_warp.kernels.joint_types import JOINT_REVOLUTE, JOINT_SPHERICAL
from shapeverse_warp.kernels.twins.math import (
    quat_conj,
    quat_from_rotvec,
    quat_mul,
    quat_rotate,
    quat_rotate_inv,
    quat_slerp,
    quat_to_rotvec,
    quat_twist_angle,
)


def blended_reference(ref_q, ref_angle, ref_vel, prev_q, prev_angle, prev_vel, prev_valid, blend, frame_dt):
    """One joint's reference ``blend`` of the way from the previous frame's to this frame's (as the kernel)."""
    if prev_valid:
        return (quat_slerp(prev_q, ref_q, blend), prev_angle + blend * (ref_angle - prev_angle),
                prev_vel + blend * (ref_vel - prev_vel))
    back = (blend - 1.0) * frame_dt
    return quat_mul(quat_from_rotvec(ref_vel * back), ref_q), ref_angle + ref_vel[0] * back, ref_vel


def pd_torque(joint_type, coord_start, dof_start, coord_count, dof_count, kp, kd, torque_limit,
              damping_in_solver, joint_q, joint_qd, ref_joint_q, ref_joint_angle, action, ref_joint_vel=None,
              prev=None, blend=1.0, frame_dt=0.0, limits=None, feedforward=None, clamp_total=0):
    """Returns (joint_f, torque) exactly as ``pd_torque_kernel`` writes them; ``ref_joint_vel`` (N, B, 3)
    defaults to zero (damping toward rest); ``prev`` = (q, angle, vel, valid) of the previous frame (default:
    none valid); ``limits`` = (lower, upper), each (B, 3) [rad] (default: none); ``feedforward`` (N, B, 3)
    [N m] (default: zero); ``clamp_total``: the limit applies to the whole torque (else to the spring part)."""
    world_count, body_count = action.shape[:2]
    joint_f = np.zeros(world_count * dof_count)
    torque = np.zeros((world_count, body_count, 3))
    if ref_joint_vel is None:
        ref_joint_vel = np.zeros((world_count, body_count, 3))
    if prev is None:
        prev = (ref_joint_q, ref_joint_angle, ref_joint_vel, np.zeros(world_count, dtype=int))
    if feedforward is None:
        feedforward = np.zeros((world_count, body_count, 3))
    if limits is None:
        limits = (np.full((body_count, 3), -np.inf), np.full((body_count, 3), np.inf))
    for w in range(world_count):
        for b in range(body_count):
            q_ref, angle_ref, vel_ref = blended_reference(
                ref_joint_q[w, b], ref_joint_angle[w, b], ref_joint_vel[w, b], prev[0][w, b], prev[1][w, b],
                prev[2][w, b], prev[3][w], blend, frame_dt)
            qs = w * coord_count + coord_start[b]
            ds = w * dof_count + dof_start[b]
            gp, gd = kp[w % kp.shape[0], b], kd[w % kd.shape[0], b]
            limit = torque_limit[w % torque_limit.shape[0], b]
            if joint_type[b] == JOINT_SPHERICAL:
                q = joint_q[qs:qs + 4]
                omega = joint_qd[ds:ds + 3]
                rotvec = quat_to_rotvec(quat_mul(quat_from_rotvec(action[w, b]), q_ref))
                q_target = quat_from_rotvec(np.clip(rotvec, limits[0][b], limits[1][b]))
                error = quat_to_rotvec(quat_mul(q_target, quat_conj(q)))
                push = gp * error + feedforward[w, b]
                if clamp_total:
                    tau = np.clip(push + gd * (vel_ref - omega), -limit, limit)
                    spring = tau + gd * omega
                else:
                    spring = np.clip(push, -limit, limit) + gd * vel_ref
                    tau = spring - gd * omega
                joint_f[ds:ds + 3] = spring if damping_in_solver else tau
                torque[w, b] = tau
            elif joint_type[b] == JOINT_REVOLUTE:
                target = np.clip(angle_ref + action[w, b, 0], limits[0][b, 0], limits[1][b, 0])
                push = gp * (target - joint_q[qs]) + feedforward[w, b, 0]
                if clamp_total:
                    tau = np.clip(push + gd * (vel_ref[0] - joint_qd[ds]), -limit, limit)
                    spring = tau + gd * joint_qd[ds]
                else:
                    spring = np.clip(push, -limit, limit) + gd * vel_ref[0]
                    tau = spring - gd * joint_qd[ds]
                joint_f[ds] = spring if damping_in_solver else tau
                torque[w, b] = [tau, 0.0, 0.0]
            else:
                joint_f[ds:ds + 6] = 0.0
    return joint_f, torque


def gravity_compensation(joint_type, joint_axis, parents, subtree, body_mass, body_com, gravity, body_pos, body_quat):
    """Returns the (N, B, 3) feed-forward ``gravity_compensation_kernel`` writes; body frames given as
    positions (N, B, 3) and rotations (N, B, 4)."""
    world_count, body_count = body_mass.shape
    out = np.zeros((world_count, body_count, 3))
    com_world = body_pos + quat_rotate(body_quat, body_com)
    for w in range(world_count):
        for j in range(body_count):
            if joint_type[j] not in (JOINT_SPHERICAL, JOINT_REVOLUTE):
                continue
            members = np.flatnonzero(subtree[j])
            m = body_mass[w, members].sum()
            c = (body_mass[w, members, None] * com_world[w, members]).sum(0) / m
            tau = -np.cross(c - body_pos[w, j], m * np.asarray(gravity))
            tau_parent = quat_rotate_inv(body_quat[w, parents[j]], tau)
            out[w, j] = tau_parent if joint_type[j] == JOINT_SPHERICAL else [tau_parent @ joint_axis[j], 0.0, 0.0]
    return out


def reference_targets(joint_type, joint_axis, ref_local_q, ref_local_ang_vel):
    """Twin of ``reference_targets_kernel``: returns (target_q (N, B, 4), target_angle (N, B),
    target_vel (N, B, 3))."""
    ref_local_q = np.asarray(ref_local_q, dtype=np.float64)
    w = np.asarray(ref_local_ang_vel, dtype=np.float64)
    axis = np.asarray(joint_axis, dtype=np.float64)
    hinge = np.asarray(joint_type) == JOINT_REVOLUTE
    angle = np.where(hinge[None], quat_twist_angle(ref_local_q, axis[None]), 0.0)
    along = np.sum(w * axis[None], axis=-1)
    hinge_vel = np.stack([along, np.zeros_like(along), np.zeros_like(along)], axis=-1)
    return ref_local_q.copy(), angle, np.where(hinge[None, :, None], hinge_vel, w)
