"""Timing kernels of the imitation task: each env's clip time and clip rate ρ (free timing: chosen by the
policy's last action), the clip times of the next and future frames, and the reference velocities of a clip
played at rate ρ. One thread per env."""

import warp as wp

wp.set_module_options({"enable_backward": False})


@wp.kernel
def advance_time_kernel(
    # Model:
    frame_dt: float,
    # State in:
    rate: wp.array(dtype=float),
    time_in: wp.array(dtype=float),
    # Out:
    time_out: wp.array(dtype=float),
    episode_length_out: wp.array(dtype=int),
):
    """Advances the clip time of every env by one frame at its clip rate (``rate · frame_dt``) and counts the
    episode length."""
    env = wp.tid()
    time_out[env] = time_in[env] + rate[env] * frame_dt
    episode_length_out[env] = episode_length_out[env] + 1


@wp.kernel
def offset_time_kernel(
    # Model:
    offset: float,
    # State in:
    rate: wp.array(dtype=float),
    time_in: wp.array(dtype=float),
    # Out:
    time_out: wp.array(dtype=float),
):
    """time_out = time_in + rate · offset [s] (the clip time of the next frame at the env's clip rate)."""
    env = wp.tid()
    time_out[env] = time_in[env] + rate[env] * offset


@wp.kernel
def rate_from_action_kernel(
    # Model:
    column: int,
    rate_scale: float,
    rate_min: float,
    rate_max: float,
    action_clip: float,
    # State in:
    actions: wp.array2d(dtype=float),
    # Out:
    rate_out: wp.array(dtype=float),
):
    """The clip rate chosen by the policy: ρ = clamp(1 + rate_scale · clip(a), rate_min, rate_max), a the
    action in ``column`` (the last one, after the joint offsets)."""
    env = wp.tid()
    a = wp.clamp(actions[env, column], -action_clip, action_clip)
    rate_out[env] = wp.clamp(1.0 + rate_scale * a, rate_min, rate_max)


@wp.kernel
def scale_reference_velocity_kernel(
    # State in:
    rate: wp.array(dtype=float),
    mask: wp.array(dtype=int),
    # Out:
    body_lin_vel_out: wp.array2d(dtype=wp.vec3),
    body_ang_vel_out: wp.array2d(dtype=wp.vec3),
    joint_ang_vel_out: wp.array2d(dtype=wp.vec3),
):
    """Reference velocities of a clip played at rate ρ: ρ times the clip's (masked envs, in place; call once
    after each evaluation)."""
    env, b = wp.tid()
    if mask[env] == 0:
        return
    r = rate[env]
    body_lin_vel_out[env, b] = r * body_lin_vel_out[env, b]
    body_ang_vel_out[env, b] = r * body_ang_vel_out[env, b]
    joint_ang_vel_out[env, b] = r * joint_ang_vel_out[env, b]


@wp.kernel
def stride_from_rate_kernel(
    # Model:
    exponent: float,
    # State in:
    rate: wp.array(dtype=float),
    # Out:
    stride_out: wp.array(dtype=float),
):
    """The stride pace's stride ratio of each env: s = ρ^κ (κ = e / (1 − e), e the step-length exponent)."""
    env = wp.tid()
    stride_out[env] = wp.pow(wp.max(rate[env], 1.0e-6), exponent)


@wp.kernel
def offset_progress_kernel(
    # Model:
    offset: float,
    # State in:
    rate: wp.array(dtype=float),
    stride: wp.array(dtype=float),
    progress_in: wp.array(dtype=float),
    # Out:
    progress_out: wp.array(dtype=float),
):
    """progress_out = progress_in + ρ · s · offset: the clip seconds at full stride covered after ``offset``
    [s] of real time (``offset = frame_dt`` advances one frame)."""
    env = wp.tid()
    progress_out[env] = progress_in[env] + rate[env] * stride[env] * offset


@wp.kernel
def reset_progress_kernel(
    # State in:
    done: wp.array(dtype=int),
    ref_time: wp.array(dtype=float),
    # Out:
    stride_out: wp.array(dtype=float),
    progress_out: wp.array(dtype=float),
):
    """Envs that reset start at full stride (ρ = 1, s = 1), their progress at their clip time."""
    env = wp.tid()
    if done[env] != 0:
        stride_out[env] = 1.0
        progress_out[env] = ref_time[env]
