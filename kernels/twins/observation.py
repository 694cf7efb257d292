"""NumPy twin of :mod:`shapeverse_warp.kernels.observation` (same names, same layouts, float64).

Every function returns new arrays. Quaternions are x, y, z, w. Shapes: N envs, B bodies. The kernels'
env mask is not twinned: the twins compute every env, and the tests compare the masked rows.
"""

import numpy as np

from shapeverse_warp.kernels.twins.math import (
    heading_quat_inv,
    quat_conj,
    quat_mul,
    quat_rotate,
    quat_to_tan_norm,
)


def observation_size(body_count: int, shape_size: int) -> int:
    """Floats per env in the observation vector (independent count of the documented layout)."""
    root = 1 + 6 + 6
    joints = (6 + 3 + 3) * (body_count - 1)
    reference = 1 + 6 + 3 + (6 + 3) * (body_count - 1)
    return root + joints + shape_size + 2 + reference


def observation(shape_state, clip_duration, body_pos, body_quat, body_lin_vel, body_ang_vel, local_q, local_ang_vel,
                ref_body_pos, ref_body_quat, ref_local_q, ref_time):
    """Twin of ``observation_kernel``: returns obs, shape (N, observation_size(B, S)); ``clip_duration``
    [s] per env (N,) (or one for all)."""
    body_pos = np.asarray(body_pos, dtype=np.float64)
    env_count, body_count = body_pos.shape[:2]
    shape_state = np.asarray(shape_state, dtype=np.float64)
    root_p = body_pos[:, 0]
    h_inv = heading_quat_inv(body_quat[:, 0])  # (N, 4)
    h_inv_b = np.broadcast_to(h_inv[:, None], (env_count, body_count - 1, 4))
    phase = np.asarray(ref_time, dtype=np.float64) / clip_duration
    phase = phase - np.floor(phase)
    parts = [
        root_p[:, 2:3],
        quat_to_tan_norm(quat_mul(h_inv, body_quat[:, 0])),
        quat_rotate(h_inv, body_lin_vel[:, 0]),
        quat_rotate(h_inv, body_ang_vel[:, 0]),
        quat_to_tan_norm(local_q[:, 1:]).reshape(env_count, -1),
        np.asarray(local_ang_vel[:, 1:], dtype=np.float64).reshape(env_count, -1),
        quat_rotate(h_inv_b, body_pos[:, 1:] - root_p[:, None]).reshape(env_count, -1),
        shape_state[np.arange(env_count) % shape_state.shape[0]],
        np.sin(2.0 * np.pi * phase)[:, None],
        np.cos(2.0 * np.pi * phase)[:, None],
        _reference_block(h_inv, body_pos, local_q, ref_body_pos, ref_body_quat, ref_local_q),
    ]
    return np.concatenate(parts, axis=1)


def reference_block_size(body_count: int) -> int:
    """Floats of one reference block (root, joints, bodies; independent count of the documented layout)."""
    return 1 + 6 + 3 + (6 + 3) * (body_count - 1)


def _reference_block(h_inv, body_pos, local_q, ref_body_pos, ref_body_quat, ref_local_q):
    env_count, body_count = body_pos.shape[:2]
    root_p = body_pos[:, 0]
    h_inv_b = np.broadcast_to(h_inv[:, None], (env_count, body_count - 1, 4))
    parts = [
        ref_body_pos[:, 0, 2:3],
        quat_to_tan_norm(quat_mul(h_inv, ref_body_quat[:, 0])),
        quat_rotate(h_inv, ref_body_pos[:, 0] - root_p),
        quat_to_tan_norm(quat_mul(ref_local_q[:, 1:], quat_conj(local_q[:, 1:]))).reshape(env_count, -1),
        quat_rotate(h_inv_b, ref_body_pos[:, 1:] - body_pos[:, 1:]).reshape(env_count, -1),
    ]
    return np.concatenate(parts, axis=1)


def future_reference(body_pos, body_quat, local_q, ref_body_pos, ref_body_quat, ref_local_q):
    """Twin of ``future_reference_kernel``: returns the reference block of one future frame,
    shape (N, reference_block_size(B)) (the columns the kernel writes from ``column`` on)."""
    body_pos = np.asarray(body_pos, dtype=np.float64)
    return _reference_block(heading_quat_inv(body_quat[:, 0]), body_pos, local_q, ref_body_pos, ref_body_quat,
                            ref_local_q)


def theta_observation(theta, column, obs):
    """Twin of ``theta_observation_kernel``."""
    obs = np.array(obs, dtype=np.float64)
    obs[:, column] = theta
    return obs
