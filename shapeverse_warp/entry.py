"""Error handling of the hydra entry points: one clear line and a non-zero exit for bad input."""

import os
import sys

from shapeverse_warp.errors import ShapeverseError


def guarded(func, *args, **kwargs):
    """Call ``func``; a :class:`ShapeverseError` or OSError prints ``error: ...`` and exits with 2 (the
    traceback only with ``HYDRA_FULL_ERROR=1``)."""
    try:
        return func(*args, **kwargs)
    except (ShapeverseError, OSError) as exc:
        if os.environ.get("HYDRA_FULL_ERROR") == "1":
            raise
        print(f"error: {exc}", file=sys.stderr)
        sys.exit(2)
