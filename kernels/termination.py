"""Termination kernels of the imitation task: why each env's episode ends, one thread per env.

Cause codes (``cause_out``): ``CAUSE_NONE`` (running) and, from 1, the causes of ``TERMINATION_CAUSES``
in order. The static parameters travel in one struct, :class:`TerminationModel` (filled host-side by
``kernels.structs.filled``). Quaternions are x, y, z, w; state arrays have shape (env_count, body_count).

The per-body checks are one ``@wp.func`` (``body_checks``); ``termination_kernel`` picks the cause.
``capsule_lowest_z`` (a capsule's lowest point) is the one definition, also used by the reference's root
lift (kernels/retarget.py).
"""

import warp as wp

wp.set_module_options({"enable_backward": False})

TERMINATION_CAUSES = ("fall", "contact", "tracking", "time_out", "invalid")
"""Names of the cause codes 1..5 (0 = running), logged as ``termination/<cause>``."""

CAUSE_NONE = wp.constant(0)
CAUSE_FALL = wp.constant(1 + TERMINATION_CAUSES.index("fall"))
CAUSE_CONTACT = wp.constant(1 + TERMINATION_CAUSES.index("contact"))
CAUSE_TRACKING = wp.constant(1 + TERMINATION_CAUSES.index("tracking"))
CAUSE_TIME_OUT = wp.constant(1 + TERMINATION_CAUSES.index("time_out"))
CAUSE_INVALID = wp.constant(1 + TERMINATION_CAUSES.index("invalid"))


@wp.func
def capsule_lowest_z(body_pos: wp.vec3, body_quat: wp.quat, center: wp.vec3, axis: wp.vec3, half_length: float,
                     radius: float) -> float:
    """Lowest z [m] of a capsule given in the body frame (center, unit axis, half-length and radius [m]) of a
    body at ``body_pos`` with rotation ``body_quat``."""
    c = body_pos + wp.quat_rotate(body_quat, center)
    a = wp.quat_rotate(body_quat, axis)
    return c[2] - wp.abs(a[2]) * half_length - radius


@wp.struct
class TerminationModel:
    """Static termination parameters. Per-env arrays are read as ``arr[env % arr.shape[0], b]``.

    Fields:
        standing_height: each body's standing height [m], (N or 1,).
        pelvis_fraction, head_fraction: fall below these fractions of the standing height.
        head_index: the head's body index.
        contact_height: a non-foot capsule below this height [m] touches the ground.
        is_foot: 1 for the feet (their contact is allowed), (B,).
        capsule_center [m], capsule_axis (unit), capsule_half_length [m], capsule_radius [m]: capsules in the
            body frame, (N or 1, B).
        tracking_threshold: mean body-position error [m] that ends an episode.
        max_episode_length: frames of a time-out.
        velocity_bound: |v| [m/s] (|ω| [rad/s]: 4 times it) beyond which the state is invalid.
        enable_early_termination: 0: only the invalid state and the time limit end an episode.
    """

    standing_height: wp.array(dtype=float)
    pelvis_fraction: float
    head_fraction: float
    head_index: int
    contact_height: float
    is_foot: wp.array(dtype=int)
    capsule_center: wp.array2d(dtype=wp.vec3)
    capsule_axis: wp.array2d(dtype=wp.vec3)
    capsule_half_length: wp.array2d(dtype=float)
    capsule_radius: wp.array2d(dtype=float)
    tracking_threshold: float
    max_episode_length: int
    velocity_bound: float
    enable_early_termination: int


@wp.func
def body_checks(
    model: TerminationModel,
    env: int,
    body_pos: wp.array2d(dtype=wp.vec3),
    body_quat: wp.array2d(dtype=wp.quat),
    body_lin_vel: wp.array2d(dtype=wp.vec3),
    body_ang_vel: wp.array2d(dtype=wp.vec3),
    ref_body_pos: wp.array2d(dtype=wp.vec3),
):
    """(invalid, contact, Σ_b ‖p̂_b − p_b‖ [m]) of one env: a non-finite or too fast body (1/0), a non-foot
    capsule below ``contact_height`` (1/0), and the summed body-position error."""
    row = env % model.capsule_radius.shape[0]
    # Dynamic (loop-mutated) variables must be declared with a typed constructor in Warp.
    err_sum = wp.float32(0.0)
    contact = wp.int32(0)
    invalid = wp.int32(0)
    velocity_bound = model.velocity_bound
    for b in range(body_pos.shape[1]):
        p = body_pos[env, b]
        v = body_lin_vel[env, b]
        w = body_ang_vel[env, b]
        check = p[0] + p[1] + p[2] + v[0] + v[1] + v[2] + w[0] + w[1] + w[2]
        if not wp.isfinite(check) or wp.length(v) > velocity_bound or wp.length(w) > 4.0 * velocity_bound:
            invalid = 1
        err_sum += wp.length(ref_body_pos[env, b] - p)
        if model.is_foot[b] == 0:
            z = capsule_lowest_z(p, body_quat[env, b], model.capsule_center[row, b], model.capsule_axis[row, b],
                                 model.capsule_half_length[row, b], model.capsule_radius[row, b])
            if z < model.contact_height:
                contact = 1
    return invalid, contact, err_sum


@wp.kernel
def termination_kernel(
    # Model:
    model: TerminationModel,
    # State in:
    body_pos: wp.array2d(dtype=wp.vec3),
    body_quat: wp.array2d(dtype=wp.quat),
    body_lin_vel: wp.array2d(dtype=wp.vec3),
    body_ang_vel: wp.array2d(dtype=wp.vec3),
    ref_body_pos: wp.array2d(dtype=wp.vec3),
    episode_length: wp.array(dtype=int),
    # Out:
    done_out: wp.array(dtype=int),
    time_out_out: wp.array(dtype=int),
    cause_out: wp.array(dtype=int),
):
    """Ends episodes: invalid state (non-finite or |v| beyond the bound) first, then fall (pelvis or
    head below a fraction of standing height), non-foot ground contact (a capsule's lowest point
    below ``contact_height``), tracking failure (mean body-position error above the threshold), and
    the time limit (a time-out, bootstrapped by the learner, not a failure)."""
    env = wp.tid()
    body_count = body_pos.shape[1]
    row = env % model.capsule_radius.shape[0]
    cause = wp.int32(CAUSE_NONE)
    invalid, contact, err_sum = body_checks(model, env, body_pos, body_quat, body_lin_vel, body_ang_vel,
                                            ref_body_pos)
    height = model.standing_height[row]
    if invalid != 0:
        cause = CAUSE_INVALID
    elif model.enable_early_termination != 0:
        if body_pos[env, 0][2] < model.pelvis_fraction * height or \
                body_pos[env, model.head_index][2] < model.head_fraction * height:
            cause = CAUSE_FALL
        elif contact != 0:
            cause = CAUSE_CONTACT
        elif err_sum / float(body_count) > model.tracking_threshold:
            cause = CAUSE_TRACKING
    time_out = wp.int32(0)
    if cause == CAUSE_NONE and episode_length[env] >= model.max_episode_length:
        cause = CAUSE_TIME_OUT
        time_out = 1
    done = wp.int32(0)
    if cause != CAUSE_NONE:
        done = 1
    done_out[env] = done
    time_out_out[env] = time_out
    cause_out[env] = cause


@wp.kernel
def sanitize_invalid_kernel(
    # State in:
    cause: wp.array(dtype=int),
    # Out:
    terms_out: wp.array2d(dtype=float),
    reward_out: wp.array(dtype=float),
    final_obs_out: wp.array2d(dtype=float),
):
    """Envs that ended invalid (non-finite or exploded state) get reward 0, reward terms 0 and a zero final
    observation: the NaNs of their last state would otherwise reach the learner (V(final_obs) · time_out is
    NaN even when time_out is 0) and the logged means."""
    env = wp.tid()
    if cause[env] != CAUSE_INVALID:
        return
    for k in range(terms_out.shape[1]):
        terms_out[env, k] = 0.0
    reward_out[env] = 0.0
    for k in range(final_obs_out.shape[1]):
        final_obs_out[env, k] = 0.0

