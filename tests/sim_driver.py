"""The caller's side of a ``CharacterWorlds`` for tests: the state pair, the control and the one frame graph.

``CharacterWorlds`` keeps no state; this is what a caller (the env, ``sim/tracking.py``) holds, bundled so
a test reads like the experiment it runs. Attributes it does not define (``body_pos``, ``solver``,
``world_count``, ...) are the worlds'.
"""

from shapeverse_warp.sim.graph import FrameGraph


class SimDriver:
    """Steps ``worlds`` frame by frame from its own ``state`` with its own ``control``.

    Args:
        worlds: a ``CharacterWorlds``.
    """

    def __init__(self, worlds):
        self.worlds = worlds
        self.state, self.state_next = worlds.state(), worlds.state()
        self.control = worlds.control()
        self.graph = FrameGraph(worlds.device, enabled=worlds.cfg.use_graph and worlds.graph_supported())

    def __getattr__(self, name):
        return getattr(self.worlds, name)

    def _frame(self):
        self.worlds.step(self.state, self.state_next, self.control)
        self.state.assign(self.state_next)

    def step(self):
        """One policy frame (captured on the first call where graphs are supported)."""
        self.graph.launch(self._frame)

    def read_state(self):
        self.worlds.read_state(self.state)

    def set_state(self, *args):
        """``CharacterWorlds.set_state`` on this driver's state and control (mask, root_pos, ...)."""
        self.worlds.set_state(self.state, self.control, *args)

    def set_root_hold(self, world_mask, hold_coords=None):
        self.worlds.set_root_hold(self.control, world_mask, hold_coords)
        self.graph.invalidate()

    def set_bodies(self, bodies, **kwargs):
        self.worlds.set_bodies(bodies, control=self.control, **kwargs)
        self.graph.invalidate()
