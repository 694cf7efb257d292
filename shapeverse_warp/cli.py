"""`shapeverse ...` / `python -m shapeverse_warp ...`: the command-line interface.

Each subcommand lives in the module that owns it and exposes ``register(subparsers)``, which adds its
parser and sets ``func`` (called with the parsed arguments, returns an exit code). Errors that reach the
user (:class:`~shapeverse_warp.errors.ShapeverseError`, OSError naming its path, RecursionError, MemoryError,
OverflowError: :func:`shapeverse_warp.entry.error_line`) print one line and exit 2; a traceback only with
``--debug``.
"""

from __future__ import annotations

import argparse
import importlib
import os
import re
import sys

from shapeverse_warp.errors import one_line_warnings

# Modules that provide subcommands, in help order. A module that is absent is skipped, so the CLI works
# while parts of the package are being built.
SUBCOMMAND_MODULES = (
    "shapeverse_warp.body.cli",
    "shapeverse_warp.motion.cli",
    "shapeverse_warp.io.cli",
    "shapeverse_warp.viewer.cli",
)


def _info(args) -> int:
    import importlib.metadata as md

    import warp as wp

    def version(dist):
        try:
            return md.version(dist)
        except md.PackageNotFoundError:
            return "not installed"

    print("shapeverse_warp", version("shapeverse_warp"))
    for dist in ("warp-lang", "newton", "mujoco", "mujoco-warp", "torch", "usd-core", "anny", "hydra-core"):
        print(f"{dist:12s} {version(dist)}")
    wp.init()
    devices = [str(d) for d in wp.get_devices()]
    print("warp devices", ", ".join(devices))
    print("kernel cache", wp.config.kernel_cache_dir)
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="shapeverse", description=__doc__.splitlines()[0])
    parser.add_argument("--debug", action="store_true", help="show full tracebacks on errors")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    info = sub.add_parser("info", help="versions, Warp devices and the kernel cache location")
    info.set_defaults(func=_info)
    for name in SUBCOMMAND_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name != name:
                raise
            continue
        module.register(sub)
    return parser


# A value that starts with "-" but is a number or a comma-separated list of numbers ("-0.9,1.7", "-inf").
_NEGATIVE_VALUE = re.compile(r"-\s*(\d|\.\d|inf|nan)[^=\s]*", re.IGNORECASE)


def _value_options(parser: argparse.ArgumentParser) -> set[str]:
    """Option strings (of the parser and every subparser) that take exactly one value."""
    options = set()
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub in action.choices.values():
                options |= _value_options(sub)
        elif action.option_strings and action.nargs is None and not isinstance(
                action, (argparse._StoreConstAction, argparse._CountAction)):
            options.update(action.option_strings)
    return options


def join_negative_values(argv: list[str], options: set[str]) -> list[str]:
    """``--betas -0.9,1.7`` -> ``--betas=-0.9,1.7`` for options that take a value: argparse would take a
    value starting with "-" for an option (only plain negative numbers like ``-1.7`` pass)."""
    out: list[str] = []
    index = 0
    while index < len(argv):
        arg = argv[index]
        if (arg in options and index + 1 < len(argv) and arg.startswith("--")
                and _NEGATIVE_VALUE.fullmatch(argv[index + 1])):
            out.append(f"{arg}={argv[index + 1]}")
            index += 2
            continue
        out.append(arg)
        index += 1
    return out


# A Warp device name: cpu, cuda or cuda:N.
_DEVICE = re.compile(r"cpu|cuda(:\d+)?")


def check_device(device: str, option: str = "--device") -> str:
    """``device`` if Warp has it; else ShapeverseError naming the option and the devices Warp sees (Warp's
    own ``ValueError: Invalid device identifier`` would reach the user as a traceback)."""
    from shapeverse_warp.errors import ConfigError

    if not isinstance(device, str) or not _DEVICE.fullmatch(device):
        raise ConfigError(f"{option}: {device!r} is not a Warp device (cpu, cuda or cuda:N)")
    if device == "cpu":
        return device
    import warp as wp

    wp.init()
    count = wp.get_cuda_device_count()
    index = int(device.partition(":")[2] or 0)
    if index >= count:
        seen = ", ".join(str(d) for d in wp.get_devices())
        raise ConfigError(f"{option}: {device!r} but Warp sees {count} CUDA device{'s' if count != 1 else ''} "
                          f"(devices: {seen})")
    return device


def _debug(args) -> bool:
    return bool(getattr(args, "debug", False) or os.environ.get("SHAPEVERSE_DEBUG"))


def main(argv: list[str] | None = None) -> int:
    """Run one subcommand. An exception that reaches the user (``entry.error_line``: ShapeverseError,
    OSError naming its path, RecursionError, MemoryError, OverflowError) prints one ``error: ...`` line and
    returns 2; ``--debug`` (or ``SHAPEVERSE_DEBUG=1``) shows the traceback instead. Other exceptions are
    bugs and keep their traceback. SIGINT (Ctrl-C) or SIGTERM print one ``interrupted: ...`` line and return
    130 / 143; outputs being written are removed (``atomic_output``), earlier ones keep their bytes."""
    from shapeverse_warp.entry import check_warp_cache, error_line, quiet_warp

    quiet_warp()
    one_line_warnings()
    parser = build_parser()
    argv = sys.argv[1:] if argv is None else list(argv)
    args = parser.parse_args(join_negative_values(argv, _value_options(parser)))
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    from shapeverse_warp.signals import Interrupted, exit_status, graceful_stop

    try:
        # SIGINT and SIGTERM raise Interrupted wherever the command is: every output is written through
        # atomic_output, whose temporary is removed on the way out, so nothing is left half-written.
        import contextlib
        import threading

        # Signal handlers can only be installed from the main thread (cli.main called from a thread: none).
        handled = graceful_stop() if threading.current_thread() is threading.main_thread() else contextlib.nullcontext()
        with handled:
            check_warp_cache()
            if getattr(args, "device", None) is not None:
                check_device(args.device)
            return int(args.func(args) or 0)
    except KeyboardInterrupt as exc:
        if _debug(args):
            raise
        signum = exc.signum if isinstance(exc, Interrupted) else 2
        print(f"interrupted: {'SIGINT' if signum == 2 else 'SIGTERM'} during '{_command_name(args)}'; "
              "no output was left half-written (an output file is replaced whole or not at all)", file=sys.stderr)
        return exit_status(signum)
    except Exception as exc:
        line = error_line(exc)
        if line is None or _debug(args):
            raise
        print(f"error: {line}", file=sys.stderr)
        return 2


def _command_name(args) -> str:
    """``motion retarget``, ``body``...: the subcommand the user ran."""
    words = [getattr(args, "command", None)]
    words += [value for key, value in sorted(vars(args).items()) if key.endswith("_command") and key != "command"]
    return " ".join(str(w) for w in words if w) or "shapeverse"


if __name__ == "__main__":
    sys.exit(main())
