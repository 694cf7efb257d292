"""shapeverse_warp: physics-based characters of varied body shapes, on NVIDIA Warp and Newton.

Subpackages: ``body`` (β → capsule characters), ``motion`` (clips, loaders, retargeting), ``sim`` (the
Newton adapter, the only place that imports newton), ``env`` (the VecEnv), ``rl`` (PPO), ``io`` (USD
export), ``analysis`` (gait metrics and reports) and ``kernels`` (Warp kernels with NumPy twins).
"""

__version__ = "0.1.0"
