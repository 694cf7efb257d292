"""Error handling of the hydra entry points: one clear line and a non-zero exit for bad input.

``train.py`` and ``evaluate.py`` call :func:`run_main`, which, before hydra starts (so that nothing is
written for a bad command line), composes the configuration itself (:func:`compose_config`), turns
hydra's composition errors into one line naming the key and the allowed values
(:func:`hydra_error_line`), validates every field (:mod:`shapeverse_warp.validation`) and checks that a
training run directory holds no earlier run (:func:`check_fresh_run_dir`); then it runs the hydra job with
SIGINT/SIGTERM handled (:mod:`shapeverse_warp.signals`). ``HYDRA_FULL_ERROR=1`` shows full tracebacks.
"""

import difflib
import errno
import io
import logging
import os
import re
import shutil
import sys
from pathlib import Path

from shapeverse_warp.errors import ConfigError, ShapeverseError
from shapeverse_warp.signals import Interrupted, TrainingStopped, exit_status


def _full_errors() -> bool:
    return os.environ.get("HYDRA_FULL_ERROR") == "1"


def _first_line(exc: BaseException) -> str:
    lines = [line.strip() for line in str(exc).splitlines() if line.strip()]
    return lines[0] if lines else type(exc).__name__


def _one_line(exc: BaseException) -> str:
    """The whole message on one line (its lines joined with spaces)."""
    return " ".join(line.strip() for line in str(exc).splitlines() if line.strip()) or type(exc).__name__


def _exit_with_error_line(exc: Exception) -> None:
    """Print ``error: <line>`` and exit with 2 when ``exc`` reaches the user as one line (:func:`error_line`,
    not with ``HYDRA_FULL_ERROR=1``); otherwise return, and the caller re-raises it."""
    line = error_line(exc)
    if line is None or _full_errors():
        return
    print(f"error: {line}", file=sys.stderr)
    sys.exit(2)


def guarded(func, *args, **kwargs):
    """Call ``func``; an exception that reaches the user (:func:`error_line`: a :class:`ShapeverseError`, an
    OSError, an omegaconf error, RecursionError, MemoryError, OverflowError) prints one ``error: ...`` line
    and exits with 2 (the traceback only with ``HYDRA_FULL_ERROR=1``). A run stopped by a signal
    (:class:`~shapeverse_warp.signals.TrainingStopped`, :class:`~shapeverse_warp.signals.Interrupted`)
    prints one ``interrupted: ...`` line and exits with 128 + the signal number."""
    try:
        return func(*args, **kwargs)
    except TrainingStopped as exc:
        print(f"interrupted: {exc}; continue with train.resume=true", file=sys.stderr)
        sys.exit(exit_status(exc.signum))
    except KeyboardInterrupt as exc:
        signum = exc.signum if isinstance(exc, Interrupted) else 2
        print(f"interrupted: {'SIGINT' if signum == 2 else 'SIGTERM'} outside the training loop; "
              "nothing was saved by this step", file=sys.stderr)
        sys.exit(exit_status(signum))
    except Exception as exc:
        _exit_with_error_line(exc)
        raise


# ------------------------------------------------------------------------ exceptions -> one error line
def error_line(exc: BaseException) -> str | None:
    """The one line (without ``error: ``) for an exception that reaches the user, class by class; None for
    any other exception (a bug: the caller lets its traceback show).

    * :class:`ShapeverseError`: its message (it names the file, field and value).
    * omegaconf errors: ``full.key: first line``.
    * OSError: ``PATH: reason`` (:func:`oserror_line`; the path from the traceback when the error has none,
      e.g. ``No space left on device`` raised by ``write``).
    * RecursionError (input nested beyond Python's recursion limit), MemoryError, OverflowError (a number
      too large to compute with): what happened, in one line.
    * any other exception raised from or while handling an OSError (a checkpoint writer's RuntimeError on a
      full disk): the OSError's line.
    """
    from omegaconf.errors import OmegaConfBaseException

    if isinstance(exc, ShapeverseError):
        return _user_paths(_one_line(exc))
    if isinstance(exc, OmegaConfBaseException):
        return _omegaconf_line(exc)
    if isinstance(exc, OSError):
        return oserror_line(exc)
    if isinstance(exc, RecursionError):
        where = _path_from_traceback(exc.__traceback__)
        return (f"{where + ': ' if where else ''}input nested too deeply to process (RecursionError: "
                f"{_first_line(exc)})")
    if isinstance(exc, MemoryError):
        text = str(exc).strip()
        return f"out of memory ({type(exc).__name__}{': ' + _first_line(exc) if text else ''})"
    if isinstance(exc, OverflowError):
        return f"a number is too large to compute with (OverflowError: {_first_line(exc)})"
    cause = _os_error_behind(exc)
    if cause is not None:
        # A library that turns a failed write into its own error (torch's checkpoint writer raises
        # RuntimeError after the OSError of a full disk): the OSError is what the user can act on.
        return oserror_line(cause)
    return None


def _os_error_behind(exc: BaseException) -> OSError | None:
    """The OSError an exception was raised from or while handling (its ``__cause__`` / ``__context__``
    chain), or None."""
    seen = set()
    link = exc.__cause__ or exc.__context__
    while link is not None and id(link) not in seen:
        if isinstance(link, OSError):
            return link
        seen.add(id(link))
        link = link.__cause__ or link.__context__
    return None


# ``.<stem>.XXXXXXXX.tmp<suffix>``: the temporary name atomic.atomic_output writes before renaming.
_ATOMIC_TEMPORARY = re.compile(r"\.(?P<stem>.+)\.[a-z0-9_]{8}\.tmp(?P<suffix>.*)")


_TEMPORARY_IN_TEXT = re.compile(r"(?P<dir>(?:[^\s:'\"]*/)?)\.(?P<stem>[^\s/:'\"]+)\.[a-z0-9_]{8}\.tmp"
                                r"(?P<suffix>(?:\.[A-Za-z0-9]+)?)")


def _user_paths(line: str) -> str:
    """``line`` with every atomic_output temporary name (``out/.walk.ab12cd34.tmp.usda``) replaced by the
    output the user named (``out/walk.usda``): a writer's message names the file it was given."""
    return _TEMPORARY_IN_TEXT.sub(lambda m: f"{m['dir']}{m['stem']}{m['suffix']}", line)


def _display_path(name) -> str:
    text = os.fsdecode(name) if isinstance(name, (str, bytes, os.PathLike)) else str(name)
    path = Path(text)
    match = _ATOMIC_TEMPORARY.fullmatch(path.name)
    if match:  # name the output the user asked for, not its temporary
        return str(path.with_name(match["stem"] + match["suffix"]))
    return text


def _path_from_traceback(tb) -> str | None:
    """The file being read or written where the exception was raised: the innermost frame that holds an
    open file object (or is a pathlib method on a path); None if no frame does."""
    frames = []
    while tb is not None:
        frames.append(tb.tb_frame)
        tb = tb.tb_next
    for frame in reversed(frames):
        for value in list(frame.f_locals.values()):
            if isinstance(value, io.IOBase) and isinstance(getattr(value, "name", None), (str, bytes)):
                return _display_path(value.name)
        if frame.f_code.co_filename.endswith("pathlib.py") and isinstance(frame.f_locals.get("self"), Path):
            return _display_path(frame.f_locals["self"])
    return None


def oserror_line(exc: OSError) -> str:
    """``PATH: reason`` for an OSError (``SRC -> DST: reason`` for a rename); the path is the error's own
    ``filename``, else the file open in the frame that raised it, so a full disk reads
    ``out/walk.json: No space left on device`` and not ``: No space left on device``."""
    reason = exc.strerror or _first_line(exc)
    path = _display_path(exc.filename) if exc.filename is not None else _path_from_traceback(exc.__traceback__)
    if path is None:
        return reason
    if exc.filename2 is not None:
        path = f"{path} -> {_display_path(exc.filename2)}"
    return f"{path}: {reason}"


def _omegaconf_line(exc) -> str:
    key = getattr(exc, "full_key", None)
    return f"{key}: {_first_line(exc)}" if key else _first_line(exc)


# ----------------------------------------------------------------------------------- before hydra starts
def compose_config(overrides: list[str], config_dir: Path):
    """The configuration hydra will compose for these overrides (hydra node included)."""
    from hydra import compose, initialize_config_dir

    with initialize_config_dir(config_dir=str(Path(config_dir).resolve()), version_base=None):
        return compose(config_name="config", overrides=list(overrides), return_hydra_config=True)


def _unknown_key_line(key: str) -> str:
    from dataclasses import fields

    from shapeverse_warp.config import GROUPS, Config

    group, _, rest = key.partition(".")
    if group in GROUPS and rest:
        known = sorted(f.name for f in fields(GROUPS[group]))
        where, name, prefix = group, rest, f"{group}."
    else:
        known = sorted(f.name for f in fields(Config))
        where, name, prefix = "the configuration", key, ""
    close = difflib.get_close_matches(name, known, n=1)
    hint = f" (did you mean {prefix}{close[0]}?)" if close else ""
    return f"{key}: unknown key{hint}; {where} has {', '.join(known)}"


def hydra_error_line(exc: BaseException, overrides: list[str]) -> str:
    """One line for a hydra composition or override error, naming the key and the allowed values."""
    from hydra.errors import MissingConfigException, OverrideParseException
    from omegaconf.errors import ConfigAttributeError, ConfigKeyError

    if isinstance(exc, MissingConfigException) and getattr(exc, "missing_cfg_file", None):
        missing = str(exc.missing_cfg_file)
        group, _, option = missing.rpartition("/")
        given = next((arg for arg in overrides if arg.lstrip("+~").partition("=")[0] == group), None)
        options = [o for o in (exc.options or []) if o != "schema"]
        if group and options:
            return f"{given or group}: no {group} {option!r}; {group} options are {', '.join(options)}"
        return f"{missing}: {_first_line(exc)}"
    if isinstance(exc, OverrideParseException):
        if not str(exc.override).isascii():
            return non_ascii_override_line(str(exc.override))
        return f"{exc.override}: cannot parse the override ({_first_line(exc)})"
    plain = next((arg for arg in overrides if arg.partition("=")[0] == "experiment"), None)
    if plain is not None and "No match in the defaults list" in str(exc):
        # experiment is deliberately not in the defaults list (conf/config.yaml): it is added with `+`.
        return (f"{plain}: experiments are added with a `+`: use +{plain} (e.g. `python train.py "
                "+experiment=large_bmi`; conf/experiment/ lists them)")
    cause = exc.__cause__ or exc.__context__
    key = getattr(cause, "full_key", None)
    if key and isinstance(cause, (ConfigAttributeError, ConfigKeyError)):
        return _unknown_key_line(key)
    if key:
        return f"{key}: {_first_line(cause)}"
    return _first_line(exc)


def non_ascii_override_line(override: str) -> str:
    """Hydra 1.3's override grammar takes only ASCII in an unquoted value (``hydra.run.dir=outputs/läuf`` is
    a parse error); a quoted value may hold any character. The line says how to quote it."""
    key, _, value = override.partition("=")
    quoted = f"'{value}'" if "'" not in value else f'"{value}"'
    shell = f"\"{key}={quoted}\"" if "'" not in value else f"'{key}={quoted}'"
    return (f"{override}: hydra cannot parse non-ASCII characters in an unquoted value; quote the value: "
            f"{key}={quoted} (in a shell: {shell})")


def check_fresh_run_dir(cfg, run_dir: Path | None = None) -> None:
    """A training run directory that already holds a run (``checkpoints/`` or ``metrics.csv``) is refused
    unless ``train.resume`` continues it or ``train.overwrite`` replaces it. ``run_dir``: default
    ``hydra.run.dir`` of ``cfg``.

    Raises:
        ConfigError: naming the directory and both ways out.
        RunLockedError: another live run holds the directory's lock.
    """
    from omegaconf import OmegaConf

    if run_dir is None:
        try:
            run_dir = Path(OmegaConf.select(cfg, "hydra.run.dir"))
        except Exception:  # an interpolation only hydra's job can resolve (${hydra:...}): hydra decides
            return
    from shapeverse_warp.outputs import check_unlocked

    # A live run there: refused before hydra writes its config or an overwrite removes anything. The ranks of
    # one distributed run share rank 0's lock, so only rank 0 checks.
    if int(os.environ.get("RANK", "0") or 0) == 0:
        check_unlocked(run_dir)
    resume = cfg.train.get("resume")
    if resume in (True, "true", "True"):
        pointer = Path(run_dir) / "checkpoints" / "latest"
        if not pointer.is_file():
            raise ConfigError(f"train.resume: {pointer.parent}: no checkpoint file and no checkpoints/latest "
                              "pointer (nothing to resume in this hydra.run.dir)")
        return
    if resume not in (False, None, "false", "False", ""):
        if not Path(str(resume)).expanduser().exists():
            raise ConfigError(f"train.resume: {resume} does not exist")
        return
    if cfg.train.get("overwrite"):
        return
    found = previous_run_outputs(Path(run_dir))
    if found:
        names = ", ".join(p.name + ("/" if p.is_dir() else "") for p in found)
        raise ConfigError(f"hydra.run.dir: {run_dir} already holds a run ({names}); continue it with "
                          "train.resume=true, replace it with train.overwrite=true, or choose another "
                          "hydra.run.dir")


EVALUATION_FILES = ("evaluation.json", "rollout.usdc", "report.md", "metrics.json", "preview.png")
"""Files whose presence in an evaluation's folder means it holds an earlier evaluation."""


def check_fresh_evaluation(cfg, out_dir: Path | None = None) -> None:
    """``evaluate.py`` into a folder that already holds an evaluation (``RUN/evaluation`` after training's own
    evaluation, or a second ``evaluate.py`` there) is refused unless ``train.overwrite=true`` says to replace
    it: the earlier stage, report and success table would be replaced without a word. ``out_dir``: default
    ``hydra.run.dir`` of ``cfg``.

    Raises:
        ConfigError: naming the folder, what it holds and both ways out.
    """
    from omegaconf import OmegaConf

    if cfg.train.get("overwrite"):
        return
    if out_dir is None:
        try:
            out_dir = OmegaConf.select(cfg, "hydra.run.dir")
        except Exception:  # an interpolation only hydra's job resolves (a fresh timestamped folder)
            return
        if out_dir is None:
            return
    out_dir = Path(out_dir)
    found = [name for name in EVALUATION_FILES if (out_dir / name).exists()]
    if found:
        raise ConfigError(f"hydra.run.dir: {out_dir} already holds an evaluation ({', '.join(found)}); replace it "
                          "with train.overwrite=true, or write this one elsewhere with hydra.run.dir=PATH")


def previous_run_outputs(run_dir: Path) -> list[Path]:
    """What an earlier training run left in ``run_dir``: checkpoints/, metrics.csv, TensorBoard event
    files, evaluation/."""
    if not run_dir.is_dir():
        return []
    found = [run_dir / name for name in ("checkpoints", "metrics.csv", "evaluation") if (run_dir / name).exists()]
    found += sorted(run_dir.glob("events.out.tfevents.*"))
    if found == [run_dir / "checkpoints"] and not any((run_dir / "checkpoints").iterdir()):
        return []  # an empty checkpoints/ (a run that failed before its first save)
    return found


def clear_previous_run(cfg, run_dir: Path) -> None:
    """With ``train.overwrite=true``: remove an earlier run's outputs from ``run_dir`` (rank 0 only)."""
    if not cfg.train.get("overwrite") or os.environ.get("RANK", "0") != "0":
        return
    for path in previous_run_outputs(Path(run_dir)):
        if path.is_dir() and not path.is_symlink():
            shutil.rmtree(path)
        else:
            path.unlink()
    logging.getLogger("shapeverse_warp").info("train.overwrite: removed the earlier run's outputs in %s", run_dir)


def precheck(argv: list[str], config_dir: Path, purpose: str) -> None:
    """Everything that can be checked before hydra creates the run directory; one ``error:`` line and
    exit 2 on failure (a traceback with ``HYDRA_FULL_ERROR=1``). Command lines with hydra's own flags
    (``--help``, ``--cfg``, ``-m``...) are left to hydra."""
    check_run_dir(argv)
    if any(arg.startswith("-") for arg in argv):
        return
    from shapeverse_warp.validation import validate_config

    try:
        cfg = compose_config(argv, config_dir)
    except Exception as exc:  # hydra and omegaconf raise many types for bad overrides
        if _full_errors():
            raise
        print(f"error: {hydra_error_line(exc, argv)}", file=sys.stderr)
        sys.exit(2)
    try:
        validate_config(cfg, purpose)
        check_motion_file(cfg)
        if purpose == "train":
            check_fresh_run_dir(cfg)
        else:
            check_fresh_evaluation(cfg)
        check_checkpoint_fits(cfg, purpose)
    except Exception as exc:
        _exit_with_error_line(exc)
        raise
    finally:
        from hydra.core.global_hydra import GlobalHydra

        GlobalHydra.instance().clear()


def check_motion_file(cfg) -> None:
    """A motion given as a file is read once before hydra starts: a file that cannot be loaded (bad format,
    nested too deeply, degenerate clip) is refused before the run directory exists. Embedded clips are not
    read here."""
    from omegaconf import OmegaConf

    from shapeverse_warp.motion.loaders import EMBEDDED, load_motion

    motion = OmegaConf.to_container(cfg.motion, resolve=True)
    for clip in motion.get("clips") or [motion.get("clip")]:
        if clip not in EMBEDDED:
            load_motion({**motion, "clip": clip})


def _checkpoints_to_read(cfg, purpose: str) -> list[tuple[str, str, bool]]:
    """(setting, checkpoint spec, exact) of every checkpoint the job will load: ``checkpoint`` for an
    evaluation (exact sizes), ``train.resume`` (exact) or an explicit ``train.init`` (a warm start: the
    checkpoint may have fewer observations) for training."""
    from omegaconf import OmegaConf

    if purpose == "evaluate":
        spec = cfg.get("checkpoint")
        return [("checkpoint", str(spec), True)] if spec else []
    resume = cfg.train.get("resume")
    if resume in (True, "true", "True"):
        try:
            run_dir = OmegaConf.select(cfg, "hydra.run.dir")
        except Exception:  # an interpolation only hydra's job resolves
            return []
        return [("train.resume", str(Path(run_dir) / "checkpoints"), True)]
    if resume not in (False, None, "false", "False", ""):
        return [("train.resume", str(resume), True)]
    init = str(cfg.train.get("init") or "auto").strip()
    return [] if init in ("auto", "scratch") else [("train.init", init, False)]


def check_checkpoint_fits(cfg, purpose: str) -> None:
    """A checkpoint the job would load (``checkpoint=``, ``train.resume``, ``train.init``) is read before hydra
    starts and compared with the observation and action sizes this configuration gives
    (:func:`~shapeverse_warp.env.observation.policy_sizes`): a policy of another experiment is refused in
    seconds, not after every env is built.

    Raises:
        CheckpointError: an unreadable checkpoint, or sizes that do not fit, naming the file, the setting
            and both sizes.
    """
    wanted = _checkpoints_to_read(cfg, purpose)
    if not wanted:
        return
    from shapeverse_warp.config import run_settings
    from shapeverse_warp.env.observation import policy_sizes
    from shapeverse_warp.errors import CheckpointError
    from shapeverse_warp.rl.checkpoints import ACTION_HINT, read_checkpoint, resolve_checkpoint

    run = run_settings(cfg)
    num_obs, num_actions = policy_sizes(run.env, run.sim)
    for setting, spec, exact in wanted:
        path = resolve_checkpoint(spec)
        data = read_checkpoint(path, "cpu")
        have_obs, have_actions = int(data["num_obs"]), int(data["num_actions"])
        obs_fit = have_obs == num_obs if exact else have_obs <= num_obs
        if have_actions != num_actions or not obs_fit:
            hint = ACTION_HINT if have_actions != num_actions else (
                "; pass the experiment it was trained with (+experiment=...)")
            raise CheckpointError(f"{path}: {setting}: policy has {have_obs} observations / {have_actions} "
                                  f"actions, this configuration has {num_obs} / {num_actions}{hint}")


def run_main(main, argv: list[str], config_dir: Path, purpose: str) -> int:
    """``precheck``, then the hydra ``main`` with SIGINT/SIGTERM handled; returns the exit status."""
    from shapeverse_warp.errors import one_line_warnings
    from shapeverse_warp.signals import graceful_stop

    one_line_warnings()
    try:
        check_warp_cache()
    except ConfigError as exc:
        if _full_errors():
            raise
        print(f"error: {exc}", file=sys.stderr)
        return 2
    precheck(argv, config_dir, purpose)
    with graceful_stop():
        try:
            return main() or 0
        except KeyboardInterrupt as exc:
            signum = exc.signum if isinstance(exc, Interrupted) else 2
            print(f"interrupted: {'SIGINT' if signum == 2 else 'SIGTERM'} before the job started; nothing was "
                  "saved", file=sys.stderr)
            return exit_status(signum)


def check_run_dir(argv: list[str]) -> None:
    """Check an explicit ``hydra.run.dir=PATH`` override before hydra starts.

    Hydra creates the run directory before the job runs and reports a failure there with a traceback; a
    folder under a regular file, a symbolic link loop or a dangling link on the way, or an unwritable
    folder prints one ``error: hydra.run.dir: ...`` line and exits with 2 instead. A quoted value
    (``hydra.run.dir='outputs/läuf'``) is checked without its quotes. Paths with interpolations (``${...}``)
    are left to hydra.
    """
    value = None
    for arg in argv:
        key, sep, text = arg.lstrip("+~").partition("=")
        if sep and key == "hydra.run.dir":
            value = text
    if value and len(value) >= 2 and value[0] == value[-1] and value[0] in "'\"":
        value = value[1:-1]
    if not value or "${" in value:
        return
    path = Path(value).expanduser()
    reason = _run_dir_problem(path)
    if reason is None:
        return
    if os.environ.get("HYDRA_FULL_ERROR") == "1":
        raise NotADirectoryError(f"hydra.run.dir: {path}: {reason}")
    print(f"error: hydra.run.dir: {path}: {reason}", file=sys.stderr)
    sys.exit(2)


def _run_dir_problem(path: Path) -> str | None:
    """Why hydra could not create (or use) the folder ``path``, or None."""
    inside = _inside_the_package(path)
    if inside is not None:
        return inside
    return _folder_problem(path)


def check_warp_cache() -> None:
    """``WARP_CACHE_PATH``, when set, must name a folder Warp can create and write its kernel cache in;
    else one ConfigError names the variable and the reason (Warp itself fails at its first kernel with
    ``error: /proc/warpcache: No such file or directory``, naming neither the variable nor what to do).

    Raises:
        ConfigError: ``WARP_CACHE_PATH: VALUE: reason; ...``.
    """
    value = os.environ.get("WARP_CACHE_PATH")
    if not value:
        return
    reason = _folder_problem(Path(value).expanduser())
    if reason is not None:
        raise ConfigError(f"WARP_CACHE_PATH: {value}: {reason}; point the variable at a writable folder or unset "
                          "it (Warp then caches its kernels in ~/.cache/warp)")


def _folder_problem(path: Path) -> str | None:
    """Why the folder ``path`` cannot be created (or used): a file, a symbolic link loop or a dangling link
    on the way, a folder that is not writable or on a pseudo file system; None when it can."""
    # Each prefix of the path, shortest first: the first that cannot be followed is the one at fault.
    existing = None
    for prefix in [*reversed(path.parents), path]:
        try:
            os.stat(prefix)
        except FileNotFoundError:
            if os.path.islink(prefix):
                return f"{prefix} is a symbolic link to {os.readlink(prefix)}, which does not exist"
            break
        except OSError as exc:
            if exc.errno == errno.ELOOP:
                return f"{prefix} is a symbolic link loop ({exc.strerror})"
            if exc.errno == errno.ENOTDIR:
                return f"{existing} is not a directory"
            return f"{prefix}: {exc.strerror or exc}"
        existing = prefix
    if existing is None:
        return None
    if not existing.is_dir():
        return f"{existing} is not a directory"
    if not os.access(existing, os.W_OK | os.X_OK):
        return f"{existing} is not writable"
    return _cannot_create_in(existing)


def _inside_the_package(path: Path) -> str | None:
    """A run directory that is, or resolves (through symbolic links on the way) into, the package's own folder
    (``shapeverse_warp/``: the shipped policies in ``data/policies``, the embedded clips) is refused: a run
    there would write checkpoints, metrics and an evaluation among the installed files."""
    package = Path(os.path.realpath(Path(__file__).parent))
    real = Path(os.path.realpath(path))
    if real != package and package not in real.parents:
        return None
    shown = f"{path} resolves to {real}, which" if Path(os.path.abspath(path)) != real else f"{path}"
    return (f"{shown} is inside the package's own folder {package} (its shipped policies and data); choose a "
            "run directory outside it")


def _cannot_create_in(folder: Path) -> str | None:
    """Why no folder can be created in ``folder`` (a pseudo file system such as /proc or /sys, a read-only
    mount, a full disk), found by creating and removing an empty one; None when that works. Permission bits
    alone do not tell: root passes ``os.access`` on /proc, where mkdir then fails inside hydra."""
    import tempfile

    try:
        probe = tempfile.mkdtemp(prefix=".shapeverse_probe_", dir=folder)
    except OSError as exc:
        kind = _pseudo_file_system(folder)
        what = f" ({kind}, a pseudo file system)" if kind else ""
        return f"{folder}{what} is not writable: creating a folder there fails ({exc.strerror or exc})"
    try:
        os.rmdir(probe)
    except OSError:
        pass
    return None


_PSEUDO_FILE_SYSTEMS = {"proc", "sysfs", "devtmpfs", "devpts", "cgroup", "cgroup2", "debugfs", "tracefs",
                        "securityfs", "pstore", "bpf", "configfs", "fusectl", "mqueue", "hugetlbfs"}


def _pseudo_file_system(folder: Path) -> str | None:
    """The type of the pseudo file system ``folder`` lies on (``proc``, ``sysfs``...), from /proc/mounts;
    None for an ordinary one or when that cannot be read."""
    try:
        mounts = Path("/proc/mounts").read_text().splitlines()
    except OSError:
        return None
    real = os.path.realpath(folder)
    best, kind = "", None
    for line in mounts:
        fields = line.split()
        if len(fields) < 3:
            continue
        point = fields[1].replace("\\040", " ")
        inside = real == point or real.startswith(point.rstrip("/") + "/")
        if inside and len(point) > len(best):
            best, kind = point, fields[2]
    return kind if kind in _PSEUDO_FILE_SYSTEMS else None


def quiet_warp() -> None:
    """Silence Warp's banner and per-module load messages (warnings still show); ``SHAPEVERSE_VERBOSE=1``
    keeps them."""
    if os.environ.get("SHAPEVERSE_VERBOSE") == "1":
        return
    import warp as wp

    wp.config.log_level = logging.WARNING
