"""Reward kernel of the imitation task: every term per env, one thread per env looping over its bodies
(deterministic, no atomics), one output column per term.

The columns are named (``REWARD_TERMS``; ``TERM_*`` are their indices as Warp constants), and the static
parameters travel in one struct, :class:`RewardModel` (filled host-side by ``kernels.structs.filled``). The
sums over bodies are ``@wp.func``s (pose and velocity errors, joint effort, COM difference, end-effector
error); ``reward_kernel`` combines them into the terms.
Quaternions are x, y, z, w; state arrays have shape (env_count, body_count) (kernels/sim_state.py,
shapeverse_warp/motion/retarget.py).
"""

import warp as wp

from shapeverse_warp.kernels.math import (
    heading_quat_inv,
    quat_conj,
    quat_to_rotvec,
)

wp.set_module_options({"enable_backward": False})

REWARD_TERMS = ("pose", "velocity", "end_effector", "com", "imitation", "energy", "theta", "total", "timing")
"""Columns of the reward-terms output, in order (logged as ``reward/<term>``)."""

REWARD_COLUMN = {name: column for column, name in enumerate(REWARD_TERMS)}
"""Column of each reward term."""

TERM_POSE = wp.constant(REWARD_COLUMN["pose"])
TERM_VELOCITY = wp.constant(REWARD_COLUMN["velocity"])
TERM_END_EFFECTOR = wp.constant(REWARD_COLUMN["end_effector"])
TERM_COM = wp.constant(REWARD_COLUMN["com"])
TERM_IMITATION = wp.constant(REWARD_COLUMN["imitation"])
TERM_ENERGY = wp.constant(REWARD_COLUMN["energy"])
TERM_THETA = wp.constant(REWARD_COLUMN["theta"])
TERM_TOTAL = wp.constant(REWARD_COLUMN["total"])
TERM_TIMING = wp.constant(REWARD_COLUMN["timing"])


@wp.struct
class RewardModel:
    """Static reward parameters. Per-env arrays are read as ``arr[env % arr.shape[0], b]``.

    Fields:
        weight_pose, weight_velocity, weight_end_effector, weight_com: w_k of the imitation sum.
        scale_pose [1/rad²], scale_velocity [s²/rad²], scale_end_effector [1/m²], scale_com [1/m²]: the
            exponents' scales.
        energy_k: the ``similar`` energy scale [1/(kg² N² m²)].
        effort_mode: 0 ``similar`` (mass-weighted torque), 1 ``effort`` (torque over its limit).
        effort_k: the ``effort`` scale (dimensionless).
        feet_mode: 0 ``similar`` (world-frame end-effector error), 1 ``heading`` (root-relative, heading frame,
            lateral freedom).
        lateral_freedom: lateral freedom per unit θ [m].
        timing_scale: scale of the timing term (dimensionless, on (ρ − 1)²).
        effort_per_metre: 0: the effort of this frame (per second); 1: per metre travelled, the effort divided by
            ρ·s, clip rate times stride ratio (the distance a body on its reference covers per second, in units
            of the clip's; s = 1 unless the stride pace).
        timing_theta: 0: the timing term's scale as given; 1: scaled by (1 − θ), so an env that is paid for its
            effort may also choose its pace.
        subtree_mass: m_J, mass carried by each joint [kg], (N or 1, B).
        body_mass: body masses [kg], (N or 1, B).
        body_com: body COM in the body frame [m], (N or 1, B).
        end_effectors: body indices of hands and feet, (E,).
        torque_limit: τ_max per joint [N m], (N or 1, B); 0: not actuated.
        joint_weight: w_J of the effort mean, (B,).
    """

    weight_pose: float
    weight_velocity: float
    weight_end_effector: float
    weight_com: float
    scale_pose: float
    scale_velocity: float
    scale_end_effector: float
    scale_com: float
    energy_k: float
    effort_mode: int
    effort_k: float
    feet_mode: int
    lateral_freedom: float
    timing_scale: float
    effort_per_metre: int
    timing_theta: int
    subtree_mass: wp.array2d(dtype=float)
    body_mass: wp.array2d(dtype=float)
    body_com: wp.array2d(dtype=wp.vec3)
    end_effectors: wp.array(dtype=int)
    torque_limit: wp.array2d(dtype=float)
    joint_weight: wp.array(dtype=float)


IMITATION_WEIGHTS = ("weight_pose", "weight_velocity", "weight_end_effector", "weight_com")
"""The :class:`RewardModel` fields of the imitation weights, in the order of ``reward.weights``."""

IMITATION_SCALES = ("scale_pose", "scale_velocity", "scale_end_effector", "scale_com")
"""The :class:`RewardModel` fields of the imitation scales, in the order of ``reward.scales``."""


@wp.func
def pose_velocity_errors(
    env: int,
    body_ang_vel: wp.array2d(dtype=wp.vec3),
    local_q: wp.array2d(dtype=wp.quat),
    local_ang_vel: wp.array2d(dtype=wp.vec3),
    ref_body_ang_vel: wp.array2d(dtype=wp.vec3),
    ref_local_q: wp.array2d(dtype=wp.quat),
    ref_local_ang_vel: wp.array2d(dtype=wp.vec3),
):
    """(Σ_b angle(q̂_b⁻¹ q_b)² [rad²], Σ_b ‖ω̂_b − ω_b‖² [rad²/s²]) of one env: local joint rotations (the root's
    world rotation included) and joint angular velocities (root: world)."""
    pose_err = wp.float32(0.0)
    vel_err = wp.float32(0.0)
    for b in range(local_q.shape[1]):
        angle = wp.length(quat_to_rotvec(quat_conj(ref_local_q[env, b]) * local_q[env, b]))
        pose_err += angle * angle
        if b == 0:
            dv = ref_body_ang_vel[env, 0] - body_ang_vel[env, 0]
        else:
            dv = ref_local_ang_vel[env, b] - local_ang_vel[env, b]
        vel_err += wp.dot(dv, dv)
    return pose_err, vel_err


@wp.func
def joint_effort(model: RewardModel, env: int, torque: wp.array2d(dtype=wp.vec3)):
    """(Σ_J ‖m_J τ_J‖², Σ_J w_J ‖τ_J / τ_max,J‖², Σ_J w_J) of one env over its actuated joints (every body but
    the root; the effort sums skip joints without a limit)."""
    mass_row = env % model.body_mass.shape[0]
    limit_row = env % model.torque_limit.shape[0]
    energy = wp.float32(0.0)
    effort = wp.float32(0.0)
    weight_sum = wp.float32(0.0)
    for b in range(1, torque.shape[1]):
        mt = model.subtree_mass[mass_row, b] * torque[env, b]
        energy += wp.dot(mt, mt)
        limit = model.torque_limit[limit_row, b]
        if limit > 0.0:
            rel = torque[env, b] / limit
            effort += model.joint_weight[b] * wp.dot(rel, rel)
            weight_sum += model.joint_weight[b]
    return energy, effort, weight_sum


@wp.func
def com_difference(
    model: RewardModel,
    env: int,
    body_pos: wp.array2d(dtype=wp.vec3),
    body_quat: wp.array2d(dtype=wp.quat),
    ref_body_pos: wp.array2d(dtype=wp.vec3),
    ref_body_quat: wp.array2d(dtype=wp.quat),
) -> wp.vec3:
    """ĉ − c [m]: the reference's whole-body COM minus the simulated one, both from this body's masses."""
    mass_row = env % model.body_mass.shape[0]
    com = wp.vec3(0.0, 0.0, 0.0)
    ref_com = wp.vec3(0.0, 0.0, 0.0)
    total_mass = wp.float32(0.0)
    for b in range(body_pos.shape[1]):
        m = model.body_mass[mass_row, b]
        c_local = model.body_com[mass_row, b]
        com += m * (body_pos[env, b] + wp.quat_rotate(body_quat[env, b], c_local))
        ref_com += m * (ref_body_pos[env, b] + wp.quat_rotate(ref_body_quat[env, b], c_local))
        total_mass += m
    return (ref_com - com) / total_mass


@wp.func
def end_effector_error(
    model: RewardModel,
    env: int,
    th: float,
    body_pos: wp.array2d(dtype=wp.vec3),
    body_quat: wp.array2d(dtype=wp.quat),
    ref_body_pos: wp.array2d(dtype=wp.vec3),
) -> float:
    """Σ_e ‖d_e‖² [m²] over the end effectors: world-frame errors (``feet_mode`` 0), or root-relative errors in
    the heading frame with the lateral freedom θ·``lateral_freedom`` (``feet_mode`` 1)."""
    ee_err = wp.float32(0.0)
    h_inv = heading_quat_inv(body_quat[env, 0])
    for e in range(model.end_effectors.shape[0]):
        d = ref_body_pos[env, model.end_effectors[e]] - body_pos[env, model.end_effectors[e]]
        if model.feet_mode != 0:
            d = wp.quat_rotate(h_inv, d - (ref_body_pos[env, 0] - body_pos[env, 0]))
            free = th * model.lateral_freedom
            d = wp.vec3(d[0], wp.sign(d[1]) * wp.max(0.0, wp.abs(d[1]) - free), d[2])
        ee_err += wp.dot(d, d)
    return ee_err


@wp.kernel
def reward_kernel(
    # Model:
    model: RewardModel,
    # State in:
    theta: wp.array(dtype=float),
    rate: wp.array(dtype=float),
    stride: wp.array(dtype=float),
    body_pos: wp.array2d(dtype=wp.vec3),
    body_quat: wp.array2d(dtype=wp.quat),
    body_ang_vel: wp.array2d(dtype=wp.vec3),
    local_q: wp.array2d(dtype=wp.quat),
    local_ang_vel: wp.array2d(dtype=wp.vec3),
    torque: wp.array2d(dtype=wp.vec3),
    ref_body_pos: wp.array2d(dtype=wp.vec3),
    ref_body_quat: wp.array2d(dtype=wp.quat),
    ref_body_ang_vel: wp.array2d(dtype=wp.vec3),
    ref_local_q: wp.array2d(dtype=wp.quat),
    ref_local_ang_vel: wp.array2d(dtype=wp.vec3),
    # Out:
    terms_out: wp.array2d(dtype=float),
    reward_out: wp.array(dtype=float),
):
    """Reward terms per env (DeepMimic forms), into the columns ``TERM_*``:

    * pose: exp(-scale_pose Σ_b angle(q̂_b⁻¹ q_b)²) over local joint rotations, the root's world rotation
      included (DeepMimic: joint rotations, so a root tilt is counted once, not once per body);
    * velocity: exp(-scale_velocity Σ_b ‖ω̂_b − ω_b‖²), joint angular velocities (root: world);
    * end effector: exp(-scale_end_effector Σ_e ‖d_e‖²) over hands and feet, with ``feet_mode`` 0
      (``similar``) d_e = p̂_e − p_e in the world frame, with ``feet_mode`` 1 (``heading``) the error of the
      positions relative to the root, in the character's heading frame,
      d = H⁻¹((p̂_e − p̂_root) − (p_e − p_root)), its lateral component reduced by the freedom
      θ·``lateral_freedom`` [m] (no cost inside it): d_y ← sign(d_y) max(0, |d_y| − θ·lateral_freedom), so a
      body may place its feet wider or narrower;
    * com: exp(-scale_com ‖ĉ − c‖²), whole-body COM (both from this body's masses);
    * timing: exp(-s (ρ − 1)²), ρ the env's clip rate ``rate`` this frame (1: the clip's own clock), s =
      timing_scale, or timing_scale · (1 − θ) with ``timing_theta``;
    * imitation R_i = (Σ w_k r_k) · timing;
    * energy, ``effort_mode`` 0 (``similar``, the paper's form): R_e = exp(-energy_k Σ_J ‖m_J τ_J‖²);
      ``effort_mode`` 1 (``effort``): R_e = exp(-effort_k Σ_J w_J ‖τ_J / τ_max,J‖² / Σ_J w_J), the torque as
      a fraction of what the joint can exert, per-joint weights ``joint_weight`` (B,); J over actuated joints;
      with ``effort_per_metre`` the mean is divided by max(ρ·s, 0.1) (s: ``stride``): effort per metre travelled;
    * total R = (1 − θ) R_i + θ R_e, θ the env's ``theta`` this episode.
    """
    env = wp.tid()
    pose_err, vel_err = pose_velocity_errors(env, body_ang_vel, local_q, local_ang_vel, ref_body_ang_vel,
                                             ref_local_q, ref_local_ang_vel)
    energy, effort, weight_sum = joint_effort(model, env, torque)
    dc = com_difference(model, env, body_pos, body_quat, ref_body_pos, ref_body_quat)
    th = theta[env % theta.shape[0]]
    ee_err = end_effector_error(model, env, th, body_pos, body_quat, ref_body_pos)
    r_pose = wp.exp(-model.scale_pose * pose_err)
    r_vel = wp.exp(-model.scale_velocity * vel_err)
    r_ee = wp.exp(-model.scale_end_effector * ee_err)
    r_com = wp.exp(-model.scale_com * wp.dot(dc, dc))
    drate = rate[env] - 1.0
    timing_scale = model.timing_scale
    if model.timing_theta != 0:
        timing_scale = timing_scale * (1.0 - th)
    r_timing = wp.exp(-timing_scale * drate * drate)
    r_imitation = (model.weight_pose * r_pose + model.weight_velocity * r_vel + model.weight_end_effector * r_ee
                   + model.weight_com * r_com) * r_timing
    r_energy = wp.exp(-model.energy_k * energy)
    if model.effort_mode != 0:
        mean_effort = effort / wp.max(weight_sum, 1.0e-9)
        if model.effort_per_metre != 0:
            mean_effort = mean_effort / wp.max(rate[env] * stride[env], 0.1)
        r_energy = wp.exp(-model.effort_k * mean_effort)
    total = (1.0 - th) * r_imitation + th * r_energy
    terms_out[env, TERM_POSE] = r_pose
    terms_out[env, TERM_VELOCITY] = r_vel
    terms_out[env, TERM_END_EFFECTOR] = r_ee
    terms_out[env, TERM_COM] = r_com
    terms_out[env, TERM_IMITATION] = r_imitation
    terms_out[env, TERM_ENERGY] = r_energy
    terms_out[env, TERM_THETA] = th
    terms_out[env, TERM_TOTAL] = total
    terms_out[env, TERM_TIMING] = r_timing
    reward_out[env] = total

