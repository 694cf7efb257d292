"""`shapeverse usd ...`: inspect a written stage and draw its preview (`shapeverse view` is in the viewer).

    shapeverse usd summary out/walk.usdc [--json summary.json]
    shapeverse usd preview out/walk.usdc out/walk.png [--frames 6] [--overlay]     (or --png out/walk.png)
    shapeverse usd preview out/walk.usdc out/walk.gif [--fps 15] [--overlay]       (animated)
"""

from __future__ import annotations

import json
import os


def _plain(value):
    """JSON-ready copy of a value read from a stage (NumPy arrays, Vt arrays, nested dicts)."""
    import numpy as np

    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (str, bool, int, float)) or value is None:
        return value
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    try:
        return [_plain(v) for v in value]
    except TypeError:
        return str(value)


def _character_brief(c: dict, fps: float) -> dict:
    meta = {k: v for k, v in c["metadata"].items() if k != "done"}
    stop = int(c.get("termination_frame", -1))
    return {
        "name": c["name"],
        "display_name": meta.get("name", c["name"]),
        "height_m": meta.get("height_m"),
        "mass_kg": meta.get("mass_kg"),
        "bmi": meta.get("bmi"),
        "theta": meta.get("theta"),
        "frames": int(c.get("frame_count", 0)),
        "done_recorded": "done" in c,
        "termination_frame": stop if stop >= 0 else None,
        "terminated_at_s": stop / fps if stop >= 0 else None,
        "metadata": _plain(meta),
        "reward_terms": sorted(c["reward_terms"]),
        "capsules": len(c["capsules"]),
    }


# Layer data items shown in the first line of the text summary (the others get a line each).
_LAYER_SHOWN = ("generator", "clip", "fps", "character_count", "frame_count", "character_names",
                "character_spacing_m")  # fmt: skip


def _num(value, digits: int) -> str:
    return "–" if value is None else f"{float(value):.{digits}f}"


def summary_text(brief: dict) -> str:
    """The human-readable summary printed by ``shapeverse usd summary``: one line per character."""
    fps = brief["fps"]
    t0, t1 = brief["time_codes"]
    chars = brief["characters"]
    data = brief["layer_data"]
    lines = [
        f"{brief['path']}: {len(chars)} characters, {int(t1 - t0) + 1} frames at {fps:g} Hz "
        f"({t0 / fps:.2f}–{t1 / fps:.2f} s), clip {data.get('clip', '?')}, {brief['prim_count']} prims, "
        f"{brief['up_axis']}-up, {brief['meters_per_unit']:g} m/unit"
    ]
    if data.get("generator"):
        lines.append(f"generator: {data['generator']}")
    for key, value in data.items():
        if key not in _LAYER_SHOWN:
            lines.append(f"{key}: {json.dumps(value)}")
    width = max([len("character")] + [len(str(c["display_name"])) for c in chars])
    lines.append(f"{'character':<{width}}  height [m]  mass [kg]   BMI     θ  frames  terminated")
    for c in chars:
        if c["termination_frame"] is not None:
            stop = f"at {c['terminated_at_s']:.2f} s (frame {c['termination_frame']})"
        else:
            stop = "no" if c["done_recorded"] else "not recorded"
        lines.append(
            f"{str(c['display_name']):<{width}}  {_num(c['height_m'], 3):>10}  {_num(c['mass_kg'], 1):>9}  "
            f"{_num(c['bmi'], 1):>4}  {_num(c['theta'], 2):>4}  {c['frames']:>6}  {stop}"
        )
    terms = sorted({t for c in chars for t in c["reward_terms"]})
    lines.append(f"reward terms: {', '.join(terms) if terms else 'none'}")
    lines.append(f"reference ghosts: {len(brief['ghosts'])}")
    return "\n".join(lines)


def _summary(args) -> int:
    from shapeverse_warp.atomic import atomic_output
    from shapeverse_warp.io.usd_read import read_stage_summary
    from shapeverse_warp.outputs import check_outputs

    check_outputs({"--json": args.json}, inputs={"stage": args.path})
    summary = read_stage_summary(args.path)
    fps = summary["time_codes_per_second"]
    brief = {
        "path": str(args.path),
        "prim_count": summary["prim_count"],
        "up_axis": summary["up_axis"],
        "meters_per_unit": summary["meters_per_unit"],
        "fps": fps,
        "time_codes": [summary["start_time_code"], summary["end_time_code"]],
        "layer_data": _plain(summary["layer_data"]),
        "characters": [_character_brief(c, fps) for c in summary["characters"]],
        "ghosts": [g["name"] for g in summary["ghosts"]],
    }
    if args.json:
        with atomic_output(args.json) as tmp:
            tmp.write_text(json.dumps(brief, indent=2) + "\n")
    print(summary_text(brief))
    return 0


def _preview_output(args) -> str:
    """The preview's output: the positional OUT or ``--png`` (either, not two different files)."""
    from shapeverse_warp.errors import ConfigError

    given = [p for p in (args.out, args.png) if p]
    if not given:
        raise ConfigError("usd preview: give the output file (OUT.png for a filmstrip, OUT.gif for an "
                          "animation, or --png OUT.png)")
    if len(given) == 2 and given[0] != given[1]:
        raise ConfigError(f"usd preview: two outputs, {given[0]} and --png {given[1]}; give one")
    out = given[0]
    suffix = os.path.splitext(out)[1].lower()
    if args.png and suffix != ".png":
        raise ConfigError(f"--png: {out}: a filmstrip is a .png file")
    if suffix not in (".png", ".gif"):
        raise ConfigError(f"usd preview: {out}: the output is a .png (filmstrip) or a .gif (animation)")
    return out


def _preview(args) -> int:
    from shapeverse_warp.io.preview import write_preview_gif, write_preview_png
    from shapeverse_warp.io.usd_read import find_stage
    from shapeverse_warp.outputs import check_outputs

    out = _preview_output(args)
    stage = find_stage(args.path)
    check_outputs({"OUT" if args.out else "--png": out}, inputs={"stage": stage})
    from shapeverse_warp.io.usd_read import read_stage_summary

    layout = "overlay" if args.overlay else "side_by_side"
    # What an evaluation's stage shows (the rollouts from clip time 0 and their MPJPE) labels the picture too.
    shows = read_stage_summary(stage)["layer_data"].get("shows")
    label = str(shows).replace(" / ", "\n") if shows else None
    if out.lower().endswith(".gif"):
        path = write_preview_gif(stage, out, fps=args.fps, layout=layout, width_px=args.width, colors=args.colors,
                                 label=label, progress=True)
    else:
        path = write_preview_png(stage, out, frames=args.frames, layout=layout, label=label, progress=True)
    print(path)
    return 0


def register(subparsers) -> None:
    """Add the ``usd`` command (``summary`` and ``preview`` subcommands)."""
    usd = subparsers.add_parser("usd", help="inspect a USD stage written by the exporter, draw its preview")
    sub = usd.add_subparsers(dest="usd_command", metavar="SUBCOMMAND", required=True)
    summary = sub.add_parser(
        "summary", help="frames, time range, and per character: height, mass, BMI, θ, frames, termination"
    )
    summary.add_argument("path")
    summary.add_argument("--json", help="also write the summary (with every metadata item) to this JSON file")
    summary.set_defaults(func=_summary)
    preview = sub.add_parser("preview", help="a filmstrip PNG (OUT.png) or an animated GIF (OUT.gif) drawn from "
                             "the stage's own transforms; one file, the one named")
    preview.add_argument("path", help="a stage, or a run directory (its rollout.usdc)")
    preview.add_argument("out", nargs="?", help="output: .png (filmstrip) or .gif (animation)")
    preview.add_argument("--png", help="output PNG (the same as a positional OUT.png)")
    preview.add_argument("--frames", type=int, default=6, help="number of panels (PNG)")
    preview.add_argument("--fps", type=float, default=15.0, help="frames per second of a .gif animation")
    preview.add_argument("--width", type=int, default=720, help="width of a .gif animation [pixels]")
    preview.add_argument("--colors", type=int, default=64, help="palette size of a .gif (2..256; fewer: smaller)")
    preview.add_argument("--overlay", action="store_true", help="draw characters on top of each other")
    preview.set_defaults(func=_preview)
