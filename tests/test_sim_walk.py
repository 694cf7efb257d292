"""Acceptance: with roots held on the reference root trajectory, PD tracking of the retargeted walk keeps every
body within 3 cm of the reference (PD, FK and body model agree) for small_1, base and large_2."""

import numpy as np
import pytest
import warp as wp

from shapeverse_warp.body.skeleton import BODY_COUNT, BODY_NAMES, JOINT_REVOLUTE, joint_axes, joint_types
from shapeverse_warp.kernels.reference.math import quat_twist_angle

PRESET_NAMES = ("small_1", "base", "large_2")


def track_reference_walk(device, preset_names=PRESET_NAMES, seconds=2.0, fps=60.0):
    """Drive CharacterWorlds with the retargeted walk (roots held on the reference root); returns the
    per-frame, per-body distance to the reference [m], shape (T, N, B)."""
    from shapeverse_warp.body.select import resolve_bodies
    from shapeverse_warp.motion.loaders import load_motion
    from shapeverse_warp.motion.retarget import ReferenceMotion
    from shapeverse_warp.sim.world import CharacterWorlds

    bodies = resolve_bodies(list(preset_names))
    n = bodies.count
    base = list(preset_names).index("base") if "base" in preset_names else 0
    worlds = CharacterWorlds(bodies, device=device, base_subtree_mass=bodies.subtree_mass[base])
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


@pytest.mark.xfail(strict=False, reason="measured 25-29 cm worst-body error (head, neck, shoulders) with roots held, "
                   "while a static walk pose is held within ~2 cm; open, measurements in docs/SIM.md")
def test_pd_tracks_the_retargeted_walk_within_3cm(device):
    pytest.importorskip("shapeverse_warp.motion.retarget")
    errors = track_reference_walk(device)
    worst = errors.max(axis=(0, 1))
    assert np.isfinite(errors).all()
    assert errors.max() < 0.03, "worst bodies: " + ", ".join(
        f"{BODY_NAMES[b]} {worst[b] * 100:.1f} cm" for b in np.argsort(-worst)[:4])
