"""shapeverse_warp.io."""
