"""The legs of the ground-contact cleanup (:mod:`shapeverse_warp.motion.contact`, steps 1, 3 and 6): knees
unbent to the source's joint lines, toes levelled, offsets held and faded, the reach of a leg, the ankle
rolled over the toe and the closed-form two-bone IK.
"""

from __future__ import annotations

import numpy as np

from shapeverse_warp import maths as rm
from shapeverse_warp.body import skeleton
from shapeverse_warp.motion.contact_geometry import (
    X_AXIS,
    Z_AXIS,
    axis_angle,
    fade_out,
    max_filter,
    middle_cycle,
    runs_of,
    smooth_series,
    unroll,
)


def _lean(v, axis):
    """Signed angle [rad] about ``axis`` (3,) from straight down to vectors ``v`` (..., 3)."""
    down = np.array([0.0, 0.0, -1.0])
    return np.arctan2(np.sum(np.cross(down, v) * axis, -1), np.sum(down * v, -1))


def unbend_knees(rot, off):
    """Knees and hips in place on ``rot`` (U, F, B, 4): the leg's joint lines become the source's.

    The clip's hip and knee rotations are those of the source's straight rest leg (``skeleton.rest_directions``:
    thigh and shin straight down), but a body's own rest leg is bent: its knee joint sits ahead of the
    hip-ankle line (the base body's thigh leans 4.9° forward, its shin 3.3° back: 8° of flexion at rest).
    Copied as they are, the clip's knee angles add to that bend (the leg shorter than the source's in every
    frame, the more so the more it flexes) and the whole leg leans 4.9° further forward than the actor's:
    the stance foot, planted in the source, rises 4-5 cm between heel strike and toe-off on the base body,
    which a cleanup can only undo by rewriting the knee. Here the knee hinge loses the rest bend (clamped to
    its limits) and the hip turns back by the thigh's rest lean about the knee axis, so the hip -> knee and
    knee -> ankle lines are the source's; the ankle keeps the foot's world orientation.
    """
    axes = skeleton.joint_axes()
    for side in ("left", "right"):
        hip, knee, ankle = (skeleton.body_index(f"{side}_{p}") for p in ("hip", "knee", "ankle"))
        axis = axes[knee]
        lo, hi = np.radians(skeleton.SKELETON[knee].limit_deg)
        thigh = _lean(off[:, knee], axis)  # (U,): < 0, the knee ahead of the hip
        bend = thigh - _lean(off[:, ankle], axis)  # (U,): < 0, knee ahead of the leg line
        phi = rm.quat_twist_angle(rot[:, :, knee], axis)  # (U, F)
        new = np.clip(phi + bend[:, None], lo, hi)
        shape = new.shape + (3,)
        back = axis_angle(np.broadcast_to(axis, shape), np.broadcast_to(-thigh[:, None], new.shape))
        rot[:, :, hip] = rm.quat_normalize(rm.quat_mul(rot[:, :, hip], back))
        q_knee = axis_angle(np.broadcast_to(axis, shape), new)
        keep = axis_angle(np.broadcast_to(axis, shape), phi + thigh[:, None] - new)  # R(φ')⁻¹ R(λ) R(φ)
        rot[:, :, ankle] = rm.quat_normalize(rm.quat_mul(keep, rot[:, :, ankle]))
        rot[:, :, knee] = q_knee


def interpolate_gaps(values, has, loop, period):
    """Per row (U, F): ``values`` where ``has``, linear in between (periodic for loops), 0 without any."""
    out = np.zeros(values.shape)
    t = np.arange(values.shape[1], dtype=np.float64)
    for i in range(values.shape[0]):
        known = has[i]
        if loop:
            known = known.copy()
            known[-1] = False  # the wrap frame repeats frame 0
        if not known.any():
            continue
        tt, vv = t[known], values[i, known]
        if loop:
            tt, vv = np.concatenate([tt - period, tt, tt + period]), np.tile(vv, 3)
        out[i] = np.interp(t, tt, vv)
    return out


def level_toe(rot, source_rot, quat, ankle, toe, weight):
    """Toe hinge (in place on ``rot``): the source's angle dorsiflexed, with ``weight`` (U, F) in [0, 1],
    as far as levels the toe segment, within the toe's limits (or the source's range where wider)."""
    axis = skeleton.joint_axes()[toe]
    lo, hi = np.radians(skeleton.SKELETON[toe].limit_deg)
    x_axis, z_axis = rm.quat_rotate(quat[:, :, ankle], X_AXIS), rm.quat_rotate(quat[:, :, ankle], Z_AXIS)
    theta = rm.quat_twist_angle(source_rot[:, :, toe], axis)
    # +X turned about the toe axis (-Y) by θ is (cos θ, 0, sin θ): level when cos θ x_z + sin θ z_z = 0.
    flat = np.arctan2(-x_axis[..., 2], z_axis[..., 2])
    new = np.clip(theta + weight * np.maximum(0.0, flat - theta), min(theta.min(), lo), max(theta.max(), hi))
    rot[:, :, toe] = axis_angle(np.broadcast_to(axis, new.shape + (3,)), new)


def hold_tail(values, mask, hold, loop, period):
    """``values`` (U, F) and ``mask`` extended past the end of every run of ``mask`` for as long as ``hold``
    stays True: the run's last value is kept there (over three unrolled cycles for loops). In a clip that
    does not loop, a run of ``hold`` at its first frame without any of ``mask`` (a foot leaving a stance that
    began before the clip) takes the last value of the next run of ``mask``: how far that foot is corrected
    as it leaves its next stance."""
    vals, m, h = (unroll(x, loop, period) for x in (values, mask, hold))
    vals, m = vals.copy(), m.copy()
    for i in range(vals.shape[0]):
        runs = runs_of(m[i])
        for _a, b in runs:
            c = b
            while c < m.shape[1] and h[i, c] and not m[i, c]:
                c += 1
            vals[i, b:c] = vals[i, b - 1]
            m[i, b:c] = True
        if not loop and runs and h[i, 0] and not mask[i, 0]:
            c = 0
            while c < m.shape[1] and h[i, c] and not mask[i, c]:
                c += 1
            if c < runs[0][0]:  # the run of hold ends before the first run of mask
                vals[i, :c] = vals[i, runs[0][1] - 1]
                m[i, :c] = True
    return middle_cycle(vals, loop, period), middle_cycle(m, loop, period)


def fade_loop(values, mask, frames, loop, period):
    """:func:`fade_out` over three unrolled cycles for loops (the wrap is not an edge)."""
    if not loop:
        return fade_out(values, mask, frames)
    ext = fade_out(np.concatenate([values[:, :period]] * 3, 1), np.concatenate([mask[:, :period]] * 3, 1), frames)
    mid = ext[:, period:2 * period]
    return np.concatenate([mid, mid[:, :1]], axis=1)


def leg_ik(rot, pos, quat, off, hip, knee, ankle, target, active):
    """Two-bone IK in place on ``rot`` where ``active`` (U, F): hip (ball) and knee (hinge) put the ankle
    joint at ``target`` (U, F, 3); the ankle's world orientation is kept."""
    k_axis = skeleton.joint_axes()[knee]
    ok = off[:, None, knee]  # (U, 1, 3) knee offset in the hip frame
    oa = off[:, None, ankle]
    q_hip, q_ankle = quat[:, :, hip], quat[:, :, ankle]
    u_vec = rm.quat_rotate_inv(q_hip, target - pos[:, :, hip])
    dist = np.linalg.norm(u_vec, axis=-1)
    # |ok + R_y(φ) oa|² = |ok|² + |oa|² + 2 (C + A cos φ + B sin φ)
    a = ok[..., 0] * oa[..., 0] + ok[..., 2] * oa[..., 2]
    b = ok[..., 0] * oa[..., 2] - ok[..., 2] * oa[..., 0]
    c = ok[..., 1] * oa[..., 1]
    r = np.sqrt(a * a + b * b)
    alpha = np.arctan2(b, a)
    rhs = (dist ** 2 - np.sum(ok * ok, -1) - np.sum(oa * oa, -1)) / 2.0 - c
    delta = np.arccos(np.clip(rhs / np.maximum(r, 1e-9), -1.0, 1.0))
    phi_src = rm.quat_twist_angle(rot[:, :, knee], k_axis)
    candidates = np.stack([alpha + delta, alpha - delta], axis=-1)
    wrapped = (candidates - phi_src[..., None] + np.pi) % (2 * np.pi) - np.pi
    phi = phi_src + np.take_along_axis(wrapped, np.abs(wrapped).argmin(-1)[..., None], -1)[..., 0]
    phi = np.clip(phi, *np.radians(skeleton.SKELETON[knee].limit_deg))  # never past the joint's limits
    q_knee = axis_angle(np.broadcast_to(k_axis, phi.shape + (3,)), phi)
    w_vec = ok + rm.quat_rotate(q_knee, oa)
    arc = _shortest_arc(w_vec, u_vec)
    q_hip_new = rm.quat_mul(q_hip, arc)
    parent = skeleton.BODY_PARENTS[hip]
    local_hip = rm.quat_mul(rm.quat_conj(quat[:, :, parent]), q_hip_new)
    q_knee_world = rm.quat_mul(q_hip_new, q_knee)
    local_ankle = rm.quat_mul(rm.quat_conj(q_knee_world), q_ankle)
    m = active[..., None]
    rot[:, :, hip] = np.where(m, local_hip, rot[:, :, hip])
    rot[:, :, knee] = np.where(m, q_knee, rot[:, :, knee])
    rot[:, :, ankle] = np.where(m, rm.quat_normalize(local_ankle), rot[:, :, ankle])


def roll_target(pos, quat, hip, ankle, toe, d, reach, where, max_angle):
    """Ankle targets (U, F, 3) and plantarflexion angles [rad] (U, F) for feet rolling over the toe: the toe joint
    at its own position plus the correction ``d``, the foot turned about the ankle's lateral axis (+Y) by the
    smallest angle on a 1° grid up to ``max_angle`` that brings the ankle within ``reach`` of the hip (the
    largest where none does); computed on the frames of ``where`` only (the ankle and angle 0 elsewhere)."""
    grid = np.arange(0.0, max_angle + 1e-9, np.radians(1.0))
    uu, ff = np.nonzero(where)
    n = rm.quat_rotate(quat[uu, ff, ankle], np.array([0.0, 1.0, 0.0]))  # (n, 3)
    r = pos[uu, ff, toe] - pos[uu, ff, ankle]
    toe_target = pos[uu, ff, toe] + d[uu, ff]
    turn = axis_angle(np.broadcast_to(n[:, None], (len(uu), len(grid), 3)), grid)
    ankle_at = toe_target[:, None] - rm.quat_rotate(turn, np.broadcast_to(r[:, None], turn.shape[:-1] + (3,)))
    within = np.linalg.norm(ankle_at - pos[uu, ff, hip][:, None], axis=-1) <= reach[uu, ff][:, None]
    k = np.where(within.any(-1), within.argmax(-1), len(grid) - 1)
    target = pos[:, :, ankle].copy()
    angle = np.zeros(where.shape)
    target[uu, ff] = ankle_at[np.arange(len(uu)), k]
    angle[uu, ff] = grid[k]
    return target, angle


def roll_ankle(rot, source_rot, ankle, toe, angle):
    """In place on ``rot``: the ankle turned about its local +Y by ``angle`` [rad] (U, F) (plantarflexion), the
    toe hinge (about -Y) taking the angle back so the toe keeps its world orientation (within the toe's limits,
    or the source's range where wider)."""
    turn = axis_angle(np.broadcast_to(np.array([0.0, 1.0, 0.0]), angle.shape + (3,)), angle)
    rot[:, :, ankle] = rm.quat_normalize(rm.quat_mul(rot[:, :, ankle], turn))
    axis = skeleton.joint_axes()[toe]
    lo, hi = np.radians(skeleton.SKELETON[toe].limit_deg)
    theta = rm.quat_twist_angle(rot[:, :, toe], axis)
    src = rm.quat_twist_angle(source_rot[:, :, toe], axis)
    new = np.clip(theta + angle, min(src.min(), lo), max(src.max(), hi))
    rot[:, :, toe] = axis_angle(np.broadcast_to(axis, new.shape + (3,)), new)


def _leg_terms(off, knee, ankle):
    """Constants of the hip-ankle distance at knee hinge angle φ: ``|d|² = e + 2 (A cos φ + B sin φ)``;
    returns (e, A, B), each (U, 1)."""
    ok, oa = off[:, None, knee], off[:, None, ankle]
    a = ok[..., 0] * oa[..., 0] + ok[..., 2] * oa[..., 2]
    b = ok[..., 0] * oa[..., 2] - ok[..., 2] * oa[..., 0]
    e = np.sum(ok * ok, -1) + np.sum(oa * oa, -1) + 2.0 * ok[..., 1] * oa[..., 1]
    return e, a, b


def leg_reach(rot, off, knee, ankle, extend):
    """Longest hip-ankle distance [m] (U, F) with the knee at most ``extend`` [rad] straighter than in
    ``rot`` (and within its limits)."""
    axis = skeleton.joint_axes()[knee]
    lo = np.radians(skeleton.SKELETON[knee].limit_deg[0])
    phi = rm.quat_twist_angle(rot[:, :, knee], axis)
    e, a, b = _leg_terms(off, knee, ankle)
    straight = np.arctan2(b, a)  # the angle of full extension (the body's rest bend, below 0)
    low = np.maximum(phi - extend, lo)
    crossed = (low <= straight) & (straight <= phi)
    best = np.where(crossed, straight, np.where(np.abs(low - straight) < np.abs(phi - straight), low, phi))
    return np.sqrt(np.maximum(e + 2.0 * (a * np.cos(best) + b * np.sin(best)), 0.0))


def actor_rising(z, leg_scale, fps, speed):
    """(U, F): the actor's joint height ``z`` (F,) [m], scaled to each body, rising faster than ``speed`` [m/s]."""
    if z.shape[0] < 2 or not np.isfinite(z).all():
        return np.zeros((np.size(leg_scale), z.shape[0]), dtype=bool)
    return np.asarray(leg_scale, dtype=np.float64).reshape(-1, 1) * np.gradient(z)[None] * fps > speed


def knee_lift_rise(rot, pos, off, idx, sides, targets, ground, reach, s, smooth, span, heel_up=None):
    """Pelvis rise per frame (U, F) or None (:mod:`shapeverse_warp.motion.knee_lift`)."""
    from shapeverse_warp.motion import knee_lift as kl

    needs, slacks = [], []
    for j, side in enumerate(sides):
        target, active = targets[j]
        knee, hip, ankle = idx[side]["knee"], pos[:, :, idx[side]["hip"]], pos[:, :, idx[side]["ankle"]]
        e, a, b = _leg_terms(off, knee, idx[side]["ankle"])
        phi = rm.quat_twist_angle(rot[:, :, knee], skeleton.joint_axes()[knee])
        length = kl.min_length(e, a, b, phi, np.radians(s.knee_flex_deg))
        raised = active & (target[..., 2] > ankle[..., 2])
        needs.append(np.where(raised, kl.rise_needed(hip, target, length), 0.0))
        spare = kl.slack(hip, target, reach[j])
        if heel_up is not None:  # a foot on the ball of the foot rolls over its toe (roll_toe) for the rest
            foot = np.linalg.norm(pos[:, :, idx[side]["toe"]] - ankle, axis=-1)
            spare = np.where(heel_up[j], spare + foot * np.sin(np.radians(s.roll_toe_max_deg)), spare)
        slacks.append(spare)
    needs, slacks = np.stack(needs, -1), np.stack(slacks, -1)
    lift = kl.pelvis_lift(needs, slacks, ground)
    if not np.any(lift > 0.0):
        return None
    return np.minimum(smooth_series(max_filter(lift, smooth, span), smooth, span),
                      np.where(ground & (needs <= 0.0), slacks, np.inf).min(-1).clip(0.0))


def reachable_fraction(v, d, reach, closest_approach=True):
    """Largest t in [0, 1] with |v + t d| <= reach (v, d (..., 3), reach (...)); where no t in [0, 1] is
    within reach (v out of reach and d not bringing it back in), the t of closest approach
    (``closest_approach=False``: 0 wherever v is out of reach, the earlier rule)."""
    a = np.sum(d * d, -1)
    b = np.sum(v * d, -1)
    c = np.sum(v * v, -1) - reach ** 2
    if not closest_approach:
        root = (-b + np.sqrt(np.maximum(b * b - a * c, 0.0))) / np.maximum(a, 1e-18)
        t = np.where(np.sum((v + d) ** 2, -1) <= reach ** 2, 1.0, np.clip(root, 0.0, 1.0))
        return np.where(c > 0.0, 0.0, t)
    disc = b * b - a * c
    sq = np.sqrt(np.maximum(disc, 0.0))
    a_safe = np.maximum(a, 1e-18)
    t_in, t_out = (-b - sq) / a_safe, (-b + sq) / a_safe  # |v + t d| <= reach on [t_in, t_out]
    inside = (disc >= 0.0) & (t_out >= 0.0) & (t_in <= 1.0)
    closest = np.clip(-b / a_safe, 0.0, 1.0)
    t = np.where(inside, np.clip(t_out, 0.0, 1.0), closest)
    return np.where(a > 1e-18, t, 1.0)


def _shortest_arc(a, b):
    """Rotation taking direction ``a`` onto ``b`` (..., 3) along the shortest arc."""
    a = a / np.linalg.norm(a, axis=-1, keepdims=True)
    b = b / np.maximum(np.linalg.norm(b, axis=-1, keepdims=True), 1e-12)
    w = 1.0 + np.sum(a * b, -1, keepdims=True)
    q = np.concatenate([np.cross(a, b), w], -1)
    # anti-parallel: 180° about any axis normal to a (legs never need it; kept finite)
    flip = w[..., 0] < 1e-9
    if np.any(flip):
        normal = np.cross(a, np.where(np.abs(a[..., :1]) < 0.9, X_AXIS, np.array([0.0, 1.0, 0.0])))
        q[flip] = np.concatenate([normal[flip] / np.linalg.norm(normal[flip], axis=-1, keepdims=True),
                                  np.zeros((int(flip.sum()), 1))], -1)
    return rm.quat_normalize(q)
