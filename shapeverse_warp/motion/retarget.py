"""`ReferenceMotion`: a clip retargeted to a batch of bodies, evaluated on the device for every env.

Usage::

    ref = ReferenceMotion(load_motion("walk"), bodies, device="cuda:0")
    state = ref.allocate_state(env_count)
    ref.evaluate(times, state)        # times: wp.array(dtype=float), shape (env_count,), seconds

``evaluate`` only launches a kernel (no host synchronisation, no allocation), so it can be captured in a
CUDA graph. Env ``e`` uses body ``e % bodies.count``.

Ground contact (``ground_contact``: ``"auto"``, ``"on"``, ``"off"``): with it on, every distinct body gets its
own clip table from :func:`shapeverse_warp.motion.contact.clean_reference` (stance feet on the ground and
pinned, toes levelled, arms out of the body), computed once here on the host; the device then samples that
table instead of the shared clip, at the same cost per step. ``"auto"`` is on for motion files and the
embedded run and off for the embedded walk, which the shipped policy was trained on (docs/MOTION.md).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import warp as wp

from shapeverse_warp import maths
from shapeverse_warp.body import skeleton
from shapeverse_warp.body.character import BodyBatch
from shapeverse_warp.kernels import retarget as kr
from shapeverse_warp.motion.clip import MotionClip

GROUND_CONTACT_MODES = ("auto", "on", "off")
AUTO_OFF_EMBEDDED = ("walk", "walk_mocap")
"""Embedded clips that ``ground_contact: auto`` leaves as they are (the shipped policy tracks the walk)."""
AS_TRAINED_EMBEDDED = ("run",)
"""Embedded clips that ``ground_contact: auto`` cleans with :meth:`ContactSettings.as_trained`, the rules the
shipped ``walk_run`` policy learned them with (``on`` applies the current rules)."""

def leg_length(joint_offset: np.ndarray) -> np.ndarray:
    """Thigh + shank length [m] per body (mean of both sides), from joint offsets (N, B, 3) -> (N,)."""
    total = 0.0
    for side in ("left", "right"):
        for part in ("knee", "ankle"):
            total = total + np.linalg.norm(joint_offset[:, skeleton.body_index(f"{side}_{part}")], axis=-1)
    return total / 2.0


@dataclass
class ReferenceState:
    """Reference state of every env (struct of Warp arrays, preallocated; N envs, B = 22 bodies).

    Attributes:
        body_pos: world position of each body frame (its joint) [m], shape (N, B), vec3.
        body_quat: world orientation of each body (x, y, z, w), shape (N, B), quat.
        body_lin_vel: world linear velocity of each body frame origin [m/s], shape (N, B), vec3.
        body_ang_vel: world angular velocity of each body [rad/s], shape (N, B), vec3.
        joint_q: local joint rotation relative to the T-pose (x, y, z, w), shape (N, B), quat; body 0 holds
            the root's world rotation.
        joint_ang_vel: local joint angular velocity in the parent frame [rad/s], shape (N, B), vec3; body 0
            holds the root's world angular velocity.

    The whole-body COM and the end-effector positions are not part of it: the reward computes both from
    ``body_pos`` / ``body_quat`` (the host helpers add ``com``).
    """

    body_pos: wp.array
    body_quat: wp.array
    body_lin_vel: wp.array
    body_ang_vel: wp.array
    joint_q: wp.array
    joint_ang_vel: wp.array

    @classmethod
    def allocate(cls, env_count: int, device=None) -> ReferenceState:
        """Arrays for ``env_count`` envs on ``device`` (contents undefined until evaluated)."""
        shape = (env_count, skeleton.BODY_COUNT)
        return cls(
            body_pos=wp.empty(shape, dtype=wp.vec3, device=device),
            body_quat=wp.empty(shape, dtype=wp.quat, device=device),
            body_lin_vel=wp.empty(shape, dtype=wp.vec3, device=device),
            body_ang_vel=wp.empty(shape, dtype=wp.vec3, device=device),
            joint_q=wp.empty(shape, dtype=wp.quat, device=device),
            joint_ang_vel=wp.empty(shape, dtype=wp.vec3, device=device),
        )

    @property
    def env_count(self) -> int:
        return self.body_pos.shape[0]

    def numpy(self) -> dict[str, np.ndarray]:
        """Host copies of every field (synchronises)."""
        return {name: getattr(self, name).numpy() for name in self.__dataclass_fields__}


class ReferenceMotion:
    """A clip retargeted to a batch of bodies, on one device.

    Args:
        clip: the motion on the canonical skeleton.
        bodies: the characters; env ``e`` uses body ``e % bodies.count``.
        device: Warp device (default: the current one).
        joint_types: joint type per body (B,) used to project the clip onto the hinges (default: the
            skeleton's); pass ``skeleton.joint_types(revolute_as_spherical=True)`` to keep full rotations.
        ground_contact: ``"auto"``, ``"on"`` or ``"off"``; None: the clip's ``metadata["ground_contact"]``
            (set by ``load_motion`` from ``motion.ground_contact``), else ``"auto"``.

    Attributes:
        leg_scale: root-translation scale per body, body leg length / source leg length, shape (Nb,).
        root_height_offset: root lift per body [m], shape (Nb,): the lowest capsule point over the clip
            (root at ``leg_scale * clip.root_pos``) then touches z = 0 (with ground contact on, the tables
            replace it by a height per frame; this stays the constant lift they start from).
        ground_contact: whether the cleanup is applied (the resolved mode).
        contact: the :class:`~shapeverse_warp.motion.contact.CleanReference` of the distinct bodies (None
            when off); ``table_index`` (Nb,) gives each body's row.
    """

    def __init__(self, clip: MotionClip, bodies: BodyBatch, device=None, joint_types=None, ground_contact=None):
        self.device = wp.get_device(device)
        self.clip = clip.close_loop().project_hinges(joint_types)
        self.bodies = bodies
        self.leg_scale = (leg_length(bodies.joint_offset) / clip.source_leg_length).astype(np.float32)
        psi, _, _ = _cycle(self.clip)
        self.cycle_yaw = float(psi)
        d = self.device
        f32 = np.float32
        self._parents = wp.array(skeleton.BODY_PARENTS, dtype=int, device=d)
        self._joint_offset = wp.array(bodies.joint_offset.astype(f32), dtype=wp.vec3, device=d)
        self._leg_scale = wp.array(self.leg_scale, dtype=float, device=d)
        self._clip_joint_rot = wp.array(self.clip.joint_rot[None].astype(f32), dtype=wp.quat, device=d)
        self._clip_root_pos = wp.array(self.clip.root_pos[None].astype(f32), dtype=wp.vec3, device=d)
        self._root_height_offset = wp.zeros(bodies.count, dtype=float, device=d)
        self._compute_root_height_offsets()
        self.root_height_offset = self._root_height_offset.numpy()
        self.ground_contact = resolve_ground_contact(clip, ground_contact)
        self._ground_contact_mode = ground_contact
        self.contact = None
        self.table_index = np.zeros(bodies.count, dtype=np.int32)
        self._root_scale = self._leg_scale
        self._root_lift = self._root_height_offset
        if self.ground_contact:
            self._apply_ground_contact()
        self._table_index = wp.array(self.table_index, dtype=int, device=d)
        self._set_stride_tables()
        self._launch_arrays = self._clip_arrays()

    # --- properties ----------------------------------------------------------------------------------
    @property
    def duration(self) -> float:
        """Length of one clip cycle [s]."""
        return self.clip.duration

    @property
    def fps(self) -> float:
        """Clip frame rate [Hz]."""
        return self.clip.fps

    @property
    def body_count(self) -> int:
        return skeleton.BODY_COUNT

    def allocate_state(self, env_count: int) -> ReferenceState:
        """A :class:`ReferenceState` for ``env_count`` envs on this device."""
        return ReferenceState.allocate(env_count, self.device)

    def _contact_settings(self):
        """The cleanup's rules: :meth:`ContactSettings.as_trained` for an embedded clip of
        :data:`AS_TRAINED_EMBEDDED` under ``auto``, else the current ones."""
        from shapeverse_warp.motion.contact import ContactSettings

        mode = self._ground_contact_mode
        if mode is None:
            mode = self.clip.metadata.get("ground_contact", "auto") if isinstance(self.clip.metadata, dict) else "auto"
        as_trained = (str(mode).lower() == "auto" and self.clip.source_format == "embedded"
                      and self.clip.name in AS_TRAINED_EMBEDDED)
        return ContactSettings.as_trained() if as_trained else ContactSettings()

    def _apply_ground_contact(self):
        """Per-body clip tables from the ground-contact cleanup, one per distinct body (host, once)."""
        from shapeverse_warp.motion.contact import clean_reference

        b = self.bodies
        key = np.concatenate([b.joint_offset.reshape(b.count, -1), b.capsule_center.reshape(b.count, -1),
                              b.capsule_axis.reshape(b.count, -1), b.capsule_half_length, b.capsule_radius,
                              self.leg_scale[:, None], self.root_height_offset[:, None]], axis=1)
        _, first, inverse = np.unique(key, axis=0, return_index=True, return_inverse=True)
        self.table_index = inverse.reshape(-1).astype(np.int32)
        u = first
        self.contact = clean_reference(self.clip, b.joint_offset[u], b.capsule_center[u], b.capsule_axis[u],
                                       b.capsule_half_length[u], b.capsule_radius[u], self.leg_scale[u],
                                       self.root_height_offset[u], self.cycle_yaw, self._contact_settings())
        d = self.device
        f32 = np.float32
        # Tables hold world roots: scale 1, no lift.
        self._clip_joint_rot = wp.array(self.contact.joint_rot.astype(f32), dtype=wp.quat, device=d)
        self._clip_root_pos = wp.array(self.contact.root_pos.astype(f32), dtype=wp.vec3, device=d)
        self._root_scale = wp.array(np.ones(b.count, dtype=f32), dtype=float, device=d)
        self._root_lift = wp.zeros(b.count, dtype=float, device=d)

    def contact_report(self, body: int = 0) -> dict | None:
        """What the ground-contact cleanup changed on body ``body`` (per joint max / mean change from the
        source [deg], pelvis height change, feet heights and sliding on ground frames;
        :func:`~shapeverse_warp.motion.contact_report.change_report`), None when the cleanup is off."""
        if self.contact is None:
            return None
        if not 0 <= body < self.bodies.count:
            raise IndexError(f"body {body} out of range for {self.bodies.count} bodies")
        return self.contact.report[int(self.table_index[body])]

    # --- launches ------------------------------------------------------------------------------------
    def _compute_root_height_offsets(self):
        b = self.bodies
        d = self.device
        f32 = np.float32
        shape = (b.count, skeleton.BODY_COUNT)
        wp.launch(
            kr.root_height_offset_kernel,
            dim=b.count,
            inputs=[
                self._parents,
                self._joint_offset,
                wp.array(b.capsule_center.astype(f32), dtype=wp.vec3, device=d),
                wp.array(b.capsule_axis.astype(f32), dtype=wp.vec3, device=d),
                wp.array(b.capsule_half_length.astype(f32), dtype=float, device=d),
                wp.array(b.capsule_radius.astype(f32), dtype=float, device=d),
                self._leg_scale,
                self._clip_joint_rot[0],
                self._clip_root_pos[0],
            ],
            outputs=[
                wp.empty(shape, dtype=wp.vec3, device=d),
                wp.empty(shape, dtype=wp.quat, device=d),
                self._root_height_offset,
            ],
            device=d,
        )

    def evaluate(self, times: wp.array, out: ReferenceState, env_mask: wp.array | None = None) -> None:
        """Reference state of every env at its clip time.

        Args:
            times: clip time per env [s], ``wp.array(dtype=float)`` of shape (env_count,) on this device.
                Looping clips wrap (root drift accumulates); others clamp to [0, duration].
            out: preallocated state with ``env_count`` rows, written in place.
            env_mask: optional ``wp.array(dtype=int)`` (env_count,): only envs with a nonzero entry are
                evaluated, the others keep their rows of ``out`` (the env's post-reset refresh passes its
                reset mask). None: every env.
        """
        launch_evaluate(self._launch_arrays, times, out, None, env_mask)

    def _set_stride_tables(self):
        """Each table's stride pivots (T, B) and mean ground velocity (T,) (:mod:`~shapeverse_warp.motion.stride`;
        read by the kernel only under the stride pace)."""
        from shapeverse_warp.motion.stride import stride_pivots, stride_velocities

        d = self.device
        self._stride_pivot = wp.array(stride_pivots(self._clip_joint_rot.numpy(), self.clip.loop).astype(np.float32),
                                      dtype=wp.quat, device=d)
        self._stride_velocity = wp.array(stride_velocities(self._clip_root_pos.numpy(), self.clip.fps)
                                         .astype(np.float32), dtype=wp.vec3, device=d)
        self._stride_lift = wp.zeros((1, 1, 1, 1), dtype=float, device=d)  # set by set_stride_lift

    def set_stride_lift(self) -> np.ndarray:
        """Root lift [m] of every body at every clip frame and stride of the lift grid, (Nb, F, G): the lowest
        capsule point at full stride minus at stride s (the legs straighten as the stride shortens; raised by
        it, the paced reference keeps its lowest point where the clip has it). Grid: ``STRIDE_LIFT_START + k
        STRIDE_LIFT_STEP`` (kernels/retarget.py), s = 0.7 … 1.2, the kernel interpolating between. Stored for
        the kernel (the stride pace); returns it."""
        b = self.bodies
        d = self.device
        f32 = np.float32
        n = b.count
        grid = np.round(kr.STRIDE_LIFT_START + kr.STRIDE_LIFT_STEP * np.arange(6), 6)
        geometry = [wp.array(x.astype(f32), dtype=dtype, device=d) for x, dtype in (
            (b.capsule_center, wp.vec3), (b.capsule_axis, wp.vec3), (b.capsule_half_length, float),
            (b.capsule_radius, float))]
        self._stride_lift = wp.zeros((1, 1, 1, 1), dtype=float, device=d)
        arrays = self._clip_arrays()
        state = ReferenceState.allocate(n, d)  # one frame of every body at a time (env i: body i)
        low = wp.zeros(n, dtype=float, device=d)
        frames = self.clip.frame_count
        lowest = np.zeros((n, frames, len(grid)))
        for f in range(frames):
            t = f / self.clip.fps
            for k, stride in enumerate(grid):
                launch_evaluate(arrays, wp.full(n, t, dtype=float, device=d), state, None, None,
                                wp.full(n, float(stride), dtype=float, device=d),
                                wp.full(n, float(stride) * t, dtype=float, device=d))
                wp.launch(kr.lowest_point_kernel, dim=n, inputs=[*geometry, state.body_pos, state.body_quat],
                          outputs=[low], device=d)
                lowest[:, f, k] = low.numpy()
        full = lowest[:, :, [int(np.argmin(np.abs(grid - 1.0)))]]
        lift = full - lowest
        self._stride_lift = wp.array(lift[None].astype(f32), dtype=float, device=d)
        self._launch_arrays = self._clip_arrays()
        return lift

    def _clip_arrays(self) -> ClipArrays:
        """The kernel's clip arrays for this clip alone (a motion library of one)."""
        d = self.device
        n = self._joint_offset.shape[0]
        return ClipArrays(
            parents=self._parents,
            joint_offset=self._joint_offset,
            fps=wp.array([self.clip.fps], dtype=float, device=d),
            frames=wp.array([self.clip.frame_count], dtype=int, device=d),
            loop=wp.array([int(self.clip.loop)], dtype=int, device=d),
            cycle_yaw=wp.array([self.cycle_yaw], dtype=float, device=d),
            root_scale=self._root_scale.reshape((1, n)),
            root_lift=self._root_lift.reshape((1, n)),
            table_index=self._table_index.reshape((1, n)),
            joint_rot=self._clip_joint_rot,
            root_pos=self._clip_root_pos,
            stride_pivot=self._stride_pivot,
            stride_velocity=self._stride_velocity,
            stride_lift=self._stride_lift,
        )

    # --- host helpers --------------------------------------------------------------------------------
    def evaluate_times(self, times, body: int = 0) -> dict[str, np.ndarray]:
        """Reference state of one body at host ``times`` [s] (S,): dict of NumPy arrays with a leading S axis,
        the :class:`ReferenceState` fields plus ``com`` (S, 3), the whole-body centre of mass [m]
        (``Σ m_b (p_b + R_b com_b) / Σ m_b``).

        For analysis and the CLI (allocates and synchronises).
        """
        times = np.atleast_1d(np.asarray(times, dtype=np.float32))
        if not 0 <= body < self.bodies.count:
            raise IndexError(f"body {body} out of range for {self.bodies.count} bodies")
        sub = ReferenceMotion.__new__(ReferenceMotion)
        sub.__dict__.update(self.__dict__)
        # A single-body view: env e uses body e % 1 = 0, so select that body's arrays.
        sel = slice(body, body + 1)
        sub._joint_offset = self._joint_offset[sel]
        sub._root_scale = self._root_scale[sel]
        sub._root_lift = self._root_lift[sel]
        sub._table_index = self._table_index[sel]
        if self._stride_lift.shape[3] > 1:
            sub._stride_lift = wp.array(self._stride_lift.numpy()[:, sel], dtype=float, device=self.device)
        sub._launch_arrays = sub._clip_arrays()
        state = ReferenceState.allocate(len(times), self.device)
        sub.evaluate(wp.array(times, dtype=float, device=self.device), state)
        out = state.numpy()
        mass = self.bodies.mass[body]
        centers = out["body_pos"] + maths.quat_rotate(out["body_quat"], self.bodies.com[body])
        out["com"] = (mass[:, None] * centers).sum(axis=-2) / mass.sum()
        return out

    def evaluate_clip(self, body: int = 0, fps: float | None = None, cycles: int = 1) -> dict[str, np.ndarray]:
        """Reference state of one body over ``cycles`` clip cycles sampled at ``fps`` (default the clip's).

        Returns the dict of :meth:`evaluate_times` plus ``times`` [s], shape (S,).
        """
        fps = self.clip.fps if fps is None else float(fps)
        count = int(round(self.clip.duration * cycles * fps)) + 1
        times = np.arange(count) / fps
        out = self.evaluate_times(times, body)
        out["times"] = times
        return out


@dataclass
class ClipArrays:
    """What :func:`launch_evaluate` reads: C clips of a motion library (C = 1 for one clip), Nb bodies, T
    tables of F frames (padded to the longest clip), B = 22 bones; Warp arrays on one device.

    Attributes:
        parents: parent bone per bone, shape (B,), int.
        joint_offset: joint offset of each bone in its parent's frame [m], shape (Nb, B), vec3.
        fps: frame rate per clip [Hz], shape (C,); frames: frame count per clip, shape (C,), int;
        loop: 1 for a looping clip, shape (C,), int; cycle_yaw: heading change per cycle [rad], shape (C,).
        root_scale: root-translation scale per clip and body, shape (C, Nb); root_lift: root lift [m],
            shape (C, Nb); table_index: table of each clip and body, shape (C, Nb), int.
        joint_rot: local rotations, shape (T, F, B), quat; root_pos: root positions [m], shape (T, F), vec3.
        stride_pivot: each table's joint pivots of the stride pace, shape (T, B), quat; stride_velocity: each
            table's mean ground velocity [m per clip second], shape (T,), vec3; stride_lift: root lift [m],
            shape (C, Nb, F, G) over the lift's stride grid, or (C, 1, 1, 1) when not set (:mod:`.stride`).
    """

    parents: wp.array
    joint_offset: wp.array
    fps: wp.array
    frames: wp.array
    loop: wp.array
    cycle_yaw: wp.array
    root_scale: wp.array
    root_lift: wp.array
    table_index: wp.array
    joint_rot: wp.array
    root_pos: wp.array
    stride_pivot: wp.array
    stride_velocity: wp.array
    stride_lift: wp.array


def launch_evaluate(arrays: ClipArrays, times: wp.array, out: ReferenceState, env_clip: wp.array | None,
                    env_mask: wp.array | None, stride: wp.array | None = None,
                    progress: wp.array | None = None) -> None:
    """Reference state of every env at its clip time and clip (``env_clip`` None: clip 0); with ``stride``
    (per env) and ``progress`` (per env, clip seconds at full stride) the stride pace (:mod:`.stride`)."""
    if (stride is None) != (progress is None):
        raise ValueError("launch_evaluate: the stride pace needs both stride and progress")
    wp.launch(
        kr.evaluate_reference_kernel,
        dim=times.shape[0],
        inputs=[arrays.parents, arrays.joint_offset, arrays.fps, arrays.frames, arrays.loop, arrays.cycle_yaw,
                arrays.root_scale, arrays.root_lift, arrays.table_index, arrays.joint_rot, arrays.root_pos,
                arrays.stride_pivot, arrays.stride_velocity, arrays.stride_lift, times, env_clip, env_mask, stride,
                progress],
        outputs=[out.body_pos, out.body_quat, out.body_lin_vel, out.body_ang_vel, out.joint_q, out.joint_ang_vel],
        device=times.device,
    )


def resolve_ground_contact(clip: MotionClip, mode=None) -> bool:
    """Whether the ground-contact cleanup applies: ``mode`` (or the clip's ``metadata["ground_contact"]``,
    else ``"auto"``); ``"auto"`` is on except for the embedded clips in :data:`AUTO_OFF_EMBEDDED`."""
    if mode is None:
        mode = clip.metadata.get("ground_contact", "auto") if isinstance(clip.metadata, dict) else "auto"
    if isinstance(mode, bool):
        return mode
    mode = str(mode).lower()
    if mode not in GROUND_CONTACT_MODES:
        raise ValueError(f"ground_contact: expected one of {', '.join(GROUND_CONTACT_MODES)}, got {mode!r}")
    if mode == "auto":
        return not (clip.source_format == "embedded" and clip.name in AUTO_OFF_EMBEDDED)
    return mode == "on"


def _cycle(clip: MotionClip):
    from shapeverse_warp.motion.sampling import cycle_parameters

    return cycle_parameters(clip.root_pos, clip.root_rot, clip.cycle_yaw)
