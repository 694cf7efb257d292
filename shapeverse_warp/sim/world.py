"""Shape-varied characters in Newton: one world per character, same topology, per-world sizes and masses.

This module (with the rest of ``shapeverse_warp/sim``) is the only place that imports newton. It
converts between Newton's generalized coordinates and the package's canonical per-body state.

Build path: one template character is built with ``ModelBuilder``, replicated ``world_count`` times in
one batched pass, finalized, and then every world's sizes, masses, inertias and joint positions are
written into the model arrays in place (``set_bodies``); the solver is told with
``notify_model_changed``. The same call rewrites bodies later (per-episode body resampling) without
rebuilding anything.

Solver: MuJoCo-Warp (``SolverMuJoCo``) on every device. On the CPU it runs on Warp's ``cpu`` device;
MuJoCo C (``use_mujoco_cpu=True``) simulates only world 0 when worlds are separate, so it is offered
only as ``solver="mujoco_c"`` with a single world. Every world sits at the origin (separate worlds do
not collide); display offsets belong to the exporters.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from shapeverse_warp.body.character import BodyBatch
from shapeverse_warp.body.collision import rest_overlap_pairs, self_collision_pairs
from shapeverse_warp.body.skeleton import (
    BODY_COUNT,
    BODY_NAMES,
    BODY_PARENTS,
    JOINT_FREE,
    JOINT_SPHERICAL,
    SKELETON,
    joint_axes,
    joint_limits,
    joint_types,
    subtree_sum,
)
from shapeverse_warp.body.strength import torque_limits
from shapeverse_warp.errors import ConfigError
from shapeverse_warp.kernels import pd as pd_kernels
from shapeverse_warp.kernels import sim_state
from shapeverse_warp.kernels.structs import JointLayout, filled
from shapeverse_warp.maths import quat_z_to
from shapeverse_warp.settings import DEFAULT_GAINS, JOINT_GROUP, ControlConfig, SimConfig
from shapeverse_warp.sim.control import PDControl
from shapeverse_warp.sim.state import CharacterState

__all__ = ["CharacterState", "CharacterWorlds", "ControlConfig", "DEFAULT_GAINS", "HELD_ROOT_ARMATURE", "JOINT_GROUP",
           "PDControl", "SimConfig"]


# Armature of a held root's six DOFs [kg and kg m^2]: ~100x the heaviest body's mass, so a walk's hip torques
# (hundreds of N m) turn the pelvis by ~1e-6 rad in a substep before the hold re-centres it.
HELD_ROOT_ARMATURE = 1.0e4

CAPACITY = {"all": (192, 768), "limbs": (64, 128)}
"""Default (nconmax, njmax) per world by self-collision pair set. The broadphase needs a slot per candidate
pair, so the capacity follows the pairs checked. Measured on the CPU (10 worlds of the presets, 4 s): walking,
~9 contacts and at most 24 constraint rows per world, and 48 slots overflow with either pair set; bodies
lying on the ground (no early termination), ~29 contacts, at most 37 per world in a frame and 36 rows,
where 64 slots overflow with ``all`` and not with ``limbs``."""


class CharacterWorlds:
    """N Newton worlds, one character each, driven by the PD torque kernel.

    The model and the solver live here; the simulation state and the control belong to the caller (Newton's
    shape): ``state_0, state_1 = worlds.state(), worlds.state()``, ``control = worlds.control()``, then per
    frame ``worlds.set_reference(control, ref_state)`` and ``worlds.step(state_0, state_1, control)``.
    Nothing here keeps a state between calls or captures a graph; a caller that wants one captures its own
    frame (``sim.graph.FrameGraph``).

    Attributes:
        world_count: number of worlds N.
        body_count: bodies per character B (22).
        model, solver: the Newton objects.
        joint_type, joint_types_np: per-body joint type as simulated (Warp int array and NumPy copy, (B,)).
        layout: the engine's joint layout (``kernels.structs.JointLayout``: joint types and axes, coordinate
            and DOF starts and counts), built once with the model and passed to every joint kernel.
        coord_count, dof_count: joint coordinates / DOFs per world.
        body_mass: per-world body masses [kg], shape (N, B) (the one copy the package reads: PD gravity
            compensation, the reward's COM).
        body_com: per-world body COM in the body frame [m], shape (N, B) vec3.
        root_com: the root's COM in its frame [m], shape (N,) vec3.

    The canonical per-body state is the caller's too: ``character = worlds.character_state()``, filled by
    ``worlds.read_state(state, character)`` (``sim.state.CharacterState``).
    """

    def __init__(self, bodies: BodyBatch, sim_cfg: SimConfig | None = None, control_cfg: ControlConfig | None = None,
                 device=None, base_subtree_mass: np.ndarray | None = None):
        import newton

        self.cfg = sim_cfg or SimConfig()
        self.control_cfg = control_cfg or ControlConfig()
        self.control_cfg.strength_table()  # validates the strength model and table
        self._clamp_total = int(self.control_cfg.strength == "muscle")
        if self.cfg.substeps < 1:
            raise ConfigError(f"sim.substeps: must be >= 1, got {self.cfg.substeps}")
        if self.cfg.fps <= 0:
            raise ConfigError(f"sim.fps: must be > 0, got {self.cfg.fps}")
        if self.cfg.solver not in ("mujoco_warp", "mujoco_c"):
            raise ConfigError(f"sim.solver: expected 'mujoco_warp' or 'mujoco_c', got {self.cfg.solver!r}")
        if self.cfg.solver == "mujoco_c" and bodies.count != 1:
            raise ConfigError("sim.solver: 'mujoco_c' simulates only one of several separate worlds; use mujoco_warp")
        self.device = wp.get_device(device)
        self.world_count = bodies.count
        self.body_count = BODY_COUNT
        self.frame_dt = 1.0 / self.cfg.fps
        self.sim_dt = self.frame_dt / self.cfg.substeps
        self._newton = newton
        self.joint_types_np = joint_types(self.cfg.revolute_as_spherical)
        self._axes_np = joint_axes()

        template = self._build_template(bodies)
        builder = newton.ModelBuilder()
        builder.replicate(template, copy_count=self.world_count)
        ground_cfg = newton.ModelBuilder.ShapeConfig(mu=self.cfg.friction, density=0.0)
        builder.add_ground_plane(cfg=ground_cfg)
        self.model = builder.finalize(device=self.device)
        self.gravity = (0.0, 0.0, -9.81)
        self.model.set_gravity(self.gravity)
        self._layout()
        self._allocate()
        self.set_bodies(bodies, base_subtree_mass=base_subtree_mass, notify=False)
        self._root_armature = self.model.joint_armature.numpy().reshape(self.world_count, self.dof_count)[:, :6].copy()
        self.solver = self._make_solver()

    # ------------------------------------------------------------------ building

    def _build_template(self, bodies: BodyBatch):
        newton = self._newton
        b = newton.ModelBuilder()
        shape_cfg = newton.ModelBuilder.ShapeConfig(density=0.0, mu=self.cfg.friction)
        first = bodies.select([0])
        links, joints = [], []
        for i, spec in enumerate(SKELETON):
            link = b.add_link(
                mass=float(first.mass[0, i]),
                com=wp.vec3(*first.com[0, i].tolist()),
                inertia=wp.mat33(*first.inertia[0, i].reshape(-1).tolist()),
                lock_inertia=True,
                label=spec.name,
            )
            links.append(link)
            q_axis = quat_z_to(first.capsule_axis[0, i])
            b.add_shape_capsule(
                link,
                xform=wp.transform(wp.vec3(*first.capsule_center[0, i].tolist()), wp.quat(*q_axis.tolist())),
                radius=float(first.capsule_radius[0, i]),
                half_height=float(first.capsule_half_length[0, i]),
                cfg=shape_cfg,
                label=f"{spec.name}_capsule",
            )
            jtype = self.joint_types_np[i]
            if jtype == JOINT_FREE:
                joints.append(b.add_joint_free(link, label=f"{spec.name}_root"))
                continue
            parent_xform = wp.transform(wp.vec3(*first.joint_offset[0, i].tolist()), wp.quat_identity())
            if jtype == JOINT_SPHERICAL:
                joints.append(b.add_joint_ball(links[spec.parent], link, parent_xform=parent_xform,
                                               armature=self.cfg.armature, label=spec.name))
            else:
                lo, hi = np.deg2rad(spec.limit_deg)
                joints.append(b.add_joint_revolute(
                    links[spec.parent], link, parent_xform=parent_xform, axis=wp.vec3(*spec.axis),
                    limit_lower=float(lo), limit_upper=float(hi), armature=self.cfg.armature, label=spec.name,
                ))
        b.add_articulation(joints, label="character")
        if self.cfg.self_collision:
            # Parent-child pairs never collide in Newton; of the others, filter those not in the chosen set
            # and those that overlap at rest.
            colliding = set(self_collision_pairs(self.cfg.self_collision_pairs))
            for i, j in self_collision_pairs("all"):
                if (i, j) not in colliding:
                    b.add_shape_collision_filter_pair(i, j)
            for i, j in rest_overlap_pairs(bodies):
                if (i, j) in colliding:
                    b.add_shape_collision_filter_pair(i, j)
        else:
            for i in range(BODY_COUNT):
                for j in range(i + 1, BODY_COUNT):
                    b.add_shape_collision_filter_pair(i, j)
        return b

    def _layout(self):
        model = self.model
        n, bc = self.world_count, self.body_count
        if model.joint_count != n * bc or model.body_count != n * bc:
            raise RuntimeError(f"unexpected Newton layout: {model.joint_count} joints for {n} worlds")
        q_start = model.joint_q_start.numpy()
        qd_start = model.joint_qd_start.numpy()
        self.coord_count = int(q_start[bc])
        self.dof_count = int(qd_start[bc])
        self.coord_start = wp.array(q_start[:bc].astype(np.int32), dtype=int, device=self.device)
        self.dof_start = wp.array(qd_start[:bc].astype(np.int32), dtype=int, device=self.device)
        self._dof_start_np = qd_start[:bc]
        self.joint_type = wp.array(self.joint_types_np, dtype=int, device=self.device)
        self.joint_axis = wp.array(self._axes_np, dtype=wp.vec3, device=self.device)
        self.layout = filled(JointLayout, joint_type=self.joint_type, joint_axis=self.joint_axis,
                             coord_start=self.coord_start, dof_start=self.dof_start, coord_count=self.coord_count,
                             dof_count=self.dof_count)
        shape_body = model.shape_body.numpy()
        self._shape_index = np.full((n, bc), -1, dtype=np.int64)
        for s, body in enumerate(shape_body):
            if body >= 0:
                self._shape_index[body // bc, body % bc] = s
        if (self._shape_index < 0).any():
            raise RuntimeError("a body has no capsule shape")

    def _allocate(self):
        n, bc, dev = self.world_count, self.body_count, self.device
        lower, upper = joint_limits(self.cfg.revolute_as_spherical)
        if not self.control_cfg.clamp_targets_to_limits:
            lower, upper = np.full_like(lower, -1.0e6), np.full_like(upper, 1.0e6)
        self._limit_lower = wp.array(lower, dtype=wp.vec3, device=dev)
        self._limit_upper = wp.array(upper, dtype=wp.vec3, device=dev)
        # Gravity compensation: the bodies each joint carries (subtree[j, i] = 1), and the torques (N, B).
        subtree = subtree_sum(np.eye(bc)).T  # subtree[j, i] = 1 where body i hangs below (or is) body j
        self._subtree = wp.array(subtree.astype(np.int32), dtype=int, device=dev)
        self._parents = wp.array(np.maximum(BODY_PARENTS, 0).astype(np.int32), dtype=int, device=dev)
        self.body_mass = wp.zeros((n, bc), dtype=float, device=dev)
        self.body_com = wp.zeros((n, bc), dtype=wp.vec3, device=dev)
        self.root_com = wp.zeros(n, dtype=wp.vec3, device=dev)
        self._all_worlds = wp.ones(n, dtype=int, device=dev)

    def _make_solver(self):
        newton = self._newton
        # MuJoCo-Warp reports an overflow (and drops contacts) when nconmax/njmax are too small; its kernels
        # run over the whole capacity, so it is sized to what is used (CAPACITY; rows grow with the contacts).
        default_contacts, default_rows = CAPACITY[self.cfg.self_collision_pairs if self.cfg.self_collision else "limbs"]
        contacts_per_world = self.cfg.nconmax or default_contacts
        common = dict(
            iterations=self.cfg.iterations,
            ls_iterations=self.cfg.ls_iterations,
            integrator=self.cfg.integrator,
            cone=self.cfg.cone,
            solver=self.cfg.constraint_solver,
            jacobian=self.cfg.jacobian,
        )
        if self.cfg.tolerance is not None:
            common["tolerance"] = self.cfg.tolerance
        if self.cfg.solver == "mujoco_c":
            return newton.solvers.SolverMuJoCo(self.model, use_mujoco_cpu=True, **common)
        return newton.solvers.SolverMuJoCo(
            self.model, nconmax=contacts_per_world,
            njmax=self.cfg.njmax or default_rows * contacts_per_world // default_contacts, **common
        )

    # ------------------------------------------------------------------ per-world parameters

    def set_bodies(self, bodies: BodyBatch, base_subtree_mass: np.ndarray | None = None, notify: bool = True,
                   control: PDControl | None = None):
        """Write every world's sizes, masses, inertias, joint positions and gains in place.

        Args:
            bodies: N bodies, one per world, in world order.
            base_subtree_mass: m_J of the base body [kg], shape (B,); gains scale by m_J / this. Defaults
                to the batch mean.
            notify: tell the solver (False only during construction, before the solver exists).
            control: a control whose gains are rewritten for the new bodies (controls made later by
                :meth:`control` get them anyway). A caller's captured frame must be captured again.
        """
        if bodies.count != self.world_count:
            raise ValueError(f"set_bodies: {bodies.count} bodies for {self.world_count} worlds")
        model, n, bc = self.model, self.world_count, self.body_count
        mass = bodies.mass.reshape(-1).astype(np.float32)
        inertia = bodies.inertia.reshape(-1, 3, 3).astype(np.float32)
        model.body_mass.assign(mass)
        model.body_inv_mass.assign(np.where(mass > 0, 1.0 / np.maximum(mass, 1e-12), 0.0).astype(np.float32))
        model.body_inertia.assign(inertia)
        model.body_inv_inertia.assign(np.linalg.inv(inertia.astype(np.float64)).astype(np.float32))
        model.body_com.assign(bodies.com.reshape(-1, 3).astype(np.float32))
        self.body_com.assign(bodies.com.astype(np.float32))
        self.body_mass.assign(bodies.mass.astype(np.float32))
        self.root_com.assign(bodies.com[:, 0].astype(np.float32))

        x_p = model.joint_X_p.numpy().reshape(n, bc, 7)
        x_p[:, 1:, :3] = bodies.joint_offset[:, 1:]
        x_p[:, 1:, 3:] = [0.0, 0.0, 0.0, 1.0]
        model.joint_X_p.assign(x_p.reshape(-1, 7))

        shape_xf = model.shape_transform.numpy()
        shape_scale = model.shape_scale.numpy()
        q_axis = quat_z_to(bodies.capsule_axis)
        idx = self._shape_index
        shape_xf[idx, :3] = bodies.capsule_center
        shape_xf[idx, 3:] = q_axis
        shape_scale[idx, 0] = bodies.capsule_radius
        shape_scale[idx, 1] = bodies.capsule_half_length
        model.shape_transform.assign(shape_xf)
        model.shape_scale.assign(shape_scale)
        if getattr(model, "shape_collision_radius", None) is not None:
            radius = model.shape_collision_radius.numpy()
            radius[idx] = bodies.capsule_radius + bodies.capsule_half_length
            model.shape_collision_radius.assign(radius)

        # Gains scaled by the mass each joint carries, relative to the base body; limits from muscle (fat-free
        # mass) or, with ``similar`` strength, scaled like the gains.
        subtree = bodies.subtree_mass
        base = subtree.mean(axis=0) if base_subtree_mass is None else np.asarray(base_subtree_mass, dtype=np.float64)
        ratio = subtree / np.maximum(base, 1e-9) if self.control_cfg.scale_with_subtree_mass else np.ones_like(subtree)
        gains = self.control_cfg.group_gains()
        kp = np.zeros((n, bc))
        kd = np.zeros((n, bc))
        limit = np.zeros((n, bc))
        for i, name in enumerate(BODY_NAMES):
            group = JOINT_GROUP[name]
            if group is None:
                continue
            kp[:, i], kd[:, i], limit[:, i] = (np.array(gains[group]) * ratio[:, i : i + 1]).T
        if self.control_cfg.strength == "muscle":
            limit = torque_limits(bodies, self.control_cfg.strength_table(), self.control_cfg.strength_bmi_loss,
                                  self.control_cfg.strength_bmi_reference)
        self._gains = (kp.astype(np.float32), kd.astype(np.float32), limit.astype(np.float32))
        if control is not None:
            self._write_gains(control)
        # Implicit damping: the solver's joint damping carries the kd term.
        damping = np.zeros((n, self.dof_count))
        if self.control_cfg.damping_in_solver:
            for i in range(1, bc):
                start = self._dof_start_np[i]
                width = 3 if self.joint_types_np[i] == JOINT_SPHERICAL else 1
                damping[:, start : start + width] = kd[:, i : i + 1]
        model.joint_damping.assign(damping.reshape(-1).astype(np.float32))

        # Initial pose: rest T-pose standing at each body's own pelvis height.
        joint_q = model.joint_q.numpy().reshape(n, self.coord_count)
        joint_q[:, :3] = bodies.joint_offset[:, 0]
        joint_q[:, 3:7] = [0.0, 0.0, 0.0, 1.0]
        model.joint_q.assign(joint_q.reshape(-1))
        self.bodies = bodies
        if notify:
            flags = self._newton.ModelFlags
            self.solver.notify_model_changed(
                flags.BODY_INERTIAL_PROPERTIES | flags.JOINT_PROPERTIES | flags.SHAPE_PROPERTIES
                | flags.JOINT_DOF_PROPERTIES
            )

    def _write_gains(self, control: PDControl):
        kp, kd, limit = self._gains
        control.kp.assign(kp)
        control.kd.assign(kd)
        control.torque_limit.assign(limit)

    # ------------------------------------------------------------------ state and control

    def state(self):
        """A new ``newton.State`` of every world: each body's rest T-pose at its own pelvis height (or the
        model's joint coordinates as last written), body poses evaluated."""
        state = self.model.state()
        self._newton.eval_fk(self.model, state.joint_q, state.joint_qd, state)
        return state

    def control(self) -> PDControl:
        """A new :class:`PDControl`: identity targets, zero action, no root held, the current bodies' gains."""
        control = PDControl(self.world_count, self.body_count, self.model.control(), device=self.device)
        self._write_gains(control)
        return control

    def set_reference(self, control: PDControl, ref_state) -> None:
        """Fill the control's frame-end PD targets from a reference state (no host round trip).

        Args:
            control: the control to write (``target_joint_q``, ``target_joint_angle``, ``target_joint_vel``).
            ref_state: reference at the frame's end (``motion.retarget.ReferenceState`` or anything with
                ``joint_q`` (N, B) quat and ``joint_ang_vel`` (N, B) vec3 [rad/s], parent frame).
        """
        wp.launch(pd_kernels.reference_targets_kernel, dim=(self.world_count, self.body_count),
                  inputs=[self.layout, ref_state.joint_q, ref_state.joint_ang_vel],
                  outputs=[control.target_joint_q, control.target_joint_angle, control.target_joint_vel],
                  device=self.device)

    def set_root_hold(self, control: PDControl, world_mask, hold_coords=None):
        """Pin (or release) the roots of the masked worlds; host-side, call between frames.

        A held root is switched to a kinematic body in the solver (a weld to the world, re-centred on the
        root's coordinates before every substep) and its six DOFs get ``HELD_ROOT_ARMATURE``, so the joints
        carry the character's weight and swing the limbs as on a fixed base; after every substep
        ``hold_root_kernel`` also resets it to ``hold_coords`` with zero velocity. Resetting coordinates alone
        is not a hold: during the substep the root would fall freely, taking the limbs with it, and the
        joints would feel no gravity load. The weld alone is not enough either: MuJoCo's weld is a soft
        constraint, so the hip torques of a walk rock the pelvis inside each substep (Newton reports the
        kinematic root where it was pushed, hiding that), and the spine, lagging behind the rocking pelvis,
        drifts 10–15° off its target (docs/SIM.md).

        The solver side (kinematic roots, armature) belongs to the model, so one control per worlds should
        hold roots at a time. A caller's captured frame must be captured again (the solver was notified).

        Args:
            control: the control whose ``hold_mask`` / ``hold_coords`` are written.
            world_mask: (N,) nonzero for worlds whose root is held (others are released).
            hold_coords: optional (N, 7) root coordinates (position [m], quaternion x, y, z, w); the control's
                ``hold_coords`` may also be rewritten later (e.g. per frame) without calling this.
        """
        mask = np.asarray(world_mask).astype(np.int32).reshape(self.world_count)
        if hold_coords is not None:
            control.hold_coords.assign(np.asarray(hold_coords, dtype=np.float32).reshape(self.world_count, 7))
        control.hold_mask.assign(mask)
        armature = self.model.joint_armature.numpy().reshape(self.world_count, self.dof_count)
        armature[:, :6] = np.where(mask[:, None] != 0, HELD_ROOT_ARMATURE, self._root_armature)
        self.model.joint_armature.assign(armature.reshape(-1))
        flags = self.model.body_flags.numpy()
        roots = np.arange(self.world_count) * self.body_count
        kinematic, dynamic = int(self._newton.BodyFlags.KINEMATIC), int(self._newton.BodyFlags.DYNAMIC)
        flags[roots] = np.where(mask != 0, kinematic, dynamic)
        self.model.body_flags.assign(flags)
        self.solver.notify_model_changed(self._newton.ModelFlags.BODY_PROPERTIES
                                         | self._newton.ModelFlags.JOINT_DOF_PROPERTIES)

    # ------------------------------------------------------------------ state I/O

    def set_state(self, state, control: PDControl, world_mask: wp.array, root_pos: wp.array, root_lin_vel: wp.array,
                  local_q: wp.array, local_ang_vel: wp.array):
        """Set the state of masked worlds from the canonical state (no host round trip).

        Args:
            state: the ``newton.State`` written (joint coordinates, then body poses by FK).
            control: its previous targets are forgotten for the masked worlds (a new episode starts there).
            world_mask: (N,) int, nonzero for worlds to write.
            root_pos: pelvis joint position [m], (N,) vec3.
            root_lin_vel: pelvis joint (frame origin) velocity [m/s], (N,) vec3.
            local_q: local joint rotations, root = world rotation, (N, B) quat.
            local_ang_vel: joint angular velocities in the parent frame, root = world, (N, B) vec3 [rad/s].
        """
        wp.launch(
            sim_state.set_joint_state_kernel,
            dim=(self.world_count, self.body_count),
            inputs=[self.layout, self.root_com, world_mask, root_pos, root_lin_vel, local_q, local_ang_vel],
            outputs=[state.joint_q, state.joint_qd],
            device=self.device,
        )
        control.forget_previous(world_mask)
        self._newton.eval_fk(self.model, state.joint_q, state.joint_qd, state)

    def character_state(self) -> CharacterState:
        """A new :class:`~shapeverse_warp.sim.state.CharacterState` for these worlds (zeros until read)."""
        return CharacterState(self.world_count, self.body_count, device=self.device)

    def read_state(self, state, character_out: CharacterState, world_mask: wp.array | None = None):
        """Fill ``character_out`` (the canonical per-body state) from ``state``, for every world or only the
        worlds where ``world_mask`` (N,) int is nonzero (the others keep what they hold)."""
        wp.launch(
            sim_state.get_body_state_kernel,
            dim=(self.world_count, self.body_count),
            inputs=[self.layout, self.body_com, self._all_worlds if world_mask is None else world_mask, state.body_q,
                    state.body_qd, state.joint_q, state.joint_qd],
            outputs=character_out.arrays(),
            device=self.device,
        )

    # ------------------------------------------------------------------ stepping

    def _pd(self, substep: int, state, control: PDControl):
        # Substep k acts until (k + 1)·dt into the frame; the reference given is the frame's end.
        blend = (substep + 1) / self.cfg.substeps if self.control_cfg.interpolate_reference else 1.0
        if self.control_cfg.gravity_compensation:
            wp.launch(pd_kernels.gravity_compensation_kernel, dim=(self.world_count, self.body_count),
                      inputs=[self.layout, self._parents, self._subtree, self.body_mass,
                              self.body_com, wp.vec3(*self.gravity), state.body_q],
                      outputs=[control.feedforward], device=self.device)
        wp.launch(
            pd_kernels.pd_torque_kernel,
            dim=(self.world_count, self.body_count),
            inputs=[self.layout, control.kp, control.kd, control.torque_limit, int(self.control_cfg.damping_in_solver),
                    self._clamp_total, state.joint_q, state.joint_qd, control.target_joint_q,
                    control.target_joint_angle, control.target_joint_vel, control.prev_joint_q,
                    control.prev_joint_angle, control.prev_joint_vel, control.prev_valid, float(blend),
                    float(self.frame_dt), self._limit_lower, self._limit_upper, control.feedforward, control.action],
            outputs=[control.engine.joint_f, control.torque],
            device=self.device,
        )

    def step(self, state_in, state_out, control: PDControl):
        """Advance one policy frame: ``substeps`` × (PD, solver step, root hold), then the targets hand-over.

        Keeps nothing between calls and launches only (no host sync, no allocation), so a caller can capture
        it in a graph. ``state_in`` is read and left as it was; the frame's result is in ``state_out``
        (substep 0 steps ``state_in`` into ``state_out``, the others step ``state_out`` in place: MuJoCo-Warp
        reads a step's input coordinates into its own data before it writes the output). ``control``'s
        ``torque`` and ``feedforward`` are written, and at the end its frame-end targets become its
        previous ones.
        """
        source = state_in
        for substep in range(self.cfg.substeps):
            self._pd(substep, source, control)
            self.solver.step(source, state_out, control.engine, None, self.sim_dt)
            source = state_out
            wp.launch(
                sim_state.hold_root_kernel,
                dim=self.world_count,
                inputs=[self.layout, control.hold_mask, control.hold_coords],
                outputs=[state_out.joint_q, state_out.joint_qd],
                device=self.device,
            )
        control.advance()

    def graph_supported(self) -> bool:
        """Whether a frame can be captured in a Warp graph (MuJoCo C runs on the host, outside Warp)."""
        return self.cfg.solver != "mujoco_c"

    def refresh_kinematics(self, state):
        """Recompute ``state``'s body poses and velocities from its joint coordinates (after writing them)."""
        self._newton.eval_fk(self.model, state.joint_q, state.joint_qd, state)

    # ------------------------------------------------------------------ read-back for checks

    def solver_body_mass(self) -> np.ndarray:
        """Per-world body masses as the solver holds them [kg], shape (N, B)."""
        mjw = self.solver.mjw_model
        mass = mjw.body_mass.numpy()
        return self._solver_body_table(mass)

    def solver_geom_size(self) -> np.ndarray:
        """Per-world capsule (radius, half-length) as the solver holds them [m], shape (N, B, 2)."""
        size = self.solver.mjw_model.geom_size.numpy()
        to_newton = self.solver.mjc_geom_to_newton_shape.numpy()
        out = np.zeros((self.world_count, self.body_count, 2))
        for w in range(to_newton.shape[0]):
            for g in range(to_newton.shape[1]):
                shape = to_newton[w, g]
                if shape < 0:
                    continue
                hit = np.argwhere(self._shape_index == shape)
                if len(hit):
                    world, body = hit[0]
                    out[world, body] = size[w % size.shape[0], g, :2]
        return out

    def _solver_body_table(self, values):
        to_newton = self.solver.mjc_body_to_newton.numpy()
        out = np.zeros((self.world_count, self.body_count))
        for w in range(to_newton.shape[0]):
            for mb in range(to_newton.shape[1]):
                body = to_newton[w, mb]
                if body >= 0:
                    out[body // self.body_count, body % self.body_count] = values[w % values.shape[0], mb]
        return out
