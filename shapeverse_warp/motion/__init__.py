"""shapeverse_warp.motion."""
