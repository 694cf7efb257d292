"""shapeverse_warp.analysis: gait events, knee flexion, COM excursion, tracking metrics and the report.

Pure NumPy on :class:`~shapeverse_warp.io.rollout.Rollout` records. ``write_report`` (and the plots) import
matplotlib, so they are loaded on first use.
"""

from shapeverse_warp.analysis.gait import GaitResult, analyze_gait, knee_flexion, whole_body_com
from shapeverse_warp.analysis.metrics import success_rate, tracking_metrics
from shapeverse_warp.errors import AnalysisError

__all__ = [
    "AnalysisError",
    "GaitResult",
    "analyze_gait",
    "knee_flexion",
    "success_rate",
    "tracking_metrics",
    "whole_body_com",
    "write_report",
]


def __getattr__(name):
    if name == "write_report":
        from shapeverse_warp.analysis.report import write_report

        return write_report
    raise AttributeError(f"module 'shapeverse_warp.analysis' has no attribute {name!r}")
