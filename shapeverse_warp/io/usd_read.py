"""The one reader of USD stages written by :func:`shapeverse_warp.io.usd.write_usd`: every stage the package
reads (the summary command, the preview, the browser viewer, tests and tools) is opened by :func:`open_stage`.

- :func:`find_stage`: a stage file, or the stage of a run directory (``rollout.usdc``, or the only ``.usd*``
  file, in the directory itself or in its ``evaluation/`` folder).
- :func:`read_stage_summary`: stage settings, per-character metadata, reward terms, termination and capsule
  transforms evaluated by pxr at chosen frames (tests, ``shapeverse usd summary``).
- :func:`read_usd_capsules`: the capsule segments the preview draws.
- :func:`read_stage_poses`: every capsule's translate / orient samples at every frame, and the capsule's
  frame in its body (the browser viewer's :class:`~shapeverse_warp.viewer.data.ViewerData`).

pxr is imported inside the functions, so importing this module is cheap.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from shapeverse_warp.body.skeleton import BODY_COUNT, BODY_NAMES
from shapeverse_warp.colors import body_colors
from shapeverse_warp.errors import ExportError
from shapeverse_warp.io.usd import NAMESPACE, USD_EXTENSIONS, CapsuleSegments

STAGE_NAME = "rollout.usdc"
"""The stage an evaluation writes into its directory (``evaluation.DEFAULT_USD_NAME``)."""
_AXES = ("X", "Y", "Z")


def find_stage(path) -> Path:
    """The stage of ``path``: a .usd/.usda/.usdc file, or a run directory (a train or evaluate output
    directory: its stage is ``rollout.usdc``, or the only ``.usd*`` file, in the directory itself or in its
    ``evaluation/`` folder).

    Raises:
        ExportError: naming the path when it does not exist, is not a USD file, or holds no stage (or more
            than one, none of them ``rollout.usdc``).
    """
    path = Path(path).expanduser()
    if path.is_file():
        if path.suffix.lower() not in USD_EXTENSIONS:
            raise ExportError(
                f"{path}: not a USD stage (extension {path.suffix or 'none'!r}; expected .usdc, .usda or .usd, "
                "or a run directory)"
            )
        return path
    if not path.exists():
        raise ExportError(f"{path}: no such file or run directory")
    if not path.is_dir():
        raise ExportError(f"{path}: not a file or a directory")
    for folder in (path, path / "evaluation"):
        if (folder / STAGE_NAME).is_file():
            return folder / STAGE_NAME
    found = sorted(p for folder in (path, path / "evaluation") if folder.is_dir() for p in folder.iterdir()
                   if p.is_file() and p.suffix.lower() in USD_EXTENSIONS and not p.name.startswith("."))
    if len(found) == 1:
        return found[0]
    if not found:
        raise ExportError(f"{path}: no USD stage in this run directory (looked for {STAGE_NAME} and *.usd* "
                          "here and in evaluation/); run evaluate.py with export.usd=true")
    names = ", ".join(os.fspath(p.relative_to(path)) for p in found)
    raise ExportError(f"{path}: {len(found)} USD stages ({names}); name the one to view")


def open_stage(path):
    """The stage of a .usd/.usda/.usdc file, opened by pxr (the one place a stage is opened for reading).

    Raises:
        ExportError: naming the file when it does not exist or pxr cannot open it.
    """
    from pxr import Usd

    path = Path(path)
    if not path.is_file():
        raise ExportError(f"{path}: no such USD file")
    try:
        stage = Usd.Stage.Open(os.fspath(path))
    except Exception as exc:  # pxr raises Tf.ErrorException
        raise ExportError(f"{path}: cannot open as a USD stage: {str(exc).splitlines()[0] if str(exc) else exc}") \
            from exc
    if stage is None:
        raise ExportError(f"{path}: cannot open as a USD stage")
    return stage


def _value(v):
    if hasattr(v, "__len__") and not isinstance(v, str):
        return [float(x) if not isinstance(x, str) else x for x in v]
    return v


def _matrix(m) -> np.ndarray:
    """Gf.Matrix4d (row-vector convention) -> 4 x 4 NumPy array acting on column vectors."""
    return np.array(m, dtype=np.float64).T


def read_stage_summary(path, frames=()) -> dict:
    """Summary of a stage written by :func:`~shapeverse_warp.io.usd.write_usd`, for tests and tools.

    Args:
        path: a .usda/.usdc/.usd file.
        frames: frame indices (time codes) at which to evaluate capsule transforms.

    Returns:
        A dict with ``prim_paths``, ``prim_count``, ``up_axis``, ``meters_per_unit``,
        ``time_codes_per_second``, ``frames_per_second``, ``start_time_code``, ``end_time_code``,
        ``layer_data`` (the "shapeverse" customLayerData) and ``characters`` / ``ghosts``: lists of dicts
        with ``name``, ``path``, ``display_offset`` (3,), ``metadata`` (attribute name without namespace ->
        value; ``done`` as an array (T,) of 0/1), ``reward_terms`` (term -> array (T,)), ``frame_count``
        (transform samples of the first capsule), ``done`` (bool array (T,)) and ``termination_frame``
        (first time code flagged done, -1 for none) when the stage has ``shapeverse:done``,
        ``capsules`` (list of dicts: ``name``, ``radius``,
        ``height``, ``axis``, ``opacity``) and ``transforms``: frame -> array (B, 4, 4), the capsule
        frames in the simulated world (display offset removed), acting on column vectors.
    """
    from pxr import Usd, UsdGeom

    stage = open_stage(path)
    prim_paths = [str(p.GetPath()) for p in stage.Traverse()]
    summary = {
        "prim_paths": prim_paths,
        "prim_count": len(prim_paths),
        "up_axis": str(UsdGeom.GetStageUpAxis(stage)),
        "meters_per_unit": float(UsdGeom.GetStageMetersPerUnit(stage)),
        "time_codes_per_second": float(stage.GetTimeCodesPerSecond()),
        "frames_per_second": float(stage.GetFramesPerSecond()),
        "start_time_code": float(stage.GetStartTimeCode()),
        "end_time_code": float(stage.GetEndTimeCode()),
        "layer_data": dict(stage.GetRootLayer().customLayerData.get(NAMESPACE, {})),
        "characters": [],
        "ghosts": [],
    }
    caches = {int(f): UsdGeom.XformCache(Usd.TimeCode(float(f))) for f in frames}
    for scope, key in (("/World/Characters", "characters"), ("/World/Ghosts", "ghosts")):
        root = stage.GetPrimAtPath(scope)
        if not root:
            continue
        for char in root.GetChildren():
            entry = {"name": char.GetName(), "path": str(char.GetPath()), "metadata": {}, "reward_terms": {}}
            for attr in char.GetAttributes():
                name = attr.GetName()
                if not name.startswith(f"{NAMESPACE}:"):
                    continue
                short = name[len(NAMESPACE) + 1 :]
                if short.startswith("reward:"):
                    samples = attr.GetTimeSamples()
                    entry["reward_terms"][short.removeprefix("reward:")] = np.array(
                        [attr.Get(t) for t in samples], dtype=np.float64
                    )
                elif short == "done":
                    samples = attr.GetTimeSamples()
                    done = np.array([bool(attr.Get(t)) for t in samples], dtype=bool)
                    entry["metadata"]["done"] = done.astype(np.float64)
                    entry["done"] = done
                    hit = np.flatnonzero(done)
                    entry["termination_frame"] = int(samples[hit[0]]) if hit.size else -1
                else:
                    entry["metadata"][short] = _value(attr.Get())
            offset = UsdGeom.Xformable(char).ComputeLocalToWorldTransform(Usd.TimeCode.Default())
            entry["display_offset"] = np.array(offset.ExtractTranslation(), dtype=np.float64)
            capsules, prims = [], []
            for child in char.GetChildren():
                if not child.IsA(UsdGeom.Capsule):
                    continue
                capsule = UsdGeom.Capsule(child)
                opacity = capsule.GetDisplayOpacityAttr().Get()
                capsules.append(
                    {
                        "name": child.GetName(),
                        "path": str(child.GetPath()),
                        "radius": float(capsule.GetRadiusAttr().Get()),
                        "height": float(capsule.GetHeightAttr().Get()),
                        "axis": str(capsule.GetAxisAttr().Get()),
                        "opacity": float(opacity[0]) if opacity else 1.0,
                        "sample_count": len(capsule.GetOrderedXformOps()[0].GetTimeSamples()),
                    }
                )
                prims.append(child)
            entry["capsules"] = capsules
            entry["frame_count"] = capsules[0]["sample_count"] if capsules else 0
            entry["transforms"] = {}
            for frame, cache in caches.items():
                char_inv = cache.GetLocalToWorldTransform(char).GetInverse()
                entry["transforms"][frame] = (
                    np.stack([_matrix(cache.GetLocalToWorldTransform(p) * char_inv) for p in prims])
                    if prims
                    else np.zeros((0, 4, 4))
                )
            summary[key].append(entry)
    return summary


def _axis_vector(token: str) -> np.ndarray:
    v = np.zeros(3)
    v[_AXES.index(token)] = 1.0
    return v


def read_usd_capsules(path, frames) -> CapsuleSegments:
    """Capsule segments read back from a stage written by ``write_usd`` (transforms evaluated by pxr).

    The same structure :func:`~shapeverse_warp.io.usd.capsule_segments` computes from a rollout, so a preview
    can be drawn from the exported file itself.
    """
    frames = np.asarray(frames, dtype=np.int64)
    summary = read_stage_summary(path)
    stop = None
    if any("termination_frame" in c for c in summary["characters"]):
        stop = np.array([c.get("termination_frame", -1) for c in summary["characters"]], dtype=np.int64)
    extra = sorted({int(k) for k in (stop if stop is not None else []) if k >= 0})
    summary = read_stage_summary(path, frames=sorted({int(f) for f in frames} | set(extra)))
    chars = summary["characters"]
    if not chars:
        raise ExportError(f"{path}: no characters under /World/Characters")

    def ends(entries, at):
        out = np.zeros((len(at), len(entries), len(entries[0]["capsules"]), 2, 3))
        for n, entry in enumerate(entries):
            for b, cap in enumerate(entry["capsules"]):
                local = np.outer((-0.5, 0.5), _axis_vector(cap["axis"]) * cap["height"])
                for f, frame in enumerate(at):
                    m = entry["transforms"][int(frame[n]) if np.ndim(frame) else int(frame)][b]
                    out[f, n, b] = local @ m[:3, :3].T + m[:3, 3]
        return out

    ghosts = summary["ghosts"]
    final = None
    if stop is not None and np.any(stop >= 0):
        final = ends(chars, [np.where(stop >= 0, stop, frames[0])])[0]
    return CapsuleSegments(
        names=[str(c["metadata"].get("name", c["name"])) for c in chars],
        fps=summary["time_codes_per_second"],
        frames=frames,
        radius=np.array([[cap["radius"] for cap in c["capsules"]] for c in chars]),
        endpoints=ends(chars, frames),
        ghost_endpoints=ends(ghosts, frames) if len(ghosts) == len(chars) else None,
        colors=body_colors(str(c["metadata"].get("name", c["name"])) for c in chars),
        termination_frames=stop,
        final_endpoints=final,
    )


def _read_capsules(path, char, frame_count):
    """Per capsule of one character prim: static attributes and (T, 3) translate / (T, 4) orient samples."""
    from pxr import UsdGeom

    capsules = []
    for child in char.GetChildren():
        if not child.IsA(UsdGeom.Capsule):
            continue
        capsule = UsdGeom.Capsule(child)
        where = f"{path}: {child.GetPath()}"
        ops = {op.GetOpType(): op for op in capsule.GetOrderedXformOps()}
        translate = ops.get(UsdGeom.XformOp.TypeTranslate)
        orient = ops.get(UsdGeom.XformOp.TypeOrient)
        if translate is None or orient is None:
            raise ExportError(f"{where}: needs xformOp:translate and xformOp:orient (a stage written by "
                              "shapeverse_warp's write_usd)")
        times = translate.GetTimeSamples()
        if len(times) != frame_count or len(orient.GetTimeSamples()) != frame_count:
            raise ExportError(f"{where}: {len(times)} translate and {len(orient.GetTimeSamples())} orient "
                              f"samples, expected {frame_count} (the stage's time range)")
        pos = np.array([tuple(translate.GetAttr().Get(t)) for t in times], dtype=np.float64)
        quat = []
        for t in times:
            q = orient.GetAttr().Get(t)
            im = q.GetImaginary()
            quat.append((im[0], im[1], im[2], q.GetReal()))
        quat = np.array(quat, dtype=np.float64)
        attrs = {}
        for name in ("capsule_center", "capsule_local_orient", "mass_kg", "body_index"):
            attr = child.GetAttribute(f"{NAMESPACE}:{name}")
            value = attr.Get() if attr else None
            if value is None:
                raise ExportError(f"{where}: attribute {NAMESPACE}:{name} missing (a stage written by "
                                  "shapeverse_warp's write_usd has it on every capsule)")
            attrs[name] = value
        lq = attrs["capsule_local_orient"]
        capsules.append({
            "name": child.GetName(),
            "radius": float(capsule.GetRadiusAttr().Get()),
            "height": float(capsule.GetHeightAttr().Get()),
            "axis": str(capsule.GetAxisAttr().Get()),
            "center": np.array(tuple(attrs["capsule_center"]), dtype=np.float64),
            "local_quat": np.array((*lq.GetImaginary(), lq.GetReal()), dtype=np.float64),
            "mass": float(attrs["mass_kg"]),
            "pos": pos,
            "quat": quat,
        })
    if [c["name"] for c in capsules] != list(BODY_NAMES):
        raise ExportError(f"{path}: {char.GetPath()} has capsules {[c['name'] for c in capsules]}, expected "
                          f"the {BODY_COUNT} bodies {list(BODY_NAMES)}")
    return capsules


def _check_finite(path, field_name, value):
    bad = ~np.isfinite(value)
    if bad.any():
        index = [int(i) for i in np.argwhere(bad)[0]]
        raise ExportError(f"{path}: {field_name}{index} is not finite")


def read_stage_poses(path) -> dict:
    """Every capsule's pose at every frame of a stage written by ``write_usd`` (``path``: a stage or a run
    directory), with what the viewer shows of each character: the fields of
    :class:`shapeverse_warp.viewer.data.ViewerData`, quaternions as read (x, y, z, w, not normalized).

    Raises:
        ExportError: naming the file and what is missing or wrong (no characters, a capsule without its
            samples or attributes, non-finite values, an unreadable file).
    """
    path = find_stage(path)
    stage = open_stage(path)
    fps = float(stage.GetTimeCodesPerSecond())
    if not np.isfinite(fps) or fps <= 0:
        raise ExportError(f"{path}: timeCodesPerSecond = {fps} must be a positive number")
    start, end = float(stage.GetStartTimeCode()), float(stage.GetEndTimeCode())
    frame_count = int(round(end - start)) + 1
    if frame_count < 1:
        raise ExportError(f"{path}: startTimeCode {start:g} after endTimeCode {end:g}")
    root = stage.GetPrimAtPath("/World/Characters")
    chars = list(root.GetChildren()) if root else []
    if not chars:
        raise ExportError(f"{path}: no characters under /World/Characters (not a stage written by "
                          "shapeverse_warp's write_usd)")
    ghost_root = stage.GetPrimAtPath("/World/Ghosts")
    ghosts = {g.GetName(): g for g in ghost_root.GetChildren()} if ghost_root else {}

    names, prim_names, metadata, offsets, per_char, per_ghost, stops = [], [], [], [], [], [], []
    done_recorded = False
    rewards: dict[str, list] = {}
    for char in chars:
        def attr(name, prim=char):
            a = prim.GetAttribute(f"{NAMESPACE}:{name}")
            return a.Get() if a else None

        prim_names.append(char.GetName())
        names.append(str(attr("name") or char.GetName()))
        meta = {}
        for key in ("height_m", "mass_kg", "bmi", "theta"):
            value = attr(key)
            meta[key] = float(value) if value is not None else float("nan")
        for key in ("gender", "clip"):
            meta[key] = str(attr(key) or "")
        metadata.append(meta)
        offset = attr("display_offset_m")
        offsets.append(np.array(tuple(offset) if offset is not None else (0.0, 0.0, 0.0), np.float64))
        per_char.append(_read_capsules(path, char, frame_count))
        ghost = ghosts.get(char.GetName())
        per_ghost.append(_read_capsules(path, ghost, frame_count) if ghost is not None else None)
        done_attr = char.GetAttribute(f"{NAMESPACE}:done")
        stop = -1
        if done_attr and done_attr.GetTimeSamples():
            done_recorded = True
            for t in done_attr.GetTimeSamples():
                if bool(done_attr.Get(t)):
                    stop = int(round(t - start))
                    break
        stops.append(stop)
        for a in char.GetAttributes():
            if a.GetName().startswith(f"{NAMESPACE}:reward:"):
                samples = a.GetTimeSamples()
                values = np.full(frame_count, np.nan)
                for t in samples:
                    index = int(round(t - start))
                    if 0 <= index < frame_count:
                        values[index] = float(a.Get(t))
                rewards.setdefault(a.GetName().split(":", 2)[2], []).append(values)

    def stack(entries, key):
        return np.stack([np.stack([c[key] for c in caps]) for caps in entries])

    capsule_pos = stack(per_char, "pos").transpose(2, 0, 1, 3)
    capsule_quat = stack(per_char, "quat").transpose(2, 0, 1, 3)
    _check_finite(path, "capsule translate samples [frame, character, body, xyz]", capsule_pos)
    _check_finite(path, "capsule orient samples [frame, character, body, xyzw]", capsule_quat)
    ghost_pos = ghost_quat = None
    if all(g is not None for g in per_ghost):
        ghost_pos = stack(per_ghost, "pos").transpose(2, 0, 1, 3)
        ghost_quat = stack(per_ghost, "quat").transpose(2, 0, 1, 3)
        _check_finite(path, "ghost translate samples [frame, character, body, xyz]", ghost_pos)
        _check_finite(path, "ghost orient samples [frame, character, body, xyzw]", ghost_quat)
    radius = stack(per_char, "radius")
    if np.any(radius <= 0):
        raise ExportError(f"{path}: capsule radius must be > 0")
    return dict(
        source=os.fspath(path),
        fps=fps,
        names=names,
        prim_names=prim_names,
        metadata=metadata,
        display_offset=np.stack(offsets),
        capsule_radius=radius,
        capsule_height=stack(per_char, "height"),
        capsule_axis=[[c["axis"] for c in caps] for caps in per_char],
        capsule_center=stack(per_char, "center"),
        capsule_local_quat=stack(per_char, "local_quat"),
        body_mass=stack(per_char, "mass"),
        capsule_pos=capsule_pos,
        capsule_quat=capsule_quat,
        ghost_pos=ghost_pos,
        ghost_quat=ghost_quat,
        termination_frame=np.array(stops, dtype=np.int64),
        done_recorded=done_recorded,
        reward_terms={k: np.stack(v, axis=1) for k, v in rewards.items() if len(v) == len(chars)},
    )
