"""USD export of rollouts: one ``UsdGeom.Capsule`` per body, transforms time-sampled every frame.

Stage layout (see docs/USD.md)::

    /World                       Xform, default prim
      /Ground                    Mesh, a quad at z = 0
      /Light                     DistantLight
      /Characters                Scope
        /<name>                  Xform, static translate (0, i * character_spacing_m, 0), metadata
          /<body name>           Capsule, time-sampled translate + orient (baked body x capsule frame)
      /Ghosts                    Scope (only with reference trajectories and ghost=True)
        /<name>/<body name>      translucent Capsule following the retargeted reference

Each capsule's transform is baked: body frame in the world (``body_pos``, ``body_quat``) composed with
the capsule's frame in the body (``capsule_center``, and a rotation taking the USD capsule axis to
``capsule_axis``). Axis-aligned capsules use the matching USD axis and no extra rotation, so their
orient equals the body quaternion. The capsule's frame in its body is stored on the prim
(``shapeverse:capsule_center``, ``shapeverse:capsule_local_orient``) so body frames can be recovered.

The display offset lives only on the character Xform: everything under it is in simulated world
coordinates. Quaternions are x, y, z, w inside the package; ``Gf.Quatf`` takes (w, x, y, z).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from shapeverse_warp.atomic import atomic_output, prepare_output
from shapeverse_warp.body.skeleton import BODY_NAMES
from shapeverse_warp.colors import body_color, body_colors
from shapeverse_warp.errors import ExportError
from shapeverse_warp.io.rollout import Rollout
from shapeverse_warp.maths import quat_mul, quat_rotate, quat_z_to

NAMESPACE = "shapeverse"
"""Namespace of every custom attribute the exporter writes."""
GHOST_OPACITY = 0.3
"""displayOpacity of the reference ghost capsules."""
PROGRESS_MIN_FRAMES = 300
"""A progress bar is shown when a rollout has at least this many frames (and ``progress=True``)."""
PROGRESS_MIN_SAMPLES = 3000
"""... or at least this many characters × frames: 55 characters of 240 frames took 7-12 s on a 2-core CPU."""
USD_EXTENSIONS = {".usda": "usda", ".usdc": "usdc", ".usd": "usdc"}
"""File extension -> USD format written."""

CHARACTER_COLORS: tuple[tuple[float, float, float], ...] = (
    (0.122, 0.467, 0.706),
    (1.000, 0.498, 0.055),
    (0.173, 0.627, 0.173),
    (0.839, 0.153, 0.157),
    (0.580, 0.404, 0.741),
    (0.549, 0.337, 0.294),
    (0.890, 0.467, 0.761),
    (0.498, 0.498, 0.498),
    (0.737, 0.741, 0.133),
    (0.090, 0.745, 0.812),
)
"""The earlier palette by position; colours now follow the body name (:mod:`shapeverse_warp.colors`)."""

_AXES = ("X", "Y", "Z")
_ALIGNED_TOL = 1e-6


# ----------------------------------------------------------------------------------------------------
# Capsule frames and segments (shared by the writer and the preview).


def sanitize_prim_names(names) -> list[str]:
    """Valid, unique prim names from display names (``"large 1"`` -> ``"large_1"``; repeats get ``_2``)."""
    from pxr import Tf

    out: list[str] = []
    seen: set[str] = set()
    for raw in names:
        base = Tf.MakeValidIdentifier(str(raw)) if str(raw) else "character"
        name, k = base, 2
        while name in seen:
            name, k = f"{base}_{k}", k + 1
        seen.add(name)
        out.append(name)
    return out


def capsule_local_frames(capsule_axis: np.ndarray) -> tuple[list[list[str]], np.ndarray]:
    """USD axis token and rotation (body frame <- capsule frame) for each capsule.

    Args:
        capsule_axis: capsule axis in the body frame, shape (N, B, 3) (normalised here).

    Returns:
        (axis_tokens, local_quat): ``axis_tokens[n][b]`` in {"X", "Y", "Z"}; ``local_quat`` shape
        (N, B, 4), x, y, z, w. A capsule whose axis is a principal axis (either sign: a capsule is
        symmetric) uses that axis and the identity; any other uses "Z" and the shortest rotation from +Z.
    """
    axis = np.asarray(capsule_axis, dtype=np.float64)
    norm = np.linalg.norm(axis, axis=-1, keepdims=True)
    if not np.all(np.isfinite(norm)) or np.any(norm < 1e-9):
        bad = np.argwhere(~np.isfinite(norm[..., 0]) | (norm[..., 0] < 1e-9))[0]
        raise ExportError(
            f"BodyBatch.capsule_axis[{bad[0]}, {bad[1]}]: zero or non-finite axis {axis[tuple(bad)]}"
        )
    axis = axis / norm
    principal = np.argmax(np.abs(axis), axis=-1)
    aligned = np.take_along_axis(np.abs(axis), principal[..., None], axis=-1)[..., 0] >= 1.0 - _ALIGNED_TOL
    local_quat = quat_z_to(axis)
    local_quat[aligned] = (0.0, 0.0, 0.0, 1.0)
    tokens = [
        [_AXES[principal[n, b]] if aligned[n, b] else "Z" for b in range(axis.shape[1])]
        for n in range(axis.shape[0])
    ]
    return tokens, local_quat


def capsule_world_frames(
    body_pos: np.ndarray, body_quat: np.ndarray, capsule_center: np.ndarray, local_quat: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """World pose of each capsule frame: body frame composed with the capsule's frame in the body.

    Args:
        body_pos: body frame positions [m], shape (..., N, B, 3).
        body_quat: body frame orientations (x, y, z, w), shape (..., N, B, 4); normalised here.
        capsule_center: capsule centre in the body frame [m], shape (N, B, 3).
        local_quat: capsule frame rotation in the body frame, shape (N, B, 4).

    Returns:
        (position [m], quaternion x, y, z, w) of each capsule centre frame, shapes (..., N, B, 3/4).
    """
    q = np.asarray(body_quat, dtype=np.float64)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    pos = np.asarray(body_pos, dtype=np.float64) + quat_rotate(
        q, np.asarray(capsule_center, dtype=np.float64)
    )
    return pos, quat_mul(q, local_quat)


@dataclass
class CapsuleSegments:
    """Capsules of N characters at F chosen frames as world segments: what the preview draws.

    Attributes:
        names: display name per character, length N.
        fps: frame rate [Hz].
        frames: frame indices, shape (F,).
        radius: capsule radius [m], shape (N, B).
        endpoints: the two ends of each capsule's cylindrical part in the simulated world (no display
            offset) [m], shape (F, N, B, 2, 3).
        ghost_endpoints: the same for the reference ghosts, or None.
        colors: RGB per character, length N.
        termination_frames: first frame each character is flagged as terminated (``Rollout.done``, or
            the stage's ``shapeverse:done`` samples), -1 for none, shape (N,); None when not known.
        final_endpoints: the endpoints at each character's termination frame, shape (N, B, 2, 3) (rows
            of characters that never terminate are unused), or None.
    """

    names: list[str]
    fps: float
    frames: np.ndarray
    radius: np.ndarray
    endpoints: np.ndarray
    ghost_endpoints: np.ndarray | None
    colors: list[tuple[float, float, float]]
    termination_frames: np.ndarray | None = None
    final_endpoints: np.ndarray | None = None


def _segments(bodies, pos, quat) -> np.ndarray:
    q = np.asarray(quat, dtype=np.float64)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    axis = np.asarray(bodies.capsule_axis, dtype=np.float64)
    axis = axis / np.linalg.norm(axis, axis=-1, keepdims=True)
    center = np.asarray(pos, dtype=np.float64) + quat_rotate(
        q, np.asarray(bodies.capsule_center, np.float64)
    )
    half = quat_rotate(q, axis) * np.asarray(bodies.capsule_half_length, np.float64)[..., None]
    return np.stack((center - half, center + half), axis=-2)


def capsule_segments(rollout: Rollout, frames=None, names=None) -> CapsuleSegments:
    """Capsule segments of a rollout at ``frames`` (default: all), computed from body poses."""
    frames = np.arange(rollout.frame_count) if frames is None else np.asarray(frames, dtype=np.int64)
    bodies = rollout.bodies
    ghost = None
    if rollout.reference_pos is not None and rollout.reference_quat is not None:
        ghost = _segments(bodies, rollout.reference_pos[frames], rollout.reference_quat[frames])
    names = list(names) if names is not None else list(bodies.names)
    stop = rollout.termination_frames()
    final = None
    if np.any(stop >= 0):
        k = np.maximum(stop, 0)
        n = np.arange(rollout.character_count)
        final = _segments(bodies, rollout.body_pos[k, n][None], rollout.body_quat[k, n][None])[0]
    return CapsuleSegments(
        names=names,
        fps=float(rollout.fps),
        frames=frames,
        radius=np.asarray(bodies.capsule_radius, dtype=np.float64),
        endpoints=_segments(bodies, rollout.body_pos[frames], rollout.body_quat[frames]),
        ghost_endpoints=ghost,
        colors=body_colors(names),
        termination_frames=stop,
        final_endpoints=final,
    )


# ----------------------------------------------------------------------------------------------------
# Validation.


def _check_finite(path, field: str, value: np.ndarray):
    finite = np.isfinite(value)
    if not finite.all():
        index = tuple(int(i) for i in np.argwhere(~finite)[0])
        raise ExportError(
            f"{path}: Rollout.{field}{list(index)} = {value[index]} is not finite; nothing written"
        )


def _validate(rollout: Rollout, path) -> None:
    if not np.isfinite(rollout.fps) or rollout.fps <= 0:
        raise ExportError(f"{path}: Rollout.fps = {rollout.fps} must be a positive number")
    if rollout.frame_count < 1:
        raise ExportError(f"{path}: Rollout.body_pos has no frames (shape {rollout.body_pos.shape})")
    body_count = rollout.bodies.capsule_radius.shape[1]
    if body_count != len(BODY_NAMES) or rollout.body_pos.shape[2] != body_count:
        raise ExportError(
            f"{path}: Rollout.body_pos shape {rollout.body_pos.shape}: expected {len(BODY_NAMES)} bodies"
        )
    _check_finite(path, "body_pos", rollout.body_pos)
    _check_finite(path, "body_quat", rollout.body_quat)
    norm = np.linalg.norm(rollout.body_quat, axis=-1)
    if np.any(norm < 1e-6):
        index = tuple(int(i) for i in np.argwhere(norm < 1e-6)[0])
        raise ExportError(f"{path}: Rollout.body_quat{list(index)} is a zero quaternion")
    for field in ("capsule_radius", "capsule_half_length", "capsule_center", "capsule_axis"):
        _check_finite(path, f"bodies.{field}", np.asarray(getattr(rollout.bodies, field)))
    if np.any(rollout.bodies.capsule_radius <= 0) or np.any(rollout.bodies.capsule_half_length < 0):
        raise ExportError(f"{path}: BodyBatch capsule radius must be > 0 and half-length >= 0")
    for field in ("reference_pos", "reference_quat"):
        value = getattr(rollout, field)
        if value is not None:
            want = rollout.body_pos.shape[:3] + (3 if field == "reference_pos" else 4,)
            if value.shape != want:
                raise ExportError(f"{path}: Rollout.{field} shape {value.shape}, expected {want}")
            _check_finite(path, field, value)
    for term, value in rollout.reward_terms.items():
        value = np.asarray(value)
        want = rollout.body_pos.shape[:2]
        if value.shape != want:
            raise ExportError(f"{path}: Rollout.reward_terms[{term!r}] shape {value.shape}, expected {want}")
        _check_finite(path, f"reward_terms[{term!r}]", value)


# ----------------------------------------------------------------------------------------------------
# Writer.


def _layer_value(path, key, value):
    """A customLayerData value: scalars as they are, sequences as typed Vt arrays, dicts recursively."""
    from pxr import Vt

    if isinstance(value, dict):
        return {str(k): _layer_value(path, f"{key}.{k}", v) for k, v in value.items()}
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return float(value)
    if isinstance(value, (str, os.PathLike)):
        return os.fspath(value)
    if isinstance(value, (list, tuple, np.ndarray)):
        items = list(np.asarray(value).reshape(-1)) if isinstance(value, np.ndarray) else list(value)
        if all(isinstance(v, (str, os.PathLike)) for v in items):
            return Vt.StringArray([os.fspath(v) for v in items])
        if all(isinstance(v, (bool, np.bool_)) for v in items):
            return Vt.BoolArray([bool(v) for v in items])
        if all(isinstance(v, (int, np.integer)) and not isinstance(v, bool) for v in items):
            return Vt.Int64Array([int(v) for v in items])
        if all(isinstance(v, (int, float, np.integer, np.floating)) for v in items):
            return Vt.DoubleArray([float(v) for v in items])
    raise ExportError(
        f"{path}: metadata[{key!r}] = {value!r}: expected str, int, float, bool or a list of one type"
    )


def _character_metadata(rollout: Rollout, index: int, display_name: str) -> dict:
    bodies = rollout.bodies
    height = float(bodies.height()[index])
    mass = float(bodies.total_mass[index])
    gender = bodies.gender[index] if index < len(bodies.gender) else "neutral"
    return {
        "betas": [float(b) for b in np.atleast_1d(bodies.betas[index])],
        "height_m": height,
        "mass_kg": mass,
        "bmi": mass / (height * height) if height > 0 else float("nan"),
        "theta": float(np.asarray(rollout.theta)[index]),
        "name": str(display_name),
        "clip": str(rollout.clip_name),
        "gender": str(gender),
        "index": int(index),
    }


def _define_capsules(stage, parent_path, rollout, index, tokens, local_quat, color, opacity):
    """Define the B capsule prims of one character; returns [(translate attr path, orient attr path)]."""
    from pxr import Gf, Sdf, UsdGeom, Vt

    bodies = rollout.bodies
    attr_paths = []
    for b, body_name in enumerate(BODY_NAMES):
        capsule = UsdGeom.Capsule.Define(stage, parent_path.AppendChild(body_name))
        radius = float(bodies.capsule_radius[index, b])
        height = float(2.0 * bodies.capsule_half_length[index, b])
        axis = tokens[index][b]
        capsule.CreateRadiusAttr(radius)
        capsule.CreateHeightAttr(height)
        capsule.CreateAxisAttr(axis)
        reach = [radius, radius, radius]
        reach[_AXES.index(axis)] = 0.5 * height + radius
        capsule.CreateExtentAttr(Vt.Vec3fArray([Gf.Vec3f(*[-r for r in reach]), Gf.Vec3f(*reach)]))
        capsule.CreateDisplayColorAttr(Vt.Vec3fArray([Gf.Vec3f(*color)]))
        if opacity < 1.0:
            capsule.CreateDisplayOpacityAttr(Vt.FloatArray([opacity]))
        translate = capsule.AddTranslateOp(UsdGeom.XformOp.PrecisionDouble)
        orient = capsule.AddOrientOp(UsdGeom.XformOp.PrecisionFloat)
        prim = capsule.GetPrim()
        lq = local_quat[index, b]
        prim.CreateAttribute(f"{NAMESPACE}:body_index", Sdf.ValueTypeNames.Int, custom=True).Set(b)
        prim.CreateAttribute(f"{NAMESPACE}:capsule_center", Sdf.ValueTypeNames.Float3, custom=True).Set(
            Gf.Vec3f(*[float(x) for x in bodies.capsule_center[index, b]])
        )
        prim.CreateAttribute(f"{NAMESPACE}:capsule_local_orient", Sdf.ValueTypeNames.Quatf, custom=True).Set(
            Gf.Quatf(float(lq[3]), float(lq[0]), float(lq[1]), float(lq[2]))
        )
        prim.CreateAttribute(f"{NAMESPACE}:mass_kg", Sdf.ValueTypeNames.Float, custom=True).Set(
            float(bodies.mass[index, b])
        )
        attr_paths.append((translate.GetAttr().GetPath(), orient.GetAttr().GetPath()))
    return attr_paths


def _author_samples(layer, attr_paths, pos, quat):
    """Author per-frame samples of one character: pos (T, B, 3), quat (T, B, 4) x, y, z, w."""
    from pxr import Gf

    frame_count = pos.shape[0]
    pos_list = np.ascontiguousarray(pos.transpose(1, 0, 2)).tolist()
    wxyz = np.ascontiguousarray(quat[..., [3, 0, 1, 2]].transpose(1, 0, 2)).tolist()
    times = [float(t) for t in range(frame_count)]
    set_sample = layer.SetTimeSample
    for b, (t_path, r_path) in enumerate(attr_paths):
        pb, qb = pos_list[b], wxyz[b]
        for t in range(frame_count):
            set_sample(t_path, times[t], Gf.Vec3d(*pb[t]))
            set_sample(r_path, times[t], Gf.Quatf(*qb[t]))


def write_usd(
    rollout: Rollout,
    path,
    *,
    character_spacing_m: float = 1.5,
    ghost: bool = True,
    names=None,
    metadata: dict | None = None,
    progress: bool = True,
) -> Path:
    """Write a rollout as a USD stage of capsules, time-sampled every frame.

    Args:
        rollout: N characters over T frames; ``body_pos`` (T, N, B, 3) [m], ``body_quat`` (T, N, B, 4)
            x, y, z, w.
        path: output file; ``.usda`` writes text, ``.usdc`` and ``.usd`` write the binary crate format.
            Parent folders are created; the file appears only when complete (temp name, then rename).
        character_spacing_m: display offset [m] between characters along +Y: character i's Xform is
            translated by (0, i * character_spacing_m, 0). Simulated positions under it are unchanged.
        ghost: also write translucent reference capsules under /World/Ghosts when the rollout has
            ``reference_pos`` and ``reference_quat``.
        names: display names per character (default: ``rollout.bodies.names``); prim names are these,
            made valid and unique.
        metadata: extra stage-wide items (str, int, float, bool, or lists of them) stored in the root
            layer's customLayerData under "shapeverse".
        progress: show tqdm bars (defining the characters' prims, then authoring their samples; one step per
            character) when the rollout has at least ``PROGRESS_MIN_FRAMES`` frames or ``PROGRESS_MIN_SAMPLES``
            characters × frames.

    Returns:
        The written path.

    Raises:
        ExportError: non-finite or inconsistent rollout data (raised before anything is written), an
            unknown extension, or an unwritable destination.
    """
    from pxr import Gf, Sdf, Usd, UsdGeom, UsdLux, Vt

    path = Path(path).expanduser()
    fmt = USD_EXTENSIONS.get(path.suffix.lower())
    if fmt is None:
        raise ExportError(f"{path}: unknown USD extension {path.suffix!r}; use .usda, .usdc or .usd")
    _validate(rollout, path)
    if not np.isfinite(character_spacing_m):
        raise ExportError(f"{path}: character_spacing_m = {character_spacing_m} is not finite")
    character_count, frame_count = rollout.character_count, rollout.frame_count
    display = list(names) if names is not None else list(rollout.bodies.names)
    if len(display) != character_count:
        raise ExportError(f"{path}: {len(display)} names for {character_count} characters")
    prim_names = sanitize_prim_names(display)
    path = prepare_output(path)

    tokens, local_quat = capsule_local_frames(rollout.bodies.capsule_axis)
    world_pos, world_quat = capsule_world_frames(
        rollout.body_pos, rollout.body_quat, rollout.bodies.capsule_center, local_quat
    )
    with_ghosts = ghost and rollout.reference_pos is not None and rollout.reference_quat is not None
    if with_ghosts:
        ghost_pos, ghost_quat = capsule_world_frames(
            rollout.reference_pos, rollout.reference_quat, rollout.bodies.capsule_center, local_quat
        )

    stage = Usd.Stage.CreateInMemory()
    layer = stage.GetRootLayer()
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z)
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    stage.SetTimeCodesPerSecond(float(rollout.fps))
    stage.SetFramesPerSecond(float(rollout.fps))
    stage.SetStartTimeCode(0.0)
    stage.SetEndTimeCode(float(frame_count - 1))
    world = UsdGeom.Xform.Define(stage, "/World")
    stage.SetDefaultPrim(world.GetPrim())
    from importlib.metadata import PackageNotFoundError, version

    try:
        package_version = version("shapeverse_warp")
    except PackageNotFoundError:
        package_version = "unknown"
    layer_data = {
        "generator": f"shapeverse_warp {package_version}",
        "clip": str(rollout.clip_name),
        "fps": float(rollout.fps),
        "character_count": int(character_count),
        "frame_count": int(frame_count),
        "character_spacing_m": float(character_spacing_m),
        "character_names": list(prim_names),
    }
    for key, value in (metadata or {}).items():
        layer_data[str(key)] = value
    layer.customLayerData = {NAMESPACE: {k: _layer_value(path, k, v) for k, v in layer_data.items()}}

    # Ground quad covering every character's path (with its display offset) plus a margin.
    xy = rollout.body_pos[..., :2].reshape(-1, 2)
    margin = 2.0
    x0, x1 = float(xy[:, 0].min()) - margin, float(xy[:, 0].max()) + margin
    y_shift = (character_count - 1) * character_spacing_m
    y0 = float(xy[:, 1].min()) + min(0.0, y_shift) - margin
    y1 = float(xy[:, 1].max()) + max(0.0, y_shift) + margin
    ground = UsdGeom.Mesh.Define(stage, "/World/Ground")
    ground.CreatePointsAttr(
        Vt.Vec3fArray([Gf.Vec3f(x0, y0, 0), Gf.Vec3f(x1, y0, 0), Gf.Vec3f(x1, y1, 0), Gf.Vec3f(x0, y1, 0)])
    )
    ground.CreateFaceVertexCountsAttr(Vt.IntArray([4]))
    ground.CreateFaceVertexIndicesAttr(Vt.IntArray([0, 1, 2, 3]))
    ground.CreateNormalsAttr(Vt.Vec3fArray([Gf.Vec3f(0, 0, 1)] * 4))
    ground.SetNormalsInterpolation(UsdGeom.Tokens.vertex)
    ground.CreateExtentAttr(Vt.Vec3fArray([Gf.Vec3f(x0, y0, 0), Gf.Vec3f(x1, y1, 0)]))
    ground.CreateDoubleSidedAttr(True)
    ground.CreateDisplayColorAttr(Vt.Vec3fArray([Gf.Vec3f(0.6, 0.6, 0.58)]))
    light = UsdLux.DistantLight.Define(stage, "/World/Light")
    light.CreateIntensityAttr(3.0)
    light.AddRotateXYZOp().Set(Gf.Vec3f(35.0, 0.0, 30.0))

    UsdGeom.Scope.Define(stage, "/World/Characters")
    if with_ghosts:
        UsdGeom.Scope.Define(stage, "/World/Ghosts")
    jobs = []  # (character index, attr paths, pos (T, B, 3), quat (T, B, 4)); ghosts share their character's
    character_prims = []
    show = progress and (frame_count >= PROGRESS_MIN_FRAMES or frame_count * character_count >= PROGRESS_MIN_SAMPLES)
    if show:
        from shapeverse_warp.progress import bar as progress_bar
    defining = progress_bar(total=character_count, desc=f"USD {path.name} prims", unit="character") if show else None
    for i, prim_name in enumerate(prim_names):
        offset = Gf.Vec3d(0.0, i * float(character_spacing_m), 0.0)
        color = body_color(display[i])
        char_path = Sdf.Path("/World/Characters").AppendChild(prim_name)
        char = UsdGeom.Xform.Define(stage, char_path)
        char.AddTranslateOp(UsdGeom.XformOp.PrecisionDouble).Set(offset)
        prim = char.GetPrim()
        character_prims.append(prim)
        meta = _character_metadata(rollout, i, display[i])
        types = Sdf.ValueTypeNames
        prim.CreateAttribute(f"{NAMESPACE}:betas", types.FloatArray, custom=True).Set(
            Vt.FloatArray(meta["betas"])
        )
        for key in ("height_m", "mass_kg", "bmi", "theta"):
            prim.CreateAttribute(f"{NAMESPACE}:{key}", types.Float, custom=True).Set(meta[key])
        for key in ("name", "clip", "gender"):
            prim.CreateAttribute(f"{NAMESPACE}:{key}", types.String, custom=True).Set(meta[key])
        prim.CreateAttribute(f"{NAMESPACE}:index", types.Int, custom=True).Set(meta["index"])
        prim.CreateAttribute(f"{NAMESPACE}:display_offset_m", types.Double3, custom=True).Set(offset)
        capsule_paths = _define_capsules(stage, char_path, rollout, i, tokens, local_quat, color, 1.0)
        jobs.append((i, capsule_paths, world_pos[:, i], world_quat[:, i]))
        if with_ghosts:
            ghost_path = Sdf.Path("/World/Ghosts").AppendChild(prim_name)
            ghost_xform = UsdGeom.Xform.Define(stage, ghost_path)
            ghost_xform.AddTranslateOp(UsdGeom.XformOp.PrecisionDouble).Set(offset)
            ghost_color = tuple(0.5 + 0.5 * c for c in color)
            ghost_paths = _define_capsules(
                stage, ghost_path, rollout, i, tokens, local_quat, ghost_color, GHOST_OPACITY
            )
            jobs.append((i, ghost_paths, ghost_pos[:, i], ghost_quat[:, i]))
        if defining is not None:
            defining.update(1)
    if defining is not None:
        defining.close()

    reward_paths = []
    for i, prim in enumerate(character_prims):
        for term in rollout.reward_terms:
            from pxr import Tf

            attr = prim.CreateAttribute(
                f"{NAMESPACE}:reward:{Tf.MakeValidIdentifier(str(term))}",
                Sdf.ValueTypeNames.Float,
                custom=True,
            )
            reward_paths.append(
                (attr.GetPath(), np.asarray(rollout.reward_terms[term][:, i], np.float64).tolist())
            )
        if rollout.done is not None:
            attr = prim.CreateAttribute(f"{NAMESPACE}:done", Sdf.ValueTypeNames.Bool, custom=True)
            reward_paths.append((attr.GetPath(), [bool(x) for x in np.asarray(rollout.done)[:, i]]))

    bar = None
    if show:
        # One step per character: its reference ghost is part of it, not another character.
        bar = progress_bar(total=character_count, desc=f"USD {path.name}", unit="character")
    with Sdf.ChangeBlock():
        for k, (character, attr_paths, pos, quat) in enumerate(jobs):
            _author_samples(layer, attr_paths, pos, quat)
            last_of_character = k + 1 == len(jobs) or jobs[k + 1][0] != character
            if bar is not None and last_of_character:
                bar.update(1)
        for attr_path, values in reward_paths:
            for t, value in enumerate(values):
                layer.SetTimeSample(attr_path, float(t), value)
    if bar is not None:
        bar.close()

    args = {"format": fmt} if path.suffix.lower() == ".usd" else {}
    with atomic_output(path) as tmp:
        if not layer.Export(os.fspath(tmp), comment="", args=args):
            raise ExportError(f"{path}: USD export failed")
    return path
