"""Atomic output files: write to a temporary name in the target directory, then rename.

A reader never sees a half-written file: either the previous file (or none) or the complete new one.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path

from shapeverse_warp.errors import ExportError


def prepare_output(path: str | os.PathLike) -> Path:
    """Resolve ``path`` and create its parent folders; raises :class:`ExportError` if that fails."""
    path = Path(path).expanduser()
    parent = path.parent
    try:
        parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ExportError(f"{path}: cannot create the output folder {parent}: {exc.strerror or exc}") from exc
    if not parent.is_dir():
        raise ExportError(f"{path}: the output folder {parent} is not a directory")
    if path.is_dir():
        raise ExportError(f"{path}: is a directory, expected a file name")
    return path


@contextlib.contextmanager
def atomic_output(path: str | os.PathLike, suffix: str | None = None) -> Iterator[Path]:
    """Context manager yielding a temporary path next to ``path``; renamed onto ``path`` on success.

    The temporary name keeps the extension (``suffix``, default ``path``'s) so that writers which pick
    the file format by extension (USD, matplotlib) write the right one. On an exception the temporary
    file is removed and ``path`` is left untouched.

    Raises:
        ExportError: the folder cannot be created or written to.
    """
    path = prepare_output(path)
    suffix = path.suffix if suffix is None else suffix
    try:
        handle, tmp_name = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}.", suffix=f".tmp{suffix}")
    except OSError as exc:
        raise ExportError(f"{path}: cannot write to the folder {path.parent}: {exc.strerror or exc}") from exc
    os.close(handle)
    tmp = Path(tmp_name)
    try:
        yield tmp
        if not tmp.is_file() or tmp.stat().st_size == 0:
            raise ExportError(f"{path}: the writer produced no data")
        # mkstemp creates 0600 files; give the result the usual permissions (umask applied).
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise
