"""`shapeverse motion info FILE` and `shapeverse motion retarget --motion walk [body] --json out.json`."""

from __future__ import annotations

import json

import numpy as np

from shapeverse_warp.body import skeleton
from shapeverse_warp.kernels.reference import math as rm


def register(subparsers) -> None:
    """Add the ``motion`` command and its subcommands."""
    from shapeverse_warp.body import select

    parser = subparsers.add_parser("motion", help="reference motions: inspect and retarget")
    sub = parser.add_subparsers(dest="motion_command", metavar="SUBCOMMAND")
    info = sub.add_parser("info", help="frames, fps, duration, joints mapped / dropped of a clip")
    info.add_argument("motion", metavar="FILE", help="embedded clip (walk, run) or a motion file")
    info.add_argument("--json", metavar="PATH", help="also write the summary as JSON")
    info.set_defaults(func=_info)
    retarget = sub.add_parser("retarget", help="retarget a clip to a body, write per-frame reference data")
    retarget.add_argument("--motion", default="walk", help="embedded clip (walk, run) or a motion file")
    retarget.add_argument("--cycles", type=int, default=1, help="clip cycles to write (looping clips)")
    retarget.add_argument("--fps", type=float, default=None, help="output frame rate [Hz] (default the clip's)")
    retarget.add_argument("--json", metavar="PATH", help="per-frame reference data (JSON)")
    retarget.add_argument("--usd", metavar="PATH", help="the retargeted reference as a USD stage (.usda/.usd)")
    retarget.add_argument("--device", default="cpu", help="Warp device (default cpu)")
    select.add_body_arguments(retarget)
    retarget.set_defaults(func=_retarget)
    parser.set_defaults(func=lambda args: (parser.print_help(), 2)[1])


def clip_summary(clip) -> dict:
    """The ``motion info`` fields of a clip."""
    return {
        "name": clip.name,
        "format": clip.source_format,
        "frames": clip.frame_count,
        "fps": round(clip.fps, 6),
        "duration_s": round(clip.duration, 6),
        "loop": clip.loop,
        "mean_speed_m_s": round(clip.mean_speed(), 4),
        "source_leg_length_m": round(clip.source_leg_length, 4),
        "joints_mapped": list(clip.mapped_joints),
        "joints_dropped": list(clip.dropped_joints),
    }


def _info(args) -> int:
    from shapeverse_warp.motion.loaders import load_motion

    clip = load_motion(args.motion)
    summary = clip_summary(clip)
    print(f"{args.motion}: {summary['format']}, {summary['frames']} frames at {summary['fps']:g} Hz, "
          f"{summary['duration_s']:.3f} s, {'looping' if clip.loop else 'not looping'}, "
          f"mean speed {summary['mean_speed_m_s']:.3f} m/s")
    print(f"joints mapped ({len(clip.mapped_joints)}): {', '.join(clip.mapped_joints) or '-'}")
    print(f"joints dropped ({len(clip.dropped_joints)}): {', '.join(clip.dropped_joints) or '-'}")
    if args.json:
        _write_json(args.json, summary)
    return 0


def retarget_data(clip, bodies, device="cpu", fps=None, cycles=1) -> tuple[dict, dict]:
    """(JSON-ready per-frame reference data, raw arrays) for body 0 of ``bodies``.

    JSON keys: ``fps`` [Hz], ``body_names``, ``body_pos`` [frames][bodies][3] [m], ``body_quat_xyzw``,
    ``com`` [frames][3] [m], ``knee_flexion_deg`` {left, right} [frames] (hinge angle, flexion positive),
    ``root_height_m`` [frames] (pelvis joint height), ``root_lift_m`` (the body's ground-contact offset),
    ``leg_scale`` (stride scale), ``height_m``, ``mass_kg``.
    """
    from shapeverse_warp.motion.retarget import ReferenceMotion

    ref = ReferenceMotion(clip, bodies, device)
    out = ref.evaluate_clip(0, fps=fps, cycles=max(int(cycles), 1) if clip.loop else 1)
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
    }
    return doc, out


def _retarget(args) -> int:
    from shapeverse_warp.body import select
    from shapeverse_warp.motion.loaders import load_motion

    clip = load_motion(args.motion)
    bodies = select.bodies_from_args(args)

    doc, out = retarget_data(clip, bodies, device=args.device, fps=args.fps, cycles=args.cycles)
    if args.json:
        _write_json(args.json, doc)
    if args.usd:
        from shapeverse_warp.io.rollout import Rollout
        from shapeverse_warp.io.usd import write_usd

        pos = out["body_pos"][:, None].astype(np.float32)
        quat = out["body_quat"][:, None].astype(np.float32)
        rollout = Rollout(fps=doc["fps"], bodies=bodies, body_pos=pos, body_quat=quat, clip_name=clip.name,
                          reference_pos=pos, reference_quat=quat)
        write_usd(rollout, args.usd, ghost=False, progress=False)
    left = doc["knee_flexion_deg"]["left"]
    print(f"{clip.name} on {bodies.names[0]} ({doc['height_m']:.2f} m, {doc['mass_kg']:.1f} kg): "
          f"{doc['frames']} frames at {doc['fps']:g} Hz, root lift {doc['root_lift_m'] * 1000:.1f} mm, "
          f"stride scale {doc['leg_scale']:.3f}, left knee {min(left):.1f}..{max(left):.1f} deg")
    for flag in ("json", "usd"):
        if getattr(args, flag):
            print(f"wrote {getattr(args, flag)}")
    return 0


def _write_json(path, doc) -> None:
    from shapeverse_warp.io.atomic import atomic_output

    with atomic_output(path) as tmp:
        tmp.write_text(json.dumps(doc) + "\n")
