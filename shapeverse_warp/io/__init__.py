"""shapeverse_warp.io: USD export of rollouts, preview PNGs, and the exporters envs record into.

Heavy imports (pxr, matplotlib) happen inside the functions, so importing this package is cheap. Its errors
are :class:`shapeverse_warp.errors.ExportError`; atomic writing is :mod:`shapeverse_warp.atomic`.
"""

from shapeverse_warp.io.exporters import Exporter, NullExporter, UsdExporter
from shapeverse_warp.io.rollout import Rollout

__all__ = [
    "Exporter",
    "NullExporter",
    "Rollout",
    "UsdExporter",
    "read_stage_summary",
    "read_usd_capsules",
    "write_preview_png",
    "write_usd",
]


def __getattr__(name):
    if name == "write_usd":
        from shapeverse_warp.io.usd import write_usd

        return write_usd
    if name in ("read_stage_summary", "read_usd_capsules"):
        from shapeverse_warp.io import usd_read

        return getattr(usd_read, name)
    if name == "write_preview_png":
        from shapeverse_warp.io.preview import write_preview_png

        return write_preview_png
    raise AttributeError(f"module 'shapeverse_warp.io' has no attribute {name!r}")
