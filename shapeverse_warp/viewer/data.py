"""What the browser viewer and the animated preview play: every capsule's pose at every frame, read from a
USD stage written by :func:`shapeverse_warp.io.usd.write_usd` (or taken from a :class:`Rollout`).

A *run* is a train or evaluate output directory: its stage is ``rollout.usdc`` (or the only ``.usd*`` file)
in the directory itself or in its ``evaluation/`` folder (:func:`shapeverse_warp.io.usd_read.find_stage`). Body
frames are recovered from the capsule frames with the local frame stored on each capsule (docs/USD.md):
``R_body = R_capsule R_local^-1``, ``p_body = p_capsule - R_body capsule_center``, and :func:`body_rollout`
rebuilds a :class:`Rollout` from them so the analysis package (gait cycles, knee flexion) runs on a stage as
it runs on a live rollout.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from shapeverse_warp.body.skeleton import BODY_COUNT, BODY_PARENTS
from shapeverse_warp.colors import body_colors
from shapeverse_warp.errors import ExportError
from shapeverse_warp.io.rollout import FrameCounts, Rollout
from shapeverse_warp.io.usd import capsule_local_frames, capsule_world_frames
from shapeverse_warp.io.usd_read import read_stage_poses
from shapeverse_warp.maths import quat_conj, quat_mul, quat_rotate

_AXES = ("X", "Y", "Z")


@dataclass
class ViewerData(FrameCounts):
    """N characters over T frames as capsules in the simulated world, with what the viewer shows of them.

    Attributes:
        source: the stage (or "rollout" when built from a :class:`Rollout`).
        fps: frame rate [Hz].
        names: display name per character, length N.
        prim_names: valid, unique scene names per character, length N.
        metadata: per character: ``height_m``, ``mass_kg``, ``bmi``, ``theta``, ``gender``, ``clip``.
        display_offset: display translation of each character [m], shape (N, 3) (the stage's +Y spacing).
        capsule_radius: capsule radius [m], shape (N, B).
        capsule_height: length of the cylindrical part [m] (USD ``height``), shape (N, B).
        capsule_axis: USD axis token ("X", "Y" or "Z") of each capsule in its own frame, N lists of B.
        capsule_center: capsule centre in the body frame [m], shape (N, B, 3).
        capsule_local_quat: capsule frame in the body frame, x, y, z, w, shape (N, B, 4).
        body_mass: mass of each body [kg], shape (N, B).
        capsule_pos: capsule centre in the simulated world [m], shape (T, N, B, 3).
        capsule_quat: capsule frame orientation in the world, x, y, z, w, shape (T, N, B, 4).
        ghost_pos, ghost_quat: the same for the reference ghosts, or None.
        termination_frame: first frame flagged terminated per character, -1 for none, shape (N,).
        done_recorded: whether the source had termination flags.
        reward_terms: per-frame reward terms, name -> array (T, N).
    """

    source: str
    fps: float
    names: list[str]
    prim_names: list[str]
    metadata: list[dict]
    display_offset: np.ndarray
    capsule_radius: np.ndarray
    capsule_height: np.ndarray
    capsule_axis: list[list[str]]
    capsule_center: np.ndarray
    capsule_local_quat: np.ndarray
    body_mass: np.ndarray
    capsule_pos: np.ndarray
    capsule_quat: np.ndarray
    ghost_pos: np.ndarray | None = None
    ghost_quat: np.ndarray | None = None
    termination_frame: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    done_recorded: bool = False
    reward_terms: dict = field(default_factory=dict)
    _counts_from = "capsule_pos"

    @property
    def colors(self) -> list[tuple[float, float, float]]:
        """Display colour per character: its body name's (:func:`shapeverse_warp.colors.body_color`, the
        stage's and the preview's), RGB in [0, 1]."""
        return body_colors(self.names)

    def capsule_endpoints(self, frames=None, ghost: bool = False) -> np.ndarray:
        """Ends of each capsule's cylindrical part in the simulated world [m], shape (F, N, B, 2, 3)."""
        pos = self.ghost_pos if ghost else self.capsule_pos
        quat = self.ghost_quat if ghost else self.capsule_quat
        frames = np.arange(self.frame_count) if frames is None else np.asarray(frames, np.int64)
        axis = np.array([[_axis_vector(t) for t in row] for row in self.capsule_axis])  # (N, B, 3)
        half = quat_rotate(quat[frames], axis) * (0.5 * self.capsule_height)[..., None]
        center = pos[frames]
        return np.stack((center - half, center + half), axis=-2)

    def body_frames(self, ghost: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """Body frame positions [m] (T, N, B, 3) and orientations x, y, z, w (T, N, B, 4) in the world."""
        pos = self.ghost_pos if ghost else self.capsule_pos
        quat = self.ghost_quat if ghost else self.capsule_quat
        body_quat = quat_mul(quat, quat_conj(self.capsule_local_quat))
        body_pos = pos - quat_rotate(body_quat, self.capsule_center)
        return body_pos, body_quat


def _axis_vector(token: str) -> np.ndarray:
    v = np.zeros(3)
    v[_AXES.index(token)] = 1.0
    return v


def load_stage(path) -> ViewerData:
    """Read every frame of a stage written by ``write_usd`` (``path``: a stage or a run directory), through
    :func:`shapeverse_warp.io.usd_read.read_stage_poses`; quaternions normalized.

    Raises:
        ExportError: naming the file and what is missing or wrong (no characters, a capsule without its
            samples or attributes, non-finite values, an unreadable file).
    """
    fields = read_stage_poses(path)
    fields["capsule_quat"] = _normalized(fields["capsule_quat"])
    if fields["ghost_quat"] is not None:
        fields["ghost_quat"] = _normalized(fields["ghost_quat"])
    return ViewerData(**fields)


def _normalized(quat: np.ndarray) -> np.ndarray:
    norm = np.linalg.norm(quat, axis=-1, keepdims=True)
    return quat / np.where(norm > 0, norm, 1.0)


def from_rollout(rollout: Rollout, character_spacing_m: float = 1.5, names=None) -> ViewerData:
    """The same data taken from a :class:`Rollout` (as ``write_usd`` would write it, without the file)."""
    from shapeverse_warp.io.usd import sanitize_prim_names

    bodies = rollout.bodies
    tokens, local_quat = capsule_local_frames(bodies.capsule_axis)
    pos, quat = capsule_world_frames(rollout.body_pos, rollout.body_quat, bodies.capsule_center, local_quat)
    ghost_pos = ghost_quat = None
    if rollout.reference_pos is not None and rollout.reference_quat is not None:
        ghost_pos, ghost_quat = capsule_world_frames(
            rollout.reference_pos, rollout.reference_quat, bodies.capsule_center, local_quat)
    names = [str(n) for n in (names if names is not None else bodies.names)]
    height = bodies.height()
    mass = bodies.total_mass
    n = rollout.character_count
    return ViewerData(
        source="rollout",
        fps=float(rollout.fps),
        names=names,
        prim_names=sanitize_prim_names(names),
        metadata=[{"height_m": float(height[i]), "mass_kg": float(mass[i]),
                   "bmi": float(mass[i] / height[i] ** 2), "theta": float(np.asarray(rollout.theta)[i]),
                   "gender": str(bodies.gender[i]) if i < len(bodies.gender) else "",
                   "clip": str(rollout.clip_name)} for i in range(n)],
        display_offset=np.stack([(0.0, i * float(character_spacing_m), 0.0) for i in range(n)]),
        capsule_radius=np.asarray(bodies.capsule_radius, np.float64),
        capsule_height=2.0 * np.asarray(bodies.capsule_half_length, np.float64),
        capsule_axis=tokens,
        capsule_center=np.asarray(bodies.capsule_center, np.float64),
        capsule_local_quat=local_quat,
        body_mass=np.asarray(bodies.mass, np.float64),
        capsule_pos=pos,
        capsule_quat=quat,
        ghost_pos=ghost_pos,
        ghost_quat=ghost_quat,
        termination_frame=rollout.termination_frames(),
        done_recorded=rollout.done is not None,
        reward_terms={k: np.asarray(v, np.float64) for k, v in rollout.reward_terms.items()},
    )


# ------------------------------------------------------------------------------------------ for analysis


def body_rollout(data: ViewerData, ghost: bool = False) -> Rollout:
    """A :class:`Rollout` of the characters (or of their reference ghosts) rebuilt from the capsule frames.

    The :class:`BodyBatch` is rebuilt from what the stage stores: capsule radius, half-length, centre and
    axis in the body frame, body masses (COM = capsule centre, as for the project's capsule bodies), and the
    joint offsets, which are constant in the parent frame (``p_b = p_parent + R_parent joint_offset_b``) and
    are read at frame 0; the root's offset is the standing pelvis height, by its definition: the pelvis
    height at which the rest pose's lowest capsule point touches z = 0. Inertia is not stored in a stage
    and is NaN (nothing the gait analysis reads). ``done`` is rebuilt from the termination frames (a ghost
    never terminates).
    """
    from shapeverse_warp.body.character import BodyBatch

    if ghost and data.ghost_pos is None:
        raise ExportError(f"{data.source}: no reference ghosts")
    body_pos, body_quat = data.body_frames(ghost=ghost)
    n = data.character_count
    axis = quat_rotate(data.capsule_local_quat,
                       np.array([[_axis_vector(t) for t in row] for row in data.capsule_axis]))
    offset = np.zeros((n, BODY_COUNT, 3))
    p0, q0 = body_pos[0], body_quat[0]
    for b in range(1, BODY_COUNT):
        p = BODY_PARENTS[b]
        offset[:, b] = quat_rotate(quat_conj(q0[:, p]), p0[:, b] - p0[:, p])
    bodies = BodyBatch(
        betas=np.zeros((n, 0), np.float32),
        gender=[m.get("gender", "") or "neutral" for m in data.metadata],
        joint_offset=offset,
        capsule_center=data.capsule_center.copy(),
        capsule_axis=axis,
        capsule_half_length=0.5 * data.capsule_height,
        capsule_radius=data.capsule_radius.copy(),
        mass=data.body_mass.copy(),
        com=data.capsule_center.copy(),
        inertia=np.full((n, BODY_COUNT, 3, 3), np.nan),
        names=list(data.names),
    )
    lowest, _ = bodies._capsule_z_extent()  # rest pose with the pelvis joint at the origin
    bodies.joint_offset[:, 0, 2] = -lowest
    done = None
    if data.done_recorded and not ghost:
        frames = np.arange(data.frame_count)[:, None]
        done = (data.termination_frame[None] >= 0) & (frames >= data.termination_frame[None])
    return Rollout(fps=data.fps, bodies=bodies, body_pos=body_pos, body_quat=body_quat,
                   clip_name=(data.metadata[0].get("clip") or "walk") if data.metadata else "walk",
                   theta=np.array([m["theta"] for m in data.metadata], np.float32), done=done)
