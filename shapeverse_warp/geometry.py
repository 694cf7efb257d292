"""Host geometry of capsule characters (NumPy, float64, batched over leading axes): the one segment-distance
routine, shared by world building (rest overlaps, ``sim/world.py``) and the ground-contact cleanup
(``motion/contact_geometry.py``)."""

import numpy as np


def segment_distance(p0, p1, q0, q1):
    """Closest distance between segments p0-p1 and q0-q1 [m], vectorized over leading axes: (..., 3) -> (...)
    (Ericson's clamped closest points; a degenerate segment is a point)."""
    d1, d2, r = p1 - p0, q1 - q0, p0 - q0
    a = np.sum(d1 * d1, axis=-1)
    e = np.sum(d2 * d2, axis=-1)
    f = np.sum(d2 * r, axis=-1)
    c = np.sum(d1 * r, axis=-1)
    b = np.sum(d1 * d2, axis=-1)
    denom = a * e - b * b
    eps = 1e-12
    s = np.where(denom > eps, np.clip((b * f - c * e) / np.maximum(denom, eps), 0.0, 1.0), 0.0)
    t = (b * s + f) / np.maximum(e, eps)
    s_low = np.clip(-c / np.maximum(a, eps), 0.0, 1.0)
    s_high = np.clip((b - c) / np.maximum(a, eps), 0.0, 1.0)
    s = np.where(t < 0.0, s_low, np.where(t > 1.0, s_high, s))
    t = np.clip(t, 0.0, 1.0)
    return np.linalg.norm(p0 + d1 * s[..., None] - (q0 + d2 * t[..., None]), axis=-1)
