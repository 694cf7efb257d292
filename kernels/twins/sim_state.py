"""NumPy twin of :mod:`shapeverse_warp.kernels.sim_state` (same layouts, same maths, float64).

Each function returns new arrays instead of writing outputs in place; the generalized-coordinate outputs
start as copies of the ``joint_q`` / ``joint_qd`` passed in, because the kernels leave unmasked worlds
untouched.
"""

import numpy as np

from shapeverse_warp.kernels.joint_types import JOINT_FREE, JOINT_SPHERICAL
from shapeverse_warp.kernels.twins.math import quat_from_axis_angle, quat_normalize, quat_rotate, quat_twist_angle


def set_joint_state(joint_type, joint_axis, coord_start, dof_start, coord_count, dof_count, root_com, world_mask,
                    root_pos, root_lin_vel, local_q, local_ang_vel, joint_q, joint_qd):
    """Twin of ``set_joint_state_kernel``.

    Args:
        joint_type, joint_axis, coord_start, dof_start: per body, shapes (B,), (B, 3), (B,), (B,).
        coord_count, dof_count: coordinates / DOFs per world.
        root_com: root COM in the pelvis frame [m], (N or 1, 3).
        world_mask: (N,) int; root_pos, root_lin_vel: (N, 3); local_q: (N, B, 4) x, y, z, w;
        local_ang_vel: (N, B, 3) [rad/s].
        joint_q, joint_qd: current engine coordinates, (N * coord_count,), (N * dof_count,).

    Returns:
        (joint_q, joint_qd) after the write.
    """
    joint_q = np.array(joint_q, dtype=np.float64)
    joint_qd = np.array(joint_qd, dtype=np.float64)
    world_count, body_count = local_q.shape[:2]
    for w in range(world_count):
        if world_mask[w] == 0:
            continue
        for b in range(body_count):
            qs = w * coord_count + coord_start[b]
            ds = w * dof_count + dof_start[b]
            q = np.asarray(local_q[w, b], dtype=np.float64)
            omega = np.asarray(local_ang_vel[w, b], dtype=np.float64)
            if joint_type[b] == JOINT_FREE:
                com_world = quat_rotate(q, root_com[w % root_com.shape[0]])
                joint_q[qs:qs + 3] = root_pos[w]
                joint_q[qs + 3:qs + 7] = q
                joint_qd[ds:ds + 3] = root_lin_vel[w] + np.cross(omega, com_world)
                joint_qd[ds + 3:ds + 6] = omega
            elif joint_type[b] == JOINT_SPHERICAL:
                joint_q[qs:qs + 4] = q
                joint_qd[ds:ds + 3] = omega
            else:
                axis = np.asarray(joint_axis[b], dtype=np.float64)
                joint_q[qs] = quat_twist_angle(q, axis)
                joint_qd[ds] = omega @ axis
    return joint_q, joint_qd


def get_body_state(joint_type, joint_axis, coord_start, dof_start, coord_count, dof_count, body_com, body_q,
                   body_qd, joint_q, joint_qd):
    """Twin of ``get_body_state_kernel`` (every world: the kernel's ``world_mask`` is not twinned).

    Args:
        body_com: COM per body in its frame [m], (N or 1, B, 3).
        body_q: body transforms (p, q x y z w), (N * B, 7); body_qd: (v_com, ω) world frame, (N * B, 6).
        joint_q, joint_qd: engine coordinates, (N * coord_count,), (N * dof_count,).

    Returns:
        (body_pos, body_quat, body_lin_vel, body_ang_vel, local_q, local_ang_vel), shapes (N, B, 3 or 4).
    """
    body_count = len(joint_type)
    world_count = body_q.shape[0] // body_count
    body_q = np.asarray(body_q, dtype=np.float64).reshape(world_count, body_count, 7)
    body_qd = np.asarray(body_qd, dtype=np.float64).reshape(world_count, body_count, 6)
    pos, rot = body_q[..., :3], body_q[..., 3:]
    v_com, omega = body_qd[..., :3], body_qd[..., 3:]
    com = np.broadcast_to(np.asarray(body_com)[np.arange(world_count) % body_com.shape[0]], pos.shape)
    lin_vel = v_com - np.cross(omega, quat_rotate(rot, com))
    local_q = np.zeros((world_count, body_count, 4))
    local_w = np.zeros((world_count, body_count, 3))
    for w in range(world_count):
        for b in range(body_count):
            qs = w * coord_count + coord_start[b]
            ds = w * dof_count + dof_start[b]
            if joint_type[b] == JOINT_FREE:
                local_q[w, b] = rot[w, b]
                local_w[w, b] = omega[w, b]
            elif joint_type[b] == JOINT_SPHERICAL:
                local_q[w, b] = quat_normalize(joint_q[qs:qs + 4])
                local_w[w, b] = joint_qd[ds:ds + 3]
            else:
                axis = np.asarray(joint_axis[b], dtype=np.float64)
                local_q[w, b] = quat_from_axis_angle(axis, joint_q[qs])
                local_w[w, b] = axis * joint_qd[ds]
    return pos.copy(), rot.copy(), lin_vel, omega.copy(), local_q, local_w


def hold_root(coord_count, dof_count, hold_mask, hold_coords, joint_q, joint_qd):
    """Twin of ``hold_root_kernel``: masked worlds get root coordinates ``hold_coords[w]`` (7) and zero
    root velocity; returns (joint_q, joint_qd)."""
    joint_q = np.array(joint_q, dtype=np.float64)
    joint_qd = np.array(joint_qd, dtype=np.float64)
    for w in range(len(hold_mask)):
        if hold_mask[w] != 0:
            joint_q[w * coord_count:w * coord_count + 7] = hold_coords[w]
            joint_qd[w * dof_count:w * dof_count + 6] = 0.0
    return joint_q, joint_qd
