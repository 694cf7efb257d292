"""NumPy twin of :mod:`shapeverse_warp.kernels.reward` (float64).

Quaternions are x, y, z, w. Shapes: N envs, B bodies.
"""

import numpy as np

from shapeverse_warp.kernels.twins.math import (
    quat_conj,
    quat_mul,
    quat_rotate,
    quat_to_rotvec,
)


def reward(weights, scales, energy_k, theta, subtree_mass, body_mass, body_com, end_effectors, body_pos, body_quat,
           body_ang_vel, local_q, local_ang_vel, torque, ref_body_pos, ref_body_quat, ref_body_ang_vel, ref_local_q,
           ref_local_ang_vel, physiology=None):
    """Twin of ``reward_kernel``: returns (terms (N, 9), reward (N,)).

    Columns: pose, velocity, end_effector, com, imitation, energy, theta, total, timing. ``physiology``: a dict
    with effort_mode, effort_k, torque_limit (N or 1, B), joint_weight (B,), feet_mode, lateral_freedom,
    timing_scale, rate (N,), stride (N,), effort_per_metre, timing_theta (default: the ``similar`` forms, rate
    and stride 1).
    """
    p = {"effort_mode": 0, "effort_k": 0.0, "torque_limit": None, "joint_weight": None, "feet_mode": 0,
         "lateral_freedom": 0.0, "timing_scale": 0.0, "rate": None, "stride": None, "effort_per_metre": False,
         "timing_theta": False}
    p.update(physiology or {})
    body_pos = np.asarray(body_pos, dtype=np.float64)
    env_count, body_count = body_pos.shape[:2]
    rows = np.arange(env_count)
    mass = np.asarray(body_mass, dtype=np.float64)[rows % body_mass.shape[0]]  # (N, B)
    m_j = np.asarray(subtree_mass, dtype=np.float64)[rows % subtree_mass.shape[0]]
    com_local = np.asarray(body_com, dtype=np.float64)[rows % body_com.shape[0]]
    angle = np.linalg.norm(quat_to_rotvec(quat_mul(quat_conj(ref_local_q), local_q)), axis=-1)  # (N, B)
    pose_err = np.sum(angle**2, axis=1)
    dv = np.concatenate([ref_body_ang_vel[:, :1] - body_ang_vel[:, :1],
                         ref_local_ang_vel[:, 1:] - local_ang_vel[:, 1:]], axis=1)
    vel_err = np.sum(dv**2, axis=(1, 2))
    mt = m_j[:, 1:, None] * np.asarray(torque, dtype=np.float64)[:, 1:]
    energy = np.sum(mt**2, axis=(1, 2))
    com = np.sum(mass[..., None] * (body_pos + quat_rotate(body_quat, com_local)), axis=1)
    ref_com = np.sum(mass[..., None] * (ref_body_pos + quat_rotate(ref_body_quat, com_local)), axis=1)
    dc = (ref_com - com) / mass.sum(axis=1, keepdims=True)
    th = np.asarray(theta, dtype=np.float64)[rows % len(theta)]
    ee = np.asarray(end_effectors)
    d = ref_body_pos[:, ee] - body_pos[:, ee]  # (N, E, 3)
    if p["feet_mode"]:
        d = d - (ref_body_pos[:, :1] - body_pos[:, :1])
        # Heading frame: rotate by minus the yaw of the root's x axis (projected on the ground).
        x_axis = quat_rotate(body_quat[:, 0], np.array([1.0, 0.0, 0.0]))
        yaw = np.arctan2(x_axis[:, 1], x_axis[:, 0])
        c, s_ = np.cos(-yaw)[:, None], np.sin(-yaw)[:, None]
        d = np.stack([c * d[..., 0] - s_ * d[..., 1], s_ * d[..., 0] + c * d[..., 1], d[..., 2]], axis=-1)
        free = (th * p["lateral_freedom"])[:, None]
        d[..., 1] = np.sign(d[..., 1]) * np.maximum(0.0, np.abs(d[..., 1]) - free)
    ee_err = np.sum(d**2, axis=(1, 2))
    rate = np.ones(env_count) if p["rate"] is None else np.asarray(p["rate"], dtype=np.float64)
    timing_scale = p["timing_scale"] * ((1.0 - th) if p["timing_theta"] else 1.0)
    r_timing = np.exp(-timing_scale * (rate - 1.0) ** 2)
    r_pose = np.exp(-scales[0] * pose_err)
    r_vel = np.exp(-scales[1] * vel_err)
    r_ee = np.exp(-scales[2] * ee_err)
    r_com = np.exp(-scales[3] * np.sum(dc**2, axis=1))
    r_imitation = (weights[0] * r_pose + weights[1] * r_vel + weights[2] * r_ee + weights[3] * r_com) * r_timing
    r_energy = np.exp(-energy_k * energy)
    if p["effort_mode"]:
        limit = np.asarray(p["torque_limit"], dtype=np.float64)[rows % len(p["torque_limit"])]  # (N, B)
        weight = np.asarray(p["joint_weight"], dtype=np.float64)
        active = limit[:, 1:] > 0.0
        rel = np.asarray(torque, dtype=np.float64)[:, 1:] / np.where(active, limit[:, 1:], 1.0)[..., None]
        effort = np.sum(np.where(active, weight[None, 1:] * np.sum(rel**2, axis=-1), 0.0), axis=1)
        weight_sum = np.sum(np.where(active, weight[None, 1:], 0.0), axis=1)
        mean_effort = effort / np.maximum(weight_sum, 1e-9)
        if p["effort_per_metre"]:
            stride = np.ones(env_count) if p["stride"] is None else np.asarray(p["stride"], dtype=np.float64)
            mean_effort = mean_effort / np.maximum(rate * stride, 0.1)
        r_energy = np.exp(-p["effort_k"] * mean_effort)
    total = (1.0 - th) * r_imitation + th * r_energy
    terms = np.stack([r_pose, r_vel, r_ee, r_com, r_imitation, r_energy, th, total, r_timing], axis=1)
    return terms, total
