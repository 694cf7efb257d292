"""Reference motions: `MotionClip` on the canonical skeleton, loaders, embedded clips, retargeting.

``load_motion("walk")`` / ``load_motion(path)`` give a :class:`MotionClip`; :class:`ReferenceMotion`
retargets it to a batch of bodies and evaluates it on the device (see docs/MOTION.md).
"""

from shapeverse_warp.motion.clip import MotionClip
from shapeverse_warp.motion.loaders import EMBEDDED, detect_format, load_motion

__all__ = ["EMBEDDED", "MotionClip", "ReferenceMotion", "ReferenceState", "detect_format", "load_motion"]


def __getattr__(name):
    # The retargeting launcher imports Warp kernels: load it on first use only.
    if name in ("ReferenceMotion", "ReferenceState"):
        from shapeverse_warp.motion import retarget

        return getattr(retarget, name)
    raise AttributeError(name)
