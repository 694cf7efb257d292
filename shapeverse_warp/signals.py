"""Graceful stop of a training run: SIGINT / SIGTERM finish the current iteration, save a checkpoint, exit.

:func:`graceful_stop` (used by ``train.py``) installs the handlers. While a training loop runs
(:func:`defer`), a first signal is only recorded: the runner polls :func:`stop_requested` after each
iteration, saves a checkpoint and raises :class:`TrainingStopped`, which the entry point prints as one line
and turns into exit status 128 + signal (130 for SIGINT, 143 for SIGTERM). Outside the loop (building the
envs, the evaluation at the end), or on a second signal, :class:`Interrupted` is raised at once.
"""

from __future__ import annotations

import contextlib
import signal
from collections.abc import Iterator
from pathlib import Path

_state = {"signum": None, "deferring": 0, "installed": False, "shielded": 0, "held": None}


class Interrupted(KeyboardInterrupt):
    """A signal that arrived where no checkpoint could be saved (or a second one)."""

    def __init__(self, signum: int):
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


class TrainingStopped(Exception):
    """Training stopped on a signal after saving a checkpoint at ``iteration``."""

    def __init__(self, signum: int, iteration: int, checkpoint: Path | None):
        self.signum = signum
        self.iteration = iteration
        self.checkpoint = checkpoint
        where = f"checkpoint {checkpoint}" if checkpoint is not None else "no log directory, nothing saved"
        super().__init__(f"stopped by {signal.Signals(signum).name} after iteration {iteration}: {where}")


def _handler(signum, frame) -> None:
    if _state["deferring"] and _state["signum"] is None:
        _state["signum"] = signum
        return
    if _state["shielded"]:
        # A checkpoint is being written: raising inside it (torch's writer turns the exception into a
        # RuntimeError) would end the run with a traceback and exit 1. Held until the write is complete.
        _state["held"] = _state["held"] or signum
        return
    raise Interrupted(signum)


@contextlib.contextmanager
def shielded() -> Iterator[None]:
    """A block that a signal must not cut in two (a checkpoint write). A signal arriving inside is held: at
    the block's end it is dropped when the run is already stopping on a recorded signal (the stop path
    raises :class:`TrainingStopped` with that one), else raised as :class:`Interrupted`."""
    _state["shielded"] += 1
    try:
        yield
    finally:
        _state["shielded"] -= 1
        held = _state["held"]
        if not _state["shielded"] and held is not None:
            _state["held"] = None
            if _state["signum"] is None:
                raise Interrupted(held)


@contextlib.contextmanager
def graceful_stop() -> Iterator[None]:
    """Install the SIGINT and SIGTERM handlers for the duration of the block (main thread only)."""
    previous = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)}
    for sig in previous:
        signal.signal(sig, _handler)
    _state.update(signum=None, installed=True, held=None)
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        _state["installed"] = False


def defer(on: bool) -> None:
    """Enter (``on``) or leave a training loop that polls :func:`stop_requested`: inside, a first signal
    is recorded, not raised."""
    _state["deferring"] = max(0, _state["deferring"] + (1 if on else -1))


def pending() -> int | None:
    """The signal recorded on this process (no agreement between ranks), or None."""
    return _state["signum"]


def stop_requested(distributed=None) -> int | None:
    """The signal number to stop on, or None. In a distributed run every rank must call it at the same
    point: the ranks agree (any rank's signal stops them all, at the same iteration)."""
    signum = _state["signum"]
    if distributed is not None and getattr(distributed, "world_size", 1) > 1:
        import torch

        # (ranks signalled, sum of their signal numbers): all-reduced, the same on every rank.
        flag = torch.tensor([float(signum is not None), float(signum or 0)], device=distributed.device)
        count, total = distributed.all_reduce_sum(flag).tolist()
        if count == 0:
            return None
        mean = total / count
        signum = int(mean) if mean == int(mean) else int(signal.SIGTERM)
    return signum


def exit_status(signum: int) -> int:
    """The shell's status for a process ended by ``signum``: 128 + the signal number."""
    return 128 + int(signum)
