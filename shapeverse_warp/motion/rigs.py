"""Built-in joint maps of common motion-capture rigs, rig detection by name set, and user joint maps.

A joint map says which joint of a file drives each canonical body (:data:`shapeverse_warp.body.skeleton.
BODY_NAMES`). Names are compared normalized (:func:`normalize_name`: prefix up to ``:`` or ``|`` removed,
lower case, without ``_``, ``-``, ``.`` and spaces), so ``mixamorig:LeftUpLeg``, ``L_Hip`` and ``left_hip``
all match. The same name means different joints in different rigs (``LeftShoulder`` is the clavicle in
CMU's MotionBuilder release and the upper arm in its 3dsMax release; ``Spine1`` is the first spine joint
in SMPL and the second in LAFAN1), so a file is matched against whole rigs and the rig that maps the
most bodies wins (:func:`detect_rig`).

User maps (``--joint-map FILE``, ``motion.joint_map``, ``load_motion(..., joint_map=...)``): a JSON or YAML
mapping ``{file joint: canonical body}``; a body of ``null`` (or ``""``) drops that joint. Entries override
the detected rig; the rig fills in the bodies the map does not name.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

from shapeverse_warp.body import skeleton
from shapeverse_warp.errors import MotionFormatError

REQUIRED_BODIES = ("pelvis", "left_hip", "left_knee", "left_ankle", "right_hip", "right_knee", "right_ankle")
"""Bodies every file must map: without them neither the leg length (units) nor the legs' motion exists."""


def _sided(left: dict[str, tuple[str, ...]]) -> dict[str, tuple[str, ...]]:
    """Left-side entries plus the same for the right (``left``/``l`` prefixes swapped)."""
    out = dict(left)
    for body, names in left.items():
        if body.startswith("left_"):
            right = []
            for n in names:
                if n.startswith("left"):
                    right.append("right" + n[4:])
                elif n.startswith("l"):
                    right.append("r" + n[1:])
            out["right_" + body[5:]] = tuple(right)
    return out


# The CMU releases' pelvis, spine, neck and head (LowerBack, Spine, Spine1, Neck, Head).
_CMU_SPINE = {
    "pelvis": ("hips",), "spine1": ("lowerback",), "spine2": ("spine",), "spine3": ("spine1",),
    "neck": ("neck",), "head": ("head",),
}
# Ubisoft LAFAN1's left side and middle (also Mixamo's, but for the toe).
_LAFAN1 = {
    "pelvis": ("hips",), "spine1": ("spine",), "spine2": ("spine1",), "spine3": ("spine2",),
    "neck": ("neck",), "head": ("head",),
    "left_hip": ("leftupleg",), "left_knee": ("leftleg",), "left_ankle": ("leftfoot",),
    "left_toe": ("lefttoe",), "left_collar": ("leftshoulder",), "left_shoulder": ("leftarm",),
    "left_elbow": ("leftforearm",), "left_wrist": ("lefthand",),
}

RIGS: dict[str, dict[str, tuple[str, ...]]] = {
    # SMPL / SMPL-H / SMPL-X joint names (AMASS exports, SMPL-to-BVH converters): L_Hip or left_hip.
    "smpl": _sided({
        "pelvis": ("pelvis",), "spine1": ("spine1",), "spine2": ("spine2",), "spine3": ("spine3",),
        "neck": ("neck",), "head": ("head",),
        "left_hip": ("lhip", "lefthip"), "left_knee": ("lknee", "leftknee"), "left_ankle": ("lankle", "leftankle"),
        "left_toe": ("lfoot", "leftfoot", "ltoe", "lefttoe"), "left_collar": ("lcollar", "leftcollar"),
        "left_shoulder": ("lshoulder", "leftshoulder"), "left_elbow": ("lelbow", "leftelbow"),
        "left_wrist": ("lwrist", "leftwrist"),
    }),
    # CMU, MotionBuilder-friendly BVH release: Hips, LHipJoint, LeftUpLeg ... LowerBack, Spine, Spine1, Neck,
    # Neck1, Head, LeftShoulder (clavicle), LeftArm ...
    "cmu-motionbuilder": _sided({
        **_CMU_SPINE,
        "left_hip": ("leftupleg",), "left_knee": ("leftleg",), "left_ankle": ("leftfoot",),
        "left_toe": ("lefttoebase",), "left_collar": ("leftshoulder",), "left_shoulder": ("leftarm",),
        "left_elbow": ("leftforearm",), "left_wrist": ("lefthand",),
    }),
    # CMU, 3dsMax-friendly BVH release: LeftHip, LeftKnee, LeftAnkle, LeftToe, LeftCollar, LeftShoulder
    # (upper arm), LeftElbow, LeftWrist; spine as in the MotionBuilder release.
    "cmu-3dsmax": _sided({
        **_CMU_SPINE,
        "left_hip": ("lefthip",), "left_knee": ("leftknee",), "left_ankle": ("leftankle",),
        "left_toe": ("lefttoe",), "left_collar": ("leftcollar",), "left_shoulder": ("leftshoulder",),
        "left_elbow": ("leftelbow",), "left_wrist": ("leftwrist",),
    }),
    # Ubisoft LAFAN1: Hips, LeftUpLeg, LeftLeg, LeftFoot, LeftToe, Spine, Spine1, Spine2, Neck, Head,
    # LeftShoulder (clavicle), LeftArm, LeftForeArm, LeftHand.
    "lafan1": _sided(_LAFAN1),
    # Mixamo (mixamorig: prefix, removed by normalize_name): as LAFAN1 with LeftToeBase.
    "mixamo": _sided({**_LAFAN1, "left_toe": ("lefttoebase",)}),
    # DeepMimic humanoid3d joint names (root, chest, neck, right_hip ...): one chest joint for the spine,
    # the neck drives the head's parent; no toes, collars or wrist rotations.
    "deepmimic": _sided({
        "pelvis": ("root",), "spine1": ("chest",), "neck": ("neck",),
        "left_hip": ("lefthip",), "left_knee": ("leftknee",), "left_ankle": ("leftankle",),
        "left_shoulder": ("leftshoulder",), "left_elbow": ("leftelbow",), "left_wrist": ("leftwrist",),
    }),
}
"""Rig name -> {canonical body: accepted normalized joint names}."""


def normalize_name(name: str) -> str:
    """Joint name as compared: namespace prefix (``mixamorig:``, ``Armature|``) removed, lower case, no
    ``_``, ``-``, ``.`` or spaces."""
    return re.sub(r"[\s_.\-]", "", re.sub(r"^.*[:|]", "", name)).lower()


def _match(rig: dict[str, tuple[str, ...]], by_name: dict[str, int], taken: set[int],
           bodies=skeleton.BODY_NAMES) -> dict[int, int]:
    mapping: dict[int, int] = {}
    for body in bodies:
        for cand in rig.get(body, ()):
            j = by_name.get(cand)
            if j is not None and j not in taken and j not in mapping.values():
                mapping[skeleton.body_index(body)] = j
                break
    return mapping


def detect_rig(names: list[str], exclude: set[int] | None = None,
               bodies=skeleton.BODY_NAMES) -> tuple[str | None, dict[int, int]]:
    """The built-in rig that maps the most of ``bodies`` from the file's joint ``names``.

    Returns (rig name or None, {body index: joint index}). Rigs that miss a required body (unless that
    body is not asked for) rank below every rig that maps them all; ties keep :data:`RIGS` order.
    ``exclude``: joint indices already taken (by a user map).
    """
    by_name: dict[str, int] = {}
    for i, n in enumerate(names):
        by_name.setdefault(normalize_name(n), i)
    taken = exclude or set()
    best, best_key, best_map = None, None, {}
    for rig_name, rig in RIGS.items():
        mapping = _match(rig, by_name, taken, bodies)
        required = sum(skeleton.body_index(b) in mapping for b in REQUIRED_BODIES if b in bodies)
        key = (required, len(mapping))
        if mapping and (best_key is None or key > best_key):
            best, best_key, best_map = rig_name, key, mapping
    return best, best_map


def load_joint_map(source, label: str = "joint_map") -> tuple[dict[str, str | None], str]:
    """A user joint map from a dict or a JSON/YAML file: ({file joint: canonical body or None}, label).

    Raises:
        MotionFormatError: unreadable file, not a mapping, or a value that is not a canonical body name;
            the message names the map file and the entry.
    """
    if isinstance(source, (str, Path)):
        path = Path(source).expanduser()
        label = str(path)
        try:
            text = path.read_bytes().decode("utf-8-sig")
        except FileNotFoundError:
            raise MotionFormatError(f"{path}: joint map: no such file") from None
        except (OSError, UnicodeDecodeError) as exc:
            raise MotionFormatError(f"{path}: joint map: cannot read ({exc})") from None
        try:
            if text.lstrip().startswith("{"):
                data = json.loads(text)
            else:
                import yaml

                data = yaml.safe_load(text)
        except Exception as exc:  # json.JSONDecodeError, yaml.YAMLError
            first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            raise MotionFormatError(f"{path}: joint map: not valid JSON or YAML ({first})") from None
    else:
        data = source
    if hasattr(data, "items") and not isinstance(data, dict):
        data = dict(data.items())  # an OmegaConf DictConfig
    if not isinstance(data, dict) or not data:
        raise MotionFormatError(f"{label}: expected a non-empty mapping {{file joint: body}}, "
                                f"got {type(data).__name__}")
    out: dict[str, str | None] = {}
    for key, value in data.items():
        if not isinstance(key, str):
            raise MotionFormatError(f"{label}[{key!r}]: joint names must be strings")
        if value in (None, ""):
            out[key] = None
            continue
        if not isinstance(value, str) or value not in skeleton.BODY_NAMES:
            raise MotionFormatError(f"{label}[{key!r}]: unknown canonical body {value!r} "
                                    f"(bodies: {', '.join(skeleton.BODY_NAMES)})")
        out[key] = value
    return out, label
