"""Conversions between the canonical per-body state and the engine's generalized coordinates.

Engine layout (Newton; the kernels take it as one ``JointLayout``, kernels/structs.py): per world,
``coord_count`` joint coordinates and ``dof_count`` DOFs; body ``b``'s joint starts at ``coord_start[b]`` /
``dof_start[b]``. Free root: 7 coordinates (position [m], quaternion x, y, z, w) and 6 DOFs (COM linear
velocity [m/s], angular velocity [rad/s], both world frame). Ball: 4 coordinates (local quaternion), 3 DOFs
(angular velocity in the parent frame). Revolute: 1 coordinate (angle [rad] about the hinge axis), 1 DOF.

Canonical state (package side), shape (world_count, body_count): local joint rotations as quaternions
(hinges as rotations about their axis), joint angular velocities in the parent frame; for the root, its
world pose and the velocity of the pelvis joint (frame origin), not of its COM.
"""

import warp as wp

from shapeverse_warp.kernels import joint_types
from shapeverse_warp.kernels.math import quat_twist_angle
from shapeverse_warp.kernels.structs import JointLayout

wp.set_module_options({"enable_backward": False})

JOINT_FREE = wp.constant(joint_types.JOINT_FREE)
JOINT_SPHERICAL = wp.constant(joint_types.JOINT_SPHERICAL)
JOINT_REVOLUTE = wp.constant(joint_types.JOINT_REVOLUTE)


@wp.kernel
def set_joint_state_kernel(
    # Model:
    layout: JointLayout,
    root_com: wp.array(dtype=wp.vec3),
    # State in:
    world_mask: wp.array(dtype=int),
    root_pos: wp.array(dtype=wp.vec3),
    root_lin_vel: wp.array(dtype=wp.vec3),
    local_q: wp.array2d(dtype=wp.quat),
    local_ang_vel: wp.array2d(dtype=wp.vec3),
    # Out:
    joint_q_out: wp.array(dtype=float),
    joint_qd_out: wp.array(dtype=float),
):
    """Writes generalized coordinates of masked worlds from the canonical state. ``local_q[w, 0]`` is
    the root's world rotation, ``local_ang_vel[w, 0]`` its world angular velocity, ``root_lin_vel`` the
    pelvis-joint (frame origin) velocity; the engine wants the COM velocity, computed here."""
    world, body = wp.tid()
    if world_mask[world] == 0:
        return
    qs = world * layout.coord_count + layout.coord_start[body]
    ds = world * layout.dof_count + layout.dof_start[body]
    q = local_q[world, body]
    w = local_ang_vel[world, body]
    jtype = layout.joint_type[body]
    if jtype == JOINT_FREE:
        p = root_pos[world]
        com_world = wp.quat_rotate(q, root_com[world % root_com.shape[0]])
        v = root_lin_vel[world] + wp.cross(w, com_world)
        for k in range(3):
            joint_q_out[qs + k] = p[k]
            joint_qd_out[ds + k] = v[k]
            joint_qd_out[ds + 3 + k] = w[k]
        for k in range(4):
            joint_q_out[qs + 3 + k] = q[k]
    elif jtype == JOINT_SPHERICAL:
        for k in range(4):
            joint_q_out[qs + k] = q[k]
        for k in range(3):
            joint_qd_out[ds + k] = w[k]
    else:
        axis = layout.joint_axis[body]
        joint_q_out[qs] = quat_twist_angle(q, axis)
        joint_qd_out[ds] = wp.dot(w, axis)


@wp.kernel
def get_body_state_kernel(
    # Model:
    layout: JointLayout,
    body_com: wp.array2d(dtype=wp.vec3),
    # State in:
    world_mask: wp.array(dtype=int),
    body_q: wp.array(dtype=wp.transform),
    body_qd: wp.array(dtype=wp.spatial_vector),
    joint_q: wp.array(dtype=float),
    joint_qd: wp.array(dtype=float),
    # Out:
    body_pos_out: wp.array2d(dtype=wp.vec3),
    body_quat_out: wp.array2d(dtype=wp.quat),
    body_lin_vel_out: wp.array2d(dtype=wp.vec3),
    body_ang_vel_out: wp.array2d(dtype=wp.vec3),
    local_q_out: wp.array2d(dtype=wp.quat),
    local_ang_vel_out: wp.array2d(dtype=wp.vec3),
):
    """Canonical per-body state from the engine state: body frame (joint) positions and rotations,
    body-frame-origin linear velocities, world angular velocities, local joint rotations and joint
    angular velocities (parent frame); worlds where ``world_mask`` is 0 are left as they are."""
    world, body = wp.tid()
    if world_mask[world] == 0:
        return
    body_count = body_pos_out.shape[1]
    i = world * body_count + body
    xf = body_q[i]
    p = wp.transform_get_translation(xf)
    r = wp.transform_get_rotation(xf)
    twist = body_qd[i]
    v_com = wp.vec3(twist[0], twist[1], twist[2])
    w = wp.vec3(twist[3], twist[4], twist[5])
    com_world = wp.quat_rotate(r, body_com[world % body_com.shape[0], body])
    body_pos_out[world, body] = p
    body_quat_out[world, body] = r
    body_lin_vel_out[world, body] = v_com - wp.cross(w, com_world)
    body_ang_vel_out[world, body] = w
    qs = world * layout.coord_count + layout.coord_start[body]
    ds = world * layout.dof_count + layout.dof_start[body]
    jtype = layout.joint_type[body]
    if jtype == JOINT_FREE:
        local_q_out[world, body] = r
        local_ang_vel_out[world, body] = w
    elif jtype == JOINT_SPHERICAL:
        local_q_out[world, body] = wp.normalize(
            wp.quat(joint_q[qs + 0], joint_q[qs + 1], joint_q[qs + 2], joint_q[qs + 3])
        )
        local_ang_vel_out[world, body] = wp.vec3(joint_qd[ds + 0], joint_qd[ds + 1], joint_qd[ds + 2])
    else:
        axis = layout.joint_axis[body]
        local_q_out[world, body] = wp.quat_from_axis_angle(axis, joint_q[qs])
        local_ang_vel_out[world, body] = axis * joint_qd[ds]


@wp.kernel
def hold_root_kernel(
    # Model:
    layout: JointLayout,
    # State in:
    hold_mask: wp.array(dtype=int),
    hold_coords: wp.array2d(dtype=float),
    # Out:
    joint_q_out: wp.array(dtype=float),
    joint_qd_out: wp.array(dtype=float),
):
    """Pins the free root of masked worlds at ``hold_coords[w]`` (7 coordinates) with zero velocity."""
    world = wp.tid()
    if hold_mask[world] == 0:
        return
    for k in range(7):
        joint_q_out[world * layout.coord_count + k] = hold_coords[world, k]
    for k in range(6):
        joint_qd_out[world * layout.dof_count + k] = 0.0
