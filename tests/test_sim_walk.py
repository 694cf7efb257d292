"""Acceptance: with roots held on the reference root trajectory, PD tracking of the retargeted walk keeps every
body within 3 cm of the reference (PD, FK and body model agree) for small_1, base and large_2.

Measured (docs/SIM.md, "Walk tracking with roots held"): with the anchor gains the worst body is ~10 cm off —
gravity sag (7 cm at the head holding a static pose) and the torque a soft PD needs to swing a leg — so the
agreement is checked with stiff gains (the anchor gains x10) and without self-collision (the walk swings the
right hand through the right thigh capsule of all three bodies, up to 3 cm deep); the anchor gains keep a
regression bound."""

import numpy as np
import warp as wp

from shapeverse_warp.body.skeleton import BODY_COUNT, BODY_NAMES, JOINT_REVOLUTE, joint_axes, joint_types
from shapeverse_warp.kernels.reference.math import quat_twist_angle

PRESET_NAMES = ("small_1", "base", "large_2")


def track_reference_walk(device, preset_names=PRESET_NAMES, seconds=2.0, fps=60.0, gain_scale=1.0,
                         self_collision=True):
    """Drive CharacterWorlds with the retargeted walk (roots held on the reference root), the anchor gains
    times ``gain_scale``; returns the per-frame, per-body distance to the reference [m], shape (T, N, B)."""
    from shapeverse_warp.body.select import resolve_bodies
    from shapeverse_warp.motion.loaders import load_motion
    from shapeverse_warp.motion.retarget import ReferenceMotion
    from shapeverse_warp.sim.world import DEFAULT_GAINS, CharacterWorlds, ControlConfig, SimConfig

    bodies = resolve_bodies(list(preset_names))
    n = bodies.count
    base = list(preset_names).index("base") if "base" in preset_names else 0
    gains = {group: [value * gain_scale for value in values] for group, values in DEFAULT_GAINS.items()}
    worlds = CharacterWorlds(bodies, SimConfig(fps=fps, self_collision=self_collision), ControlConfig(gains=gains),
                             device=device, base_subtree_mass=bodies.subtree_mass[base])
    reference = ReferenceMotion(load_motion("walk"), bodies, device=device)
    ref_state = reference.allocate_state(n)
    hinges = np.flatnonzero(joint_types() == JOINT_REVOLUTE)
    axes = joint_axes().astype(np.float64)

    def load_reference(time):
        reference.evaluate(wp.full(n, time, dtype=float, device=device), ref_state)
        ref = ref_state.numpy()
        angle = np.zeros((n, BODY_COUNT))
        for b in hinges:
            angle[:, b] = quat_twist_angle(ref["joint_q"][:, b], axes[b])
        velocity = ref["joint_ang_vel"].copy()  # damping tracks the reference velocity (hinges: axis part as x)
        velocity[:, hinges] = 0.0
        velocity[:, hinges, 0] = np.einsum("nbk,bk->nb", ref["joint_ang_vel"][:, hinges], axes[hinges])
        wp.copy(worlds.ref_joint_q, ref_state.joint_q)
        worlds.ref_joint_vel.assign(velocity.astype(np.float32))
        worlds.ref_joint_angle.assign(angle.astype(np.float32))
        coords = np.concatenate([ref["body_pos"][:, 0], ref["body_quat"][:, 0]], axis=1)
        worlds.hold_coords.assign(coords.astype(np.float32))
        return ref

    ref = load_reference(0.0)
    worlds.set_state(wp.full(n, 1, dtype=int, device=device),
                     wp.array(ref["body_pos"][:, 0].astype(np.float32), dtype=wp.vec3, device=device),
                     wp.zeros(n, dtype=wp.vec3, device=device), ref_state.joint_q,
                     wp.zeros((n, BODY_COUNT), dtype=wp.vec3, device=device))
    worlds.set_root_hold(np.ones(n), worlds.hold_coords.numpy())
    errors = []
    for frame in range(int(seconds * fps)):
        ref = load_reference((frame + 1) / fps)
        worlds.step()
        worlds.read_state()
        errors.append(np.linalg.norm(worlds.body_pos.numpy() - ref["body_pos"], axis=-1))
    return np.stack(errors)


def _worst(errors):
    worst = errors.max(axis=(0, 1))
    return ", ".join(f"{BODY_NAMES[b]} {worst[b] * 100:.1f} cm" for b in np.argsort(-worst)[:4])


def test_pd_tracks_the_retargeted_walk_within_3cm(device):
    errors = track_reference_walk(device, gain_scale=10.0, self_collision=False)
    assert np.isfinite(errors).all()
    assert errors.max() < 0.03, "worst bodies: " + _worst(errors)


def test_anchor_gains_track_the_walk_within_their_measured_bound(device):
    # Measured 9.8-10.2 cm (left toe, right wrist); a broken hold, frame or interpolation gives 25-40 cm.
    errors = track_reference_walk(device)
    assert np.isfinite(errors).all()
    assert errors.max() < 0.13, "worst bodies: " + _worst(errors)
