"""Reference-motion retargeting: clip sampling and per-body forward kinematics, one thread per env.

Each env has a clip time, a clip of the motion library and a body (``body = env % body_total``: one body
may be shared by every env, or each env has its own). The clip's local rotations are shape-independent;
positions come from the body's joint offsets, the root translation is scaled by the body's leg length over
the source skeleton's, and a per-body root height offset puts the feet on the ground. With the ground-contact cleanup
(:mod:`shapeverse_warp.motion.contact`) each body samples its own precomputed clip table instead (root in
world metres, scale 1, no offset); the kernel is the same. Velocities are central finite differences over
one clip frame for the root and the local joint rotations (quaternion log), propagated down the tree:
``ω_b = ω_p + R_p ω_rel,b`` and ``v_b = v_p + ω_p × (R_p offset_b)``.

The time model (frame interpolation, looping with the cycle map) is documented in
:mod:`shapeverse_warp.motion.sampling`, its host version; the tests compare the kernel with its NumPy twin.
Quaternions x, y, z, w.
"""

import warp as wp

from shapeverse_warp.kernels import math as km
from shapeverse_warp.kernels.termination import capsule_lowest_z

wp.set_module_options({"enable_backward": False})

# The stride lift's grid of stride ratios: s = STRIDE_LIFT_START + k · STRIDE_LIFT_STEP, k = 0 … G − 1.
STRIDE_LIFT_START = wp.constant(0.7)
STRIDE_LIFT_STEP = wp.constant(0.1)


@wp.func
def clip_sample_point(t: float, fps: float, frame_count: int, loop: int) -> wp.vec3:
    """(first frame index, interpolation weight, cycle count k) of clip time ``t`` [s], as floats."""
    if frame_count < 2:
        return wp.vec3(0.0, 0.0, 0.0)
    duration = float(frame_count - 1) / fps
    k = wp.float32(0.0)
    phase = t
    if loop != 0:
        k = wp.floor(t / duration)
        phase = t - k * duration
    else:
        phase = wp.clamp(t, 0.0, duration)
    f = phase * fps
    i0 = wp.min(int(wp.floor(f)), frame_count - 2)
    w = wp.clamp(f - float(i0), 0.0, 1.0)
    return wp.vec3(float(i0), w, k)


@wp.func
def cycle_offset(k: int, cycle_yaw: float, first_root: wp.vec3, last_root: wp.vec3) -> wp.vec3:
    """Ground-plane offset of the cycle map applied ``k`` times: ``M^k(x) = R_z(k ψ) x + offset``."""
    step_yaw = cycle_yaw
    origin = wp.vec3(first_root[0], first_root[1], 0.0)
    target = wp.vec3(last_root[0], last_root[1], 0.0)
    if k < 0:
        step_yaw = -cycle_yaw
        origin = wp.vec3(last_root[0], last_root[1], 0.0)
        target = wp.vec3(first_root[0], first_root[1], 0.0)
    rot = wp.quat_from_axis_angle(wp.vec3(0.0, 0.0, 1.0), step_yaw)
    offset = wp.vec3(0.0, 0.0, 0.0)
    for _ in range(wp.abs(k)):
        offset = km.quat_rotate(rot, offset - origin) + target
    return offset


@wp.func
def sample_root_pos(clip_root_pos: wp.array2d(dtype=wp.vec3), table: int, frame_count: int, point: wp.vec3,
                    cycle_yaw: float) -> wp.vec3:
    """Root position [m] of clip table ``table`` (its first ``frame_count`` frames: tables of a motion
    library are padded to the longest clip) at a sample point (see :func:`clip_sample_point`), cycle map
    applied."""
    i0 = int(point[0])
    i1 = wp.min(i0 + 1, frame_count - 1)
    w = point[1]
    k = int(point[2])
    pos = clip_root_pos[table, i0] * (1.0 - w) + clip_root_pos[table, i1] * w
    if k != 0:
        qz = wp.quat_from_axis_angle(wp.vec3(0.0, 0.0, 1.0), float(k) * cycle_yaw)
        pos = km.quat_rotate(qz, pos) + cycle_offset(k, cycle_yaw, clip_root_pos[table, 0],
                                                     clip_root_pos[table, frame_count - 1])
    return pos


@wp.func
def sample_joint_rot(clip_joint_rot: wp.array3d(dtype=wp.quat), table: int, point: wp.vec3, body: int,
                     cycle_yaw: float) -> wp.quat:
    """Local rotation of ``body`` in clip table ``table`` at a sample point; the root (body 0) gets the
    cycle yaw."""
    i0 = int(point[0])
    i1 = wp.min(i0 + 1, clip_joint_rot.shape[1] - 1)
    q = km.quat_slerp(clip_joint_rot[table, i0, body], clip_joint_rot[table, i1, body], point[1])
    k = int(point[2])
    if body == 0 and k != 0:
        q = wp.quat_from_axis_angle(wp.vec3(0.0, 0.0, 1.0), float(k) * cycle_yaw) * q
    return q


@wp.func
def stride_scaled_rot(q: wp.quat, pivot: wp.quat, stride: float) -> wp.quat:
    """A joint rotation with its excursion from ``pivot`` scaled by ``stride``: ``pivot · exp(s · log(pivot⁻¹
    q))`` (the stride pace, :mod:`shapeverse_warp.motion.stride`)."""
    return pivot * km.quat_from_rotvec(stride * km.quat_to_rotvec(km.quat_conj(pivot) * q))


@wp.func
def stride_scaled_root(root: wp.vec3, t: float, progress: float, stride: float, velocity: wp.vec3) -> wp.vec3:
    """A root position of a straight clip at clip time ``t`` with its ground-plane sway scaled by ``stride`` and
    its drift set by ``progress`` (the clip seconds covered at full stride): ``s (r − v̄ t) + v̄ P`` in x and y,
    z as sampled."""
    sway = root - velocity * t
    return wp.vec3(stride * sway[0] + velocity[0] * progress, stride * sway[1] + velocity[1] * progress, root[2])


@wp.func
def sample_stride_lift(stride_lift: wp.array4d(dtype=float), c: int, i: int, point: wp.vec3, frame_count: int,
                       stride: float) -> float:
    """Root lift [m] of clip ``c`` and body ``i`` at a sample point and stride ratio: bilinear in the frame and
    in the stride grid (``STRIDE_LIFT_START`` + k ``STRIDE_LIFT_STEP``, clamped to its ends); 0 when the
    table is not set (shape (·, ·, ·, 1))."""
    grid = stride_lift.shape[3]
    if grid < 2:
        return 0.0
    i0 = int(point[0])
    i1 = wp.min(i0 + 1, frame_count - 1)
    w = point[1]
    u = wp.clamp((stride - STRIDE_LIFT_START) / STRIDE_LIFT_STEP, 0.0, float(grid - 1))
    g0 = wp.min(int(wp.floor(u)), grid - 2)
    v = u - float(g0)
    lo = stride_lift[c, i, i0, g0] * (1.0 - w) + stride_lift[c, i, i1, g0] * w
    hi = stride_lift[c, i, i0, g0 + 1] * (1.0 - w) + stride_lift[c, i, i1, g0 + 1] * w
    return lo * (1.0 - v) + hi * v


@wp.kernel
def lowest_point_kernel(
    # Model:
    capsule_center: wp.array2d(dtype=wp.vec3),
    capsule_axis: wp.array2d(dtype=wp.vec3),
    capsule_half_length: wp.array2d(dtype=float),
    capsule_radius: wp.array2d(dtype=float),
    # State in:
    body_pos: wp.array2d(dtype=wp.vec3),
    body_quat: wp.array2d(dtype=wp.quat),
    # Out:
    lowest_out: wp.array(dtype=float),
):
    """One thread per env: the lowest z [m] of its character's capsules (body ``env % body_total``)."""
    e = wp.tid()
    i = e % capsule_center.shape[0]
    lowest = wp.float32(1.0e30)
    for b in range(body_pos.shape[1]):
        lowest = wp.min(lowest, capsule_lowest_z(body_pos[e, b], body_quat[e, b], capsule_center[i, b],
                                                 capsule_axis[i, b], capsule_half_length[i, b], capsule_radius[i, b]))
    lowest_out[e] = lowest


@wp.kernel
def root_height_offset_kernel(
    # Model:
    parents: wp.array(dtype=int),
    joint_offset: wp.array2d(dtype=wp.vec3),
    capsule_center: wp.array2d(dtype=wp.vec3),
    capsule_axis: wp.array2d(dtype=wp.vec3),
    capsule_half_length: wp.array2d(dtype=float),
    capsule_radius: wp.array2d(dtype=float),
    leg_scale: wp.array(dtype=float),
    clip_joint_rot: wp.array2d(dtype=wp.quat),
    clip_root_pos: wp.array(dtype=wp.vec3),
    # Out:
    body_pos_scratch_out: wp.array2d(dtype=wp.vec3),
    body_quat_scratch_out: wp.array2d(dtype=wp.quat),
    root_height_offset_out: wp.array(dtype=float),
):
    """One thread per body: ``-min`` over clip frames and capsules of the lowest point, root at scale * clip."""
    i = wp.tid()
    body_count = parents.shape[0]
    lowest = wp.float32(1.0e30)
    for f in range(clip_joint_rot.shape[0]):
        for b in range(body_count):
            p = parents[b]
            q = clip_joint_rot[f, b]
            if p < 0:
                pos = clip_root_pos[f] * leg_scale[i]
                quat = q
            else:
                pos = body_pos_scratch_out[i, p] + km.quat_rotate(body_quat_scratch_out[i, p], joint_offset[i, b])
                quat = body_quat_scratch_out[i, p] * q
            body_pos_scratch_out[i, b] = pos
            body_quat_scratch_out[i, b] = quat
            z = capsule_lowest_z(pos, quat, capsule_center[i, b], capsule_axis[i, b], capsule_half_length[i, b],
                                 capsule_radius[i, b])
            lowest = wp.min(lowest, z)
    root_height_offset_out[i] = -lowest


@wp.kernel
def evaluate_reference_kernel(
    # Model:
    parents: wp.array(dtype=int),
    joint_offset: wp.array2d(dtype=wp.vec3),
    clip_fps: wp.array(dtype=float),
    clip_frames: wp.array(dtype=int),
    clip_loop: wp.array(dtype=int),
    clip_cycle_yaw: wp.array(dtype=float),
    leg_scale: wp.array2d(dtype=float),
    root_height_offset: wp.array2d(dtype=float),
    table_index: wp.array2d(dtype=int),
    clip_joint_rot: wp.array3d(dtype=wp.quat),
    clip_root_pos: wp.array2d(dtype=wp.vec3),
    stride_pivot: wp.array2d(dtype=wp.quat),
    stride_velocity: wp.array(dtype=wp.vec3),
    stride_lift: wp.array4d(dtype=float),
    # State in:
    times: wp.array(dtype=float),
    env_clip: wp.array(dtype=int),
    env_mask: wp.array(dtype=int),
    stride: wp.array(dtype=float),
    progress: wp.array(dtype=float),
    # Out:
    body_pos_out: wp.array2d(dtype=wp.vec3),
    body_quat_out: wp.array2d(dtype=wp.quat),
    body_lin_vel_out: wp.array2d(dtype=wp.vec3),
    body_ang_vel_out: wp.array2d(dtype=wp.vec3),
    joint_q_out: wp.array2d(dtype=wp.quat),
    joint_ang_vel_out: wp.array2d(dtype=wp.vec3),
):
    """One thread per env: the reference state at ``times[env]`` of clip ``c = env_clip[env]`` (clip 0 when
    ``env_clip`` is empty) for body ``i = env % body_total``, from clip table ``table_index[c, i]`` (tables
    (T, F, ·) padded to the longest clip, clip ``c`` using its first ``clip_frames[c]`` frames: one table per
    clip, or one per clip and body after the ground-contact cleanup; root at ``leg_scale[c, i] * table root +
    root_height_offset[c, i]`` up). With a non-empty ``env_mask`` only envs whose entry is nonzero are
    written; the others keep their previous values. With a non-empty ``stride`` (the stride pace) each joint's
    excursion from its pivot ``stride_pivot[table, b]`` is scaled by ``stride[e]`` and the root sways by it
    and drifts with ``progress[e]`` at the table's mean velocity ``stride_velocity[table]``
    (:func:`stride_scaled_rot`, :func:`stride_scaled_root`), the root raised by ``stride_lift[c, i, frame,
    s]`` (:func:`sample_stride_lift`) so the lowest point stays where the clip has it."""
    e = wp.tid()
    if env_mask.shape[0] > 0:
        if env_mask[e] == 0:
            return
    i = e % joint_offset.shape[0]
    c = wp.int32(0)
    if env_clip.shape[0] > 0:
        c = env_clip[e]
    table = table_index[c, i]
    fps = clip_fps[c]
    frame_count = clip_frames[c]
    loop = clip_loop[c]
    cycle_yaw = clip_cycle_yaw[c]
    body_count = parents.shape[0]
    t = times[e]
    half = 0.5 / fps
    t_lo = t - half
    t_hi = t + half
    if loop == 0:
        duration = float(frame_count - 1) / fps
        t_lo = wp.clamp(t_lo, 0.0, duration)
        t_hi = wp.clamp(t_hi, 0.0, duration)
    dt = t_hi - t_lo
    inv_dt = wp.float32(0.0)
    if dt > 0.0:
        inv_dt = 1.0 / dt
    s = clip_sample_point(t, fps, frame_count, loop)
    s_lo = clip_sample_point(t_lo, fps, frame_count, loop)
    s_hi = clip_sample_point(t_hi, fps, frame_count, loop)
    scale = leg_scale[c, i]
    root_mid = sample_root_pos(clip_root_pos, table, frame_count, s, cycle_yaw)
    root_lo = sample_root_pos(clip_root_pos, table, frame_count, s_lo, cycle_yaw)
    root_hi = sample_root_pos(clip_root_pos, table, frame_count, s_hi, cycle_yaw)
    paced = stride.shape[0] > 0
    step = wp.float32(1.0)
    if paced:
        step = stride[e]
        prog = progress[e]
        v_mean = stride_velocity[table]
        root_mid = stride_scaled_root(root_mid, t, prog, step, v_mean)
        root_lo = stride_scaled_root(root_lo, t_lo, prog - step * (t - t_lo), step, v_mean)
        root_hi = stride_scaled_root(root_hi, t_hi, prog + step * (t_hi - t), step, v_mean)
        up = wp.vec3(0.0, 0.0, 1.0 / scale)  # the lift is in metres, the root in clip units until scaled
        root_mid = root_mid + up * sample_stride_lift(stride_lift, c, i, s, frame_count, step)
        root_lo = root_lo + up * sample_stride_lift(stride_lift, c, i, s_lo, frame_count, step)
        root_hi = root_hi + up * sample_stride_lift(stride_lift, c, i, s_hi, frame_count, step)
    root = root_mid * scale + wp.vec3(0.0, 0.0, root_height_offset[c, i])
    root_vel = (root_hi - root_lo) * (scale * inv_dt)
    for b in range(body_count):
        q = sample_joint_rot(clip_joint_rot, table, s, b, cycle_yaw)
        if paced:
            q = stride_scaled_rot(q, stride_pivot[table, b], step)
        rel = wp.vec3(0.0, 0.0, 0.0)
        if dt > 0.0:
            q_lo = sample_joint_rot(clip_joint_rot, table, s_lo, b, cycle_yaw)
            q_hi = sample_joint_rot(clip_joint_rot, table, s_hi, b, cycle_yaw)
            if paced:
                q_lo = stride_scaled_rot(q_lo, stride_pivot[table, b], step)
                q_hi = stride_scaled_rot(q_hi, stride_pivot[table, b], step)
            rel = km.angular_velocity(q_lo, q_hi, dt)
        p = parents[b]
        if p < 0:
            pos = root
            quat = q
            ang = rel
            lin = root_vel
        else:
            parent_quat = body_quat_out[e, p]
            parent_ang = body_ang_vel_out[e, p]
            arm = km.quat_rotate(parent_quat, joint_offset[i, b])
            pos = body_pos_out[e, p] + arm
            quat = parent_quat * q
            ang = parent_ang + km.quat_rotate(parent_quat, rel)
            lin = body_lin_vel_out[e, p] + wp.cross(parent_ang, arm)
        body_pos_out[e, b] = pos
        body_quat_out[e, b] = quat
        body_lin_vel_out[e, b] = lin
        body_ang_vel_out[e, b] = ang
        joint_q_out[e, b] = q
        joint_ang_vel_out[e, b] = rel
