"""shapeverse_warp.analysis."""
