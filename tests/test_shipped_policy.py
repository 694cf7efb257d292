"""The shipped population policy keeps walking: the regression guard of observations, actions, PD, physics
and the body model.

The policy in ``shapeverse_warp/data/policies/`` was trained on a GPU by this project's own code
(provenance in its ``index.json``). On the CPU it must keep base, small_1 and large_2 walking for 5 s from
clip time 0 and from two other phases, tracking the reference within ``MPJPE_BOUND_MM``. A change that
breaks the learned walk fails here: retrain (the command is in the index) and record the new provenance.

Oracles independent of the env's own bookkeeping: falls are judged from the simulated pelvis and head
heights against the body's standing heights, MPJPE is recomputed here from the recorded body positions.
"""

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest
import torch
from hydra import compose, initialize_config_dir

from shapeverse_warp.body import skeleton
from shapeverse_warp.config import register
from shapeverse_warp.errors import CheckpointError
from shapeverse_warp.evaluation import rollout_policy
from shapeverse_warp.rl import pretrained
from shapeverse_warp.rl.runner import load_policy, resolve_checkpoint
from shapeverse_warp.training import build_env

CONF = Path(__file__).resolve().parents[1] / "conf"
BODIES = ["base", "small_1", "large_2"]
PHASES = [0.0, 1.0 / 3.0, 2.0 / 3.0]
SECONDS = 5.0
# Measured on the CPU at the shipped commit (10 s from clip time 0): base 39.2, small_1 37.4, large_2 45.0 mm;
# over these 5 s and three phases: 34-47 mm. The bound leaves room for solver-level noise, not for a change
# of gait.
MPJPE_BOUND_MM = 55.0


def _compose(overrides):
    register()
    with initialize_config_dir(config_dir=str(CONF), version_base=None):
        return compose(config_name="config", overrides=overrides)


@pytest.fixture(scope="module")
def shipped_rollout():
    cfg = _compose(["+experiment=population", "train.device=cpu"])
    env = build_env(cfg, "cpu", body_specs=BODIES, num_envs=len(BODIES) * len(PHASES), random_start=False,
                    max_episode_length=10**9)
    env.set_start_phases(np.repeat(PHASES, len(BODIES)))
    policy, _, meta = load_policy(resolve_checkpoint("pretrained"), device="cpu")
    assert (meta["num_obs"], meta["num_actions"]) == (env.num_obs, env.num_actions)
    rollout = rollout_policy(env, policy, int(round(SECONDS / env.frame_dt)))
    return env, rollout


def test_shipped_policy_keeps_bodies_walking_from_three_phases(shipped_rollout):
    env, rollout = shipped_rollout
    pelvis, head = skeleton.body_index("pelvis"), skeleton.body_index("head")
    ref_pos = rollout.reference_pos
    # Standing heights from the reference itself at the first frame of each env (the clip's own pose).
    for i in range(env.num_envs):
        name = f"{env.bodies.names[i]} from phase {PHASES[i // len(BODIES)]:.2f}"
        assert not rollout.done[:, i].any(), f"{name}: terminated at frame {np.argmax(rollout.done[:, i])}"
        # Independent fall check: pelvis and head stay within 25 % of the reference's heights.
        for b in (pelvis, head):
            sim_z, ref_z = rollout.body_pos[:, i, b, 2], ref_pos[:, i, b, 2]
            assert np.all(sim_z > 0.75 * ref_z), f"{name}: {skeleton.BODY_NAMES[b]} fell to {sim_z.min():.2f} m"
        err_mm = 1000.0 * np.linalg.norm(rollout.body_pos[:, i] - ref_pos[:, i], axis=-1).mean()
        assert err_mm < MPJPE_BOUND_MM, f"{name}: MPJPE {err_mm:.1f} mm >= {MPJPE_BOUND_MM} mm"
        # It walks, not stands: the pelvis travels forward with the reference (≈ 1 m/s for the walk).
        travel = rollout.body_pos[-1, i, pelvis, 0] - rollout.body_pos[0, i, pelvis, 0]
        ref_travel = ref_pos[-1, i, pelvis, 0] - ref_pos[0, i, pelvis, 0]
        assert travel > 0.8 * ref_travel > 0.0, f"{name}: travelled {travel:.2f} m of the reference's {ref_travel:.2f}"


def test_pretrained_names_resolve_and_are_checked(tmp_path, monkeypatch):
    default = resolve_checkpoint("pretrained")
    table = json.loads((default.parent / "index.json").read_text())
    assert default == resolve_checkpoint(f"pretrained:{table['default']}")
    entry = table["policies"][table["default"]]
    assert hashlib.sha256(default.read_bytes()).hexdigest() == entry["sha256"]
    for key in ("commit", "command", "device", "iterations", "samples", "evaluation"):
        assert entry[key], key
    data = torch.load(default, weights_only=True)
    assert "optimizer" not in data and "rank_states" not in data
    assert data["iteration"] == entry["iterations"]

    with pytest.raises(CheckpointError, match="pretrained:walk_population"):
        resolve_checkpoint("pretrained:no_such_policy")

    # A damaged file is refused by its sha256.
    damaged = tmp_path / "policies"
    damaged.mkdir()
    (damaged / "index.json").write_text(json.dumps(table))
    blob = bytearray(default.read_bytes())
    blob[-10] ^= 0xFF
    (damaged / entry["file"]).write_bytes(bytes(blob))
    monkeypatch.setattr(pretrained, "_directory", lambda: damaged)
    pretrained.index.cache_clear()
    try:
        with pytest.raises(CheckpointError, match="sha256"):
            resolve_checkpoint("pretrained")
    finally:
        pretrained.index.cache_clear()


def test_the_guard_fails_when_the_action_layout_changes():
    """The same check on a changed control law (PD offsets twice as large per action unit): the walk is
    lost within a second, and the check says so."""
    cfg = _compose(["+experiment=population", "train.device=cpu", "control.action_scale=1.0"])
    env = build_env(cfg, "cpu", body_specs=BODIES[:1], num_envs=1, random_start=False, max_episode_length=10**9)
    policy, _, _ = load_policy(resolve_checkpoint("pretrained"), device="cpu")
    rollout = rollout_policy(env, policy, int(round(2.0 / env.frame_dt)))
    assert rollout.done[:, 0].any(), "a doubled action scale should make the shipped policy fall"
