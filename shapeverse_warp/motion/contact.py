"""Ground-contact cleanup of a retargeted reference, per body (host side, once per `ReferenceMotion`).

The clip's local rotations are shape-independent, so on a body whose legs and feet differ from the
source's the stance foot floats or sinks, slides, and the hands swing through the thighs. This module
turns the clip into one table per distinct body — root position per frame (world, metres) and local
rotations per frame — that the retargeting kernel then samples exactly like the shared clip (no per-step
cost beyond reading a different table). The rule is to keep what the actor did: the pelvis height and
the stance foot's placement change by a few centimetres, joint angles only where a foot would otherwise
penetrate or slide, and no knee straightens more than ``knee_extend_deg`` past the source's angle to reach
a target (the pelvis comes down instead, or the correction is cut to what the leg reaches). Steps, for
every body and frame (vectorised over both; docs/MOTION.md gives the numbers):

1. **Pose:** root at ``leg_scale * clip.root_pos`` plus the constant lift; knees and hips corrected for the
   body's rest bend so the leg's joint lines are the source's (:func:`_unbend_knees`); forward kinematics.
2. **Contact per foot** (ankle + toe capsules) against its floor, with hysteresis: *ground* when low, or
   fairly low and still (a crouch's planted feet); *firm* when on the ground, low or still, and not rising
   faster than ``rise_speed`` (not a foot leaving it); *pinned* when on the ground and its toe slow on the
   ground plane (speeds scale with the root speed). Runs shorter than ``min_frames`` are dropped. Loops
   are labelled over three cycles.
3. **Toes levelled** on the ground (the foot rolls over the toe joint at push-off).
4. **Pelvis height per frame:** the lowest firm foot touches z = 0; frames without one (flight)
   interpolate the correction between their neighbours; smoothed over ``smooth_s``.
5. **Foot targets:** ground feet near z = 0 snapped onto it (fading out between ``snap_full`` and
   ``snap_end``), planted feet (pinned and firm) from further (``snap_pinned_full`` … ``snap_pinned_end``),
   no foot below it, pinned toes at the mean of their pinned positions; offsets fade out over ``blend_s``
   (a planted foot's vertical one held while the foot, leaving, is still on the ground: ``hold_leaving``).
6. **Reach and leg IK:** the pelvis lowered (at most ``max_drop``) where the carrying foot is out of reach
   with ``knee_extend_deg`` of extra extension; feet keep their world targets where it came down (a swing
   foot is not lowered with it); remaining corrections cut to what the leg reaches (never one towards the
   hip), except that a flat or heel-up ground foot rolls over the toe instead (``roll_toe``: the toe joint at
   its target, the ankle plantarflexed about it until the leg reaches); then a closed-form two-bone IK
   (knee nearest the source's angle, within its limits).
7. **Arms out of the body:** the shoulder turned outward by the smallest angle on a 1° grid that clears
   the trunk and leg capsules by ``arm_clearance``.

:func:`change_report` says what the cleanup changed per body.

Everything here is NumPy (float64) and runs once; the result is what the device evaluates.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from shapeverse_warp import maths as rm
from shapeverse_warp.body import skeleton

_Z = np.array([0.0, 0.0, 1.0])
_X = np.array([1.0, 0.0, 0.0])

ARM_BODIES = {side: tuple(skeleton.body_index(f"{side}_{p}") for p in ("shoulder", "elbow", "wrist"))
              for side in ("left", "right")}
ARM_OBSTACLES = ("pelvis", "spine1", "spine2", "left_hip", "right_hip", "left_knee", "right_knee")
"""Capsules the arm capsules must stay out of; forearm and hand also avoid ``spine3`` (the chest, which the
upper arm meets at the shoulder by construction)."""


@dataclass(frozen=True)
class ContactSettings:
    """Thresholds of the cleanup (see the module docstring)."""

    height_on: float = 0.02
    height_off: float = 0.04
    height_still: float = 0.06
    speed_on: tuple[float, float] = (0.2, 0.35)
    speed_off: tuple[float, float] = (0.3, 0.5)
    min_frames: int = 3
    blend_s: float = 0.1
    smooth_s: float = 0.05
    arm_clearance: float = 0.005
    arm_max_deg: float = 45.0
    swing_clearance: float = 0.006
    floor_gap: float = 0.08
    snap_full: float = 0.01
    snap_end: float = 0.02
    snap_pinned_full: float = 0.04
    snap_pinned_end: float = 0.06
    knee_extend_deg: float = 3.0
    max_drop: float = 0.05
    rise_speed: float = 0.15
    pull_planted: bool = True
    """Bring planted feet down from up to ``snap_pinned_full`` (False: only from ``snap_full``)."""
    hold_swing_feet: bool = True
    """Where the pelvis comes down, a foot without a correction of its own keeps its world position."""
    reach_closest: bool = True
    """A correction out of the leg's reach is cut to its closest approach (False: dropped whole)."""
    roll_toe: bool = True
    """A foot on the ball of the foot (heel up) whose planted target the leg cannot reach rolls over the toe:
    the ankle plantarflexes until the toe joint is down by what the leg left, the toe keeping its world
    orientation (False: the foot stays up by that much)."""
    follow_source: bool = True
    """Where the clip holds the file's own joints (``clip.source_pos``): a foot is held on the ground while still
    but up to ``height_still`` high, and a planted foot pulled down from ``snap_pinned_full``, only where the
    actor's own foot is within ``height_on`` of its floor (False: whatever the actor's foot does)."""
    roll_toe_max_deg: float = 30.0
    roll_flat: float = 0.01
    """A foot whose toe capsule is at most this much [m] above its ankle capsule counts as flat (may roll)."""
    hold_leaving: bool = True
    """A planted foot's vertical correction is held while the foot, leaving, is still on the ground (rolling
    over the toe at push-off), and fades out over ``blend_s`` after (False: it fades out from the last planted
    frame, and the foot rises faster than the actor's)."""
    knee_lift: bool = True
    """Where a foot's correction raises it (out of the ground, ``swing_clearance``) by more than the knee takes
    with ``knee_flex_deg`` of extra flexion, the pelvis rises by the rest, as far as a foot on the ground that
    needs no rise still reaches its target (:mod:`shapeverse_warp.motion.knee_lift`; False: the knee alone)."""
    knee_flex_deg: float = 3.0
    heel_rise_speed: float = 0.01
    """With ``knee_lift``, a ground foot with its heel up whose actor's ankle rises faster than this [m/s] (a
    pushing foot, not one standing) rolls over its toe rather than bring the pelvis down."""
    pin_exit_backward: bool = True
    """A pinned toe stays pinned until it has moved faster than the exit speed *into* a frame (backward
    difference; False: the central difference, which counts the next frame's step and let the generated walk's
    toe go a frame before the actor's: 1.26 cm of slide on base against the actor's 0.61 cm)."""

    @classmethod
    def as_trained(cls) -> ContactSettings:
        """The rules the shipped ``walk_run`` policy learned the embedded run with (before the planted-foot
        pull, the rising foot, the held swing foot and the closest-approach reach of docs/MOTION.md): the
        embedded run keeps them under ``ground_contact: auto`` until that policy is retrained, since it falls
        on the run the current rules make (tests/test_shipped_policy.py)."""
        return cls(rise_speed=float("inf"), pull_planted=False, hold_swing_feet=False, reach_closest=False,
                   hold_leaving=False, roll_toe=False, follow_source=False, pin_exit_backward=False,
                   knee_lift=False)


@dataclass
class CleanReference:
    """Per-body tables: ``root_pos`` (U, F, 3) world [m], ``joint_rot`` (U, F, B, 4) local rotations,
    ``ground`` / ``pinned`` (U, F, 2) contact labels (left, right foot), ``shoulder_deg`` (U, F, 2), and per
    body the :func:`change_report` of what the cleanup changed (``report``, a list of U dicts)."""

    root_pos: np.ndarray
    joint_rot: np.ndarray
    ground: np.ndarray
    pinned: np.ndarray
    shoulder_deg: np.ndarray
    report: list


def _axis_angle(axis, angle):
    """Quaternions of rotations by ``angle`` [rad] (...) about unit ``axis`` (..., 3), broadcast."""
    angle = np.asarray(angle, dtype=np.float64)[..., None]
    axis = np.asarray(axis, dtype=np.float64)
    xyz = axis * np.sin(0.5 * angle)
    return np.concatenate([xyz, np.broadcast_to(np.cos(0.5 * angle), xyz.shape[:-1] + (1,))], -1)


# --- geometry --------------------------------------------------------------------------------------------

def forward_kinematics(joint_offset, root_pos, joint_rot):
    """Batched FK: offsets (U, B, 3), root (U, F, 3), local rotations (U, F, B, 4) -> (pos, quat) (U, F, B, ·)."""
    u, f, b = joint_rot.shape[:3]
    pos = np.zeros((u, f, b, 3))
    quat = np.zeros((u, f, b, 4))
    for k, p in enumerate(skeleton.BODY_PARENTS):
        if p < 0:
            pos[:, :, k] = root_pos
            quat[:, :, k] = joint_rot[:, :, k]
        else:
            pos[:, :, k] = pos[:, :, p] + rm.quat_rotate(quat[:, :, p], joint_offset[:, None, k])
            quat[:, :, k] = rm.quat_mul(quat[:, :, p], joint_rot[:, :, k])
    return pos, quat


def capsule_segment(pos, quat, center, axis, half):
    """World end points of capsules: body pos (..., 3), quat (..., 4), body-frame centre/axis/half-length."""
    c = pos + rm.quat_rotate(quat, center)
    a = rm.quat_rotate(quat, axis) * half[..., None]
    return c - a, c + a


def capsule_low(pos, quat, center, axis, half, radius):
    """Lowest z of capsules (same shapes as :func:`capsule_segment`)."""
    c = pos + rm.quat_rotate(quat, center)
    a = rm.quat_rotate(quat, axis)
    return c[..., 2] - np.abs(a[..., 2]) * half - radius


def segment_distance(p0, p1, q0, q1):
    """Distance between segments p0-p1 and q0-q1 (..., 3): the one definition, in ``shapeverse_warp.geometry``."""
    from shapeverse_warp.geometry import segment_distance as shared

    return shared(p0, p1, q0, q1)


# --- labels over time ------------------------------------------------------------------------------------

def hysteresis(enter, stay):
    """Boolean state per frame (..., F): on where ``enter``, kept while ``stay``."""
    out = np.zeros(enter.shape, dtype=bool)
    state = np.zeros(enter.shape[:-1], dtype=bool)
    for f in range(enter.shape[-1]):
        state = np.where(state, stay[..., f], enter[..., f])
        out[..., f] = state
    return out


def _runs(mask):
    """(start, stop) of the True runs of a 1-D mask."""
    padded = np.concatenate([[False], mask, [False]])
    edges = np.flatnonzero(np.diff(padded.astype(np.int8)))
    return list(zip(edges[::2], edges[1::2]))


def _drop_short(mask, min_frames):
    out = mask.copy()
    for row in np.ndindex(mask.shape[:-1]):
        for a, b in _runs(mask[row]):
            if b - a < min_frames:
                out[row][a:b] = False
    return out


def _fade(values, mask, frames):
    """``values`` (..., F, C) kept where ``mask`` (..., F), faded linearly to 0 over ``frames`` frames on
    both sides of every run, zero elsewhere (two neighbouring fades are summed, at most full weight)."""
    out = np.zeros_like(values)
    total = np.zeros(values.shape[:-1])
    n = values.shape[-2]
    for row in np.ndindex(mask.shape[:-1]):
        for a, b in _runs(mask[row]):
            out[row][a:b] = values[row][a:b]
            total[row][a:b] = 1.0
            for k in range(1, frames + 1):
                w = 1.0 - k / (frames + 1)
                for frame, edge in ((a - k, a), (b - 1 + k, b - 1)):
                    if 0 <= frame < n and not mask[row][frame]:
                        out[row][frame] += w * values[row][edge]
                        total[row][frame] += w
    scale = np.where(total > 1.0, total, 1.0)
    return out / scale[..., None]


def _smooth(x, frames, loop_period=None):
    """Moving average over ±frames along the last axis (periodic with ``loop_period`` frames)."""
    if frames <= 0:
        return x
    kernel = np.ones(2 * frames + 1) / (2 * frames + 1)
    return _filter(x, frames, loop_period, lambda w: np.tensordot(w, kernel, axes=([-1], [0])))


def _max_filter(x, frames, loop_period=None):
    if frames <= 0:
        return x
    return _filter(x, frames, loop_period, lambda w: w.max(axis=-1))


def _filter(x, frames, loop_period, reduce):
    if loop_period is not None:
        body = x[..., :loop_period]
        ext = np.concatenate([body[..., -frames:], body, body[..., :frames]], axis=-1)
    else:
        ext = np.concatenate([np.repeat(x[..., :1], frames, -1), x, np.repeat(x[..., -1:], frames, -1)], -1)
    windows = np.lib.stride_tricks.sliding_window_view(ext, 2 * frames + 1, axis=-1)
    out = reduce(windows)
    if loop_period is not None:
        out = np.concatenate([out, out[..., :x.shape[-1] - loop_period]], axis=-1)
    return out


# --- the cleanup -----------------------------------------------------------------------------------------

def _cycle_map(root, psi, k):
    """Points (..., 3) moved by the cycle map ``k`` times: ``x -> R_z(ψ)(x - p0) + pL`` (ground plane)."""
    p0 = root[:, 0] * np.array([1.0, 1.0, 0.0])
    pl = root[:, -1] * np.array([1.0, 1.0, 0.0])
    step_from, step_to, yaw = (p0, pl, psi) if k > 0 else (pl, p0, -psi)
    rot = _axis_angle(_Z, yaw)

    def apply(x):
        for _ in range(abs(k)):
            x = rm.quat_rotate(rot, x - step_from[:, None]) + step_to[:, None]
        return x

    return apply


def _unroll(x, loop, period):
    """Three cycles (previous, this, next) of a per-frame array (U, F, ...) for a looping clip."""
    if not loop:
        return x
    return np.concatenate([x[:, :period]] * 3, axis=1)


def _labels(rel, speed_u, speed3_u, root_speed, loop, period, s: ContactSettings, fps=1.0, source_rel=None,
            exit_speed_u=None):
    """(ground, pinned, firm) per frame (U, F) from a foot's lowest point above its floor (U, F) and its toe speeds
    (ground plane, and 3-D) over the unrolled cycles.

    *Ground*: within ``height_on`` of the floor, or within ``height_still`` and still (3-D toe speed below
    the pinning speed): a planted foot whose body-side height drifts by a few centimetres from the
    source's (a crouch on legs shaped unlike the actor's) is still on the ground; with ``source_rel`` (U, F), the
    source's own foot height above its floor scaled to the body [m], only where the actor's foot is within
    ``height_on`` of its floor (a foot the actor lifts slowly, toe down, is not held on the ground). A pinned foot
    stays pinned while ``exit_speed_u`` (default ``speed_u``) is below the exit speed."""
    v_on = s.speed_on[0] + s.speed_on[1] * root_speed
    v_off = s.speed_off[0] + s.speed_off[1] * root_speed
    rel_u = _unroll(rel, loop, period)
    still = rel_u < s.height_still
    if source_rel is not None:
        still &= _unroll(source_rel, loop, period) < s.height_on
    ground = hysteresis((rel_u < s.height_on) | (still & (speed3_u < v_on)),
                        (rel_u < s.height_off) | (still & (speed3_u < v_off)))
    exit_speed_u = speed_u if exit_speed_u is None else exit_speed_u
    pinned = hysteresis(ground & (speed_u < v_on), ground & (exit_speed_u < v_off))
    ground, pinned = _drop_short(ground, s.min_frames), _drop_short(pinned, s.min_frames)
    # Firm: on the ground and either low or still; not a foot leaving it (the hysteresis tail, or a foot
    # rising: a run's pushing foot moves faster than the root-speed-scaled stillness threshold); a foot
    # within snap_full of its floor is not leaving it (a rolling stance foot's height wobbles by mm).
    rise = np.gradient(rel_u, axis=-1) * fps if rel_u.shape[-1] > 1 else np.zeros(rel_u.shape)
    rising = (rise > s.rise_speed) & (rel_u > s.snap_full)
    firm = ground & ((rel_u < s.height_on) | (speed3_u < v_on)) & ~rising
    return _middle(ground, loop, period), _middle(pinned, loop, period), _middle(firm, loop, period)


def _speed(x, fps, dims=2):
    """Central-difference speed of positions (U, F, 3) -> (U, F): on the ground plane (``dims=2``) or 3-D."""
    if x.shape[1] < 2:
        return np.zeros(x.shape[:2])
    return np.linalg.norm(np.gradient(x[..., :dims], axis=1) * fps, axis=-1)


def _speed_into(x, fps):
    """Ground-plane speed into each frame (backward difference; the first frame's forward) (U, F, 3) -> (U, F)."""
    if x.shape[1] < 2:
        return np.zeros(x.shape[:2])
    step = np.diff(x[..., :2], axis=1)
    return np.linalg.norm(np.concatenate([step[:, :1], step], axis=1) * fps, axis=-1)


def _unroll_points(x, root, psi, loop, period):
    """Positions (U, F, 3) over three cycles (the neighbours through the cycle map) for loops."""
    if not loop:
        return x
    body = x[:, :period]
    return np.concatenate([_cycle_map(root, psi, -1)(body), body, _cycle_map(root, psi, 1)(body)], axis=1)


def _middle(x, loop, period):
    """The middle cycle of an unrolled per-frame array, the wrap frame appended."""
    if not loop:
        return x
    mid = x[:, period:2 * period]
    return np.concatenate([mid, mid[:, :1]], axis=1)


def clean_reference(clip, joint_offset, capsule_center, capsule_axis, capsule_half_length, capsule_radius,
                    leg_scale, lift, cycle_yaw, settings: ContactSettings | None = None) -> CleanReference:
    """Per-body ground-contact cleanup (module docstring). Body arrays have a leading (U,) axis; ``clip``
    is the hinge-projected, loop-closed clip the kernel would otherwise sample; ``lift`` (U,) the
    constant root lift [m]; ``cycle_yaw`` [rad] the clip's heading change per cycle."""
    s = settings or ContactSettings()
    off, center, axis, half, radius = (np.asarray(a, dtype=np.float64) for a in (
        joint_offset, capsule_center, capsule_axis, capsule_half_length, capsule_radius))
    u = off.shape[0]
    frames = clip.frame_count
    fps = clip.fps
    loop = bool(clip.loop) and frames > 2
    period = frames - 1
    rot = np.repeat(clip.joint_rot[None].astype(np.float64), u, axis=0)
    _unbend_knees(rot, off)
    root = np.asarray(leg_scale, dtype=np.float64)[:, None, None] * clip.root_pos[None]
    root[..., 2] += np.asarray(lift, dtype=np.float64)[:, None]
    pos, quat = forward_kinematics(off, root, rot)
    root_speed = clip.path_speed() * float(np.mean(leg_scale)) if clip.duration > 0 else 0.0

    sides = ("left", "right")
    idx = {side: {p: skeleton.body_index(f"{side}_{p}") for p in ("hip", "knee", "ankle", "toe")} for side in sides}

    def body_low(k, p=None, q=None):
        p = pos[:, :, k] if p is None else p
        q = quat[:, :, k] if q is None else q
        return capsule_low(p, q, center[:, None, k], axis[:, None, k], half[:, None, k], radius[:, None, k])

    def foot_low(side):
        return np.minimum(body_low(idx[side]["ankle"]), body_low(idx[side]["toe"]))

    # The source's own foot height above its floor (the file's joints, scaled to each body), where the clip holds
    # the file's forward kinematics: a foot the actor lifted is not treated as a planted foot drifting up.
    source_rel = None
    if s.follow_source and getattr(clip, "source_pos", None) is not None:
        source_pos, _ = _source_positions(clip)
        if np.isfinite(source_pos[:, [idx[side][p] for side in sides for p in ("ankle", "toe")]]).all():
            source_rel = np.stack([source_stances(source_pos, side, fps)[1] for side in sides], -1)  # (F, 2)
            source_rel = np.asarray(leg_scale, dtype=np.float64)[:, None, None] * source_rel[None]

    psi = float(cycle_yaw) if loop else 0.0
    blend = max(1, int(round(s.blend_s * fps)))
    smooth = int(round(s.smooth_s * fps))
    span = period if loop else None
    source_rot, source_root = rot.copy(), root.copy()

    # Floors: per foot its lowest point over the clip; a foot whose lowest is far above the other's (held up
    # over the whole clip, a one-legged stance) keeps the other's floor instead of being glued down.
    def floors():
        low = np.stack([foot_low(side) for side in sides], -1).min(axis=1)  # (U, 2)
        common = low.min(axis=-1, keepdims=True)
        return np.where(low - common > s.floor_gap, common, low)

    def labels():
        ground = np.zeros((u, frames, 2), dtype=bool)
        pinned = np.zeros((u, frames, 2), dtype=bool)
        firm = np.zeros((u, frames, 2), dtype=bool)
        floor = floors()
        for j, side in enumerate(sides):
            toe = _unroll_points(pos[:, :, idx[side]["toe"]], root, psi, loop, period)
            rel = foot_low(side) - floor[:, None, j]
            ground[..., j], pinned[..., j], firm[..., j] = _labels(
                rel, _speed(toe, fps), _speed(toe, fps, 3), root_speed, loop, period, s, fps,
                None if source_rel is None else source_rel[..., j],
                _speed_into(toe, fps) if s.pin_exit_backward else None)
        return ground, pinned, firm

    # 2. + 4. Contact labels, and toes levelled while on the ground; labelled again on the levelled feet
    # (a toe that pointed down at push-off no longer sets the foot's lowest height).
    for _ in range(2):
        ground, pinned, firm = labels()
        weights = np.stack([_fade_loop(ground[..., j, None].astype(np.float64), ground[..., j], blend, loop,
                                       period)[..., 0] for j in range(2)], axis=-1)
        for j, side in enumerate(sides):
            _level_toe(rot, source_rot, quat, idx[side]["ankle"], idx[side]["toe"], weights[..., j])
        pos, quat = forward_kinematics(off, root, rot)

    # 3. Root height per frame: the lowest foot that is firmly on the ground (within height_on of its floor,
    # not the hysteresis tail of a foot leaving it) touches z = 0; frames without one (flight, a swing with
    # no stance foot) interpolate the correction between their neighbours, so a jump keeps its own height.
    lows = np.stack([foot_low(side) for side in sides], axis=-1)
    masked = np.where(firm, lows, np.inf).min(axis=-1)
    root[..., 2] += _smooth(_interpolate_gaps(-masked, np.isfinite(masked), loop, period), smooth, span)
    pos, quat = forward_kinematics(off, root, rot)

    # 5. Foot targets (world positions of the ankle joints). Vertically, a ground foot's lowest point is
    # brought to z = 0 when within snap_full of it, by a correction fading to nothing at snap_end (a foot
    # rising off the ground is not pulled down); no foot below the ground anywhere.
    v_off = s.speed_off[0] + s.speed_off[1] * root_speed
    planted = pinned & firm
    targets = []
    ramp = s.snap_full / max(s.snap_end - s.snap_full, 1e-9)
    ramp_pinned = s.snap_pinned_full / max(s.snap_pinned_end - s.snap_pinned_full, 1e-9)
    for j, side in enumerate(sides):
        ankle, toe = idx[side]["ankle"], idx[side]["toe"]
        low = foot_low(side)
        snap = np.where(low <= s.snap_full, -low, -np.maximum(s.snap_end - low, 0.0) * ramp)
        d = np.zeros((u, frames, 3))
        d[..., 2:] = _fade_loop(np.where(ground[..., j], snap, 0.0)[..., None], ground[..., j], blend, loop, period)
        # A planted foot (pinned and firm: still, not rising) is brought down from up to snap_pinned_full
        # (fading out at snap_pinned_end); the correction of its last planted frame fades out over blend_s
        # as it leaves the ground (the foot rises from where the actor's did, no step).
        snap_pinned = np.where(low <= s.snap_pinned_full, -low, -np.maximum(s.snap_pinned_end - low, 0.0) * ramp_pinned)
        pull = planted[..., j] if source_rel is None else planted[..., j] & (source_rel[..., j] < s.height_on)
        held, held_mask = np.where(pull, snap_pinned, 0.0), pull
        if s.hold_leaving:
            held, held_mask = _hold_tail(held, held_mask, ground[..., j], loop, period)
        d_planted = _fade_loop(held[..., None], held_mask, blend, loop, period)
        if s.pull_planted:
            d[..., 2:] = np.minimum(d[..., 2:], d_planted)
        d[..., 2] = np.maximum(d[..., 2], -low)  # never below the ground
        ext = _unroll_points(pos[:, :, toe], root, psi, loop, period)
        # A foot that moves faster than a stance foot (swinging in, or landing) keeps clear of the ground.
        fast = _middle(_speed(ext, fps) > v_off, loop, period) & ~pinned[..., j]
        d[..., 2] = np.where(fast, np.maximum(d[..., 2], s.swing_clearance - low), d[..., 2])
        mask = _unroll(pinned[..., j], loop, period)
        pin_d = np.zeros(ext.shape[:2] + (2,))
        for i in range(u):
            for a, b in _runs(mask[i]):
                pin_d[i, a:b] = ext[i, a:b, :2].mean(axis=0) - ext[i, a:b, :2]
        d[..., :2] = _middle(_fade(pin_d, mask, blend), loop, period)
        if psi != 0.0:  # the wrap frame is the next cycle's first: its offset turned by the cycle yaw
            d[:, -1] = rm.quat_rotate(_axis_angle(_Z, psi), d[:, -1])
        targets.append((pos[:, :, ankle] + d, (np.abs(d).max(axis=-1) > 0.0) | (weights[..., j] > 0.0)))

    # Reach: a leg may extend its knee by at most knee_extend_deg beyond the source's angle to reach its
    # target, within the knee's limits. Where the foot carrying the body (the lowest firm foot) is out of
    # that reach, the pelvis comes down instead; an out-of-reach target of the other foot is raised to what
    # its leg reaches (it stays a little above the ground rather than straightening).
    lows = np.stack([foot_low(side) for side in sides], axis=-1)
    carrying = np.where(firm, lows, np.inf).argmin(axis=-1)
    carried = firm.any(axis=-1)
    reach = [_reach(rot, off, idx[side]["knee"], idx[side]["ankle"], np.radians(s.knee_extend_deg))
             for side in sides]

    def excess(j, side):
        """How far [m] the hip is above the highest point from which the leg reaches its target."""
        target, active = targets[j]
        hip = pos[:, :, idx[side]["hip"]]
        dxy = np.linalg.norm((target - hip)[..., :2], axis=-1)
        top = target[..., 2] + np.sqrt(np.maximum(reach[j] ** 2 - dxy ** 2, 0.0))
        return np.where(active, hip[..., 2] - top, 0.0), dxy

    # Ground feet flat or on the ball of the foot may roll over the toe (roll_toe) when the pelvis rises; those
    # whose actor's ankle is rising (pushing off) roll rather than bring the pelvis down.
    heel_up = rolling = None
    if s.roll_toe and s.knee_lift:
        heel_up, rolling = [], []
        actor = _source_positions(clip)[0]
        for j, side in enumerate(sides):
            heel = body_low(idx[side]["ankle"]) - body_low(idx[side]["toe"])
            rising = _actor_rising(actor[:, idx[side]["ankle"], 2], leg_scale, fps, s.heel_rise_speed)
            heel_up.append(ground[..., j] & (heel > -s.roll_flat))
            rolling.append(ground[..., j] & (heel > 0.0) & rising)
    lift = (_knee_lift(rot, pos, off, idx, sides, targets, ground, reach, s, smooth, span, heel_up)
            if s.knee_lift else None)
    if lift is not None:
        root[..., 2] += lift
        pos, quat = forward_kinematics(off, root, rot)
    drop = np.zeros((u, frames))
    for j, side in enumerate(sides):
        over, dxy = excess(j, side)
        reachable = dxy < reach[j]  # a target too far ahead or behind is not fixed by lowering the pelvis
        if rolling is not None:  # a pushing foot rolls over its toe rather than lower the pelvis
            reachable &= ~rolling[j]
        drop = np.maximum(drop, np.where(carried & (carrying == j) & reachable, np.minimum(over, s.max_drop), 0.0))
    if np.any(drop > 0.0):
        drop = np.maximum(_smooth(_max_filter(drop, smooth, span), smooth, span), drop)
        root[..., 2] -= drop
        pos, quat = forward_kinematics(off, root, rot)
    # What is still out of reach (the other foot; a target the pelvis could not bring within reach) gets
    # only as much of its correction as the leg reaches: the foot stays a little off rather than the knee
    # straightening.
    # Targets are world positions: where the pelvis came down, a foot without a correction of its own (a
    # swing foot) is held where it was rather than lowered with the pelvis into the ground.
    rolls = [np.zeros((u, frames)), np.zeros((u, frames))]
    for j, side in enumerate(sides):
        target, active = targets[j]
        v = pos[:, :, idx[side]["ankle"]] - pos[:, :, idx[side]["hip"]]
        d = target - pos[:, :, idx[side]["ankle"]]
        if s.roll_toe:
            # On the ball of the foot (heel up) or flat, a target lower than the leg reaches is met by rolling
            # over the toe: the toe joint goes where the correction takes it and the ankle plantarflexes about it
            # (not a landing foot, heel first with the toe up).
            ankle, toe = idx[side]["ankle"], idx[side]["toe"]
            heel_up = body_low(toe) < body_low(ankle) + s.roll_flat
            candidate = ground[..., j] & heel_up & (d[..., 2] < 0.0) & (np.sum((v + d) ** 2, -1) > reach[j] ** 2)
            if candidate.any():
                new_target, rolls[j] = _roll_target(pos, quat, idx[side]["hip"], ankle, toe, d, reach[j], candidate,
                                                    np.radians(s.roll_toe_max_deg))
                d = np.where(candidate[..., None], new_target - pos[:, :, ankle], d)
        frac = _reachable_fraction(v, d, reach[j], s.reach_closest)
        moved = (drop > 0.0) | (lift is not None and lift > 0.0)
        targets[j] = (pos[:, :, idx[side]["ankle"]] + frac[..., None] * d,
                      active | moved if s.hold_swing_feet else active)

    # 6. Leg IK.
    for (target, active), side in zip(targets, sides):
        _leg_ik(rot, pos, quat, off, idx[side]["hip"], idx[side]["knee"], idx[side]["ankle"], target, active)
    pos, quat = forward_kinematics(off, root, rot)
    if s.roll_toe:
        for j, side in enumerate(sides):
            if np.any(rolls[j] > 0.0):
                _roll_ankle(rot, source_rot, idx[side]["ankle"], idx[side]["toe"], rolls[j])
        pos, quat = forward_kinematics(off, root, rot)

    # 7. Arms.
    shoulder_deg = _arms(rot, pos, quat, off, center, axis, half, radius, s, smooth, loop, period)
    source_pos, source_kind = _source_positions(clip)
    report = [change_report(source_rot[i], source_root[i], rot[i], root[i], off[i], center[i], axis[i], half[i],
                            radius[i], ground[i], fps, source_pos=source_pos, source_kind=source_kind,
                            leg_scale=float(np.asarray(leg_scale)[i])) for i in range(u)]
    return CleanReference(root, rot, ground, pinned, shoulder_deg, report)


def _source_positions(clip):
    """The source's joint positions (F, B, 3) [m] and what they come from: the file's own forward kinematics
    (``clip.source_pos``), else the clip's rotations on its straight rest skeleton."""
    if getattr(clip, "source_pos", None) is not None and clip.source_pos.shape[0] == clip.frame_count:
        return np.asarray(clip.source_pos, dtype=np.float64), "file"
    from shapeverse_warp.motion.orient import rest_skeleton_positions

    return rest_skeleton_positions(clip.joint_rot, clip.root_pos, clip.source_leg_length), "clip rotations"


def _unit(v):
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-12)


def joint_angles(pos) -> dict:
    """Joint-line angles [deg] per frame from joint positions (F, B, 3) (NaN where a joint is missing): per side
    ``knee`` (hip->knee vs knee->ankle), ``hip`` (the thigh's pitch: signed angle from straight down to the
    hip->knee line projected on the plane normal to the right->left hip line, about that line's negative,
    flexion positive; the pelvis tilt included), ``ankle`` (knee->ankle vs ankle->toe) and ``elbow``
    (shoulder->elbow vs elbow->wrist)."""
    def p(name):
        return pos[:, skeleton.body_index(name)]

    def between(a, b):
        return np.degrees(np.arccos(np.clip(np.sum(_unit(a) * _unit(b), -1), -1.0, 1.0)))

    lateral = _unit(p("left_hip") - p("right_hip"))
    out = {}
    for side in ("left", "right"):
        thigh = p(f"{side}_knee") - p(f"{side}_hip")
        out[f"{side}_knee"] = between(thigh, p(f"{side}_ankle") - p(f"{side}_knee"))
        flat = thigh - np.sum(thigh * lateral, -1, keepdims=True) * lateral
        down = np.broadcast_to(-_Z, flat.shape)
        out[f"{side}_hip"] = np.degrees(np.arctan2(np.sum(np.cross(down, flat) * -lateral, -1),
                                                   np.sum(down * flat, -1)))
        shank = p(f"{side}_ankle") - p(f"{side}_knee")
        out[f"{side}_ankle"] = between(shank, p(f"{side}_toe") - p(f"{side}_ankle"))
        upper = p(f"{side}_elbow") - p(f"{side}_shoulder")
        out[f"{side}_elbow"] = between(upper, p(f"{side}_wrist") - p(f"{side}_elbow"))
    return out


def source_stances(source_pos, side, fps):
    """(start, stop) frame runs where the source's foot is planted: its toe joint within 2 cm of its floor (the
    lowest of the ankle and toe joints above their own lowest heights over the clip) and slower than 0.5 m/s on
    the ground plane, at least 3 frames; and the foot's height above the ground per frame (F,) [m]."""
    ankle, toe = source_pos[:, skeleton.body_index(f"{side}_ankle")], source_pos[:, skeleton.body_index(f"{side}_toe")]
    joints = np.stack([ankle[:, 2], toe[:, 2]], -1)
    height = (joints - joints.min(axis=0)).min(axis=-1)
    speed = np.r_[0.0, np.linalg.norm(np.diff(toe[:, :2], axis=0), axis=-1) * fps]
    runs = [(int(a), int(b)) for a, b in _runs((height < 0.02) & (speed < 0.5)) if b - a >= 3]
    return runs, height


def _stats(x):
    x = np.asarray(x, dtype=np.float64)
    x = x[np.isfinite(x)]
    return {"mean": round(float(x.mean()), 2), "max": round(float(x.max()), 2)} if len(x) else None


def source_comparison(source_pos, body_pos, body_knee_deg, foot_low, leg_scale, fps, kind="file") -> dict:
    """The retargeted body against the source's own forward kinematics (JSON-ready; see :func:`change_report`).

    ``source_pos`` (F, B, 3) [m] the source's joints (NaN: none), ``body_pos`` (F, B, 3) the body's joints,
    ``body_knee_deg`` {side: (F,)} the body's knee hinge angles, ``foot_low`` {side: (F,)} the lowest point of
    the body's foot capsules [m], ``leg_scale`` the body's leg length over the source's."""
    src, body = joint_angles(source_pos), joint_angles(body_pos)
    angles = {}
    for key in src:
        err = _stats(np.abs(body[key] - src[key]))
        if err is not None:
            angles[key] = {**err, "source_range": [round(float(np.nanmin(src[key])), 1),
                                                   round(float(np.nanmax(src[key])), 1)],
                           "body_range": [round(float(np.nanmin(body[key])), 1), round(float(np.nanmax(body[key])), 1)]}
    feet = {}
    for side in ("left", "right"):
        if np.isnan(source_pos[:, skeleton.body_index(f"{side}_toe")]).any() or \
                np.isnan(source_pos[:, skeleton.body_index(f"{side}_ankle")]).any():
            continue
        runs, height = source_stances(source_pos, side, fps)
        toe_src = source_pos[:, skeleton.body_index(f"{side}_toe"), :2]
        toe_body = body_pos[:, skeleton.body_index(f"{side}_toe"), :2]
        slides = [(float(np.linalg.norm(toe_body[a:b] - toe_body[a], axis=-1).max()),
                   float(np.linalg.norm(toe_src[a:b] - toe_src[a], axis=-1).max() * leg_scale)) for a, b in runs]
        on = height < 0.01
        low = foot_low[side]
        feet[side] = {
            "stances": len(runs),
            "body_slide_max_m": round(max(b for b, _ in slides), 4) if slides else None,
            "actor_slide_max_m": round(max(a for _, a in slides), 4) if slides else None,
            "slide_excess_max_m": round(max(b - a for b, a in slides), 4) if slides else None,
            "source_ground_frames": int(on.sum()),
            "ground_offset_max_m": round(float(np.abs(low[on]).max()), 4) if on.any() else None,
            "ground_offset_mean_m": round(float(low[on].mean()), 4) if on.any() else None,
            "height_offset_mean_m": round(float(np.abs(low - leg_scale * height).mean()), 4),
            "height_offset_max_m": round(float(np.abs(low - leg_scale * height).max()), 4),
            "knee_hinge_min_deg": round(float(body_knee_deg[side].min()), 2),
        }
    return {"from": kind, "joint_angle_error_deg": angles, "feet": feet}


def change_report(source_rot, source_root, joint_rot, root_pos, joint_offset, capsule_center, capsule_axis,
                  capsule_half_length, capsule_radius, ground, fps, source_pos=None, source_kind="file",
                  leg_scale=1.0) -> dict:
    """What the cleanup changed on one body, and where its feet are (JSON-ready).

    The source is the clip's pose on this body before the cleanup (``source_rot`` (F, B, 4), root
    ``source_root`` (F, 3), with the knee and hip rest corrections of :func:`_unbend_knees`, which keep the
    source's joint lines); the result is ``joint_rot`` / ``root_pos``. Keys:

    * ``joint_change_deg``: per body with any change, ``{"max": .., "mean": ..}`` of the angle of
      (source local rotation)⁻¹ · (result local rotation) over the frames [deg];
    * ``changed_frames``: per such body, the fraction of frames where it changed by more than 1°;
    * ``pelvis_height_change_m``: max and mean |Δz| of the root [m];
    * ``feet``: per foot, ``ground_frames``, the lowest point's height on those frames (``max_height_m``,
      ``mean_height_m``), the lowest point anywhere (``min_height_m``, below 0 is penetration) and the toe
      joint's ground-plane speed on the ``touching_frames`` (lowest point within 5 mm of the ground:
      ``max_slide_m_s``, ``mean_slide_m_s``);
    * ``source`` (with ``source_pos`` (F, B, 3), the source's own joints [m], :func:`source_comparison`): the
      result against the source itself rather than against the clip's pose on this body: ``from`` (``file``: the
      file's own forward kinematics; ``clip rotations``: the clip's rotations on its straight rest skeleton, for
      formats without positions), ``joint_angle_error_deg`` per joint of :func:`joint_angles` (``mean``, ``max``
      of |body − source|, and both ranges), and per foot over the source's stances (:func:`source_stances`) the
      largest ground-plane travel of the toe joint from where each began, the body's and the actor's scaled by
      ``leg_scale`` (``body_slide_max_m``, ``actor_slide_max_m``, the largest difference ``slide_excess_max_m``),
      the body's lowest foot point on the frames the source's foot is on the ground (within 1 cm:
      ``ground_offset_max_m`` of its absolute value, ``ground_offset_mean_m``), its difference from the source's
      foot height scaled (``height_offset_mean_m``, ``height_offset_max_m``) and the knee hinge's lowest angle.
    """
    rel = rm.quat_mul(rm.quat_conj(source_rot), joint_rot)
    angle = np.degrees(2.0 * np.arctan2(np.linalg.norm(rel[..., :3], axis=-1), np.abs(rel[..., 3])))
    changes, frames_changed = {}, {}
    for b, name in enumerate(skeleton.BODY_NAMES):
        if b == 0 or angle[:, b].max() < 0.05:
            continue
        changes[name] = {"max": round(float(angle[:, b].max()), 2), "mean": round(float(angle[:, b].mean()), 2)}
        frames_changed[name] = round(float(np.mean(angle[:, b] > 1.0)), 3)
    dz = np.abs(root_pos[:, 2] - source_root[:, 2])
    pos, quat = forward_kinematics(joint_offset[None], root_pos[None], joint_rot[None])
    pos, quat = pos[0], quat[0]
    feet, lows_by_side = {}, {}
    for j, side in enumerate(("left", "right")):
        lows = []
        for part in ("ankle", "toe"):
            k = skeleton.body_index(f"{side}_{part}")
            lows.append(capsule_low(pos[:, k], quat[:, k], capsule_center[k], capsule_axis[k],
                                    capsule_half_length[k], capsule_radius[k]))
        low = np.minimum(*lows)
        lows_by_side[side] = low
        toe = pos[:, skeleton.body_index(f"{side}_toe")]
        speed = _speed(toe[None], fps)[0]
        on = ground[:, j]
        touching = low <= 0.005
        feet[side] = {
            "ground_frames": int(on.sum()),
            "max_height_m": round(float(low[on].max()), 4) if on.any() else None,
            "mean_height_m": round(float(low[on].mean()), 4) if on.any() else None,
            "min_height_m": round(float(low.min()), 4),
            "touching_frames": int(touching.sum()),
            "max_slide_m_s": round(float(speed[touching].max()), 4) if touching.any() else None,
            "mean_slide_m_s": round(float(speed[touching].mean()), 4) if touching.any() else None,
        }
    out = {"joint_change_deg": changes, "changed_frames": frames_changed,
           "pelvis_height_change_m": {"max": round(float(dz.max()), 4), "mean": round(float(dz.mean()), 4)},
           "feet": feet}
    if source_pos is not None:
        knees = {side: np.degrees(rm.quat_twist_angle(joint_rot[:, skeleton.body_index(f"{side}_knee")],
                                                      skeleton.joint_axes()[skeleton.body_index(f"{side}_knee")]))
                 for side in ("left", "right")}
        out["source"] = source_comparison(source_pos, pos, knees, lows_by_side, leg_scale, fps, source_kind)
    return out


def _lean(v, axis):
    """Signed angle [rad] about ``axis`` (3,) from straight down to vectors ``v`` (..., 3)."""
    down = np.array([0.0, 0.0, -1.0])
    return np.arctan2(np.sum(np.cross(down, v) * axis, -1), np.sum(down * v, -1))


def _unbend_knees(rot, off):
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
        back = _axis_angle(np.broadcast_to(axis, shape), np.broadcast_to(-thigh[:, None], new.shape))
        rot[:, :, hip] = rm.quat_normalize(rm.quat_mul(rot[:, :, hip], back))
        q_knee = _axis_angle(np.broadcast_to(axis, shape), new)
        keep = _axis_angle(np.broadcast_to(axis, shape), phi + thigh[:, None] - new)  # R(φ')⁻¹ R(λ) R(φ)
        rot[:, :, ankle] = rm.quat_normalize(rm.quat_mul(keep, rot[:, :, ankle]))
        rot[:, :, knee] = q_knee


def _interpolate_gaps(values, has, loop, period):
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


def _level_toe(rot, source_rot, quat, ankle, toe, weight):
    """Toe hinge (in place on ``rot``): the source's angle dorsiflexed, with ``weight`` (U, F) in [0, 1],
    as far as levels the toe segment, within the toe's limits (or the source's range where wider)."""
    axis = skeleton.joint_axes()[toe]
    lo, hi = np.radians(skeleton.SKELETON[toe].limit_deg)
    x_axis, z_axis = rm.quat_rotate(quat[:, :, ankle], _X), rm.quat_rotate(quat[:, :, ankle], _Z)
    theta = rm.quat_twist_angle(source_rot[:, :, toe], axis)
    # +X turned about the toe axis (-Y) by θ is (cos θ, 0, sin θ): level when cos θ x_z + sin θ z_z = 0.
    flat = np.arctan2(-x_axis[..., 2], z_axis[..., 2])
    new = np.clip(theta + weight * np.maximum(0.0, flat - theta), min(theta.min(), lo), max(theta.max(), hi))
    rot[:, :, toe] = _axis_angle(np.broadcast_to(axis, new.shape + (3,)), new)


def _hold_tail(values, mask, hold, loop, period):
    """``values`` (U, F) and ``mask`` extended past the end of every run of ``mask`` for as long as ``hold``
    stays True: the run's last value is kept there (over three unrolled cycles for loops). In a clip that
    does not loop, a run of ``hold`` at its first frame without any of ``mask`` (a foot leaving a stance that
    began before the clip) takes the last value of the next run of ``mask``: how far that foot is corrected
    as it leaves its next stance."""
    vals, m, h = (_unroll(x, loop, period) for x in (values, mask, hold))
    vals, m = vals.copy(), m.copy()
    for i in range(vals.shape[0]):
        runs = _runs(m[i])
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
    return _middle(vals, loop, period), _middle(m, loop, period)


def _fade_loop(values, mask, frames, loop, period):
    """:func:`_fade` over three unrolled cycles for loops (the wrap is not an edge)."""
    if not loop:
        return _fade(values, mask, frames)
    ext = _fade(np.concatenate([values[:, :period]] * 3, 1), np.concatenate([mask[:, :period]] * 3, 1), frames)
    mid = ext[:, period:2 * period]
    return np.concatenate([mid, mid[:, :1]], axis=1)


def _leg_ik(rot, pos, quat, off, hip, knee, ankle, target, active):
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
    q_knee = _axis_angle(np.broadcast_to(k_axis, phi.shape + (3,)), phi)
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


def _roll_target(pos, quat, hip, ankle, toe, d, reach, where, max_angle):
    """Ankle targets (U, F, 3) and plantarflexion angles [rad] (U, F) for feet rolling over the toe: the toe joint
    at its own position plus the correction ``d``, the foot turned about the ankle's lateral axis (+Y) by the
    smallest angle on a 1° grid up to ``max_angle`` that brings the ankle within ``reach`` of the hip (the
    largest where none does); computed on the frames of ``where`` only (the ankle and angle 0 elsewhere)."""
    grid = np.arange(0.0, max_angle + 1e-9, np.radians(1.0))
    uu, ff = np.nonzero(where)
    n = rm.quat_rotate(quat[uu, ff, ankle], np.array([0.0, 1.0, 0.0]))  # (n, 3)
    r = pos[uu, ff, toe] - pos[uu, ff, ankle]
    toe_target = pos[uu, ff, toe] + d[uu, ff]
    turn = _axis_angle(np.broadcast_to(n[:, None], (len(uu), len(grid), 3)), grid)
    ankle_at = toe_target[:, None] - rm.quat_rotate(turn, np.broadcast_to(r[:, None], turn.shape[:-1] + (3,)))
    within = np.linalg.norm(ankle_at - pos[uu, ff, hip][:, None], axis=-1) <= reach[uu, ff][:, None]
    k = np.where(within.any(-1), within.argmax(-1), len(grid) - 1)
    target = pos[:, :, ankle].copy()
    angle = np.zeros(where.shape)
    target[uu, ff] = ankle_at[np.arange(len(uu)), k]
    angle[uu, ff] = grid[k]
    return target, angle


def _roll_ankle(rot, source_rot, ankle, toe, angle):
    """In place on ``rot``: the ankle turned about its local +Y by ``angle`` [rad] (U, F) (plantarflexion), the
    toe hinge (about -Y) taking the angle back so the toe keeps its world orientation (within the toe's limits,
    or the source's range where wider)."""
    turn = _axis_angle(np.broadcast_to(np.array([0.0, 1.0, 0.0]), angle.shape + (3,)), angle)
    rot[:, :, ankle] = rm.quat_normalize(rm.quat_mul(rot[:, :, ankle], turn))
    axis = skeleton.joint_axes()[toe]
    lo, hi = np.radians(skeleton.SKELETON[toe].limit_deg)
    theta = rm.quat_twist_angle(rot[:, :, toe], axis)
    src = rm.quat_twist_angle(source_rot[:, :, toe], axis)
    new = np.clip(theta + angle, min(src.min(), lo), max(src.max(), hi))
    rot[:, :, toe] = _axis_angle(np.broadcast_to(axis, new.shape + (3,)), new)


def _leg_terms(off, knee, ankle):
    """Constants of the hip-ankle distance at knee hinge angle φ: ``|d|² = e + 2 (A cos φ + B sin φ)``;
    returns (e, A, B), each (U, 1)."""
    ok, oa = off[:, None, knee], off[:, None, ankle]
    a = ok[..., 0] * oa[..., 0] + ok[..., 2] * oa[..., 2]
    b = ok[..., 0] * oa[..., 2] - ok[..., 2] * oa[..., 0]
    e = np.sum(ok * ok, -1) + np.sum(oa * oa, -1) + 2.0 * ok[..., 1] * oa[..., 1]
    return e, a, b


def _reach(rot, off, knee, ankle, extend):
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


def _actor_rising(z, leg_scale, fps, speed):
    """(U, F): the actor's joint height ``z`` (F,) [m], scaled to each body, rising faster than ``speed`` [m/s]."""
    if z.shape[0] < 2 or not np.isfinite(z).all():
        return np.zeros((np.size(leg_scale), z.shape[0]), dtype=bool)
    return np.asarray(leg_scale, dtype=np.float64).reshape(-1, 1) * np.gradient(z)[None] * fps > speed


def _knee_lift(rot, pos, off, idx, sides, targets, ground, reach, s, smooth, span, heel_up=None):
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
    return np.minimum(_smooth(_max_filter(lift, smooth, span), smooth, span),
                      np.where(ground & (needs <= 0.0), slacks, np.inf).min(-1).clip(0.0))


def _reachable_fraction(v, d, reach, closest_approach=True):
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
        normal = np.cross(a, np.where(np.abs(a[..., :1]) < 0.9, _X, np.array([0.0, 1.0, 0.0])))
        q[flip] = np.concatenate([normal[flip] / np.linalg.norm(normal[flip], axis=-1, keepdims=True),
                                  np.zeros((int(flip.sum()), 1))], -1)
    return rm.quat_normalize(q)


def arm_pairs():
    """(arm body, obstacle body) pairs the arm cleanup keeps apart."""
    pairs = []
    chest = skeleton.body_index("spine3")
    for side in ("left", "right"):
        shoulder, elbow, wrist = ARM_BODIES[side]
        for arm in (shoulder, elbow, wrist):
            for name in ARM_OBSTACLES:
                pairs.append((arm, skeleton.body_index(name)))
        pairs += [(elbow, chest), (wrist, chest)]
    return pairs


ARM_CHUNK = 4096
"""Frames (times bodies) whose arm clearance is searched at once: memory stays bounded on long files."""
ARM_BLOCK = 8
"""Grid angles tried at once where the arm is not yet clear."""


def _arm_clear(rot, pos, quat, off, center, axis, half, radius, s, side, forward, uu, ff, angles):
    """Whether the arm of ``side`` turned outward by each of ``angles`` [rad] (K,) clears every obstacle by
    ``arm_clearance``, for the (body, frame) items ``uu``, ``ff`` (n,): (n, K) booleans."""
    shoulder, elbow, wrist = ARM_BODIES[side]
    sign = 1.0 if side == "left" else -1.0
    turn = _axis_angle(forward[uu, ff][:, None], sign * angles[None, :])  # (n, K, 4)
    q_s = rm.quat_mul(turn, quat[uu, ff, shoulder][:, None])
    q_e = rm.quat_mul(q_s, rot[uu, ff, elbow][:, None])
    q_w = rm.quat_mul(q_e, rot[uu, ff, wrist][:, None])
    p_s = np.broadcast_to(pos[uu, ff, shoulder][:, None], q_s.shape[:-1] + (3,))
    p_e = p_s + rm.quat_rotate(q_s, off[uu, elbow][:, None])
    p_w = p_e + rm.quat_rotate(q_e, off[uu, wrist][:, None])
    posed = {shoulder: (p_s, q_s), elbow: (p_e, q_e), wrist: (p_w, q_w)}

    def seg(k, p, q):
        return capsule_segment(p, q, center[uu, k][:, None], axis[uu, k][:, None], half[uu, k][:, None])

    obstacles = {}
    clear = np.ones(q_s.shape[:-1], dtype=bool)
    for arm, obstacle in arm_pairs():
        if arm not in posed:
            continue
        if obstacle not in obstacles:
            obstacles[obstacle] = seg(obstacle, pos[uu, ff, obstacle][:, None], quat[uu, ff, obstacle][:, None])
        a0, a1 = seg(arm, *posed[arm])
        b0, b1 = obstacles[obstacle]
        gap = segment_distance(a0, a1, b0, b1) - radius[uu, arm][:, None] - radius[uu, obstacle][:, None]
        clear &= gap >= s.arm_clearance
    return clear


def _arm_need(rot, pos, quat, off, center, axis, half, radius, s, side, forward, grid):
    """The smallest grid angle [rad] (U, F) that clears the arm of ``side`` (the last where none does):
    the unturned arm is tried first and the grid searched only where it is not clear, in chunks of
    :data:`ARM_CHUNK` items, so time and memory grow linearly with the frames."""
    u, frames = rot.shape[:2]
    uu, ff = np.repeat(np.arange(u), frames), np.tile(np.arange(frames), u)
    need = np.zeros(u * frames)
    args = (rot, pos, quat, off, center, axis, half, radius, s, side, forward)
    for lo in range(0, len(uu), ARM_CHUNK):
        todo = np.arange(lo, min(lo + ARM_CHUNK, len(uu)))
        need[todo] = grid[-1]
        # The grid in blocks (the unturned arm, then 8 angles at a time), each tried only where no smaller
        # angle cleared: the first clear angle, as a search of the whole grid would find it.
        for start in [0, *range(1, len(grid), ARM_BLOCK)]:
            if not len(todo):
                break
            angles = grid[start:1] if start == 0 else grid[start:start + ARM_BLOCK]
            clear = _arm_clear(*args, uu[todo], ff[todo], angles)
            found = clear.any(-1)
            need[todo[found]] = angles[clear[found].argmax(-1)]
            todo = todo[~found]
    return need.reshape(u, frames)


def _arms(rot, pos, quat, off, center, axis, half, radius, s, smooth, loop, period):
    u, frames = rot.shape[:2]
    out = np.zeros((u, frames, 2))
    grid = np.radians(np.arange(0.0, s.arm_max_deg + 0.5, 1.0))
    forward = rm.quat_rotate(rm.heading_quat(quat[:, :, 0]), _X)  # (U, F, 3)

    for j, side in enumerate(("left", "right")):
        shoulder, elbow, wrist = ARM_BODIES[side]
        sign = 1.0 if side == "left" else -1.0
        need = _arm_need(rot, pos, quat, off, center, axis, half, radius, s, side, forward, grid)
        angle = _smooth(_max_filter(need, smooth, period if loop else None), smooth, period if loop else None)
        angle = np.maximum(angle, need)
        out[..., j] = np.degrees(angle)
        turn = _axis_angle(forward, sign * angle)
        collar = skeleton.BODY_PARENTS[shoulder]
        q_new = rm.quat_mul(turn, quat[:, :, shoulder])
        rot[:, :, shoulder] = np.where((angle > 0.0)[..., None],
                                       rm.quat_normalize(rm.quat_mul(rm.quat_conj(quat[:, :, collar]), q_new)),
                                       rot[:, :, shoulder])
    return out
