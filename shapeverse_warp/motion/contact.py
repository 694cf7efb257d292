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
   body's rest bend so the leg's joint lines are the source's (:func:`.contact_legs.unbend_knees`); forward
   kinematics.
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

This module holds the settings, the labels and the order of the steps; the rooms it calls hold the rest:
:mod:`~shapeverse_warp.motion.contact_geometry` (forward kinematics, capsules, hysteresis, runs, looped
filters), :mod:`~shapeverse_warp.motion.contact_legs` (steps 1, 3, 6), :mod:`~shapeverse_warp.motion.contact_arms`
(step 7) and :mod:`~shapeverse_warp.motion.contact_report` (:func:`change_report`: what the cleanup changed
per body).

Everything here is NumPy (float64) and runs once; the result is what the device evaluates.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from shapeverse_warp import maths as rm
from shapeverse_warp.body import skeleton
from shapeverse_warp.motion.contact_arms import arms_out_of_body
from shapeverse_warp.motion.contact_geometry import (
    Z_AXIS,
    axis_angle,
    capsule_low,
    drop_short,
    fade_out,
    forward_kinematics,
    hysteresis,
    max_filter,
    middle_cycle,
    point_speed,
    runs_of,
    smooth_series,
    speed_into,
    unroll,
)
from shapeverse_warp.motion.contact_legs import (
    actor_rising,
    fade_loop,
    hold_tail,
    interpolate_gaps,
    knee_lift_rise,
    leg_ik,
    leg_reach,
    level_toe,
    reachable_fraction,
    roll_ankle,
    roll_target,
    unbend_knees,
)
from shapeverse_warp.motion.contact_report import change_report, source_positions, source_stances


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


# --- the cleanup -----------------------------------------------------------------------------------------

def _cycle_map(root, psi, k):
    """Points (..., 3) moved by the cycle map ``k`` times: ``x -> R_z(ψ)(x - p0) + pL`` (ground plane)."""
    p0 = root[:, 0] * np.array([1.0, 1.0, 0.0])
    pl = root[:, -1] * np.array([1.0, 1.0, 0.0])
    step_from, step_to, yaw = (p0, pl, psi) if k > 0 else (pl, p0, -psi)
    rot = axis_angle(Z_AXIS, yaw)

    def apply(x):
        for _ in range(abs(k)):
            x = rm.quat_rotate(rot, x - step_from[:, None]) + step_to[:, None]
        return x

    return apply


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
    rel_u = unroll(rel, loop, period)
    still = rel_u < s.height_still
    if source_rel is not None:
        still &= unroll(source_rel, loop, period) < s.height_on
    ground = hysteresis((rel_u < s.height_on) | (still & (speed3_u < v_on)),
                        (rel_u < s.height_off) | (still & (speed3_u < v_off)))
    exit_speed_u = speed_u if exit_speed_u is None else exit_speed_u
    pinned = hysteresis(ground & (speed_u < v_on), ground & (exit_speed_u < v_off))
    ground, pinned = drop_short(ground, s.min_frames), drop_short(pinned, s.min_frames)
    # Firm: on the ground and either low or still; not a foot leaving it (the hysteresis tail, or a foot
    # rising: a run's pushing foot moves faster than the root-speed-scaled stillness threshold); a foot
    # within snap_full of its floor is not leaving it (a rolling stance foot's height wobbles by mm).
    rise = np.gradient(rel_u, axis=-1) * fps if rel_u.shape[-1] > 1 else np.zeros(rel_u.shape)
    rising = (rise > s.rise_speed) & (rel_u > s.snap_full)
    firm = ground & ((rel_u < s.height_on) | (speed3_u < v_on)) & ~rising
    return middle_cycle(ground, loop, period), middle_cycle(pinned, loop, period), middle_cycle(firm, loop, period)


def _unroll_points(x, root, psi, loop, period):
    """Positions (U, F, 3) over three cycles (the neighbours through the cycle map) for loops."""
    if not loop:
        return x
    body = x[:, :period]
    return np.concatenate([_cycle_map(root, psi, -1)(body), body, _cycle_map(root, psi, 1)(body)], axis=1)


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
    unbend_knees(rot, off)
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
        source_pos, _ = source_positions(clip)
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
                rel, point_speed(toe, fps), point_speed(toe, fps, 3), root_speed, loop, period, s, fps,
                None if source_rel is None else source_rel[..., j],
                speed_into(toe, fps) if s.pin_exit_backward else None)
        return ground, pinned, firm

    # 2. + 4. Contact labels, and toes levelled while on the ground; labelled again on the levelled feet
    # (a toe that pointed down at push-off no longer sets the foot's lowest height).
    for _ in range(2):
        ground, pinned, firm = labels()
        weights = np.stack([fade_loop(ground[..., j, None].astype(np.float64), ground[..., j], blend, loop,
                                       period)[..., 0] for j in range(2)], axis=-1)
        for j, side in enumerate(sides):
            level_toe(rot, source_rot, quat, idx[side]["ankle"], idx[side]["toe"], weights[..., j])
        pos, quat = forward_kinematics(off, root, rot)

    # 3. Root height per frame: the lowest foot that is firmly on the ground (within height_on of its floor,
    # not the hysteresis tail of a foot leaving it) touches z = 0; frames without one (flight, a swing with
    # no stance foot) interpolate the correction between their neighbours, so a jump keeps its own height.
    lows = np.stack([foot_low(side) for side in sides], axis=-1)
    masked = np.where(firm, lows, np.inf).min(axis=-1)
    root[..., 2] += smooth_series(interpolate_gaps(-masked, np.isfinite(masked), loop, period), smooth, span)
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
        d[..., 2:] = fade_loop(np.where(ground[..., j], snap, 0.0)[..., None], ground[..., j], blend, loop, period)
        # A planted foot (pinned and firm: still, not rising) is brought down from up to snap_pinned_full
        # (fading out at snap_pinned_end); the correction of its last planted frame fades out over blend_s
        # as it leaves the ground (the foot rises from where the actor's did, no step).
        snap_pinned = np.where(low <= s.snap_pinned_full, -low, -np.maximum(s.snap_pinned_end - low, 0.0) * ramp_pinned)
        pull = planted[..., j] if source_rel is None else planted[..., j] & (source_rel[..., j] < s.height_on)
        held, held_mask = np.where(pull, snap_pinned, 0.0), pull
        if s.hold_leaving:
            held, held_mask = hold_tail(held, held_mask, ground[..., j], loop, period)
        d_planted = fade_loop(held[..., None], held_mask, blend, loop, period)
        if s.pull_planted:
            d[..., 2:] = np.minimum(d[..., 2:], d_planted)
        d[..., 2] = np.maximum(d[..., 2], -low)  # never below the ground
        ext = _unroll_points(pos[:, :, toe], root, psi, loop, period)
        # A foot that moves faster than a stance foot (swinging in, or landing) keeps clear of the ground.
        fast = middle_cycle(point_speed(ext, fps) > v_off, loop, period) & ~pinned[..., j]
        d[..., 2] = np.where(fast, np.maximum(d[..., 2], s.swing_clearance - low), d[..., 2])
        mask = unroll(pinned[..., j], loop, period)
        pin_d = np.zeros(ext.shape[:2] + (2,))
        for i in range(u):
            for a, b in runs_of(mask[i]):
                pin_d[i, a:b] = ext[i, a:b, :2].mean(axis=0) - ext[i, a:b, :2]
        d[..., :2] = middle_cycle(fade_out(pin_d, mask, blend), loop, period)
        if psi != 0.0:  # the wrap frame is the next cycle's first: its offset turned by the cycle yaw
            d[:, -1] = rm.quat_rotate(axis_angle(Z_AXIS, psi), d[:, -1])
        targets.append((pos[:, :, ankle] + d, (np.abs(d).max(axis=-1) > 0.0) | (weights[..., j] > 0.0)))

    # Reach: a leg may extend its knee by at most knee_extend_deg beyond the source's angle to reach its
    # target, within the knee's limits. Where the foot carrying the body (the lowest firm foot) is out of
    # that reach, the pelvis comes down instead; an out-of-reach target of the other foot is raised to what
    # its leg reaches (it stays a little above the ground rather than straightening).
    lows = np.stack([foot_low(side) for side in sides], axis=-1)
    carrying = np.where(firm, lows, np.inf).argmin(axis=-1)
    carried = firm.any(axis=-1)
    reach = [leg_reach(rot, off, idx[side]["knee"], idx[side]["ankle"], np.radians(s.knee_extend_deg))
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
        actor = source_positions(clip)[0]
        for j, side in enumerate(sides):
            heel = body_low(idx[side]["ankle"]) - body_low(idx[side]["toe"])
            rising = actor_rising(actor[:, idx[side]["ankle"], 2], leg_scale, fps, s.heel_rise_speed)
            heel_up.append(ground[..., j] & (heel > -s.roll_flat))
            rolling.append(ground[..., j] & (heel > 0.0) & rising)
    lift = (knee_lift_rise(rot, pos, off, idx, sides, targets, ground, reach, s, smooth, span, heel_up)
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
        drop = np.maximum(smooth_series(max_filter(drop, smooth, span), smooth, span), drop)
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
                new_target, rolls[j] = roll_target(pos, quat, idx[side]["hip"], ankle, toe, d, reach[j], candidate,
                                                    np.radians(s.roll_toe_max_deg))
                d = np.where(candidate[..., None], new_target - pos[:, :, ankle], d)
        frac = reachable_fraction(v, d, reach[j], s.reach_closest)
        moved = (drop > 0.0) | (lift is not None and lift > 0.0)
        targets[j] = (pos[:, :, idx[side]["ankle"]] + frac[..., None] * d,
                      active | moved if s.hold_swing_feet else active)

    # 6. Leg IK.
    for (target, active), side in zip(targets, sides):
        leg_ik(rot, pos, quat, off, idx[side]["hip"], idx[side]["knee"], idx[side]["ankle"], target, active)
    pos, quat = forward_kinematics(off, root, rot)
    if s.roll_toe:
        for j, side in enumerate(sides):
            if np.any(rolls[j] > 0.0):
                roll_ankle(rot, source_rot, idx[side]["ankle"], idx[side]["toe"], rolls[j])
        pos, quat = forward_kinematics(off, root, rot)

    # 7. Arms.
    shoulder_deg = arms_out_of_body(rot, pos, quat, off, center, axis, half, radius, s, smooth, loop, period)
    source_pos, source_kind = source_positions(clip)
    report = [change_report(source_rot[i], source_root[i], rot[i], root[i], off[i], center[i], axis[i], half[i],
                            radius[i], ground[i], fps, source_pos=source_pos, source_kind=source_kind,
                            leg_scale=float(np.asarray(leg_scale)[i])) for i in range(u)]
    return CleanReference(root, rot, ground, pinned, shoulder_deg, report)
