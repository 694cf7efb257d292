"""NumPy twin of :mod:`shapeverse_warp.kernels.action` (float64). Shapes: N envs, B bodies."""

import numpy as np


def scatter_action(action_body, action_component, action_scale, action_clip, actions, body_count):
    """Twin of ``scatter_action_kernel``: returns PD offsets (N, B, 3) [rad]."""
    # A trailing clip-rate column (free timing) is not a joint offset.
    actions = np.asarray(actions, dtype=np.float64)[:, :len(action_body)]
    out = np.zeros((actions.shape[0], body_count, 3))
    out[:, np.asarray(action_body), np.asarray(action_component)] = np.clip(actions, -action_clip,
                                                                            action_clip) * action_scale
    return out
