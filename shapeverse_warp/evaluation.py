"""Deterministic evaluation of a trained policy, one env per body: USD stage, preview, biomechanics report.

Each body of the experiment (``body.bodies``, duplicates removed) gets one env that starts at clip time 0
and is rolled out for ``export.seconds`` with the policy's mean action. A body that terminates is marked
(``done``) and its later frames are left out of the analysis; success = no termination.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path

import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf

from shapeverse_warp.body import skeleton
from shapeverse_warp.config import resolve_device
from shapeverse_warp.errors import CheckpointError
from shapeverse_warp.io.rollout import Rollout
from shapeverse_warp.kernels.reference.math import quat_rotate

log = logging.getLogger("shapeverse_warp")

CONTACT_HEIGHT = 0.01
"""A foot capsule whose lowest point is below this height [m] counts as touching the ground."""


def foot_contacts(bodies, body_pos: np.ndarray, body_quat: np.ndarray) -> np.ndarray:
    """Ground contact per foot body (skeleton.FOOT_BODIES) from capsule geometry, shape (T, N, 4)."""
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


def rollout_policy(env, policy, frame_count: int) -> Rollout:
    """Roll ``policy`` (obs -> actions) out in ``env`` for ``frame_count`` frames, recording everything the
    exporters and the analysis use. Frames after a body's first termination keep the auto-reset state
    but are flagged by ``done``."""
    sim = env.sim
    obs = env.reset()
    record = {k: [] for k in ("pos", "quat", "ref_pos", "ref_quat", "local_q", "torque", "ang_vel", "done")}
    terms = []
    terminated = np.zeros(env.num_envs, dtype=bool)
    for _ in range(frame_count):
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
        record["torque"].append(sim.torque.numpy().copy())
        record["done"].append(terminated.copy())
        terms.append(env.terms_t.cpu().numpy().copy())
    from shapeverse_warp.env.imitation_env import REWARD_TERMS

    stack = {k: np.stack(v) for k, v in record.items()}
    term_arr = np.stack(terms)
    return Rollout(
        fps=1.0 / env.frame_dt,
        bodies=env.bodies,
        body_pos=stack["pos"],
        body_quat=stack["quat"],
        clip_name=str(env.clip.name),
        theta=env.theta_np,
        reference_pos=stack["ref_pos"],
        reference_quat=stack["ref_quat"],
        joint_q=stack["local_q"],
        foot_contact=foot_contacts(env.bodies, stack["pos"], stack["quat"]),
        torque=stack["torque"],
        joint_velocity=stack["ang_vel"],
        reward_terms={name: term_arr[:, :, i] for i, name in enumerate(REWARD_TERMS)},
        done=stack["done"],
    )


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


def run_evaluation(cfg: DictConfig, checkpoint, out_dir) -> dict:
    """Evaluate ``checkpoint`` on every body of ``cfg``; write USD, preview and report into ``out_dir``."""
    from shapeverse_warp.rl.runner import load_policy, resolve_checkpoint
    from shapeverse_warp.training import build_env

    out_dir = Path(out_dir)
    device = resolve_device(cfg.train.device)
    checkpoint = resolve_checkpoint(checkpoint)
    policy, _, meta = load_policy(checkpoint, device="cuda:0" if device.startswith("cuda") else "cpu")
    specs = _unique_specs(list(OmegaConf.to_container(cfg.body.bodies, resolve=True)))
    env = build_env(cfg, device, body_specs=specs, num_envs=len(specs), random_start=False,
                    max_episode_length=10**9, use_graph=True)
    if meta["num_obs"] != env.num_obs or meta["num_actions"] != env.num_actions:
        raise CheckpointError(
            f"{checkpoint}: policy has {meta['num_obs']} observations / {meta['num_actions']} actions, "
            f"this configuration has {env.num_obs} / {env.num_actions}"
        )
    frames = max(2, int(round(cfg.export.seconds / env.frame_dt)))
    rollout = rollout_policy(env, policy, frames)
    out_dir.mkdir(parents=True, exist_ok=True)
    outputs = {}
    if cfg.export.usd:
        from shapeverse_warp.io.usd import write_usd

        outputs["usd"] = str(write_usd(rollout, out_dir / cfg.export.usd_path,
                                       character_spacing_m=cfg.export.character_spacing_m, ghost=cfg.export.ghost))
    if cfg.export.preview:
        from shapeverse_warp.io.preview import write_preview_png

        outputs["preview"] = str(write_preview_png(rollout, out_dir / "preview.png"))
    if cfg.export.report:
        from shapeverse_warp.analysis.report import write_report

        names = list(env.bodies.names)
        base = names.index("base") if "base" in names else 0
        reference = reference_rollout(env, base, max(cfg.export.seconds, 4.0 * env.reference.duration))
        outputs["report"] = str(write_report(out_dir, rollout, reference_rollout=reference,
                                             skip_seconds=cfg.export.settle_seconds))
    success = (~rollout.done[-1]).tolist()
    log.info("evaluation of %s: success per body %s; outputs %s", checkpoint,
             dict(zip(env.bodies.names, success)), outputs)
    return {"checkpoint": str(checkpoint), "bodies": env.bodies.names, "success": success, "outputs": outputs}
