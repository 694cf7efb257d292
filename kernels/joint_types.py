"""Joint-type codes, the one definition shared by the kernels, their NumPy twins and the skeleton.

Plain integers (no Warp import), so host code and twins can use them; kernels wrap them in ``wp.constant``.
"""

JOINT_FREE = 0
"""The root (pelvis) joint: 6 DOF."""
JOINT_SPHERICAL = 1
"""3-DOF ball joint, driven by an axis-angle target."""
JOINT_REVOLUTE = 2
"""1-DOF hinge about the joint axis, driven by a scalar angle target."""
