"""AMASS ``.npz`` motions (SMPL, SMPL-H, SMPL-X axis-angle poses) to and from the canonical skeleton.

Fields: ``poses`` (F, 72 | 156 | 165) axis-angle [rad]; the first 3 values are the root (pelvis) orientation
in AMASS's Z-up world, then the body joints in SMPL order; ``trans`` (F, 3) [m]; ``betas``; ``gender``;
``mocap_framerate`` or ``mocap_frame_rate`` [Hz].

Joint map: canonical body ``b`` reads SMPL joint ``skeleton.SMPL_INDEX[b]`` (pelvis 0, hips 1/2, spine 3/6/9,
knees 4/5, ankles 7/8, feet 10/11 -> toes, neck 12, collars 13/14, head 15, shoulders 16/17, elbows 18/19,
wrists 20/21). SMPL's hand joints 22/23 and SMPL-H/SMPL-X finger, jaw and eye joints are dropped (we have no
hand bodies). The body joints 0-21 are the first 66 values in all three layouts.

Axes: SMPL's rest frame is Y up, facing +Z, left +X; ours is Z up, facing +X, left +Y. The fixed rotation
``S`` (a 120° turn about (1, 1, 1)/√3: SMPL x -> our y, y -> z, z -> x) takes SMPL body axes to ours; a local
joint rotation becomes ``S L S⁻¹``. The root orientation maps SMPL's pelvis frame into AMASS's world (already
Z up), so ours is ``G S⁻¹`` (the world is kept as it is). SMPL's zero pose is a T-pose like ours: no rest
correction (the small tilts of SMPL's template bones are ignored).

Root position: SMPL rotates about the pelvis joint ``J0`` and adds ``trans``, so the pelvis sits at
``trans + J0(β)``. Without an SMPL model file we use the mean-shape ``J0`` (:data:`SMPL_MEAN_PELVIS`, within
~2 cm for adults): a constant offset of the trajectory; retargeting re-fits the height anyway. The source
leg length is the SMPL mean shape's (:data:`SMPL_MEAN_LEG_LENGTH`).
"""

from __future__ import annotations

import zipfile
from pathlib import Path

import numpy as np

from shapeverse_warp import maths as rm
from shapeverse_warp.body import skeleton
from shapeverse_warp.motion import _common, orient
from shapeverse_warp.motion.clip import MIN_FRAMES, MotionClip

POSE_WIDTHS = {72: "SMPL", 156: "SMPL-H", 165: "SMPL-X"}
SMPL_TO_OURS = rm.quat_from_axis_angle(np.ones(3) / np.sqrt(3.0), 2.0 * np.pi / 3.0)
"""``S``: rotation taking SMPL's rest axes (Y up, facing +Z) to ours (Z up, facing +X)."""
SMPL_MEAN_PELVIS = np.array([0.0, -0.22, 0.03])
"""Approximate pelvis joint of SMPL's mean shape in the model frame [m] (see the module docstring)."""
SMPL_MEAN_LEG_LENGTH = 0.78
"""Approximate thigh + shank of SMPL's mean shape [m]."""
SMPL_JOINT_NAMES = (
    "pelvis", "left_hip", "right_hip", "spine1", "left_knee", "right_knee", "spine2", "left_ankle",
    "right_ankle", "spine3", "left_foot", "right_foot", "neck", "left_collar", "right_collar", "head",
    "left_shoulder", "right_shoulder", "left_elbow", "right_elbow", "left_wrist", "right_wrist",
    "left_hand", "right_hand",
)


MAX_NPZ_BYTES = 1 << 30
"""Largest uncompressed size of a motion ``.npz`` [bytes], all arrays together (1 GiB: an hour of SMPL-X at
120 Hz is 0.3 GiB as float64). A compressed archive can declare far more than its file size (25 MB that
inflates to 5.8 GB); :func:`check_npz_sizes` refuses it before anything is allocated."""


def _npz_member_sizes(archive: zipfile.ZipFile, info: zipfile.ZipInfo) -> tuple[int, str]:
    """(bytes, description) of one member: the larger of the size its zip entry declares and the size its
    ``.npy`` header declares (shape x itemsize; only the header is decompressed)."""
    declared = int(info.file_size)
    described = f"{declared} bytes declared by the archive"
    try:
        with archive.open(info) as member:
            version = np.lib.format.read_magic(member)
            if version == (1, 0):
                shape, _, dtype = np.lib.format.read_array_header_1_0(member)
            else:
                shape, _, dtype = np.lib.format.read_array_header_2_0(member)
        array_bytes = int(np.prod(shape, dtype=object)) * int(dtype.itemsize)
    except Exception:  # not an .npy member or a damaged header: np.load reports it, with the file named
        return declared, described
    if array_bytes > declared:
        return array_bytes, f"shape {tuple(int(n) for n in shape)} {dtype}"
    return declared, f"shape {tuple(int(n) for n in shape)} {dtype}"


def check_npz_sizes(path, limit: int | None = None) -> int:
    """Refuse a ``.npz`` whose arrays would take more than ``limit`` bytes uncompressed (default
    :data:`MAX_NPZ_BYTES`), from the archive's headers alone (each member's zip ``file_size`` and its
    ``.npy`` header's shape and dtype), before anything is allocated; returns the total. A file that is not
    a readable zip archive passes (the loader that follows reports it).

    Raises:
        MotionFormatError: ``"<file>: <array>: ... GiB uncompressed (shape, dtype) ..."``, naming the
            largest array.
    """
    limit = MAX_NPZ_BYTES if limit is None else int(limit)
    try:
        with zipfile.ZipFile(path) as archive:
            members = [(info.filename, *_npz_member_sizes(archive, info)) for info in archive.infolist()]
    except (zipfile.BadZipFile, OSError, EOFError, ValueError):
        return 0
    total = sum(size for _, size, _ in members)
    if total > limit:
        name, size, described = max(members, key=lambda m: m[1])
        array = name[:-4] if name.endswith(".npy") else name
        others = f"; {total / 2**30:.3g} GiB in all" if len(members) > 1 else ""
        raise _common.fail(path, array, f"{size / 2**30:.3g} GiB uncompressed ({described}){others}, above "
                                        f"the {limit / 2**30:.3g} GiB limit of a motion .npz "
                                        "(shapeverse_warp.motion.amass.MAX_NPZ_BYTES)")
    return total


def _load_arrays(path: Path) -> dict:
    check_npz_sizes(path)
    try:
        with np.load(path, allow_pickle=False) as data:
            return {key: data[key] for key in data.files}
    except (zipfile.BadZipFile, EOFError, OSError) as exc:
        raise _common.fail(path, "archive", f"unreadable .npz ({exc}); truncated file?") from None
    except ValueError as exc:
        raise _common.fail(path, "archive", f"cannot read ({exc})") from None


def _numeric(path, key, value, ndim) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise _common.fail(path, key, f"non-numeric values (dtype {np.asarray(value).dtype})") from None
    if arr.ndim != ndim:
        raise _common.fail(path, key, f"expected {ndim} dimensions, got shape {arr.shape}")
    return arr


def load_amass(path, fps: float | None = None, name: str | None = None, unit=None, up=None,
               forward=None) -> MotionClip:
    """Read an AMASS .npz onto the canonical skeleton.

    Args:
        fps: frame rate [Hz] for files without one.
        unit: metres per ``trans`` unit (``m`` by default: AMASS is in metres), as for BVH.
        up, forward: world axes (``"z"``, ``"-y"`` ...) that are up and forward. Default: up is +Z (AMASS's
            convention) and forward the travel (or facing) direction, turned to +X.
    """
    path = Path(path)
    data = _load_arrays(path)
    if "poses" not in data:
        raise _common.fail(path, "poses", "missing key")
    poses = _numeric(path, "poses", data["poses"], 2)
    frame_count, width = poses.shape
    if frame_count == 0:
        raise _common.fail(path, "poses", "zero frames")
    if frame_count < MIN_FRAMES:
        raise _common.fail(path, "poses", f"{frame_count} frame; a motion clip needs at least {MIN_FRAMES} "
                                          "(one frame has no duration and no velocities to imitate)")
    if width not in POSE_WIDTHS:
        raise _common.fail(path, "poses", f"width {width} is not SMPL (72), SMPL-H (156) or SMPL-X (165)")
    _common.check_finite(path, "poses", poses)
    _common.check_magnitude(path, "poses", poses, _common.MAX_ANGLE_RAD, "rad")
    if "trans" not in data:
        raise _common.fail(path, "trans", "missing key")
    trans = _numeric(path, "trans", data["trans"], 2)
    if trans.shape != (frame_count, 3):
        raise _common.fail(path, "trans", f"expected shape ({frame_count}, 3), got {trans.shape}")
    _common.check_finite(path, "trans", trans)
    scale = 1.0 if unit is None else _common.parse_unit(path, unit)
    trans = trans * scale
    _common.check_magnitude(path, "trans", trans, _common.MAX_ROOT_M, "m")
    axes = {}
    for key, value in (("up", up), ("forward", forward)):
        try:
            axes[key] = None if value is None else orient.parse_axis(value, key)
        except ValueError as exc:
            raise _common.fail(path, key, str(exc).split(": ", 1)[1]) from None
    rate_key = next((k for k in ("mocap_framerate", "mocap_frame_rate") if k in data), None)
    if rate_key is not None:
        rate = float(_numeric(path, rate_key, data[rate_key], 0))
    elif fps is not None:
        rate = float(fps)
    else:
        raise _common.fail(path, "mocap_framerate", "missing key (nor mocap_frame_rate)")
    rate = _common.round_fps(_common.check_fps(path, rate_key or "fps", rate))
    betas = None
    if "betas" in data:
        betas = _numeric(path, "betas", data["betas"], 1)
        _common.check_finite(path, "betas", betas)
    gender = None
    if "gender" in data:
        value = np.asarray(data["gender"]).item()
        gender = (value.decode() if isinstance(value, bytes) else str(value)).strip()
    if gender is not None and gender not in ("male", "female", "neutral"):
        raise _common.fail(path, "gender", f"expected male, female or neutral, got {gender!r}")

    rotvec = poses[:, :66].reshape(frame_count, 22, 3)
    smpl_local = rm.quat_from_rotvec(rotvec)
    s = SMPL_TO_OURS
    rot = np.empty((frame_count, skeleton.BODY_COUNT, 4))
    for b in range(skeleton.BODY_COUNT):
        q = smpl_local[:, skeleton.SMPL_INDEX[b]]
        rot[:, b] = rm.quat_mul(q, rm.quat_conj(s)) if b == 0 else _common.conjugate(q, s)
    dropped = ["left_hand", "right_hand"] if width == 72 else [f"{POSE_WIDTHS[width]} joints 22-{width // 3 - 1}"]
    root = trans + SMPL_MEAN_PELVIS
    try:
        rot, root, how = orient.orient(rot, root, rate, SMPL_MEAN_LEG_LENGTH,
                                       up=np.array([0.0, 0.0, 1.0]) if axes["up"] is None else axes["up"],
                                       forward=axes["forward"])
    except ValueError as exc:
        raise _common.fail(path, "forward", str(exc).split(": ", 1)[1]) from None
    described = orient.describe_axes(how["rotation"])
    clip = _common.converted_clip(
        path, name, rate, rot, root, False,
        source_leg_length=SMPL_MEAN_LEG_LENGTH,
        source_betas=betas,
        source_gender=gender,
        source_format="amass",
        mapped_joints=[SMPL_JOINT_NAMES[i] for i in skeleton.SMPL_INDEX],
        dropped_joints=dropped,
        metadata={"file": path.name, "layout": POSE_WIDTHS[width], "rig": "smpl (positional)",
                  "unit": "m" if unit is None else str(unit), "scale_m_per_unit": scale,
                  "up": described["up"], "up_found_by": "given" if axes["up"] is not None else "convention",
                  "forward": described["forward"], "forward_found_by": how["forward"],
                  "joint_map": {b: SMPL_JOINT_NAMES[i] for b, i in zip(skeleton.BODY_NAMES, skeleton.SMPL_INDEX)}},
        source_pos=orient.rest_skeleton_positions(rot, root, SMPL_MEAN_LEG_LENGTH),
    )
    return clip.check_trainable(path)


def write_amass(clip: MotionClip, path, width: int = 72, gender: str | None = None) -> None:
    """Write a clip as an AMASS-style .npz (atomic); the inverse of :func:`load_amass` (hands at rest)."""
    from shapeverse_warp.atomic import atomic_output

    if width not in POSE_WIDTHS:
        raise ValueError(f"width must be one of {sorted(POSE_WIDTHS)}, got {width}")
    s = SMPL_TO_OURS
    poses = np.zeros((clip.frame_count, width))
    for b in range(skeleton.BODY_COUNT):
        q = clip.joint_rot[:, b]
        smpl = rm.quat_mul(q, s) if b == 0 else _common.conjugate(q, rm.quat_conj(s))
        j = skeleton.SMPL_INDEX[b]
        poses[:, 3 * j:3 * j + 3] = rm.quat_to_rotvec(smpl)
    arrays = {
        "poses": poses,
        "trans": clip.root_pos - SMPL_MEAN_PELVIS,
        "betas": np.zeros(16) if clip.source_betas is None else np.asarray(clip.source_betas),
        "gender": np.array(gender or clip.source_gender or "neutral"),
        "mocap_framerate": np.array(clip.fps),
    }
    with atomic_output(path, suffix=".npz") as tmp:
        with open(tmp, "wb") as handle:
            np.savez(handle, **arrays)
