"""`FrameGraph`: one frame's launches captured once in a Warp graph and replayed, for the caller that owns the
frame (the env captures its whole step; tracking and the benchmarks capture physics plus the state commit).

A graph records array addresses, so what it launches must read and write the same arrays on every replay:
with a state pair, step ``state_0 → state_1`` and copy the result back (``state_0.assign(state_1)``) inside
the captured frame. Writing into the captured arrays (targets, actions, hold coordinates) keeps the graph
valid; changing a launch argument passed by value (a Python float such as θ's sampling probability),
replacing an array, or telling the solver about a model change (``CharacterWorlds.set_bodies``,
``set_root_hold``) must be followed by :meth:`invalidate`.
"""

from __future__ import annotations

from collections.abc import Callable

import warp as wp

__all__ = ["FrameGraph"]


class FrameGraph:
    """Capture ``launches`` on the first :meth:`launch` and replay it afterwards.

    Args:
        device: the Warp device the launches run on.
        enabled: capture at all (False: every call runs ``launches`` directly, e.g. MuJoCo C or
            ``use_graph`` off).
    """

    def __init__(self, device, enabled: bool = True):
        self.device = wp.get_device(device)
        self.enabled = bool(enabled)
        self._graph = None

    def launch(self, launches: Callable[[], None]) -> None:
        """Run one frame: replay the captured graph, capturing ``launches`` first when there is none."""
        if not self.enabled:
            launches()
            return
        if self._graph is None:
            with wp.ScopedCapture(device=self.device) as capture:
                launches()
            self._graph = capture.graph
        wp.capture_launch(self._graph)

    def invalidate(self) -> None:
        """Drop the captured graph; the next :meth:`launch` captures again."""
        self._graph = None
