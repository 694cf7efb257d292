"""What a command may write: never over one of its inputs, and never into a run directory in use.

:func:`check_output_path` refuses an output file that is one of the command's input files, whatever name
it goes by (the same path, a relative path with ``..``, a symbolic link, a hard link: the file's device and
inode decide). :func:`check_outputs` does that for every output flag of a command and also refuses two
outputs that are one file. :class:`RunLock` holds ``<run_dir>/.lock`` for the whole of a training run or an
evaluation, so that a second run into the same directory fails at once instead of interleaving its files;
a lock left by a process that no longer runs (killed with SIGKILL, a machine restart) is replaced.
"""

from __future__ import annotations

import contextlib
import datetime
import json
import os
import socket
import threading
import time
import uuid
from collections.abc import Iterable, Mapping
from pathlib import Path

from shapeverse_warp.errors import ExportError, ShapeverseError

LOCK_NAME = ".lock"
"""The lock file of a run directory."""

BREAK_STALE_AFTER_S = 30.0
"""A ``.lock.break`` file (held only while a stale lock is being replaced) older than this is abandoned."""


class OutputPathError(ExportError):
    """An output that would write over one of the command's inputs (or over another of its outputs)."""


class RunLockedError(ShapeverseError, RuntimeError):
    """A run directory that another live process (named by pid and host) is writing into."""


# --- outputs and inputs ------------------------------------------------------------------------------------

def _identity(path: str | os.PathLike) -> tuple[str, tuple[int, int] | None]:
    """(real path, (st_dev, st_ino) of the file it names, None when there is none)."""
    real = os.path.realpath(os.path.expanduser(os.fspath(path)))
    try:
        st = os.stat(real)
    except (OSError, ValueError):
        return real, None
    return real, (st.st_dev, st.st_ino)


def _same_file(a: str | os.PathLike, b: str | os.PathLike) -> bool:
    real_a, id_a = _identity(a)
    real_b, id_b = _identity(b)
    if id_a is not None and id_b is not None:
        return id_a == id_b
    return real_a == real_b


def _labelled(items) -> list[tuple[str | None, str]]:
    """[(label or None, path)] from a mapping {label: path} or a sequence of paths; None and "" dropped."""
    pairs = items.items() if isinstance(items, Mapping) else ((None, p) for p in (items or ()))
    return [(label, os.fspath(p)) for label, p in pairs
            if p is not None and not isinstance(p, (bool, Mapping)) and os.fspath(p) != ""]


def _how(path: str, real: str) -> str:
    return "" if os.path.abspath(os.path.expanduser(path)) == real else f" (resolves to {real})"


def check_output_path(path, *, inputs: Iterable | Mapping = (), field: str = "--json") -> Path | None:
    """Refuse to write ``path`` when it is one of ``inputs`` (a sequence of paths, or {label: path}).

    The comparison follows symbolic links (``os.path.realpath``) and, for files that exist, compares device
    and inode (``os.stat``), so a hard link, a link to the input or ``dir/../input`` are all caught. Inputs
    that are not files (an embedded clip name such as ``walk``, None) are skipped. Returns ``path`` as a
    Path (None for None).

    Raises:
        OutputPathError: one line naming ``field``, the output and the input.
    """
    if path is None or os.fspath(path) == "":
        return None
    text = os.fspath(path)
    real, ident = _identity(text)
    for label, source in _labelled(inputs):
        src_real, src_ident = _identity(source)
        if src_ident is None:
            continue  # not a file (an embedded clip name): nothing to protect
        if (ident is not None and ident == src_ident) or real == src_real:
            what = f"the input {label} {source}" if label else f"the input file {source}"
            raise OutputPathError(f"{field}: {text}{_how(text, real)} is {what}; refusing to write over an "
                                  "input, choose another output path")
    return Path(text)


def check_outputs(outputs: Mapping, *, inputs: Iterable | Mapping = ()) -> None:
    """:func:`check_output_path` for every {field: path} of ``outputs`` (None values skipped), and no two
    outputs that are one file.

    Raises:
        OutputPathError: naming the field and path at fault.
    """
    given = [(field, os.fspath(p)) for field, p in outputs.items() if p is not None and os.fspath(p) != ""]
    for field, path in given:
        check_output_path(path, inputs=inputs, field=field)
    for i, (field, path) in enumerate(given):
        for other_field, other in given[:i]:
            if _same_file(path, other):
                real = os.path.realpath(os.path.expanduser(path))
                raise OutputPathError(f"{field}: {path}{_how(path, real)} is also the {other_field} output "
                                      f"{other}; give each output its own file")


def inside(directory: str | os.PathLike, path: str | os.PathLike) -> bool:
    """Whether ``path``, with every symbolic link and ``..`` resolved, lies inside ``directory``."""
    root = os.path.realpath(os.fspath(directory))
    real = os.path.realpath(os.fspath(path))
    try:
        return os.path.commonpath([root, real]) == root and real != root
    except ValueError:  # different drives
        return False


# --- the run-directory lock ---------------------------------------------------------------------------------

def _boot_id() -> str | None:
    try:
        return Path("/proc/sys/kernel/random/boot_id").read_text().strip()
    except OSError:
        return None


def _start_ticks(pid: int) -> int | None:
    """The start time of process ``pid`` in clock ticks since boot (Linux), None where unknown."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    try:
        return int(stat.rsplit(")", 1)[1].split()[19])
    except (IndexError, ValueError):
        return None


def _process_alive(pid: int) -> bool:
    """Whether ``pid`` runs on this machine (a zombie, exited but not yet reaped, does not)."""
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        pass  # another user's process: alive
    except OSError:
        return False
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return True
    return state not in ("Z", "X")


def read_lock(path: str | os.PathLike) -> dict | None:
    """The holder recorded in a lock file ({pid, host, ...}); None when it is missing; {} when unreadable."""
    try:
        text = Path(path).read_text()
    except FileNotFoundError:
        return None
    except (OSError, UnicodeDecodeError):
        return {}
    try:
        holder = json.loads(text)
    except ValueError:
        # A plain "pid host" lock file.
        parts = text.split()
        holder = {"pid": parts[0], "host": parts[1] if len(parts) > 1 else None} if parts else {}
    if not isinstance(holder, dict):
        return {}
    try:
        holder["pid"] = int(holder.get("pid"))
    except (TypeError, ValueError):
        holder["pid"] = None
    return holder


def lock_is_stale(holder: dict | None) -> bool:
    """Whether the process that wrote ``holder`` is gone: on this host (or a host that cannot be named), a
    pid that does not run, or runs but started after the lock was taken (a pid used again), or a lock from
    before the last restart. A lock of another host is never stale: it cannot be checked from here."""
    if holder is None:
        return True
    pid = holder.get("pid")
    if holder.get("host") not in (None, socket.gethostname()):
        return False
    if not isinstance(pid, int):
        return True  # unreadable: no process can be waited for
    boot = _boot_id()
    if holder.get("boot_id") and boot and holder["boot_id"] != boot:
        return True
    if not _process_alive(pid):
        return True
    ticks = holder.get("start_ticks")
    now = _start_ticks(pid)
    return ticks is not None and now is not None and int(ticks) != now


_held: dict[str, int] = {}  # lock file (real path) -> how many RunLocks of this process hold it
_held_guard = threading.Lock()


class RunLock:
    """``with RunLock(run_dir):`` -- hold ``<run_dir>/.lock`` for the duration of the block.

    The lock file is created atomically (``O_CREAT | O_EXCL``) and holds this process's pid, host, boot id,
    start time and a token. A lock whose holder no longer runs on this host is replaced; a live one raises
    :class:`RunLockedError` naming the directory and the pid. The lock is released (the file removed, only
    if it is still ours) when the block ends: normally, on an exception, on KeyboardInterrupt or on the
    signal exceptions of :mod:`shapeverse_warp.signals`. A process that holds the lock may take it again
    (nested: a training run's closing evaluation). ``run_dir`` is created if missing, and removed again on
    release when the lock created it and it is still empty.
    """

    def __init__(self, run_dir: str | os.PathLike, *, field: str = "hydra.run.dir"):
        self.run_dir = Path(run_dir).expanduser()
        self.path = self.run_dir / LOCK_NAME
        self.field = field
        self._key: str | None = None
        self._token: str | None = None
        self._created_dir = False

    # The record written into the lock file.
    def _record(self) -> dict:
        return {"pid": os.getpid(), "host": socket.gethostname(), "boot_id": _boot_id(),
                "start_ticks": _start_ticks(os.getpid()),
                "since": datetime.datetime.now().astimezone().isoformat(timespec="seconds"),
                "token": self._token}

    def _refusal(self, holder: dict) -> RunLockedError:
        pid = holder.get("pid")
        host = holder.get("host") or "unknown host"
        since = f" since {holder['since']}" if holder.get("since") else ""
        return RunLockedError(f"{self.field}: {self.run_dir} is in use by another run (pid {pid} on {host}"
                              f"{since}, lock file {self.path}); wait for it to finish or choose another "
                              f"{self.field}")

    def _create(self) -> bool:
        """Create the lock file with our record; False when it exists."""
        try:
            fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
        except FileExistsError:
            return False
        try:
            os.write(fd, (json.dumps(self._record()) + "\n").encode())
            os.fsync(fd)
        except BaseException:
            os.close(fd)
            with contextlib.suppress(OSError):
                os.unlink(self.path)
            raise
        os.close(fd)
        return True

    def _young(self, seconds: float = 5.0) -> bool:
        try:
            return time.time() - self.path.stat().st_mtime < seconds
        except OSError:
            return False

    def _break_stale(self, holder: dict) -> None:
        """Remove a stale lock, under ``.lock.break`` so that two processes never both replace it (one could
        otherwise remove the other's fresh lock)."""
        guard = self.run_dir / (LOCK_NAME + ".break")
        try:
            fd = os.open(guard, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
        except FileExistsError:
            with contextlib.suppress(OSError):
                if time.time() - guard.stat().st_mtime > BREAK_STALE_AFTER_S:
                    guard.unlink()
            return  # another process is replacing it: try again
        os.close(fd)
        try:
            again = read_lock(self.path)
            if again is not None and again == holder and lock_is_stale(again):
                os.unlink(self.path)
        finally:
            with contextlib.suppress(OSError):
                os.unlink(guard)

    def acquire(self) -> RunLock:
        if self._key is not None:
            raise RuntimeError(f"{self.path}: this RunLock is already held")
        if not self.run_dir.exists():
            try:
                self.run_dir.mkdir(parents=True)
                self._created_dir = True
            except FileExistsError:
                pass
            except OSError as exc:
                raise ExportError(f"{self.field}: {self.run_dir}: cannot create the directory: "
                                  f"{exc.strerror or exc}") from exc
        key = os.path.realpath(self.path)
        with _held_guard:
            if _held.get(key):
                holder = read_lock(self.path)
                if holder and holder.get("pid") == os.getpid():
                    _held[key] += 1
                    self._key = key
                    return self
                _held.pop(key, None)  # our lock file was removed or replaced behind our back
        self._token = uuid.uuid4().hex
        for _ in range(200):
            try:
                if self._create():
                    break
            except OSError as exc:
                raise ExportError(f"{self.field}: {self.run_dir}: cannot create the lock file {self.path}: "
                                  f"{exc.strerror or exc}") from exc
            holder = read_lock(self.path)
            if holder is None:
                continue  # released meanwhile
            if holder.get("pid") is None and self._young():
                time.sleep(0.05)  # created but not yet written by its holder
                continue
            if not lock_is_stale(holder):
                raise self._refusal(holder)
            self._break_stale(holder)
            time.sleep(0.01)
        else:
            raise self._refusal(read_lock(self.path) or {})
        with _held_guard:
            _held[key] = 1
        self._key = key
        return self

    def release(self) -> None:
        key, self._key = self._key, None
        if key is None:
            return
        with _held_guard:
            count = _held.get(key, 0) - 1
            if count > 0:
                _held[key] = count
                return
            _held.pop(key, None)
        holder = read_lock(self.path)
        if holder and holder.get("token") == self._token and holder.get("pid") == os.getpid():
            with contextlib.suppress(FileNotFoundError):
                os.unlink(self.path)
        if self._created_dir:
            with contextlib.suppress(OSError):
                self.run_dir.rmdir()  # only when empty
            self._created_dir = False

    @property
    def held(self) -> bool:
        return self._key is not None

    def __enter__(self) -> RunLock:
        return self.acquire()

    def __exit__(self, *exc) -> None:
        self.release()


def check_unlocked(run_dir: str | os.PathLike, *, field: str = "hydra.run.dir") -> None:
    """Raise :class:`RunLockedError` when a live process of another run holds ``<run_dir>/.lock`` (for a
    check before anything is written; the run itself takes :class:`RunLock`)."""
    path = Path(run_dir).expanduser() / LOCK_NAME
    holder = read_lock(path)
    if holder is None or lock_is_stale(holder):
        return
    with _held_guard:
        if _held.get(os.path.realpath(path)) and holder.get("pid") == os.getpid():
            return
    raise RunLock(run_dir, field=field)._refusal(holder)
