"""shapeverse_warp.rl."""
