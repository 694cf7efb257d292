"""`shapeverse usd ...`: inspect a written stage and draw its preview.

    shapeverse usd summary out/walk.usdc [--json summary.json]
    shapeverse usd preview out/walk.usdc --png out/walk.png [--frames 6] [--overlay]
"""

from __future__ import annotations

import json


def _summary(args) -> int:
    from shapeverse_warp.io.atomic import atomic_output
    from shapeverse_warp.io.usd import read_stage_summary

    summary = read_stage_summary(args.path)
    brief = {
        "path": str(args.path),
        "prim_count": summary["prim_count"],
        "up_axis": summary["up_axis"],
        "meters_per_unit": summary["meters_per_unit"],
        "fps": summary["time_codes_per_second"],
        "time_codes": [summary["start_time_code"], summary["end_time_code"]],
        "layer_data": {k: v if isinstance(v, (str, int, float, bool)) else list(v)
                       for k, v in summary["layer_data"].items()},  # fmt: skip
        "characters": [
            {
                "name": c["name"],
                "metadata": c["metadata"],
                "reward_terms": sorted(c["reward_terms"]),
                "capsules": len(c["capsules"]),
            }
            for c in summary["characters"]
        ],
        "ghosts": [g["name"] for g in summary["ghosts"]],
    }
    text = json.dumps(brief, indent=2, default=float)
    if args.json:
        with atomic_output(args.json) as tmp:
            tmp.write_text(text + "\n")
    print(text)
    return 0


def _preview(args) -> int:
    from shapeverse_warp.io.preview import write_preview_png

    path = write_preview_png(
        args.path, args.png, frames=args.frames, layout="overlay" if args.overlay else "side_by_side"
    )
    print(path)
    return 0


def register(subparsers) -> None:
    """Add the ``usd`` command and its ``summary`` and ``preview`` subcommands."""
    usd = subparsers.add_parser("usd", help="inspect a USD stage written by the exporter, draw its preview")
    sub = usd.add_subparsers(dest="usd_command", metavar="SUBCOMMAND", required=True)
    summary = sub.add_parser("summary", help="prim count, time range, metadata per character")
    summary.add_argument("path")
    summary.add_argument("--json", help="also write the summary to this JSON file")
    summary.set_defaults(func=_summary)
    preview = sub.add_parser("preview", help="filmstrip PNG drawn from the stage's own transforms")
    preview.add_argument("path")
    preview.add_argument("--png", required=True, help="output PNG")
    preview.add_argument("--frames", type=int, default=6, help="number of panels")
    preview.add_argument("--overlay", action="store_true", help="draw characters on top of each other")
    preview.set_defaults(func=_preview)
