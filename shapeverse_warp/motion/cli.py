"""`shapeverse motion info FILE` and `shapeverse motion retarget --motion walk [body] --json out.json`."""

from __future__ import annotations

import contextlib
import json
import math
import re

import numpy as np

from shapeverse_warp import maths as rm
from shapeverse_warp.body import skeleton
from shapeverse_warp.errors import ConfigError, MotionFormatError

MAX_OUTPUT_FPS = 1000.0
"""Highest ``--fps`` of ``motion retarget`` [Hz]."""
MAX_CYCLES = 1000
"""Most ``--cycles`` of ``motion retarget``."""
MAX_OUTPUT_FRAMES = 1_000_000
"""Most frames ``motion retarget`` writes (duration x cycles x fps)."""
# Values that start with "-" but are not options: numbers and lists of them (--betas -0.9,1.7) and signed
# axes (--forward -x), so that they need no "=".
_VALUE_LIKE = re.compile(r"^-(\d|\.\d|inf|nan|[xyz]$)", re.IGNORECASE)


def _add_loader_arguments(parser) -> None:
    group = parser.add_argument_group("reading motion files")
    group.add_argument("--unit", metavar="U", help="file units: m, cm, mm, inch, cmu or metres per unit "
                                                   "(default: detected from the leg length)")
    group.add_argument("--up", metavar="AXIS", help="the file's up axis: x, y, z, -x, -y, -z "
                                                    "(default: detected from the motion)")
    group.add_argument("--forward", metavar="AXIS", help="the file's forward axis (default: the travel "
                                                         "direction, else the facing direction)")
    group.add_argument("--joint-map", metavar="FILE", help="JSON/YAML {file joint: canonical body} for rigs "
                                                           "the built-in maps do not cover")
    group.add_argument("--ground-contact", metavar="MODE", choices=("auto", "on", "off"),
                       help="ground-contact cleanup: auto (on for motion files), on, off (default: "
                            "motion.ground_contact, else auto)")
    parser._negative_number_matcher = _VALUE_LIKE  # argparse's hook for values that look like options


def _load(args, name):
    from shapeverse_warp.motion.loaders import load_motion

    return load_motion(name, unit=args.unit, up=args.up, forward=args.forward, joint_map=args.joint_map,
                       ground_contact=args.ground_contact)


def register(subparsers) -> None:
    """Add the ``motion`` command and its subcommands."""
    from shapeverse_warp.body import select

    parser = subparsers.add_parser("motion", help="reference motions: inspect and retarget")
    sub = parser.add_subparsers(dest="motion_command", metavar="SUBCOMMAND")
    info = sub.add_parser("info", help="frames, fps, duration, units, axes, joints mapped / dropped of a clip")
    info.add_argument("motion", metavar="FILE", help="embedded clip (walk, run, walk_mocap) or a motion file")
    info.add_argument("--json", metavar="PATH", help="also write the summary as JSON")
    _add_loader_arguments(info)
    info.set_defaults(func=_info)
    retarget = sub.add_parser("retarget", help="retarget a clip to a body, write per-frame reference data")
    retarget.add_argument("--motion", default="walk", help="embedded clip (walk, run, walk_mocap) or a motion file")
    retarget.add_argument("--cycles", type=str, default="1", help="clip cycles to write (looping clips)")
    retarget.add_argument("--fps", type=str, default=None, help="output frame rate [Hz] (default the clip's)")
    retarget.add_argument("--json", metavar="PATH", help="per-frame reference data (JSON)")
    retarget.add_argument("--usd", metavar="PATH", help="the retargeted reference as a USD stage (.usda/.usd)")
    retarget.add_argument("--device", default="cpu", help="Warp device (default cpu)")
    _add_loader_arguments(retarget)
    select.add_body_arguments(retarget)
    retarget.set_defaults(func=_retarget)
    parser.set_defaults(func=lambda args: (parser.print_help(), 2)[1])


def _positive(text, flag, limit, integer=False):
    """``--fps`` / ``--cycles``: a finite number in (0, limit] (an integer >= 1 for ``integer``)."""
    try:
        value = int(text) if integer else float(text)
    except (TypeError, ValueError):
        kind = "an integer" if integer else "a number"
        raise ConfigError(f"{flag}: {text!r} is not {kind}") from None
    if not math.isfinite(value) or value <= 0 or value > limit:
        raise ConfigError(f"{flag}: {text} must be {'>= 1' if integer else 'positive'} and at most {limit:g}")
    return value


def clip_summary(clip) -> dict:
    """The ``motion info`` fields of a clip (lengths in metres, speeds in m/s)."""
    from shapeverse_warp.motion import _common

    meta = clip.metadata
    joint_map = dict(meta.get("joint_map", {}))
    return {
        "name": clip.name,
        "format": clip.source_format,
        "rig": meta.get("rig"),
        "unit": meta.get("unit", "m"),
        "scale_m_per_unit": meta.get("scale_m_per_unit", 1.0),
        "up": meta.get("up", "z"),
        "up_found_by": meta.get("up_found_by", "convention"),
        "forward": meta.get("forward", "x"),
        "forward_found_by": meta.get("forward_found_by", "convention"),
        "frames": clip.frame_count,
        "fps": round(_common.round_fps(clip.fps), 6),
        "duration_s": round(clip.duration, 6),
        "loop": clip.loop,
        "leg_length_m": round(clip.source_leg_length, 4),
        "source_leg_length_m": round(clip.source_leg_length, 4),
        "path_length_m": round(clip.path_length(), 4),
        "mean_speed_m_s": round(clip.path_speed(), 4),
        "net_speed_m_s": round(clip.mean_speed(), 4),
        "joint_map": joint_map,
        "joints_mapped": list(clip.mapped_joints),
        "joints_dropped": list(clip.dropped_joints),
        "bodies_unmapped": [b for b in skeleton.BODY_NAMES if joint_map and b not in joint_map],
    }


def _axis_text(value) -> str:
    return value if isinstance(value, str) else "(" + ", ".join(f"{v:g}" for v in value) + ")"


def _inputs(args, motion_label: str) -> dict:
    """The files a motion command reads (an embedded clip name is no file): outputs may not be any of them."""
    return {motion_label: args.motion, "--joint-map": args.joint_map}


def _info(args) -> int:
    from shapeverse_warp.outputs import check_outputs

    check_outputs({"--json": args.json}, inputs=_inputs(args, "FILE"))
    clip = _load(args, args.motion)
    s = clip_summary(clip)
    print(f"{args.motion}: {s['format']}, {s['frames']} frames at {s['fps']:g} Hz, {s['duration_s']:.3f} s, "
          f"{'looping' if clip.loop else 'not looping'}")
    unit = f"{s['unit']} ({s['scale_m_per_unit']:g} m per unit)" if s["unit"] not in (None, "m") else "m"
    print(f"units {unit}, up {_axis_text(s['up'])} ({s['up_found_by']}), forward {_axis_text(s['forward'])} "
          f"({s['forward_found_by']}), leg length {s['leg_length_m']:.3f} m")
    print(f"path {s['path_length_m']:.3f} m, mean speed along it {s['mean_speed_m_s']:.3f} m/s "
          f"(net {s['net_speed_m_s']:.3f} m/s)")
    pairs = [f"{joint}->{body}" for body, joint in s["joint_map"].items()]
    print(f"joints mapped ({len(clip.mapped_joints)}{', rig ' + s['rig'] if s['rig'] else ''}): "
          f"{', '.join(pairs) or ', '.join(clip.mapped_joints) or '-'}")
    dropped = clip.dropped_joints
    shown = ", ".join(dropped[:40]) + (f", ... ({len(dropped) - 40} more)" if len(dropped) > 40 else "")
    print(f"joints dropped ({len(dropped)}): {shown or '-'}")
    if s["bodies_unmapped"]:
        print(f"bodies without a joint ({len(s['bodies_unmapped'])}, kept at rest): "
              f"{', '.join(s['bodies_unmapped'])}; map them with --joint-map FILE "
              "(JSON/YAML {file joint: body})")
    from shapeverse_warp.body import select
    from shapeverse_warp.motion.retarget import ReferenceMotion

    ref = ReferenceMotion(clip, select.resolve_bodies(["base"]), "cpu")
    s["ground_contact"] = {"applied": bool(ref.ground_contact), "body": "base", "report": ref.contact_report(0)}
    for line in contact_lines(s["ground_contact"]["report"], "base"):
        print(line)
    if args.json:
        _write_json(args.json, s)
    return 0


def contact_lines(report, body: str) -> list[str]:
    """Printed summary of a :func:`~shapeverse_warp.motion.contact_report.change_report` (None: cleanup off)."""
    if report is None:
        return [f"ground contact on {body}: off (the reference is the clip as it is, one constant lift)"]
    changes = report["joint_change_deg"]
    legs = [f"{n} {c['mean']:.1f}/{c['max']:.1f}" for n, c in changes.items()
            if n.split("_", 1)[-1] in ("hip", "knee", "ankle")]
    others = [n for n in changes if n.split("_", 1)[-1] not in ("hip", "knee", "ankle")]
    pelvis = report["pelvis_height_change_m"]
    lines = [f"ground contact on {body}: pelvis height changed by {pelvis['mean'] * 1000:.1f} mm on average "
             f"(max {pelvis['max'] * 1000:.1f} mm); joint change from the source, mean/max deg: "
             f"{', '.join(legs) or 'none'}" + (f"; also {', '.join(others)}" if others else "")]
    for side, foot in report["feet"].items():
        if not foot["ground_frames"]:
            lines.append(f"  {side} foot: never on the ground, lowest {foot['min_height_m'] * 100:.1f} cm")
            continue
        lines.append(f"  {side} foot: on the ground {foot['ground_frames']} frames, lowest point there "
                     f"{foot['mean_height_m'] * 100:.1f} cm on average (max {foot['max_height_m'] * 100:.1f} cm), "
                     f"lowest anywhere {foot['min_height_m'] * 100:.1f} cm"
                     + (f"; sliding while touching (within 5 mm, {foot['touching_frames']} frames) "
                        f"{foot['mean_slide_m_s']:.3f} m/s on average (max {foot['max_slide_m_s']:.3f} m/s)"
                        if foot["touching_frames"] else ""))
    source = report.get("source")
    if source:
        errors = source["joint_angle_error_deg"]
        parts = [f"{key} {errors[key]['mean']:.1f}/{errors[key]['max']:.1f}" for key in
                 ("left_hip", "right_hip", "left_knee", "right_knee", "left_ankle", "right_ankle") if key in errors]
        what = ("the file's own joints" if source["from"] == "file"
                else "the clip's rotations on a straight rest skeleton")
        lines.append(f"  against the source ({what}): joint-line angle error mean/max deg: {', '.join(parts) or '-'}")
        for side, foot in source["feet"].items():
            text = f"  {side} foot against the source: knee hinge at least {foot['knee_hinge_min_deg']:.1f} deg"
            if foot["stances"]:
                text += (f"; planted toe travels at most {foot['body_slide_max_m'] * 100:.1f} cm per stance "
                         f"(the actor's, scaled, {foot['actor_slide_max_m'] * 100:.1f} cm; {foot['stances']} stances)")
            if foot["ground_offset_max_m"] is not None:
                text += (f"; where the source's foot is on the ground the body's is within "
                         f"{foot['ground_offset_max_m'] * 100:.1f} cm of it")
            lines.append(text)
    return lines


def retarget_data(clip, bodies, device="cpu", fps=None, cycles=1, ground_contact=None) -> tuple[dict, dict]:
    """(JSON-ready per-frame reference data, raw arrays) for body 0 of ``bodies``.

    JSON keys: ``fps`` [Hz], ``body_names``, ``body_pos`` [frames][bodies][3] [m], ``body_quat_xyzw``,
    ``com`` [frames][3] [m], ``knee_flexion_deg`` {left, right} [frames] (hinge angle, flexion positive),
    ``root_height_m`` [frames] (pelvis joint height), ``root_lift_m`` (the body's ground-contact offset),
    ``leg_scale`` (stride scale), ``height_m``, ``mass_kg``, ``ground_contact`` {``applied``, ``report``: what
    the cleanup changed (:func:`~shapeverse_warp.motion.contact_report.change_report`, null when off)}.
    ``ground_contact`` (auto, on, off; None: the clip's setting) is passed to ``ReferenceMotion``.
    """
    from shapeverse_warp.motion.retarget import ReferenceMotion

    ref = ReferenceMotion(clip, bodies, device, ground_contact=ground_contact)
    out = ref.evaluate_clip(0, fps=fps, cycles=max(int(cycles), 1) if clip.loop else 1)
    for key in ("body_pos", "body_quat", "com"):
        bad = np.argwhere(~np.isfinite(out[key]))
        if len(bad):
            raise MotionFormatError(f"{clip.name}: retargeted {key} is not finite at frame {int(bad[0][0])} "
                                    "(a degenerate motion file?)")
    flexion = {}
    for side in ("left", "right"):
        b = skeleton.body_index(f"{side}_knee")
        axis = skeleton.joint_axes()[b]
        flexion[side] = np.degrees(rm.quat_twist_angle(out["joint_q"][:, b], axis))
    doc = {
        "motion": clip.name,
        "body": bodies.names[0],
        "fps": float(fps or clip.fps),
        "frames": int(len(out["times"])),
        "body_names": list(skeleton.BODY_NAMES),
        "body_pos": np.round(out["body_pos"], 6).tolist(),
        "body_quat_xyzw": np.round(out["body_quat"], 6).tolist(),
        "com": np.round(out["com"], 6).tolist(),
        "knee_flexion_deg": {k: np.round(v, 4).tolist() for k, v in flexion.items()},
        "root_height_m": np.round(out["body_pos"][:, 0, 2], 6).tolist(),
        "root_lift_m": float(ref.root_height_offset[0]),
        "leg_scale": float(ref.leg_scale[0]),
        "height_m": float(bodies.height()[0]),
        "mass_kg": float(bodies.total_mass[0]),
        "ground_contact": {"applied": bool(ref.ground_contact), "report": ref.contact_report(0)},
    }
    return doc, out


def _retarget(args) -> int:
    from shapeverse_warp.body import select
    from shapeverse_warp.outputs import check_outputs

    check_outputs({"--json": args.json, "--usd": args.usd}, inputs=_inputs(args, "--motion"))
    check_usd_name(args.usd)
    fps = None if args.fps is None else _positive(args.fps, "--fps", MAX_OUTPUT_FPS)
    cycles = _positive(args.cycles, "--cycles", MAX_CYCLES, integer=True)
    clip = _load(args, args.motion)
    bodies = select.bodies_from_args(args)
    frames = clip.duration * (cycles if clip.loop else 1) * (fps or clip.fps) + 1
    if frames > MAX_OUTPUT_FRAMES:
        raise ConfigError(f"--fps/--cycles: {frames:.0f} frames to write, more than {MAX_OUTPUT_FRAMES}")

    doc, out = retarget_data(clip, bodies, device=args.device, fps=fps, cycles=cycles)
    text = json.dumps(doc, allow_nan=False) + "\n" if args.json else None
    rollout = None
    if args.usd:
        from shapeverse_warp.io.rollout import Rollout

        pos = out["body_pos"][:, None].astype(np.float32)
        quat = out["body_quat"][:, None].astype(np.float32)
        rollout = Rollout(fps=doc["fps"], bodies=bodies, body_pos=pos, body_quat=quat, clip_name=clip.name,
                          reference_pos=pos, reference_quat=quat)
    # All outputs or none: each is written to a temporary name, and all are renamed only once every one
    # of them is complete.
    from shapeverse_warp.atomic import atomic_output

    with contextlib.ExitStack() as stack:
        if args.json:
            tmp = stack.enter_context(atomic_output(args.json))
            tmp.write_text(text)
        if args.usd:
            from shapeverse_warp.io.usd import write_usd

            tmp = stack.enter_context(atomic_output(args.usd))
            write_usd(rollout, tmp, ghost=False, progress=False)
    left = doc["knee_flexion_deg"]["left"]
    print(f"{clip.name} on {bodies.names[0]} ({doc['height_m']:.2f} m, {doc['mass_kg']:.1f} kg): "
          f"{doc['frames']} frames at {doc['fps']:g} Hz, root lift {doc['root_lift_m'] * 1000:.1f} mm, "
          f"stride scale {doc['leg_scale']:.3f}, left knee {min(left):.1f}..{max(left):.1f} deg")
    for line in contact_lines(doc["ground_contact"]["report"], bodies.names[0]):
        print(line)
    for flag in ("json", "usd"):
        if getattr(args, flag):
            print(f"wrote {getattr(args, flag)}")
    return 0


USD_SUFFIXES = (".usda", ".usdc", ".usd")
"""Extensions ``--usd`` takes (:data:`shapeverse_warp.io.usd.USD_EXTENSIONS`: the extension picks the format)."""


def check_usd_name(path, flag: str = "--usd") -> None:
    """A USD output named with an extension USD cannot write (``--usd OUT.json``) is refused before any
    work, naming the path as given (the writer would have named its temporary file)."""
    from pathlib import Path

    if path is not None and Path(str(path)).suffix.lower() not in USD_SUFFIXES:
        suffix = Path(str(path)).suffix
        what = f"extension {suffix!r} is not a USD format" if suffix else "no USD extension"
        raise ConfigError(f"{flag}: {path}: {what}; name the stage {Path(str(path)).stem or 'out'}.usda (text) or "
                          ".usdc / .usd (binary)")


def _write_json(path, doc) -> None:
    from shapeverse_warp.atomic import atomic_output

    text = json.dumps(doc, allow_nan=False) + "\n"
    with atomic_output(path) as tmp:
        tmp.write_text(text)
