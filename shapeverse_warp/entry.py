"""Error handling of the hydra entry points: one clear line and a non-zero exit for bad input."""

import logging
import os
import sys
from pathlib import Path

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


def check_run_dir(argv: list[str]) -> None:
    """Check an explicit ``hydra.run.dir=PATH`` override before hydra starts.

    Hydra creates the run directory before the job runs and reports a failure there with a traceback; a
    folder under a regular file (or otherwise unwritable) prints one ``error: hydra.run.dir: ...`` line and
    exits with 2 instead. Paths with interpolations (``${...}``) are left to hydra.
    """
    value = None
    for arg in argv:
        key, sep, text = arg.lstrip("+~").partition("=")
        if sep and key == "hydra.run.dir":
            value = text
    if not value or "${" in value:
        return
    path = Path(value).expanduser()
    existing = path
    while not existing.exists() and existing != existing.parent:
        existing = existing.parent
    if not existing.is_dir():
        reason = f"{existing} is not a directory"
    elif not os.access(existing, os.W_OK | os.X_OK):
        reason = f"{existing} is not writable"
    else:
        return
    if os.environ.get("HYDRA_FULL_ERROR") == "1":
        raise NotADirectoryError(f"hydra.run.dir: {path}: {reason}")
    print(f"error: hydra.run.dir: {path}: {reason}", file=sys.stderr)
    sys.exit(2)


def quiet_warp() -> None:
    """Silence Warp's banner and per-module load messages (warnings still show); ``SHAPEVERSE_VERBOSE=1``
    keeps them."""
    if os.environ.get("SHAPEVERSE_VERBOSE") == "1":
        return
    import warp as wp

    wp.config.log_level = logging.WARNING
