"""The pelvis raised where a foot's correction would otherwise be taken by the knee alone (host side, NumPy).

A foot raised by the cleanup (kept out of the ground at heel strike, a landing foot held ``swing_clearance``
up) on a near-straight knee bends that knee by about 8° per centimetre of hip-ankle shortening: the CMU
walk's landing knee was 10° more bent than the actor's on small_1 (issue 37). Where the other foot on the
ground has reach to spare, the pelvis rises instead, so that the raised leg keeps the actor's knee to within
``flex_deg``; :func:`pelvis_lift` gives that rise per frame (``contact.clean_reference`` also keeps a pushing
foot, heel up, from bringing the pelvis down: it rolls over its toe instead).
"""

from __future__ import annotations

import numpy as np


def min_length(e, a, b, phi, flex):
    """Hip-ankle distance [m] with the knee hinge at ``phi + flex`` [rad]: ``sqrt(e + 2 (A cos + B sin))``."""
    ang = phi + flex
    return np.sqrt(np.maximum(e + 2.0 * (a * np.cos(ang) + b * np.sin(ang)), 0.0))


def rise_needed(hip, target, length):
    """How far [m] (U, F) the hip must rise for ``target`` (U, F, 3) to be ``length`` (U, F) from it (0 where it
    already is at least that far, or the target is too far on the ground plane for a rise to help)."""
    d = hip - target
    dxy2 = np.sum(d[..., :2] ** 2, -1)
    dist = np.sqrt(dxy2 + d[..., 2] ** 2)
    rise = np.sqrt(np.maximum(length ** 2 - dxy2, 0.0)) - d[..., 2]
    return np.where((dist < length) & (length ** 2 > dxy2), np.maximum(rise, 0.0), 0.0)


def slack(hip, target, reach):
    """How far [m] (U, F) the hip may rise with ``target`` still within ``reach`` (below 0: already out)."""
    d = hip - target
    dxy2 = np.sum(d[..., :2] ** 2, -1)
    return np.sqrt(np.maximum(reach ** 2 - dxy2, 0.0)) - d[..., 2]


def pelvis_lift(needs, slacks, holding):
    """Rise of the pelvis per frame (U, F): the largest need of the raised feet (``needs`` (U, F, 2)), never more
    than the slack of a foot on the ground that needs none (``slacks``, ``holding`` (U, F, 2))."""
    need = needs.max(axis=-1)
    limit = np.where(holding & (needs <= 0.0), slacks, np.inf).min(axis=-1)
    return np.clip(np.minimum(need, limit), 0.0, None)
