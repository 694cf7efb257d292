"""Progress bars of the long stages (rollouts, drawing, the report): one look for all of them, on stderr,
with an ETA from a smoothed rate.

tqdm's ETA divides what is left by its rate estimate; with ``SMOOTHING`` = 0.05 that estimate is an
exponential mean over the last ≈ 20 updates instead of tqdm's default 0.3 (≈ 3 updates), so one slow step
on shared cores does not swing the ETA (the main job's swung 12-38 minutes).
"""

from __future__ import annotations

import sys

SMOOTHING = 0.05
"""tqdm's ``smoothing``: weight of the newest step in the rate behind the ETA."""


def bar(iterable=None, desc: str | None = None, total: int | None = None, unit: str = "it",
        disable: bool = False, leave: bool = False, **kwargs):
    """A tqdm bar (on stderr, smoothed ETA); ``disable`` hides it."""
    from tqdm import tqdm

    return tqdm(iterable=iterable, desc=desc, total=total, unit=unit, disable=disable, leave=leave, file=sys.stderr,
                dynamic_ncols=True, smoothing=SMOOTHING, **kwargs)


HEARTBEAT_S = 8.0
"""A stage without its own bar says it is still running this often [s] (no stage silent for 10 s)."""


class heartbeat:  # noqa: N801 (used as a context manager, like a function)
    """``with heartbeat("building 45 envs"):`` logs ``building 45 envs: still running (8 s)`` every
    ``every`` seconds until the block ends, for a stage that has no bar (building the envs: Warp and Newton
    give no progress). Nothing is printed for a block shorter than ``every``, nor at all with ``disable``."""

    def __init__(self, what: str, every: float = HEARTBEAT_S, logger=None, disable: bool = False):
        import logging
        import threading

        self.what, self.every, self.disable = what, float(every), bool(disable)
        self.log = logger or logging.getLogger("shapeverse_warp")
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True, name="heartbeat")

    def _run(self) -> None:
        import time

        start = time.time()
        while not self._stop.wait(self.every):
            self.log.info("%s: still running (%.0f s)", self.what, time.time() - start)

    def __enter__(self):
        if not self.disable:
            self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        if not self.disable:
            self._thread.join(timeout=1.0)
