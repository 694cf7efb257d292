"""The engine's joint layout for kernel tests: Newton's coordinate and DOF widths, and the ``JointLayout`` struct."""

import numpy as np
import warp as wp

from shapeverse_warp.body.skeleton import JOINT_FREE, JOINT_REVOLUTE, joint_axes
from shapeverse_warp.kernels.structs import JointLayout, filled


def newton_layout(types):
    """(coord_start, dof_start, coord_count, dof_count) of Newton's per-world layout of ``types``: free 7/6,
    ball 4/3, hinge 1/1 coordinates/DOFs."""
    widths_q = np.where(types == JOINT_FREE, 7, np.where(types == JOINT_REVOLUTE, 1, 4))
    widths_d = np.where(types == JOINT_FREE, 6, np.where(types == JOINT_REVOLUTE, 1, 3))
    coord_start = np.concatenate([[0], np.cumsum(widths_q)[:-1]]).astype(np.int32)
    dof_start = np.concatenate([[0], np.cumsum(widths_d)[:-1]]).astype(np.int32)
    return coord_start, dof_start, int(widths_q.sum()), int(widths_d.sum())


def layout_struct(types, coord_start=None, dof_start=None, coord_count=0, dof_count=0, axes=None,
                  device=None) -> JointLayout:
    """The kernels' ``JointLayout`` of ``types`` (NumPy): the given starts and counts, or Newton's
    (:func:`newton_layout`) when ``coord_start`` is None; ``axes`` the skeleton's hinge axes when None."""
    types = np.asarray(types, np.int32)
    if coord_start is None:
        coord_start, dof_start, coord_count, dof_count = newton_layout(types)
    axes = joint_axes() if axes is None else axes
    return filled(JointLayout, joint_type=wp.array(types, dtype=int, device=device),
                  joint_axis=wp.array(np.asarray(axes, np.float32), dtype=wp.vec3, device=device),
                  coord_start=wp.array(np.asarray(coord_start, np.int32), dtype=int, device=device),
                  dof_start=wp.array(np.asarray(dof_start, np.int32), dtype=int, device=device),
                  coord_count=coord_count, dof_count=dof_count)
