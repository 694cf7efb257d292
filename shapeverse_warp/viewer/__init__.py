"""shapeverse_warp.viewer: the browser viewer (viser) of a written stage or a live rollout, and its HTML export.

It sits above ``io/`` (which writes and reads the stages) and ``analysis/`` (the gait curves it draws);
nothing in the package imports it but the command line (``shapeverse view``). viser is imported inside the
functions, so importing this package is cheap.
"""
