"""shapeverse_warp.sim."""
