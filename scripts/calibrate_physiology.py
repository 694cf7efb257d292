"""Anchor the muscle strength model and calibrate the effort term on the walk of the five presets.

Method (docs/PHYSIOLOGY.md): the shipped population policy walks the five presets for ``--seconds`` from clip
time 0 under the pipeline it was trained with (``physiology=similar``) plus the command line's overrides.
Per frame the last substep's joint torques τ_J [N m] are recorded.

1. **Strength anchor** (``--anchor``, run with the similar strength): for each strength joint J the demand of
   the heaviest preset (highest BMI) is D_J = the ``--leg-percentile`` (hip, knee, ankle) or
   ``--other-percentile`` (other joints) of max_k |τ_Jk| over its frames and both sides, and
   s_J = D_J / FFM_heaviest · (1 for the legs, ``--other-headroom`` for the others) [N m per kg FFM]: the
   heaviest body meets its leg limits in the walk, the trunk and arms keep headroom.
2. **Saturation** (always): with the limits the run uses, the fraction of frames at which a joint's torque is
   at its limit (any component ≥ 98 % of it), per body and strength joint.
3. **Effort k** (always): E = Σ_J w_J ‖τ_J/τ_max,J‖² / Σ_J w_J per frame, and k = ln 2 / mean(E over the
   presets), so that R_e = exp(−k E) averages about one half; also the legs' share of Σ_J w_J ‖τ_J/τ_max,J‖².

    python scripts/calibrate_physiology.py --anchor                               # similar strength: anchors
    python scripts/calibrate_physiology.py control.strength=muscle                # pre-test: saturation, k
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import sys
from pathlib import Path

import numpy as np

LEGS = ("hip", "knee", "ankle")


def compose(overrides: list[str]):
    from hydra import compose as hydra_compose
    from hydra import initialize_config_dir

    from shapeverse_warp.config import register

    register()
    conf = Path(__file__).resolve().parents[1] / "conf"
    with initialize_config_dir(config_dir=str(conf), version_base=None):
        return hydra_compose(config_name="config", overrides=["+experiment=population", "physiology=similar",
                                                              "train.device=cpu", *overrides])


def run(overrides: list[str], seconds: float, policy_name: str, device: str = "cpu") -> dict:
    """Roll the policy out and return torques (T, N, B, 3), limits (N, B), bodies, weights."""
    from shapeverse_warp.config import run_settings
    from shapeverse_warp.evaluation import rollout_policy
    from shapeverse_warp.rl.runner import load_policy, resolve_checkpoint
    from shapeverse_warp.training import build_env

    cfg = run_settings(compose(overrides))
    bodies = list(cfg.body.bodies)
    env = build_env(cfg, device, body_specs=bodies, num_envs=len(bodies), random_start=False,
                    max_episode_length=10**9, early_termination=False)
    env.set_start_phases(np.zeros(len(bodies)))
    env.set_theta(np.zeros(len(bodies)))
    policy, _, _ = load_policy(resolve_checkpoint(policy_name), device=device)
    rollout = rollout_policy(env, policy, int(round(seconds / env.frame_dt)))
    return {"torque": rollout.torque, "limit": rollout.torque_limit, "bodies": env.bodies,
            "weights": env.reward_cfg.joint_weights(), "fell": rollout.body_pos[:, :, 0, 2].min(axis=0)}


def joint_columns():
    from shapeverse_warp.body.skeleton import BODY_NAMES
    from shapeverse_warp.body.strength import STRENGTH_JOINT

    columns: dict[str, list[int]] = {}
    for b, name in enumerate(BODY_NAMES):
        joint = STRENGTH_JOINT[name]
        if joint is not None:
            columns.setdefault(joint, []).append(b)
    return columns


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("overrides", nargs="*", help="hydra overrides on top of +experiment=population "
                        "physiology=similar")
    parser.add_argument("--seconds", type=float, default=5.0)
    parser.add_argument("--policy", default="pretrained:walk_population_similar")
    parser.add_argument("--anchor", action="store_true", help="print the strength anchors s_J")
    parser.add_argument("--leg-percentile", type=float, default=97.5)
    parser.add_argument("--other-percentile", type=float, default=99.0)
    parser.add_argument("--other-headroom", type=float, default=1.5)
    parser.add_argument("--device", default="cpu")
    args = parser.parse_args(argv)
    logging.getLogger("warp").setLevel(logging.WARNING)

    from shapeverse_warp.body.strength import bmi, fat_free_mass

    out = run(args.overrides, args.seconds, args.policy, args.device)
    tau, limit, bodies = np.abs(out["torque"]).max(axis=-1), out["limit"], out["bodies"]  # (T, N, B)
    ffm = fat_free_mass(bodies.total_mass, bodies.height(), bodies.gender)
    index = bmi(bodies.total_mass, bodies.height())
    heaviest = int(np.argmax(index))
    columns = joint_columns()
    result = {"overrides": args.overrides, "seconds": args.seconds, "policy": args.policy,
              "bodies": bodies.names, "bmi": index.round(2).tolist(), "ffm_kg": ffm.round(2).tolist(),
              "heaviest": bodies.names[heaviest], "pelvis_min_z": out["fell"].round(3).tolist()}
    if args.anchor:
        anchors = {}
        for joint, cols in columns.items():
            leg = joint in LEGS
            demand = np.percentile(tau[:, heaviest, cols], args.leg_percentile if leg else args.other_percentile)
            anchors[joint] = round(float(demand / ffm[heaviest] * (1.0 if leg else args.other_headroom)), 3)
        result["strength_per_ffm"] = anchors
    at_limit = tau >= 0.98 * limit[None]
    result["saturated_fraction"] = {
        name: {joint: round(float(at_limit[:, n, cols].any(axis=-1).mean()), 4) for joint, cols in columns.items()}
        for n, name in enumerate(bodies.names)}
    result["peak_over_limit"] = {
        name: {joint: round(float((tau[:, n, cols] / np.maximum(limit[n, cols], 1e-9)).max()), 3)
               for joint in LEGS for cols in [columns[joint]]} for n, name in enumerate(bodies.names)}
    rel = np.abs(out["torque"]) / np.maximum(limit, 1e-9)[None, :, :, None]
    weight = np.zeros(limit.shape[1])
    for joint, cols in columns.items():
        weight[cols] = out["weights"][joint]
    per_joint = weight[None, None, :] * np.sum(rel**2, axis=-1)  # (T, N, B)
    effort = per_joint.sum(axis=-1) / weight.sum()
    k = math.log(2.0) / float(effort.mean())
    legs = [c for joint in LEGS for c in columns[joint]]
    result["effort_mean"] = round(float(effort.mean()), 4)
    result["effort_k"] = round(k, 3)
    result["energy_mean_at_k"] = {name: round(float(np.exp(-k * effort[:, n]).mean()), 3)
                                  for n, name in enumerate(bodies.names)}
    result["leg_share"] = {name: round(float(per_joint[:, n, legs].sum() / per_joint[:, n].sum()), 3)
                           for n, name in enumerate(bodies.names)}
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
