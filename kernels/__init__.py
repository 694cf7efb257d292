"""Warp kernels of shapeverse_warp (installed as ``shapeverse_warp.kernels``).

Three layers, as in Newton: maths in ``@wp.func``, thin ``@wp.kernel`` wrappers that call them, and
Python launchers (in this package's modules or in ``shapeverse_warp``) that call ``wp.launch``. Nothing here
imports an engine. Every kernel module ``kernels/<name>.py`` has a NumPy twin ``kernels/twins/<name>.py``
that the tests compare it with.
"""
