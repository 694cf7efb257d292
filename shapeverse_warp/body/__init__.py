"""shapeverse_warp.body."""
