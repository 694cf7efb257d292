"""Kernel argument groups as Warp structs, and the one host-side filler of any kernel struct.

:class:`JointLayout` is the engine's joint layout (Newton's generalized coordinates, see kernels/sim_state.py),
built once by the simulator (``CharacterWorlds.layout``) and passed to every kernel that reads joint
coordinates or joint types. The imitation task's static parameters travel in structs of their own modules
(``RewardModel`` in kernels/reward.py, ``TerminationModel`` in kernels/termination.py); :func:`filled` fills
any of them. No kernels here, so no NumPy twin: the twins take the layout's arrays one by one.
"""

import warp as wp

wp.set_module_options({"enable_backward": False})


@wp.struct
class JointLayout:
    """Per-world joint layout of the engine state.

    Fields:
        joint_type: joint-type code per body (kernels/joint_types.py), (B,).
        joint_axis: hinge axis per body, parent frame (unit; unused for ball and free joints), (B,).
        coord_start, dof_start: first joint coordinate / DOF of body ``b``'s joint inside a world, (B,).
        coord_count, dof_count: joint coordinates / DOFs per world; world ``w``'s start at ``w * coord_count``
            and ``w * dof_count``.
    """

    joint_type: wp.array(dtype=int)
    joint_axis: wp.array(dtype=wp.vec3)
    coord_start: wp.array(dtype=int)
    dof_start: wp.array(dtype=int)
    coord_count: int
    dof_count: int


def filled(struct, **values):
    """An instance of the Warp struct ``struct`` with every field set from the keyword of its name: scalar fields
    cast to the field's type (``float``, ``int``; a bool gives 0/1), Warp arrays held, not copied. A field left
    out or a name that is not a field raises ``TypeError``."""
    fields = struct.vars
    missing = [name for name in fields if name not in values]
    unknown = [name for name in values if name not in fields]
    if missing or unknown:
        raise TypeError(f"{struct.key}: missing fields {missing}, unknown fields {unknown}")
    instance = struct()
    for name, var in fields.items():
        value = values[name]
        if wp.types.type_is_float(var.type):
            value = float(value)
        elif wp.types.type_is_int(var.type):
            value = int(value)
        setattr(instance, name, value)
    return instance
