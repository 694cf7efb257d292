"""`PDControl`: everything that drives the characters of a :class:`~shapeverse_warp.sim.world.CharacterWorlds`
for one policy frame, owned by the caller (Newton's ``Control``, widened to the PD law of kernels/pd.py).

``CharacterWorlds.step(state_in, state_out, control)`` reads the targets, action, gains and root hold from it,
writes the torques it applied (``torque``, and the engine's ``joint_f``) and, at the frame's end, hands the
frame's targets over as the previous ones (the reference moves through the next frame from there). Create one
with ``CharacterWorlds.control()`` (gains of the current bodies written); fill its targets with
``CharacterWorlds.set_reference(control, ref_state)``.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from shapeverse_warp.kernels import pd as pd_kernels

__all__ = ["PDControl"]


class PDControl:
    """PD targets, action, feed-forward, gains and root hold of N characters of B bodies.

    Attributes:
        target_joint_q: PD reference local rotations (x, y, z, w) at the frame's end, shape (N, B) quat.
        target_joint_angle: PD reference hinge angles at the frame's end [rad], shape (N, B).
        target_joint_vel: reference joint angular velocities the damping tracks [rad/s] (parent frame; hinges
            use the axis component as x), shape (N, B) vec3; zeros (the default) damp toward rest.
        prev_joint_q, prev_joint_angle, prev_joint_vel: the previous frame's targets (same shapes and units),
            blended with the frame-end ones inside a frame.
        prev_valid: 1 where the previous targets belong to this episode, shape (N,) int; 0 after a reset.
        action: PD target offsets [rad] (axis-angle for ball joints, x component for hinges), shape (N, B) vec3.
        feedforward: torques added to the PD inside the torque limit [N m] (same frames), shape (N, B) vec3;
            the gravity compensation of the current substep when ``ControlConfig.gravity_compensation``,
            else zero.
        kp: spring gains [N m/rad], shape (N, B).
        kd: damping gains [N m s/rad], shape (N, B).
        torque_limit: spring torque limit per axis [N m], shape (N, B).
        hold_mask: worlds whose root is pinned at ``hold_coords``, shape (N,) int; set with
            ``CharacterWorlds.set_root_hold`` (which also makes those roots kinematic in the solver).
        hold_coords: held root coordinates (position [m], quaternion x, y, z, w), shape (N, 7); may be
            rewritten every frame without calling ``set_root_hold`` again.
        torque: the last substep's joint torques [N m] (ball: parent frame; hinge: x component), shape
            (N, B) vec3; written by ``step``, read by the energy reward.
        engine: the engine's ``newton.Control``; the PD writes its generalized forces into ``engine.joint_f``.
    """

    def __init__(self, world_count: int, body_count: int, engine_control, device=None):
        n, bc = world_count, body_count
        self.world_count = world_count
        self.body_count = body_count
        self.device = wp.get_device(device)
        dev = self.device
        self.target_joint_q = wp.array(np.tile([0.0, 0.0, 0.0, 1.0], (n, bc, 1)), dtype=wp.quat, device=dev)
        self.target_joint_angle = wp.zeros((n, bc), dtype=float, device=dev)
        self.target_joint_vel = wp.zeros((n, bc), dtype=wp.vec3, device=dev)
        self.prev_joint_q = wp.clone(self.target_joint_q)
        self.prev_joint_angle = wp.zeros((n, bc), dtype=float, device=dev)
        self.prev_joint_vel = wp.zeros((n, bc), dtype=wp.vec3, device=dev)
        self.prev_valid = wp.zeros(n, dtype=int, device=dev)
        self.action = wp.zeros((n, bc), dtype=wp.vec3, device=dev)
        self.feedforward = wp.zeros((n, bc), dtype=wp.vec3, device=dev)
        self.kp = wp.zeros((n, bc), dtype=float, device=dev)
        self.kd = wp.zeros((n, bc), dtype=float, device=dev)
        self.torque_limit = wp.zeros((n, bc), dtype=float, device=dev)
        self.hold_mask = wp.zeros(n, dtype=int, device=dev)
        self.hold_coords = wp.zeros((n, 7), dtype=float, device=dev)
        self.torque = wp.zeros((n, bc), dtype=wp.vec3, device=dev)
        self.engine = engine_control
        self.engine.joint_f.zero_()

    def forget_previous(self, world_mask: wp.array) -> None:
        """Mark the previous targets of the masked worlds (N,) int as not this episode's (after a reset)."""
        wp.launch(pd_kernels.invalidate_reference_kernel, dim=self.world_count, inputs=[world_mask],
                  outputs=[self.prev_valid], device=self.device)

    def advance(self) -> None:
        """At a frame's end: the frame's targets become the previous ones, valid in every world."""
        wp.launch(pd_kernels.advance_reference_kernel, dim=(self.world_count, self.body_count),
                  inputs=[self.target_joint_q, self.target_joint_angle, self.target_joint_vel],
                  outputs=[self.prev_joint_q, self.prev_joint_angle, self.prev_joint_vel, self.prev_valid],
                  device=self.device)
