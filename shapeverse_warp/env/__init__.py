"""shapeverse_warp.env."""
