"""Bad-input corpus: every case is a file or option a user could plausibly pass, generated here (no binary
fixtures), fed to the real entry points as a subprocess (`python -m shapeverse_warp ...`, `train.py`,
`evaluate.py`).

Each case asserts: a non-zero exit, one clear line on stderr naming the file (when there is one) and the
field at fault, no Python traceback (those appear only with ``--debug`` / ``HYDRA_FULL_ERROR=1``, checked
at the end), and no output file (the ``--json``/``--usd`` target, or checkpoints/metrics of a run) left
behind, complete or partial. SMPL model files have no command-line path (they are read by
:func:`shapeverse_warp.body.smpl.load_smpl` from Python only), so those cases call the loader and assert
the error type and message.

Valid "control" versions of the generated files are checked to load, so each failure is due to the one
defect the case introduces.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import types
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
TIMEOUT_S = 240


# ------------------------------------------------------------------------------------- generated inputs
def amass_arrays(frame_count: int = 4, width: int = 72) -> dict:
    """A small valid AMASS-style motion: poses (F, width) axis-angle [rad], trans (F, 3) [m], 30 Hz."""
    rng = np.random.default_rng(7)
    return {
        "poses": rng.normal(scale=0.1, size=(frame_count, width)),
        "trans": np.column_stack([np.linspace(0.0, 0.1, frame_count), np.zeros(frame_count),
                                  np.full(frame_count, 0.95)]),
        "betas": np.zeros(10),
        "gender": np.array("neutral"),
        "mocap_framerate": np.array(30.0),
    }


def write_npz(path: Path, arrays: dict) -> Path:
    with open(path, "wb") as handle:
        np.savez(handle, **arrays)
    return path


def write_amass(path: Path, **changes) -> Path:
    """A valid AMASS file with ``changes`` applied (value None removes the key)."""
    arrays = amass_arrays()
    for key, value in changes.items():
        if value is None:
            arrays.pop(key)
        else:
            arrays[key] = value
    return write_npz(path, arrays)


# BVH: a ten-joint CMU-style skeleton in centimetres, Y up, facing +Z, left +X.
BVH_JOINTS = (
    ("Hips", None, (0.0, 95.0, 0.0)),
    ("LeftUpLeg", "Hips", (9.0, 0.0, 0.0)),
    ("LeftLeg", "LeftUpLeg", (0.0, -42.0, 0.0)),
    ("LeftFoot", "LeftLeg", (0.0, -41.0, 0.0)),
    ("RightUpLeg", "Hips", (-9.0, 0.0, 0.0)),
    ("RightLeg", "RightUpLeg", (0.0, -42.0, 0.0)),
    ("RightFoot", "RightLeg", (0.0, -41.0, 0.0)),
    ("Spine", "Hips", (0.0, 10.0, 0.0)),
    ("Neck", "Spine", (0.0, 40.0, 0.0)),
    ("Head", "Neck", (0.0, 10.0, 0.0)),
)
BVH_ROT = "Zrotation Xrotation Yrotation"


def bvh_text(channels: dict | None = None, rename: dict | None = None, frame_values: dict | None = None,
             frame_count: int = 3) -> str:
    """BVH text of :data:`BVH_JOINTS`. ``channels``: joint -> text after ``CHANNELS`` (default ``3 Z X Y``,
    root ``6`` with positions); ``rename``: joint -> name written; ``frame_values``: (frame, column) -> token."""
    channels = channels or {}
    rename = rename or {}
    frame_values = frame_values or {}
    lines = ["HIERARCHY"]

    def emit(index: int, depth: int) -> None:
        name, parent, offset = BVH_JOINTS[index]
        pad = "  " * depth
        lines.append(f"{pad}{'ROOT' if parent is None else 'JOINT'} {rename.get(name, name)}")
        lines.append(f"{pad}{{")
        lines.append(f"{pad}  OFFSET {offset[0]:g} {offset[1]:g} {offset[2]:g}")
        default = f"6 Xposition Yposition Zposition {BVH_ROT}" if parent is None else f"3 {BVH_ROT}"
        lines.append(f"{pad}  CHANNELS {channels.get(name, default)}")
        kids = [i for i, (_, p, _) in enumerate(BVH_JOINTS) if p == name]
        for kid in kids:
            emit(kid, depth + 1)
        if not kids:
            lines.append(f"{pad}  End Site")
            lines.append(f"{pad}  {{")
            lines.append(f"{pad}    OFFSET 0 -5 8")
            lines.append(f"{pad}  }}")
        lines.append(f"{pad}}}")

    emit(0, 0)
    column_count = 6 + 3 * (len(BVH_JOINTS) - 1)
    lines += ["MOTION", f"Frames: {frame_count}", "Frame Time: 0.0333333"]
    for f in range(frame_count):
        row = [f"{v:.4f}" for v in np.concatenate([[0.0, 95.0, 2.0 * f], np.full(column_count - 3, 5.0 * f)])]
        for (frame, column), token in frame_values.items():
            if frame == f:
                row[column] = token
        lines.append(" ".join(row))
    return "\n".join(lines) + "\n"


def deepmimic_doc(frame_count: int = 3) -> dict:
    """A valid humanoid3d DeepMimic document: dt, root position, then w,x,y,z quaternions and hinges."""
    frames = []
    for f in range(frame_count):
        frame = [1.0 / 30.0, 0.1 * f, 0.9, 0.0] + [1.0, 0.0, 0.0, 0.0]
        # chest, neck, right hip, knee, ankle, shoulder, elbow, left hip, knee, ankle, shoulder, elbow
        for count in (4, 4, 4, 1, 4, 4, 1, 4, 1, 4, 4, 1):
            frame += [1.0, 0.0, 0.0, 0.0] if count == 4 else [-0.1 * f]
        frames.append(frame)
    return {"Loop": "wrap", "Frames": frames}


def write_json(path: Path, doc) -> Path:
    path.write_text(json.dumps(doc))
    return path


SMPL_VERTEX_COUNT = 30
SMPL_PARENTS = (-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19, 20, 21)


def smpl_arrays() -> dict:
    """A tiny SMPL-shaped model (30 vertices, 24 joints, 2 shape directions), enough for the reader."""
    rng = np.random.default_rng(3)
    v = SMPL_VERTEX_COUNT
    weights = rng.random((v, 24))
    kintree = np.array([[2**32 - 1 if p < 0 else p for p in SMPL_PARENTS], list(range(24))], dtype=np.int64)
    return {
        "v_template": rng.normal(size=(v, 3)),
        "shapedirs": rng.normal(scale=0.01, size=(v, 3, 2)),
        "J_regressor": rng.random((24, v)),
        "weights": weights / weights.sum(axis=1, keepdims=True),
        "kintree_table": kintree,
        "f": rng.integers(0, v, size=(40, 3)),
    }


# ------------------------------------------------------------------------------------------- the corpus
@dataclass
class Case:
    """``argv`` of the CLI (``entry="cli"``), train.py or evaluate.py; ``expect``: substrings of stderr."""

    argv: list[str]
    expect: list[str]
    entry: str = "cli"
    outputs: list[Path] = field(default_factory=list)
    unchanged: list[Path] = field(default_factory=list)
    """Existing files (or folders, compared file by file) that the failed command must leave as they were."""


CASES = {}


def case(func):
    CASES[func.__name__] = func
    return func


def motion_info(path: Path, tmp: Path, *expect: str) -> Case:
    out = tmp / "out" / "info.json"
    return Case(["motion", "info", str(path), "--json", str(out)], [path.name, *expect], outputs=[out])


# npz archives
@case
def npz_truncated(tmp):
    good = write_amass(tmp / "walk.npz").read_bytes()
    path = tmp / "truncated.npz"
    path.write_bytes(good[: len(good) // 2])
    return motion_info(path, tmp, "archive", "truncated")


@case
def npz_corrupt_data(tmp):
    raw = bytearray(write_amass(tmp / "walk.npz").read_bytes())
    start = raw.index(b"poses.npy") + 200  # inside the poses array data: the CRC check fails
    raw[start:start + 64] = bytes(64)
    path = tmp / "corrupt.npz"
    path.write_bytes(bytes(raw))
    return motion_info(path, tmp, "archive")


@case
def npz_not_a_motion(tmp):
    path = write_npz(tmp / "weights.npz", {"layer0": np.ones((3, 3))})
    return motion_info(path, tmp, "poses", "missing key")


@case
def motion_empty_file(tmp):
    path = tmp / "empty.bvh"
    path.write_bytes(b"")
    return motion_info(path, tmp, "empty file")


@case
def motion_unknown_format(tmp):
    path = tmp / "notes.txt"
    path.write_text("frame,x,y\n0,1,2\n")
    return motion_info(path, tmp, "unknown motion format")


@case
def motion_missing_file(tmp):
    return motion_info(tmp / "nowhere.bvh", tmp, "no such motion file")


# AMASS
@case
def amass_wrong_pose_width(tmp):
    path = write_amass(tmp / "wide.npz", poses=np.zeros((4, 70)))
    return motion_info(path, tmp, "poses", "width 70")


@case
def amass_zero_frames(tmp):
    path = write_amass(tmp / "zero.npz", poses=np.zeros((0, 72)), trans=np.zeros((0, 3)))
    return motion_info(path, tmp, "poses", "zero frames")


@case
def amass_nan_poses(tmp):
    poses = amass_arrays()["poses"]
    poses[2, 17] = np.nan
    path = write_amass(tmp / "nan.npz", poses=poses)
    return motion_info(path, tmp, "poses[2, 17]", "not finite")


@case
def amass_missing_framerate(tmp):
    path = write_amass(tmp / "norate.npz", mocap_framerate=None)
    return motion_info(path, tmp, "mocap_framerate", "missing")


@case
def amass_negative_framerate(tmp):
    path = write_amass(tmp / "rate.npz", mocap_framerate=np.array(-120.0))
    return motion_info(path, tmp, "mocap_framerate", "positive")


@case
def amass_trans_frame_mismatch(tmp):
    path = write_amass(tmp / "trans.npz", trans=np.zeros((3, 3)))
    return motion_info(path, tmp, "trans", "(4, 3)")


@case
def amass_text_poses(tmp):
    path = write_amass(tmp / "text.npz", poses=np.array([["a"] * 72] * 4))
    return motion_info(path, tmp, "poses", "non-numeric")


# BVH
@case
def bvh_bad_channel_count(tmp):
    path = tmp / "count.bvh"
    path.write_text(bvh_text(channels={"LeftUpLeg": f"4 {BVH_ROT}"}))
    return motion_info(path, tmp, "line", "LeftUpLeg", "bad channel count '4'")


@case
def bvh_channel_count_not_matching_names(tmp):
    path = tmp / "short.bvh"
    path.write_text(bvh_text(channels={"LeftLeg": "3 Zrotation Xrotation"}))  # two names, count says 3
    return motion_info(path, tmp, "line", "LeftLeg", "CHANNELS 3 but 2 channel names")


@case
def bvh_unknown_channel_name(tmp):
    path = tmp / "channel.bvh"
    path.write_text(bvh_text(channels={"RightLeg": "3 Zrotation Wrotation Yrotation"}))
    return motion_info(path, tmp, "line", "RightLeg", "unknown channel name 'Wrotation'")


@case
def bvh_non_numeric_value(tmp):
    path = tmp / "value.bvh"
    path.write_text(bvh_text(frame_values={(1, 8): "abc"}))
    return motion_info(path, tmp, "line", "frame 1 channel 8", "non-numeric value 'abc'")


@case
def bvh_nan_value(tmp):
    path = tmp / "nan.bvh"
    path.write_text(bvh_text(frame_values={(2, 4): "nan"}))
    return motion_info(path, tmp, "frames[2, 4]", "not finite")


@case
def bvh_joint_missing_from_map(tmp):
    path = tmp / "names.bvh"
    path.write_text(bvh_text(rename={"LeftLeg": "Shin_L"}))
    return motion_info(path, tmp, "HIERARCHY", "left_knee", "Shin_L")


@case
def bvh_truncated_frames(tmp):
    path = tmp / "cut.bvh"
    text = bvh_text()
    path.write_text(text[: text.rindex("\n", 0, len(text) - 1) - 20])
    return motion_info(path, tmp, "frame 1", "expected 33 values", "truncated")


# DeepMimic
@case
def deepmimic_wrong_frame_length(tmp):
    doc = deepmimic_doc()
    doc["Frames"][1] = doc["Frames"][1][:43]
    path = write_json(tmp / "short.txt", doc)
    return motion_info(path, tmp, "Frames[1]", "expected 44 values", "got 43")


@case
def deepmimic_non_unit_quaternion(tmp):
    doc = deepmimic_doc()
    doc["Frames"][2][16:20] = [2.0, 0.0, 0.0, 0.0]  # right hip, w = 2
    path = write_json(tmp / "quat.txt", doc)
    return motion_info(path, tmp, "right_hip", "quaternion norm 2.0000")


@case
def deepmimic_missing_frames_key(tmp):
    path = write_json(tmp / "nokey.json", {"Loop": "wrap", "frames": deepmimic_doc()["Frames"]})
    return motion_info(path, tmp, "Frames", "missing key")


@case
def deepmimic_non_numeric_value(tmp):
    doc = deepmimic_doc()
    doc["Frames"][0][5] = "0.9"
    path = write_json(tmp / "string.txt", doc)
    return motion_info(path, tmp, "Frames[0][5]", "non-numeric value")


@case
def deepmimic_invalid_json(tmp):
    path = tmp / "cut.json"
    path.write_text(json.dumps(deepmimic_doc())[:300])
    return motion_info(path, tmp, "line 1", "not valid JSON")


# Bodies (β, measurements) through `shapeverse body --json` and `motion retarget --json`
def body(tmp, *args_and_expect):
    *argv, expect = args_and_expect
    out = tmp / "out" / "body.json"
    return Case(["body", *argv, "--json", str(out)], expect, outputs=[out])


@case
def betas_nan(tmp):
    return body(tmp, "--betas", "nan,0", ["betas[0]: nan", "not finite"])


@case
def betas_inf(tmp):
    return body(tmp, "--betas=0.5,-inf", ["betas[1]: -inf", "not finite"])


@case
def betas_too_short(tmp):
    return body(tmp, "--betas", "0.5", ["betas", "[0.5]", "at least 2"])


@case
def betas_too_long(tmp):
    return body(tmp, "--betas", ",".join(["0.1"] * 12), ["betas", "length 12"])


@case
def betas_out_of_range(tmp):
    return body(tmp, "--betas", "7.5,0", ["betas[0]: 7.5", "outside the supported range"])


@case
def betas_not_numbers(tmp):
    return body(tmp, "--betas", "tall,wide", ["betas", "'tall,wide'", "not a comma-separated list"])


@case
def height_mass_unreachable(tmp):
    return body(tmp, "--height", "1.7", "--mass", "400", ["height/mass", "400", "outside the shape space"])


@case
def height_unreachable_short(tmp):
    return body(tmp, "--height", "0.45", "--mass", "12", ["height/mass", "0.45", "outside the shape space"])


@case
def height_negative(tmp):
    return body(tmp, "--height=-1.7", "--mass", "70", ["height", "-1.7", "positive"])


@case
def mass_without_height(tmp):
    return body(tmp, "--mass", "70", ["--mass", "needs --height"])


@case
def preset_unknown(tmp):
    return body(tmp, "--preset", "giant", ["preset", "'giant'", "base"])


@case
def retarget_with_bad_body(tmp):
    out_json, out_usd = tmp / "out" / "walk.json", tmp / "out" / "walk.usda"
    return Case(["motion", "retarget", "--motion", "walk", "--betas", "0,4.5", "--json", str(out_json),
                 "--usd", str(out_usd)], ["betas[1]: 4.5", "outside"], outputs=[out_json, out_usd])


@case
def retarget_with_bad_motion(tmp):
    doc = deepmimic_doc()
    doc["Frames"][0][0] = -1.0 / 30.0
    path = write_json(tmp / "dt.txt", doc)
    out = tmp / "out" / "dt.json"
    return Case(["motion", "retarget", "--motion", str(path), "--preset", "base", "--json", str(out)],
                [path.name, "Frames[0][0]", "dt must be positive"], outputs=[out])


# Unwritable outputs: the parent "folder" is a regular file (chmod does not stop root).
@case
def output_parent_is_a_file_json(tmp):
    blocker = tmp / "blocker"
    blocker.write_text("a file, not a folder\n")
    out = blocker / "sub" / "info.json"
    return Case(["motion", "info", "walk", "--json", str(out)], ["info.json", "blocker"], outputs=[out])


@case
def output_parent_is_a_file_body_json(tmp):
    blocker = tmp / "blocker"
    blocker.write_text("a file, not a folder\n")
    out = blocker / "body.json"
    return Case(["body", "--preset", "base", "--json", str(out)], ["body.json", "blocker"], outputs=[out])


@case
def output_parent_is_a_file_usd(tmp):
    blocker = tmp / "blocker"
    blocker.write_text("a file, not a folder\n")
    out = blocker / "walk.usda"
    return Case(["motion", "retarget", "--motion", "walk", "--usd", str(out)], ["walk.usda", "blocker"],
                outputs=[out])


# train.py / evaluate.py: fail at composition or at the first input check, before any simulation.
def train(tmp, overrides, expect, entry="train"):
    run_dir = tmp / "run"
    argv = [*overrides, f"hydra.run.dir={run_dir}", "train.device=cpu", "train.num_envs=2",
            "train.max_iterations=1", "train.evaluate_at_end=false", "train.progress_bar=false"]
    return Case(argv, expect, entry=entry, outputs=[run_dir / "checkpoints", run_dir / "metrics.csv", run_dir])


@case
def config_wrong_type(tmp):
    return train(tmp, ["train.save_interval=abc"], ["train.save_interval", "'abc'", "Integer"])


@case
def config_wrong_type_float(tmp):
    return train(tmp, ["ppo.learning_rate=fast"], ["ppo.learning_rate", "'fast'", "Float"])


@case
def config_unknown_key(tmp):
    return train(tmp, ["env.no_such_key=1"], ["env.no_such_key", "unknown key", "max_episode_length"])


@case
def config_unknown_key_appended(tmp):
    return train(tmp, ["+env.no_such_key=1"], ["env.no_such_key", "unknown key"])


@case
def config_unknown_experiment(tmp):
    return train(tmp, ["+experiment=nope"], ["+experiment=nope", "no experiment 'nope'", "average, large_bmi"])


@case
def config_unknown_device(tmp):
    case_ = train(tmp, [], ["train.device", "'tpu'"])
    case_.argv = [a if a != "train.device=cpu" else "train.device=tpu" for a in case_.argv]
    return case_


@case
def config_zero_iterations(tmp):
    case_ = train(tmp, [], ["train.max_iterations", "got 0"])
    case_.argv = [a if a != "train.max_iterations=1" else "train.max_iterations=0" for a in case_.argv]
    return case_


@case
def config_bad_body_in_population(tmp):
    return train(tmp, ["body.bodies=[base,{betas:[0.0,7.0]}]"], ["bodies[1].betas[1]: 7", "outside"])


@case
def config_motion_file_bad(tmp):
    path = write_amass(tmp / "wide.npz", poses=np.zeros((4, 70)))
    case_ = train(tmp, [f"motion.clip={path}"], ["wide.npz", "poses", "width 70"])
    case_.outputs = case_.outputs[:-1]  # read inside the job: hydra has created the run directory
    return case_


@case
def config_run_dir_under_a_file(tmp):
    blocker = tmp / "blocker"
    blocker.write_text("a file, not a folder\n")
    case_ = train(tmp, [], ["hydra.run.dir", "blocker", "not a directory"])
    case_.argv = [a if not a.startswith("hydra.run.dir=") else f"hydra.run.dir={blocker / 'run'}"
                  for a in case_.argv]
    case_.outputs = [blocker / "run"]
    return case_


@case
def resume_missing_checkpoint(tmp):
    return train(tmp, ["train.resume=true"], ["checkpoints", "latest"])


def _save_checkpoint(path: Path, num_obs: int, num_actions: int) -> Path:
    from shapeverse_warp.rl.ppo import PPOConfig
    from shapeverse_warp.rl.runner import OnPolicyRunner

    env = types.SimpleNamespace(num_envs=2, num_obs=num_obs, num_actions=num_actions, device="cpu",
                                max_episode_length=10)
    cfg = PPOConfig(num_steps_per_env=4, num_mini_batches=1, actor_hidden_dims=[16], critic_hidden_dims=[16])
    OnPolicyRunner(env, cfg, log_dir=None, progress_bar=False).save(path)
    return path


def _action_count() -> int:
    from shapeverse_warp.body import skeleton

    types_ = skeleton.joint_types()
    return int(3 * np.sum(types_ == skeleton.JOINT_SPHERICAL) + np.sum(types_ == skeleton.JOINT_REVOLUTE))


@case
def checkpoint_other_observation_size(tmp):
    path = _save_checkpoint(tmp / "ckpt" / "model_3.pt", num_obs=17, num_actions=_action_count())
    run_dir = tmp / "eval"
    return Case([f"checkpoint={path}", f"hydra.run.dir={run_dir}", "train.device=cpu", "+experiment=average",
                 "export.seconds=0.1"], ["model_3.pt", "17 observations"], entry="evaluate",
                outputs=[run_dir / "rollout.usdc", run_dir / "report.md"])


@case
def checkpoint_not_a_checkpoint(tmp):
    path = tmp / "model_9.pt"
    path.write_bytes(b"\x80\x02 definitely not a torch file")
    run_dir = tmp / "eval"
    return Case([f"checkpoint={path}", f"hydra.run.dir={run_dir}", "train.device=cpu"],
                ["model_9.pt", "cannot read checkpoint", "not a PyTorch checkpoint"], entry="evaluate",
                outputs=[run_dir / "rollout.usdc"])


@case
def checkpoint_truncated(tmp):
    complete = _save_checkpoint(tmp / "ckpt" / "model_3.pt", num_obs=17, num_actions=_action_count())
    path = tmp / "ckpt" / "model_4.pt"
    path.write_bytes(complete.read_bytes()[:5000])
    run_dir = tmp / "eval"
    return Case([f"checkpoint={path}", f"hydra.run.dir={run_dir}", "train.device=cpu"],
                ["model_4.pt", "cannot read checkpoint", "truncated"], entry="evaluate",
                outputs=[run_dir / "rollout.usdc"])


@case
def checkpoint_latest_dangling(tmp):
    checkpoints = tmp / "old_run" / "checkpoints"
    checkpoints.mkdir(parents=True)
    (checkpoints / "latest").write_text("model_40.pt\n")
    run_dir = tmp / "eval"
    return Case([f"checkpoint={tmp / 'old_run'}", f"hydra.run.dir={run_dir}", "train.device=cpu"],
                ["latest", "model_40.pt", "does not exist"], entry="evaluate", outputs=[run_dir / "rollout.usdc"])


# Round 2: every config field is checked (type, finite, range, choices, lengths, combinations) before hydra
# creates the run directory, so a refused command writes nothing.
def config(tmp, overrides, *expect):
    return train(tmp, overrides, list(expect))


@case
def config_bodies_empty(tmp):
    return config(tmp, ["body.bodies=[]"], "body.bodies", "non-empty list", "base, small_1")


@case
def config_mini_batches_exceed_samples(tmp):
    # 2 envs x 8 steps = 16 samples: 1000 minibatches used to loop over 984 empty ones (NaN loss, a hang).
    return config(tmp, ["ppo.num_mini_batches=1000", "ppo.num_steps_per_env=8"], "ppo.num_mini_batches",
                  "16 samples", "at most 16")


@case
def config_save_interval_zero(tmp):
    return config(tmp, ["train.save_interval=0"], "train.save_interval", ">= 1", "got 0")


@case
def config_max_episode_length_zero(tmp):
    return config(tmp, ["env.max_episode_length=0"], "env.max_episode_length", ">= 1")


@case
def config_export_seconds_zero(tmp):
    return config(tmp, ["export.seconds=0"], "export.seconds", "> 0", "got 0.0")


@case
def config_export_seconds_nan(tmp):
    return config(tmp, ["export.seconds=nan"], "export.seconds", "finite")


@case
def config_export_seconds_huge(tmp):
    return config(tmp, ["export.seconds=1e9"], "export.seconds", "<= 600")


@case
def config_learning_rate_nan(tmp):
    return config(tmp, ["ppo.learning_rate=nan"], "ppo.learning_rate", "finite", "nan")


@case
def config_learning_rate_negative(tmp):
    return config(tmp, ["ppo.learning_rate=-0.001"], "ppo.learning_rate", "> 0")


@case
def config_gamma_above_one(tmp):
    return config(tmp, ["ppo.gamma=1.5"], "ppo.gamma", "<= 1", "1.5")


@case
def config_min_lr_above_max(tmp):
    return config(tmp, ["ppo.min_learning_rate=0.1", "ppo.max_learning_rate=0.01"], "ppo.min_learning_rate",
                  "above", "ppo.max_learning_rate")


@case
def config_hidden_dims_empty(tmp):
    return config(tmp, ["ppo.actor_hidden_dims=[]"], "ppo.actor_hidden_dims", "at least 1")


@case
def config_hidden_dim_zero(tmp):
    return config(tmp, ["ppo.critic_hidden_dims=[256,0]"], "ppo.critic_hidden_dims[1]", ">= 1")


@case
def config_activation_unknown(tmp):
    return config(tmp, ["ppo.activation=gelu"], "ppo.activation", "elu, relu, tanh, silu", "'gelu'")


@case
def config_schedule_unknown(tmp):
    return config(tmp, ["ppo.schedule=cosine"], "ppo.schedule", "adaptive, fixed")


@case
def config_sim_fps_inf(tmp):
    return config(tmp, ["sim.fps=inf"], "sim.fps", "finite", "inf")


@case
def config_substeps_zero(tmp):
    return config(tmp, ["sim.substeps=0"], "sim.substeps", ">= 1")


@case
def config_nconmax_zero(tmp):
    return config(tmp, ["sim.nconmax=0"], "sim.nconmax", ">= 1")


@case
def config_solver_unknown(tmp):
    return config(tmp, ["sim.solver=featherstone"], "sim.solver", "mujoco_warp, mujoco_c")


@case
def config_reward_weights_length(tmp):
    return config(tmp, ["reward.weights=[1,2]"], "reward.weights", "4 values")


@case
def config_reward_weight_negative(tmp):
    return config(tmp, ["reward.weights=[0.65,-0.1,0.15,0.1]"], "reward.weights[1]", ">= 0", "-0.1")


@case
def config_theta_max_above_one(tmp):
    return config(tmp, ["reward.theta_max=2"], "reward.theta_max", "<= 1")


@case
def config_seed_negative(tmp):
    return config(tmp, ["train.seed=-1"], "seed", ">= 0", "got -1")


@case
def config_num_envs_zero(tmp):
    return config(tmp, ["env.num_envs=0"], "env.num_envs", ">= 1", "got 0")


@case
def config_gains_unknown_group(tmp):
    return config(tmp, ["+control.gains.tail=[1,2,3]"], "control.gains.tail", "unknown joint group", "leg")


@case
def config_gain_negative(tmp):
    return config(tmp, ["control.gains.leg=[800,-80,400]"], "control.gains.leg[1]", ">= 0")


@case
def config_action_scale_zero(tmp):
    return config(tmp, ["control.action_scale=0"], "control.action_scale", "> 0")


@case
def config_usd_path_extension(tmp):
    return config(tmp, ["export.usd_path=rollout.txt"], "export.usd_path", ".usda, .usdc or .usd")


@case
def config_motion_clip_missing(tmp):
    return config(tmp, [f"motion.clip={tmp / 'nowhere.bvh'}"], "motion.clip", "nowhere.bvh", "walk, run")


@case
def config_base_unknown_preset(tmp):
    return config(tmp, ["body.base=giant"], "body.base", "'giant'", "large_1")


@case
def config_body_height_unreachable(tmp):
    return config(tmp, ["body.bodies=[{height:2.6,mass:80}]"], "body.bodies[0]", "outside the shape space",
                  "reachable", "stature")


@case
def config_finetune_unknown_key(tmp):
    return config(tmp, ["+train.finetune.warmup=3"], "train.finetune.warmup", "not a ppo setting")


@case
def config_finetune_bad_value(tmp):
    return config(tmp, ["train.finetune.max_kl=-1"], "train.finetune.max_kl", "> 0")


@case
def config_keep_checkpoints_negative(tmp):
    return config(tmp, ["train.keep_checkpoints=-2"], "train.keep_checkpoints", ">= 0")


@case
def config_resume_from_a_shipped_policy(tmp):
    return config(tmp, ["train.resume=pretrained"], "train.resume", "train.init=pretrained")


@case
def config_init_unknown_shipped_policy(tmp):
    return config(tmp, ["train.init=pretrained:nope"], "pretrained:nope", "pretrained:walk_population")


@case
def config_overwrite_with_resume(tmp):
    return config(tmp, ["train.overwrite=true", "train.resume=true"], "train.overwrite", "choose one")


@case
def config_evaluate_under_two_frames(tmp):
    # 0.02 s is 1.2 frames at 60 Hz: evaluation used to round it up to a 2-frame "success 1.00" report.
    run_dir = tmp / "eval"
    return Case([f"checkpoint={tmp / 'model.pt'}", f"hydra.run.dir={run_dir}", "train.device=cpu",
                 "export.seconds=0.02"], ["export.seconds", "1.2 frames", "at least 2"], entry="evaluate",
                outputs=[run_dir])


# hydra's composition and override errors: one line naming the key and what is allowed.
@case
def hydra_typo_key(tmp):
    return config(tmp, ["train.max_iteration=3"], "train.max_iteration:", "unknown key",
                  "did you mean train.max_iterations?", "save_interval")


@case
def hydra_typo_key_evaluate(tmp):
    run_dir = tmp / "eval"
    return Case(["checkpoint=x.pt", f"hydra.run.dir={run_dir}", "export.second=3"],
                ["export.second:", "did you mean export.seconds?"], entry="evaluate", outputs=[run_dir])


@case
def hydra_int_not_a_number(tmp):
    return config(tmp, ["train.max_iterations=abc"], "train.max_iterations", "'abc'", "Integer")


@case
def hydra_unknown_group_option(tmp):
    return config(tmp, ["motion=jog"], "motion=jog", "no motion 'jog'", "run, walk")


@case
def hydra_unknown_top_level_key(tmp):
    return config(tmp, ["+learning_rate=3"], "learning_rate: unknown key", "ppo")


@case
def hydra_override_syntax(tmp):
    return config(tmp, ["train.max_iterations=["], "train.max_iterations=[", "cannot parse")


@case
def hydra_list_for_a_number(tmp):
    return config(tmp, ["ppo.gamma=[1,2]"], "ppo.gamma")


# A run directory holding a run: refused unless resumed or overwritten; nothing in it changes.
def _previous_run(tmp) -> Path:
    run_dir = tmp / "run"
    (run_dir / "checkpoints").mkdir(parents=True)
    (run_dir / "checkpoints" / "model_2.pt").write_bytes(b"checkpoint of the first run")
    (run_dir / "checkpoints" / "latest").write_text("model_2.pt\n")
    (run_dir / "metrics.csv").write_text("iteration,loss\n1,0.5\n2,0.4\n")
    (run_dir / ".hydra").mkdir()
    (run_dir / ".hydra" / "config.yaml").write_text("first: run\n")
    return run_dir


@case
def run_dir_holds_a_run(tmp):
    run_dir = _previous_run(tmp)
    case_ = train(tmp, [], ["hydra.run.dir", "already holds a run", "checkpoints/", "metrics.csv",
                            "train.resume=true", "train.overwrite=true"])
    case_.outputs, case_.unchanged = [], [run_dir]
    return case_


@case
def run_dir_holds_metrics_only(tmp):
    run_dir = tmp / "run"
    run_dir.mkdir()
    (run_dir / "metrics.csv").write_text("iteration,loss\n1,0.5\n")
    case_ = train(tmp, [], ["already holds a run", "metrics.csv"])
    case_.outputs, case_.unchanged = [], [run_dir]
    return case_


@case
def resume_path_missing(tmp):
    return config(tmp, [f"train.resume={tmp / 'old' / 'model_9.pt'}"], "train.resume", "model_9.pt",
                  "does not exist")


# Checkpoint pointers
@case
def checkpoint_latest_file_dangling(tmp):
    checkpoints = tmp / "old_run" / "checkpoints"
    checkpoints.mkdir(parents=True)
    (checkpoints / "latest").write_text("model_7.pt\n")
    run_dir = tmp / "eval"
    return Case([f"checkpoint={checkpoints / 'latest'}", f"hydra.run.dir={run_dir}", "train.device=cpu"],
                ["latest", "model_7.pt", "does not exist"], entry="evaluate", outputs=[run_dir / "rollout.usdc"])


@case
def checkpoint_latest_not_text(tmp):
    checkpoints = tmp / "old_run" / "checkpoints"
    checkpoints.mkdir(parents=True)
    (checkpoints / "latest").write_bytes(b"\xff\xfe\x00model")
    run_dir = tmp / "eval"
    return Case([f"checkpoint={checkpoints / 'latest'}", f"hydra.run.dir={run_dir}", "train.device=cpu"],
                ["latest", "unreadable pointer file"], entry="evaluate", outputs=[run_dir / "rollout.usdc"])


# Bodies: negative values after a flag, the reachable range, an existing output left alone.
@case
def betas_negative_out_of_range(tmp):
    return body(tmp, "--betas", "-5,0", ["betas[0]: -5", "outside the supported range -4.2 to 7"])


@case
def betas_negative_nan(tmp):
    return body(tmp, "--betas", "-nan,1", ["betas[0]", "not finite"])


@case
def height_tall_unreachable(tmp):
    return body(tmp, "--height", "2.5", "--mass", "90", "--gender", "female",
                ["height/mass", "2.5", "reachable for female: stature 1.33-2.11 m"])


@case
def height_negative_after_flag(tmp):
    return body(tmp, "--height", "-1.7", "--mass", "70", ["height", "-1.7", "positive"])


@case
def body_bad_input_keeps_existing_json(tmp):
    out = tmp / "out" / "body.json"
    out.parent.mkdir()
    out.write_text('{"previous": "document"}\n')
    return Case(["body", "--betas", "nan,0", "--json", str(out)], ["betas[0]", "not finite"], unchanged=[out])


@case
def body_bad_input_keeps_symlink_target(tmp):
    target = tmp / "real" / "body.json"
    target.parent.mkdir()
    target.write_text('{"previous": "document"}\n')
    link = tmp / "link.json"
    link.symlink_to(target)
    return Case(["body", "--height", "1.7", "--mass", "400", "--json", str(link)], ["outside the shape space"],
                unchanged=[target])


# ------------------------------------------------------------------------------------------------ runner
def _clean_env() -> dict:
    env = {k: v for k, v in os.environ.items() if k not in ("HYDRA_FULL_ERROR", "SHAPEVERSE_DEBUG")}
    env["PYTHONUNBUFFERED"] = "1"
    return env


def run_case(c: Case, env: dict | None = None) -> subprocess.CompletedProcess:
    if c.entry == "cli":
        command = [sys.executable, "-m", "shapeverse_warp", *c.argv]
    else:
        command = [sys.executable, str(REPO / f"{c.entry}.py"), *c.argv]
    return subprocess.run(command, cwd=REPO, env=env or _clean_env(), capture_output=True, text=True,
                          timeout=TIMEOUT_S)


def _leftovers(path: Path) -> list[Path]:
    """The output itself, or a temporary file of it, if either exists."""
    found = [path] if path.exists() else []
    if path.parent.is_dir():
        found += [p for p in path.parent.iterdir() if p.name.startswith(".") and path.stem in p.name]
    return found


def _snapshot(paths: list[Path]) -> dict:
    """Bytes and modification time of every file under ``paths``."""
    state = {}
    for path in paths:
        for file in [path] if path.is_file() else sorted(p for p in path.rglob("*") if p.is_file()):
            state[file] = (file.read_bytes(), file.stat().st_mtime_ns)
        if path.is_dir():
            state[path] = sorted(p.name for p in path.iterdir())
    return state


@pytest.mark.parametrize("name", sorted(CASES))
def test_bad_input(name, tmp_path):
    c = CASES[name](tmp_path)
    before = _snapshot(c.unchanged)
    result = run_case(c)
    stderr = result.stderr
    assert result.returncode != 0, f"exit 0 for {c.argv}\nstdout: {result.stdout}\nstderr: {stderr}"
    assert "Traceback" not in stderr, stderr
    # Exit 2 and exactly one line starting with "error:" (hydra's own composition errors included).
    errors = [line for line in stderr.splitlines() if line.startswith("error: ")]
    assert result.returncode == 2 and len(errors) == 1, stderr
    message = errors[0]
    for text in c.expect:
        assert text in message, f"{text!r} not in: {message}"
    for output in c.outputs:
        assert not _leftovers(output), f"{output} left behind"
    assert _snapshot(c.unchanged) == before, f"{c.unchanged} changed"


# ------------------------------------------------------------------------------------- controls, debug
def test_generated_controls_load(tmp_path):
    """The unmodified generated files are valid, so every case fails for the one defect it adds."""
    from shapeverse_warp.body.smpl import load_smpl
    from shapeverse_warp.motion.loaders import load_motion

    amass = load_motion(write_amass(tmp_path / "walk.npz"))
    assert amass.frame_count == 4 and amass.fps == 30.0
    (tmp_path / "walk.bvh").write_text(bvh_text())
    bvh = load_motion(tmp_path / "walk.bvh")
    assert bvh.frame_count == 3 and abs(bvh.fps - 30.0) < 1e-3
    dm = load_motion(write_json(tmp_path / "walk.txt", deepmimic_doc()))
    assert dm.frame_count == 3 and dm.loop
    model = load_smpl(str(write_npz(tmp_path / "smpl.npz", smpl_arrays())))
    assert model.shape_count == 2 and model.v_template.shape == (SMPL_VERTEX_COUNT, 3)


SMPL_CASES = {
    "missing_J_regressor": ({"J_regressor": None}, ["'J_regressor'", "missing"]),
    "missing_shapedirs": ({"shapedirs": None}, ["'shapedirs'", "missing"]),
    "weights_wrong_joint_count": ({"weights": np.ones((SMPL_VERTEX_COUNT, 23))}, ["'weights'", "(30, 23)",
                                                                                   "(30, 24)"]),
    "regressor_wrong_vertex_count": ({"J_regressor": np.ones((24, 29))}, ["'J_regressor'", "(24, 29)"]),
    "shapedirs_wrong_rank": ({"shapedirs": np.ones((SMPL_VERTEX_COUNT, 3))}, ["'shapedirs'", "(30, 3)"]),
    "kintree_not_smpl": ({"kintree_table": np.array([[0] * 24, list(range(24))])}, ["'kintree_table'", "tree"]),
}


@pytest.mark.parametrize("name", sorted(SMPL_CASES))
def test_bad_smpl_file(name, tmp_path):
    """SMPL files are read from Python only (no CLI path): BodyError naming the file and the field."""
    from shapeverse_warp.body.smpl import load_smpl
    from shapeverse_warp.errors import BodyError

    changes, expect = SMPL_CASES[name]
    arrays = smpl_arrays()
    for key, value in changes.items():
        if value is None:
            arrays.pop(key)
        else:
            arrays[key] = value
    path = write_npz(tmp_path / f"{name}.npz", arrays)
    with pytest.raises(BodyError) as error:
        load_smpl(str(path))
    message = str(error.value)
    assert path.name in message, message
    for text in expect:
        assert text in message, message


def test_bad_smpl_file_truncated(tmp_path):
    from shapeverse_warp.body.smpl import load_smpl
    from shapeverse_warp.errors import BodyError

    good = write_npz(tmp_path / "smpl.npz", smpl_arrays()).read_bytes()
    path = tmp_path / "smpl_cut.npz"
    path.write_bytes(good[: len(good) // 3])
    with pytest.raises(BodyError, match="smpl_cut.npz: not a readable SMPL model file"):
        load_smpl(str(path))


def test_debug_flags_show_tracebacks(tmp_path):
    """``--debug`` (CLI) and ``HYDRA_FULL_ERROR=1`` (train.py) turn the one-line error into a traceback."""
    c = CASES["amass_nan_poses"](tmp_path)
    c.argv = ["--debug", *c.argv]
    result = run_case(c)
    assert result.returncode != 0
    assert "Traceback" in result.stderr and "MotionFormatError" in result.stderr
    c = CASES["config_zero_iterations"](tmp_path)
    result = run_case(c, env={**_clean_env(), "HYDRA_FULL_ERROR": "1"})
    assert result.returncode != 0
    assert "Traceback" in result.stderr and "ConfigError" in result.stderr


def test_corpus_size():
    """The corpus the docs report on (docs/RELIABILITY.md): at least 25 subprocess cases."""
    assert len(CASES) >= 25


# ------------------------------------------------------------------------------- round 2: valid inputs
def test_every_config_field_has_a_rule():
    """validation.RULES covers every field of every schema, so a new field cannot skip validation."""
    from dataclasses import fields as schema_fields

    from shapeverse_warp.config import GROUPS
    from shapeverse_warp.validation import RULES

    for group, schema in GROUPS.items():
        missing = {f.name for f in schema_fields(schema)} - set(RULES.get(group, {}))
        assert not missing, f"{group}: no validation rule for {sorted(missing)}"


def test_hydra_full_error_shows_hydra_message(tmp_path):
    """HYDRA_FULL_ERROR=1 shows the composition error in full (a traceback) instead of the one line."""
    c = CASES["hydra_typo_key"](tmp_path)
    result = run_case(c, env={**_clean_env(), "HYDRA_FULL_ERROR": "1"})
    assert result.returncode != 0
    assert "Traceback" in result.stderr and "max_iteration" in result.stderr


@pytest.mark.parametrize("argv,expect", [
    (["--betas", "-0.9,1.7"], {"betas": [-0.9, 1.7]}),
    (["--height", "1.93", "--mass", "62"], {"height_m": 1.93, "mass_kg": 62.0, "gender": "neutral"}),
    (["--height", "2.0", "--mass", "100", "--gender", "male"], {"height_m": 2.0, "mass_kg": 100.0}),
    (["--height", "1.45", "--mass", "33.64", "--gender", "female"], {"height_m": 1.45}),  # BMI 16
    (["--height", "2.05", "--mass", "189.1", "--gender", "female"], {"height_m": 2.05}),  # BMI 45
])
def test_valid_bodies_accepted(argv, expect, tmp_path):
    """Real adults the first corpus refused (|β| > 3), and negative β after the flag, are accepted; beyond
    the fitted population with one ``warning:`` line."""
    out = tmp_path / "body.json"
    result = run_case(Case(["body", *argv, "--json", str(out)], []))
    assert result.returncode == 0, result.stderr
    assert "Traceback" not in result.stderr and "error:" not in result.stderr
    doc = json.loads(out.read_text())
    for key, value in expect.items():
        assert doc[key] == pytest.approx(value, abs=2e-3) if isinstance(value, float) else doc[key] == value
    warned = [line for line in result.stderr.splitlines() if line.startswith("warning: ")]
    beyond = doc["height_m"] > 1.96 or doc["bmi"] > 38.5 or doc["height_m"] < 1.44
    assert len(warned) == (1 if beyond else 0), result.stderr
    if beyond:
        assert "beyond the fitted population" in warned[0]


def test_body_json_through_a_symlink(tmp_path):
    """``--json LINK`` writes the link's target; the link stays a link."""
    target = tmp_path / "real" / "body.json"
    target.parent.mkdir()
    target.write_text("{}\n")
    link = tmp_path / "link.json"
    link.symlink_to(target)
    result = run_case(Case(["body", "--preset", "large_1", "--json", str(link)], []))
    assert result.returncode == 0, result.stderr
    assert link.is_symlink() and json.loads(target.read_text())["name"] == "large_1"


def test_atomic_output_long_name_and_symlink(tmp_path):
    from shapeverse_warp.atomic import atomic_output

    name_max = os.pathconf(tmp_path, "PC_NAME_MAX")
    long = tmp_path / ("a" * (name_max - len(".json")) + ".json")  # the longest legal name
    with atomic_output(long) as tmp:
        assert len(tmp.name.encode()) <= name_max and tmp.suffix == ".json"
        tmp.write_text("{}")
    assert long.read_text() == "{}"
    target = tmp_path / "target.usda"
    target.write_text("old")
    target.chmod(0o640)
    link = tmp_path / "link.usda"
    link.symlink_to(target.name)  # relative link
    with atomic_output(link) as tmp:
        assert tmp.suffix == ".usda"
        tmp.write_text("new")
    assert link.is_symlink() and target.read_text() == "new" and (target.stat().st_mode & 0o777) == 0o640
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([long.name, "target.usda", "link.usda"])


def test_resolve_checkpoint_follows_latest_file(tmp_path):
    """``checkpoint=RUN/checkpoints/latest`` (the pointer file itself) names the newest checkpoint."""
    from shapeverse_warp.rl.runner import resolve_checkpoint

    checkpoints = tmp_path / "checkpoints"
    checkpoints.mkdir()
    (checkpoints / "model_4.pt").write_bytes(b"x")
    (checkpoints / "latest").write_text("model_4.pt\n")
    for given in (checkpoints / "latest", checkpoints, tmp_path):
        assert resolve_checkpoint(given) == checkpoints / "model_4.pt"


# --------------------------------------------------------------------- round 2: signals and run directories
TINY_RUN = ["+experiment=average", "train.device=cpu", "train.num_envs=2", "ppo.num_steps_per_env=8",
            "ppo.num_mini_batches=2", "train.evaluate_at_end=false", "train.progress_bar=false", "train.init=scratch"]


def _metrics_iterations(run_dir: Path) -> list[int]:
    import csv

    with open(run_dir / "metrics.csv", newline="") as file:
        return [int(float(row["iteration"])) for row in csv.DictReader(file)]


@pytest.mark.parametrize("signum,status", [(2, 130), (15, 143)])
def test_signal_saves_a_checkpoint_and_exits(signum, status, tmp_path):
    """SIGINT / SIGTERM during training: the current iteration finishes, a checkpoint of it is saved and
    named by ``latest``, one ``interrupted:`` line, exit 130 / 143; the run then resumes from it."""
    import signal as signal_module
    import time

    import torch

    run_dir = tmp_path / "run"
    command = [sys.executable, str(REPO / "train.py"), *TINY_RUN, f"hydra.run.dir={run_dir}",
               "train.max_iterations=500", "train.save_interval=1000"]
    process = subprocess.Popen(command, cwd=REPO, env=_clean_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                               text=True)
    try:
        deadline = time.time() + TIMEOUT_S
        while time.time() < deadline and process.poll() is None:
            if (run_dir / "metrics.csv").is_file() and len(_metrics_iterations(run_dir)) >= 2:
                break
            time.sleep(0.2)
        assert process.poll() is None, process.communicate()
        process.send_signal(signum)
        _, stderr = process.communicate(timeout=TIMEOUT_S)
    finally:
        if process.poll() is None:
            process.kill()
    assert process.returncode == status, stderr
    assert "Traceback" not in stderr, stderr
    lines = [line for line in stderr.splitlines() if line.startswith(("interrupted:", "error:"))]
    name = signal_module.Signals(signum).name
    assert len(lines) == 1 and lines[0].startswith(f"interrupted: stopped by {name}"), stderr
    latest = (run_dir / "checkpoints" / "latest").read_text().strip()
    iteration = int(latest.removeprefix("model_").removesuffix(".pt"))
    assert latest in lines[0] and _metrics_iterations(run_dir)[-1] == iteration
    data = torch.load(run_dir / "checkpoints" / latest, weights_only=True)
    assert data["iteration"] == iteration
    if signum == 2:
        # A second fresh run in this directory is refused; train.resume=true continues it.
        again = subprocess.run(command, cwd=REPO, env=_clean_env(), capture_output=True, text=True,
                               timeout=TIMEOUT_S)
        assert again.returncode == 2 and "already holds a run" in again.stderr
        resumed = subprocess.run([*command[:-2], f"train.max_iterations={iteration + 1}", "train.resume=true"],
                                 cwd=REPO, env=_clean_env(), capture_output=True, text=True, timeout=TIMEOUT_S)
        assert resumed.returncode == 0, resumed.stderr
        assert _metrics_iterations(run_dir) == list(range(1, iteration + 2))


def test_overwrite_replaces_the_previous_run(tmp_path):
    """``train.overwrite=true`` removes the earlier run's checkpoints, metrics and events, then trains."""
    run_dir = _previous_run(tmp_path)
    (run_dir / "events.out.tfevents.1.host.0").write_bytes(b"old events")
    (run_dir / "checkpoints" / "model_9.pt").write_bytes(b"old")
    command = [sys.executable, str(REPO / "train.py"), *TINY_RUN, f"hydra.run.dir={run_dir}",
               "train.max_iterations=1", "train.overwrite=true"]
    result = subprocess.run(command, cwd=REPO, env=_clean_env(), capture_output=True, text=True, timeout=TIMEOUT_S)
    assert result.returncode == 0, result.stderr
    assert sorted(p.name for p in (run_dir / "checkpoints").iterdir()) == ["latest", "model_1.pt"]
    assert _metrics_iterations(run_dir) == [1]
    assert not (run_dir / "events.out.tfevents.1.host.0").exists()
