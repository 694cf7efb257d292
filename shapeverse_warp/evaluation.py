"""Deterministic evaluation of a trained policy: USD stage, preview, biomechanics report, success table.

Each body of the experiment (``body.bodies``, duplicates removed) is rolled out for ``export.seconds``
with the policy's mean action from clip time 0 and from ``export.start_phases`` seeded random phases of
the clip, all in one batch of envs (env i: body i mod B, phase i div B). A rollout that terminates is
marked (``done``) and its later frames are left out of the analysis. Success of a body = the fraction of
its start phases whose rollout never terminates; a body *walks* when that is ≥ ``WALKS_AT``. The stage,
preview and joint effort show the rollouts from clip time 0; the report's gait and tracking pool the
rollouts of all start phases; ``evaluation.json`` has the per-phase table. The MPJPE of a body is the mean
over its start phases of each rollout's MPJPE (``MPJPE_DEFINITION``), the same figure in ``evaluation.json``,
``report.md`` and the log line, each with the value of the rollout from clip time 0 beside it.
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
from pathlib import Path

import numpy as np
import torch

from shapeverse_warp.atomic import atomic_write_text
from shapeverse_warp.body import skeleton
from shapeverse_warp.body.select import random_specs
from shapeverse_warp.body.sets import body_set_specs
from shapeverse_warp.config import random_space, resolve_device
from shapeverse_warp.errors import CheckpointError, ConfigError
from shapeverse_warp.io.rollout import Rollout
from shapeverse_warp.maths import quat_rotate
from shapeverse_warp.outputs import RunLock, check_outputs, inside
from shapeverse_warp.settings import RunSettings

log = logging.getLogger("shapeverse_warp")

WALKS_AT = 0.95
"""A body walks when at least this fraction of its start phases never terminates."""

SUMMARY_FILE = "evaluation.json"

MPJPE_DEFINITION = (
    "mpjpe_mm: mean over the start phases of each rollout's MPJPE (mean over its frames up to the first "
    "termination and over the 22 body frames of the distance to the retargeted reference [mm]); mpjpe_sd_mm: "
    "their sd (ddof = 1); mpjpe_clip_time_0_mm: the rollout from clip time 0 alone (the one the USD stage, "
    "preview and joint effort show). report.md and the log line give the same figures."
)
"""``evaluation.json`` → ``mpjpe_definition``."""

CONTACT_HEIGHT = 0.01
"""A foot capsule whose lowest point is below this height [m] counts as touching the ground."""


def foot_body_contact_flags(bodies, body_pos: np.ndarray, body_quat: np.ndarray) -> np.ndarray:
    """Ground contact per foot body (skeleton.FOOT_BODIES) from capsule geometry, shape (T, N, 4): the flags
    a rollout records as ``Rollout.foot_contact`` (:func:`shapeverse_warp.analysis.foot_contact.foot_stance` judges the
    stance of a whole foot)."""
    idx = [skeleton.body_index(name) for name in skeleton.FOOT_BODIES]
    q = body_quat[:, :, idx]
    center = body_pos[:, :, idx] + quat_rotate(q, bodies.capsule_center[None, :, idx])
    axis = quat_rotate(q, bodies.capsule_axis[None, :, idx])
    lowest = center[..., 2] - np.abs(axis[..., 2]) * bodies.capsule_half_length[None, :, idx] \
        - bodies.capsule_radius[None, :, idx]
    return lowest < CONTACT_HEIGHT


def _unique_specs(specs: list) -> list:
    seen, out = set(), []
    for spec in specs:
        key = json.dumps(spec, sort_keys=True, default=str)
        if key not in seen:
            seen.add(key)
            out.append(spec)
    return out


def rollout_policy(env, policy, frame_count: int, progress: str | None = None) -> Rollout:
    """Roll ``policy`` (obs -> actions) out in ``env`` for ``frame_count`` frames, recording everything the
    exporters and the analysis use. Frames after a body's first termination keep the auto-reset state
    but are flagged by ``done``. ``progress``: the description of a tqdm bar over the frames (None: no bar)."""
    from shapeverse_warp.progress import bar

    obs = env.reset()
    record = {k: [] for k in ("pos", "quat", "ref_pos", "ref_quat", "local_q", "torque", "ang_vel", "done")}
    terms = []
    terminated = np.zeros(env.num_envs, dtype=bool)
    for _ in bar(range(frame_count), desc=progress, unit="frame", disable=progress is None):
        with torch.no_grad():
            actions = policy(obs)
        obs, _, dones, extras = env.step(actions)
        failed = (dones & ~extras["time_outs"]).cpu().numpy()
        terminated |= failed
        # Body state of the frame just simulated: the final observation's state (before any reset).
        record["pos"].append(env.final_body_pos.numpy().copy())
        record["quat"].append(env.final_body_quat.numpy().copy())
        record["ref_pos"].append(env.final_ref_body_pos.numpy().copy())
        record["ref_quat"].append(env.final_ref_body_quat.numpy().copy())
        record["local_q"].append(env.final_local_q.numpy().copy())
        record["ang_vel"].append(env.final_local_ang_vel.numpy().copy())
        record["torque"].append(env.control.torque.numpy().copy())
        record["done"].append(terminated.copy())
        terms.append(env.terms_t.cpu().numpy().copy())
    from shapeverse_warp.env.imitation_env import REWARD_TERMS

    stack = {k: np.stack(v) for k, v in record.items()}
    term_arr = np.stack(terms)
    rollout = Rollout(
        fps=1.0 / env.frame_dt,
        bodies=env.bodies,
        body_pos=stack["pos"],
        body_quat=stack["quat"],
        clip_name=str(env.clip.name),
        theta=env.theta_np,
        reference_pos=stack["ref_pos"],
        reference_quat=stack["ref_quat"],
        joint_q=stack["local_q"],
        foot_contact=foot_body_contact_flags(env.bodies, stack["pos"], stack["quat"]),
        torque=stack["torque"],
        joint_velocity=stack["ang_vel"],
        reward_terms={name: term_arr[:, :, i] for i, name in enumerate(REWARD_TERMS)},
        done=stack["done"],
        torque_limit=_torque_limit(env),
    )
    return rollout


def _torque_limit(env) -> np.ndarray | None:
    """The PD torque limit per env and bone [N m], shape (N, B) (0 for the root); None for an env without
    one (a controller without a strength model)."""
    limit = getattr(getattr(env, "control", None), "torque_limit", None)
    if limit is None:
        return None
    return np.asarray(limit.numpy() if hasattr(limit, "numpy") else limit, dtype=np.float32).copy()


def reference_rollout(env, body: int, seconds: float) -> Rollout:
    """The retargeted reference clip of one body as a continuous Rollout (no resets), for the report's
    reference curves: local rotations included. No contact flags: a kinematic clip hovers or dips a little
    where a simulated foot would rest, so the analysis falls back to foot height with hysteresis."""
    frame_count = max(2, int(round(seconds / env.frame_dt)))
    times = np.arange(frame_count) * env.frame_dt
    ref = env.reference.evaluate_times(times, body=body)
    one = env.bodies.select([body])

    def one_character(x):
        return x[:, None]

    pos, quat = one_character(ref["body_pos"]), one_character(ref["body_quat"])
    return Rollout(fps=1.0 / env.frame_dt, bodies=one, body_pos=pos, body_quat=quat,
                   clip_name=str(env.clip.name), joint_q=one_character(ref["joint_q"]),
                   joint_velocity=one_character(ref["joint_ang_vel"]))


def checkpoint_run_dir(checkpoint) -> Path | None:
    """The run directory a checkpoint argument belongs to: ``RUN`` for ``RUN``, ``RUN/checkpoints``,
    ``RUN/checkpoints/latest`` or ``RUN/checkpoints/model_N.pt``; None for a shipped policy or a file
    outside a run directory."""
    from shapeverse_warp.rl import pretrained

    if not checkpoint or pretrained.is_pretrained(str(checkpoint)):
        return None
    path = Path(str(checkpoint)).expanduser()
    if path.is_file():
        path = path.parent
    if path.name == "checkpoints":
        path = path.parent
    return path if (path / "checkpoints").is_dir() else None


def default_output_argv(argv: list[str]) -> list[str]:
    """``evaluate.py``'s command line with ``hydra.run.dir=RUN/evaluation`` added when the checkpoint
    lies in a run directory and no ``hydra.run.dir`` is given: an evaluation lands next to what it
    evaluates unless told otherwise."""
    keys = {arg.lstrip("+~").partition("=")[0]: arg.partition("=")[2] for arg in argv if "=" in arg}
    if "hydra.run.dir" in keys:
        return argv
    run_dir = checkpoint_run_dir(keys.get("checkpoint"))
    return argv if run_dir is None else [*argv, f"hydra.run.dir={run_dir / 'evaluation'}"]


def start_phases(count: int, seed: int) -> np.ndarray:
    """Start phases [fraction of the clip]: 0, then ``count`` seeded uniform ones in [0, 1)."""
    rng = np.random.default_rng(int(seed))
    return np.concatenate([[0.0], rng.uniform(0.0, 1.0, size=int(count))]).astype(np.float32)


def phase_table(rollout: Rollout, body_count: int, phases: np.ndarray, clip_duration: float) -> dict:
    """Per body: success over the start phases and MPJPE, from a rollout of ``body_count × len(phases)``
    characters laid out as env i = (phase i div B, body i mod B)."""
    from shapeverse_warp.analysis import metrics

    shape = (len(phases), body_count)
    success = metrics.success(rollout).reshape(shape)
    mpjpe = metrics.mpjpe(rollout).reshape(shape)
    done = rollout.done if rollout.done is not None else np.zeros(rollout.body_pos.shape[:2], dtype=bool)
    alive_frames = (~done.astype(bool)).sum(axis=0).reshape(shape)
    table = {}
    for b in range(body_count):
        name = str(rollout.bodies.names[b])
        finite = mpjpe[:, b][np.isfinite(mpjpe[:, b])]
        table[name] = {
            "success_rate": float(success[:, b].mean()),
            "walks": bool(success[:, b].mean() >= WALKS_AT),
            # MPJPE_DEFINITION: the mean over the start phases, their sd, and the rollout from clip time 0.
            "mpjpe_mm": float(finite.mean()) if finite.size else None,
            "mpjpe_sd_mm": float(finite.std(ddof=1)) if finite.size > 1 else None,
            "mpjpe_clip_time_0_mm": (float(mpjpe[0, b]) if float(phases[0]) == 0.0 and np.isfinite(mpjpe[0, b])
                                     else None),
            "per_phase": [
                {"phase": float(p), "clip_time_s": float(p * clip_duration), "success": bool(success[k, b]),
                 "seconds": float(alive_frames[k, b] / rollout.fps),
                 "mpjpe_mm": float(mpjpe[k, b]) if np.isfinite(mpjpe[k, b]) else None}
                for k, p in enumerate(phases)
            ],
        }
    return table


REFERENCE_CLIP_REPEATS = 8.0
"""The report's reference is the retargeted clip over this many clip durations (at least ``export.seconds``):
≥ 6 gait cycles after the settling period for a clip of one cycle."""


def _mm(value) -> str:
    return "–" if value is None else f"{value:.1f}"


def summary_line(checkpoint, table: dict, phase_count: int) -> str:
    """The evaluation's log line: per body its success and MPJPE over the start phases (mean ± sd) and the
    MPJPE from clip time 0, the figures of ``evaluation.json`` and ``report.md``."""
    parts = []
    for name, row in table.items():
        mpjpe = _mm(row.get("mpjpe_mm"))
        if row.get("mpjpe_sd_mm") is not None:
            mpjpe += f" ± {row['mpjpe_sd_mm']:.1f}"
        parts.append(f"{name} success {row['success_rate']:.2f}, MPJPE {mpjpe} mm "
                     f"(clip time 0: {_mm(row.get('mpjpe_clip_time_0_mm'))})")
    return f"evaluation of {checkpoint} over {phase_count} start phases: " + "; ".join(parts)


def clip_time_0_label(clip: str, table: dict, phase_count: int, max_bodies: int = 6) -> list[str]:
    """What the stage, preview and GIF show, as title lines: the rollout from clip time 0 (one of the start
    phases) and its MPJPE per body beside the mean over all start phases (more than ``max_bodies`` bodies:
    the median over them)."""
    lines = [f"{clip} from clip time 0: the rollout this picture shows (1 of the {phase_count} start phases)"]
    rows = [(name, row.get("mpjpe_clip_time_0_mm"), row.get("mpjpe_mm")) for name, row in table.items()]
    if len(rows) <= max_bodies:
        lines.append("MPJPE from clip time 0 [mm]: " + ", ".join(f"{n} {_mm(t0)}" for n, t0, _ in rows))
        lines.append(f"mean over all {phase_count} start phases [mm]: " + ", ".join(f"{n} {_mm(m)}"
                                                                                 for n, _, m in rows))
    else:
        def median(values):
            values = [v for v in values if v is not None]
            return float(np.median(values)) if values else None

        lines.append(f"MPJPE from clip time 0: median {_mm(median(r[1] for r in rows))} mm over {len(rows)} bodies "
                     f"(mean over all {phase_count} start phases: median {_mm(median(r[2] for r in rows))} mm)")
    return lines


def write_previews(rollout: Rollout, table: dict, phase_count: int, out_dir: Path, gif: bool = True,
                   limit: int = 6, progress: bool = False) -> tuple[dict, list[str]]:
    """``preview.png`` (and ``preview.gif``) of the rollouts from clip time 0 in ``out_dir``: every body, or for a
    set of more than ``limit`` bodies (``export.shown_bodies``; 0: no limit) the ``limit`` bodies that span it
    (:func:`~shapeverse_warp.body.sets.spanning_subset`), the title saying which. Drawing time grows with the
    bodies drawn (a GIF of 55 drew for 65-83 s on a 2-core CPU, of 6 for 6-7 s), so it is bounded by ``limit``.

    Returns:
        ({"preview": path[, "preview_gif": path]}, the names of the bodies drawn).
    """
    from shapeverse_warp.body.sets import spanning_subset, subset_words
    from shapeverse_warp.io.preview import write_preview_gif, write_preview_png

    bodies = rollout.bodies
    heights, masses = bodies.height(), bodies.total_mass
    bmis = [float(m) / float(h) ** 2 if h > 0 else float("nan") for m, h in zip(masses, heights, strict=True)]
    names = [str(n) for n in bodies.names]
    picked, reasons = spanning_subset(names, list(bodies.gender), heights, bmis, limit)
    label = clip_time_0_label(str(rollout.clip_name), {names[i]: table[names[i]] for i in picked} if table else {},
                              phase_count)
    if len(picked) < len(names):
        label.append(f"{subset_words(picked, reasons, len(names))}; the stage and the report have every body")
        rollout = rollout.select(picked)
    title = "\n".join(label)
    log.info("evaluation: drawing preview.png (the rollouts from clip time 0, %s)",
             subset_words(picked, reasons, len(names)) if len(picked) < len(names) else f"{len(names)} bodies")
    out_dir = Path(out_dir)
    outputs = {"preview": str(write_preview_png(rollout, out_dir / "preview.png", label=title, progress=progress))}
    if gif:
        outputs["preview_gif"] = str(write_preview_gif(rollout, out_dir / "preview.gif", label=title,
                                                       progress=progress))
    return outputs, [names[i] for i in picked]


def _base_reference(env, cfg: RunSettings) -> Rollout:
    """The base body's retargeted clip (the first body when none is called "base"), long enough for the
    report's reference gait cycles."""
    names = list(env.bodies.names)
    return reference_rollout(env, names.index("base") if "base" in names else 0,
                             max(cfg.export.seconds, REFERENCE_CLIP_REPEATS * env.reference.duration))


def _theta_study(env, evaluate_at, sweep: list[float], out_dir: Path, cfg: RunSettings, report) -> dict:
    """Every body at each θ of ``sweep``: ``theta_sweep.json``/``.png`` and a section appended to the
    report (when there is one)."""
    from shapeverse_warp.analysis.body_analysis import analyze_run
    from shapeverse_warp.analysis.comparison import literature_comparison
    from shapeverse_warp.analysis.plots import plot_gait_cycle
    from shapeverse_warp.analysis.report import figure_subset
    from shapeverse_warp.analysis.theta_study import sweep_rows, write_theta_study

    reference = _base_reference(env, cfg)
    rows, comparisons, figures = [], {}, {}
    for theta in sweep:
        rollout, table, _ = evaluate_at(float(theta))
        analyses, ref_gait, _ = analyze_run(rollout, reference_rollout=reference,
                                            skip_seconds=cfg.export.settle_seconds, progress=True)
        rows += sweep_rows(theta, analyses, table)
        comparisons[theta] = literature_comparison(analyses)
        if theta in (min(sweep), max(sweep)):  # Figure 2 at both ends of the sweep
            name = f"gait_cycle_theta_{theta:g}.png"
            shown, words = figure_subset(analyses, int(cfg.export.shown_bodies))
            plot_gait_cycle(out_dir / name, {a.name: a.gait for a in shown}, ref_gait,
                            title=f"{rollout.clip_name} at θ = {theta:g}: one gait cycle "
                                  + ("per body" if words is None else f"of {words}"))
            figures[theta] = name
        log.info("θ = %g: %s", theta, ", ".join(f"{name} success {row['success_rate']:.2f}"
                                                 for name, row in table.items()))
    from shapeverse_warp.analysis.body_analysis import comparison_gait
    from shapeverse_warp.analysis.reference_walk import MOCAP_WALK, MOCAP_WALK_LABEL
    from shapeverse_warp.analysis.theta_study import comparison_row

    mocap = comparison_gait(MOCAP_WALK, (reference.bodies.select([0]), float(reference.fps)), ref_gait)
    paths, section = write_theta_study(out_dir, rows, comparisons, observes_theta=bool(env.cfg.observe_theta),
                                       figures=figures, comparison=comparison_row(MOCAP_WALK_LABEL, mocap["gait"]))
    if report is not None:
        atomic_write_text(Path(report), Path(report).read_text() + "\n" + section)
    return {"theta_sweep": str(paths[0]), "theta_sweep_plot": str(paths[1])}


DEFAULT_USD_NAME = "rollout.usdc"
"""The stage's name when ``export.usd_path`` is not set."""


def _earlier_files(out_dir: Path) -> set[str]:
    """The files an earlier evaluation into ``out_dir`` recorded as written by it (``files`` of its
    evaluation.json, relative to ``out_dir``)."""
    try:
        files = json.loads((out_dir / SUMMARY_FILE).read_text()).get("files", [])
    except (OSError, ValueError, AttributeError):
        return set()
    return {str(f) for f in files if isinstance(f, str)} if isinstance(files, list) else set()


def _own_file(out_dir: Path, name) -> Path | None:
    """``out_dir / name`` when it is a regular file (no symbolic link) inside ``out_dir``, with links and
    ``..`` resolved (an absolute ``name`` or one that leaves the directory gives None)."""
    path = out_dir / str(name)
    if not inside(out_dir, path) or path.is_symlink() or not path.is_file():
        return None
    return path


def _remove_stale_outputs(out_dir: Path, cfg: RunSettings) -> list[Path]:
    """Deletes what an earlier evaluation into ``out_dir`` wrote and this one will not rewrite (USD, preview,
    report, θ study switched off), so the directory describes one evaluation only. Returns what it deleted.

    Only files inside ``out_dir`` (symbolic links and ``..`` resolved; links themselves are never removed)
    with the names an evaluation writes: ``rollout.usdc``, ``preview.png``, the report's files, the θ study's.
    A stage named by ``export.usd_path`` is removed only when it lies inside ``out_dir`` and the earlier
    evaluation recorded it as its own (``files`` in its evaluation.json): a file the user named, or one
    outside the directory, is never deleted."""
    from shapeverse_warp.analysis.report_text import BMI_FIGURE, GAIT_FIGURE, REPORT_FILE

    out_dir = Path(out_dir)
    if not out_dir.is_dir():
        return []
    earlier = _earlier_files(out_dir)
    names = []
    if not cfg.export.usd:
        names.append(DEFAULT_USD_NAME)
        usd_path = str(cfg.export.usd_path)
        if usd_path != DEFAULT_USD_NAME and usd_path in earlier:
            names.append(usd_path)
        # a stage an earlier evaluation wrote under another export.usd_path
        names += sorted(f for f in earlier if Path(f).suffix in (".usda", ".usdc", ".usd"))
    if not cfg.export.preview:
        names.append("preview.png")
    if not (cfg.export.preview and cfg.export.preview_gif):
        names.append("preview.gif")
    if not cfg.export.report:
        names += [REPORT_FILE, "metrics.json", GAIT_FIGURE, BMI_FIGURE]
    if not list(cfg.export.theta_sweep):
        names += ["theta_sweep.json", "theta_sweep.png"]
    names += sorted(p.name for p in out_dir.glob("gait_cycle_theta_*.png"))  # named by the sweep's ends
    removed, seen = [], set()
    for name in names:
        path = _own_file(out_dir, name)
        if path is None or path in seen:
            continue
        seen.add(path)
        path.unlink()
        removed.append(path)
        log.info("removed %s from an earlier evaluation (not written by this one)", path)
    return removed


def _evaluation_inputs(cfg: RunSettings, checkpoint) -> dict:
    """The files an evaluation reads: none of its outputs may be one of them."""
    inputs = {"checkpoint": checkpoint}
    motion = cfg.get("motion") or {}
    for key in ("clip", "joint_map"):
        value = motion.get(key) if hasattr(motion, "get") else None
        if isinstance(value, str):
            inputs[f"motion.{key}"] = value
    return inputs


def _check_evaluation_outputs(cfg: RunSettings, checkpoint, out_dir: Path) -> None:
    """Refuse an evaluation whose outputs (``export.usd_path`` and the fixed names in ``out_dir``) would write
    over one of its inputs (the checkpoint, the motion file)."""
    from shapeverse_warp.analysis.report_text import BMI_FIGURE, GAIT_FIGURE, REPORT_FILE

    outputs = {"export.usd_path": out_dir / str(cfg.export.usd_path)} if cfg.export.usd else {}
    names = [SUMMARY_FILE]
    if cfg.export.preview:
        names.append("preview.png")
        if cfg.export.preview_gif:
            names.append("preview.gif")
    if cfg.export.report:
        names += [REPORT_FILE, "metrics.json", GAIT_FIGURE, BMI_FIGURE]
    if list(cfg.export.theta_sweep):
        names += ["theta_sweep.json", "theta_sweep.png"]
    outputs.update({f"hydra.run.dir ({name})": out_dir / name for name in names})
    check_outputs(outputs, inputs=_evaluation_inputs(cfg, checkpoint))


def _run_locks(out_dir: Path) -> list:
    """The locks an evaluation holds: the run directory ``out_dir`` lies in (``RUN/evaluation``), then
    ``out_dir`` itself."""
    locks = []
    if (out_dir.parent / "checkpoints").is_dir():
        locks.append(RunLock(out_dir.parent))
    locks.append(RunLock(out_dir))
    return locks


def run_evaluation(cfg: RunSettings, checkpoint, out_dir) -> dict:
    """Evaluate ``checkpoint`` on every body of the run settings ``cfg``; write USD, preview, report and
    ``evaluation.json`` into ``out_dir``. Returns the checkpoint, bodies, per-body table and outputs."""
    out_dir = Path(out_dir)
    with contextlib.ExitStack() as locks:
        for lock in _run_locks(out_dir):
            locks.enter_context(lock)
        return _evaluate(cfg, checkpoint, out_dir)


def clip_directory(clip) -> str:
    """The subdirectory of an evaluation that holds one clip's outputs (a motion library): the embedded
    clip's name, or the motion file's stem."""
    return Path(str(clip)).stem or str(clip)


def _evaluate(cfg: RunSettings, checkpoint, out_dir: Path) -> dict:
    """:func:`run_evaluation` with the run directory locked. A motion library (``motion.clips``) is evaluated
    clip by clip, each clip as a one-clip evaluation into ``out_dir/<clip>/`` (stage, preview, report and its
    own evaluation.json); ``out_dir/evaluation.json`` then holds every clip's table (``clips``) and one row
    per clip and body (``bodies``, keys ``clip/body``)."""
    clips = [str(c) for c in (cfg.motion.get("clips") or [])]
    if len(clips) <= 1:
        if clips:
            cfg = _one_clip(cfg, clips[0])
        return _evaluate_clip(cfg, checkpoint, out_dir)
    names = [clip_directory(c) for c in clips]
    if len(set(names)) != len(names):
        raise ConfigError(f"motion.clips: two clips would share an evaluation directory ({', '.join(names)})")
    results = {name: _evaluate_clip(_one_clip(cfg, clip), checkpoint, out_dir / name)
               for clip, name in zip(clips, names, strict=True)}
    first = next(iter(results.values()))
    table = {f"{name}/{body}": row for name, r in results.items() for body, row in r["table"].items()}
    files = sorted({SUMMARY_FILE} | {f"{name}/{f}" for name, r in results.items() for f in r["files"]})
    summary = {"checkpoint": first["checkpoint"], "seconds": first["seconds"], "device": first["device"],
               "start_phases": first["start_phases"], "walks_at": WALKS_AT, "mpjpe_definition": MPJPE_DEFINITION,
               "clips": {name: r["table"] for name, r in results.items()}, "bodies": table, "files": files}
    outputs = {f"{name}/{key}": path for name, r in results.items() for key, path in r["outputs"].items()}
    outputs["summary"] = str(atomic_write_text(out_dir / SUMMARY_FILE, json.dumps(summary, indent=2) + "\n"))
    return {**summary, "bodies": list(table), "table": table, "outputs": outputs}


def _one_clip(cfg: RunSettings, clip: str) -> RunSettings:
    """``cfg`` with the motion library replaced by its one clip ``clip``."""
    import copy

    one = copy.deepcopy(cfg)
    one.motion.clips = None
    one.motion.weights = None
    one.motion.clip = clip
    return one


def check_pretrained_physiology(checkpoint: str, physiology: str | None) -> None:
    """Refuse to evaluate a shipped policy (``pretrained[:NAME]``) under another physiology than the one it
    was trained with (its index entry's ``physiology``): the same action size would hide the mismatch. A path
    to the file evaluates it under any physiology."""
    if physiology is None or not (checkpoint == "pretrained" or checkpoint.startswith("pretrained:")):
        return
    from shapeverse_warp.rl.pretrained import provenance

    entry = provenance(checkpoint.partition(":")[2] or None)
    if entry.get("physiology") and entry["physiology"] != physiology:
        raise ConfigError(f"checkpoint={checkpoint}: {entry['name']} was trained with physiology="
                          f"{entry['physiology']}, this run has physiology={physiology}; add "
                          f"physiology={entry['physiology']} (docs/PHYSIOLOGY.md), or give the policy's file path "
                          "to evaluate it under another physiology")


def _evaluate_clip(cfg: RunSettings, checkpoint, out_dir: Path) -> dict:
    """One clip's evaluation into ``out_dir``."""
    from shapeverse_warp.env.factory import build_env
    from shapeverse_warp.rl.runner import load_policy, resolve_checkpoint

    device = resolve_device(cfg.train.device)
    checkpoint = resolve_checkpoint(checkpoint)
    _check_evaluation_outputs(cfg, checkpoint, out_dir)
    policy, _, meta = load_policy(checkpoint, device="cuda:0" if device.startswith("cuda") else "cpu")
    specs = _unique_specs(list(cfg.body.bodies)
                          + random_specs(int(cfg.export.random_bodies), float(cfg.body.random_beta_max),
                                         int(cfg.export.random_seed), **random_space(cfg.body)))
    if cfg.export.get("body_set"):  # a named evaluation set (body/sets.py) instead of the experiment's bodies
        specs = body_set_specs(str(cfg.export.body_set))
    phases = start_phases(cfg.export.start_phases, cfg.export.phase_seed)
    log.info("evaluation: building %d envs (%d bodies × %d start phases) on %s", len(specs) * len(phases),
             len(specs), len(phases), device)
    from shapeverse_warp.progress import heartbeat

    with heartbeat(f"evaluation: building {len(specs) * len(phases)} envs"):
        env = build_env(cfg, device, body_specs=specs, num_envs=len(specs) * len(phases), random_start=False,
                        max_episode_length=10**9, use_graph=True)
    if meta["num_obs"] != env.num_obs or meta["num_actions"] != env.num_actions:
        raise CheckpointError(
            f"{checkpoint}: policy has {meta['num_obs']} observations / {meta['num_actions']} actions, "
            f"this configuration has {env.num_obs} / {env.num_actions}"
        )
    env.set_start_phases(np.repeat(phases, len(specs)))
    frames = max(2, int(round(cfg.export.seconds / env.frame_dt)))

    def evaluate_at(theta):
        """(rollout from clip time 0, per-body table over the start phases, the rollouts of every body from
        every start phase) at θ (one value or one per env); never sampled at resets."""
        env.set_theta(theta)
        label = "evaluation" if np.ndim(theta) else f"evaluation θ={float(theta):g}"
        everything = rollout_policy(env, policy, frames, progress=f"{label} ({env.num_envs} envs)")
        table = phase_table(everything, len(specs), phases, env.clip_duration)
        return everything.select(np.arange(len(specs))), table, everything

    shape_theta = env.theta_np.copy()
    log.info("evaluation: rolling out %d envs for %.1f s (%d frames)", env.num_envs, frames * env.frame_dt, frames)
    rollout, table, everything = evaluate_at(shape_theta if cfg.export.theta is None else float(cfg.export.theta))
    out_dir.mkdir(parents=True, exist_ok=True)
    _remove_stale_outputs(out_dir, cfg)
    outputs = {}
    # The stage, the filmstrip and the GIF show the rollouts from clip time 0; they say so, with its MPJPE.
    label = clip_time_0_label(str(env.clip.name), table, len(phases))

    if cfg.export.usd:
        from shapeverse_warp.io.usd import write_usd

        log.info("evaluation: writing the USD stage (%d characters from clip time 0)", len(specs))
        shows = {"shows": " / ".join(label),
                 "mpjpe_clip_time_0_mm": [float(r.get("mpjpe_clip_time_0_mm") or float("nan")) for r in table.values()],
                 "mpjpe_mean_over_start_phases_mm": [float(r.get("mpjpe_mm") or float("nan")) for r in table.values()]}
        outputs["usd"] = str(write_usd(rollout, out_dir / cfg.export.usd_path,
                                       character_spacing_m=cfg.export.character_spacing_m, ghost=cfg.export.ghost,
                                       metadata=shows))
    shown = None
    if cfg.export.preview:
        previews, shown = write_previews(rollout, table, len(phases), out_dir, gif=cfg.export.preview_gif,
                                         limit=int(cfg.export.shown_bodies), progress=True)
        outputs.update(previews)
    if cfg.export.report:
        from shapeverse_warp.analysis.report import write_report

        log.info("evaluation: writing the biomechanics report (gait over all %d start phases)", len(phases))
        reference = _base_reference(env, cfg)
        outputs["report"] = str(write_report(out_dir, everything, reference_rollout=reference,
                                             skip_seconds=cfg.export.settle_seconds, start_phases=phases,
                                             body_set=cfg.export.get("body_set"), progress=True,
                                             shown_bodies=int(cfg.export.shown_bodies)))
    sweep = [float(t) for t in cfg.export.theta_sweep]
    if sweep:
        outputs.update(_theta_study(env, evaluate_at, sweep, out_dir, cfg, outputs.get("report")))
    # What this evaluation wrote inside out_dir (relative names): the next evaluation into out_dir may
    # remove these, and nothing else it was not told to write.
    files = sorted({os.path.relpath(path, out_dir) for path in outputs.values() if inside(out_dir, path)}
                   | {SUMMARY_FILE})
    summary = {"checkpoint": str(checkpoint), "seconds": float(frames * env.frame_dt), "device": device,
               "start_phases": [float(p) for p in phases], "walks_at": WALKS_AT,
               "mpjpe_definition": MPJPE_DEFINITION, "bodies": table, "files": files}
    if shown is not None:
        summary["preview_bodies"] = shown
    outputs["summary"] = str(atomic_write_text(out_dir / SUMMARY_FILE, json.dumps(summary, indent=2) + "\n"))
    log.info("%s%s", summary_line(checkpoint, table, len(phases)), f" (clip {cfg.motion.clip})")
    return {**summary, "bodies": list(table), "table": table, "outputs": outputs}
