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

from shapeverse_warp import policy_index
from shapeverse_warp.body import skeleton
from shapeverse_warp.config import register, run_settings
from shapeverse_warp.errors import CheckpointError
from shapeverse_warp.evaluation import rollout_policy
from shapeverse_warp.rl import pretrained
from shapeverse_warp.rl.runner import load_policy, resolve_checkpoint
from shapeverse_warp.training import build_env

CONF = Path(__file__).resolve().parents[1] / "conf"
BODIES = ["base", "small_1", "large_2"]
PHASES = [0.0, 1.0 / 3.0, 2.0 / 3.0]
SECONDS = 5.0
# walk_population (physiology=muscle, the earlier default), measured on the CPU over these 5 s: from clip time 0 it
# starts far from the clip and catches up (base 98.4, small_1 90.9, large_2 84.5 mm), from the other two phases
# 27.5-38.0 mm.
# Bounds per phase: room for solver-level noise, not for a change of gait.
MPJPE_BOUND_MM = (115.0, 50.0, 50.0)
# walk_shape (physiology=shape, trained on the supported range) on base, large_2 and the BMI-45 man of the sweep
# (body/sets.py), CPU, these 5 s and three phases: measured from clip time 0 base 91.1, large_2 89.6, m176_bmi45
# 74.3 mm; from the other two 26.2-33.7 mm (base, large_2) and 54.7-55.7 mm (m176_bmi45).
SHAPE_BODIES = ["base", "large_2", {"height": 1.76, "mass": round(45.0 * 1.76**2, 3), "gender": "male",
                                    "name": "m176_bmi45"}]
SHAPE_MPJPE_BOUND_MM = (115.0, 70.0, 70.0)
# walk_stride (physiology=stride: the stride pace; not converged, the heavy bodies trade tracking for effort), same
# bodies, CPU, these 5 s: measured from clip time 0 base 75.3, large_2 109.8, m176_bmi45 97.8 mm; from 1/3 37.0,
# 57.7, 82.6 mm; from 2/3 31.4, 49.6, 63.4 mm.
STRIDE_MPJPE_BOUND_MM = (125.0, 95.0, 80.0)
# walk_population_similar (physiology=similar), measured at its commit (10 s from clip time 0): base 39.2,
# small_1 37.4, large_2 45.0 mm; over these 5 s and three phases: 31-52 mm.
SIMILAR_MPJPE_BOUND_MM = 60.0
# walk_theta tracks less closely (its reward weights energy by θ up to 1), worst from clip time 0: measured
# 62-87 mm from phase 0 and 41-50 mm from the other two for base, large_1, large_2.
THETA_MPJPE_BOUND_MM = 100.0
# walk_run in a one-clip env of each of its clips, CPU, these 5 s and three phases (measured): walk 22-88 mm
# per env (worst from clip time 0), run 94-118 mm.
WALK_RUN_WALK_MPJPE_BOUND_MM = 115.0
WALK_RUN_RUN_MPJPE_BOUND_MM = 140.0


def _physiology(policy_name: str) -> str:
    """The physiology a shipped policy was trained with (its index entry's ``physiology``)."""
    entry = pretrained.provenance(policy_name.partition(":")[2] or None)
    return entry["physiology"]


def _compose(overrides, physiology: str = "muscle"):
    """The config a shipped policy acts in: the physiology it was trained with (``walk_population``: the shipped
    ``muscle``; ``walk_population_similar`` and ``walk_theta``: the earlier ``similar`` pipeline, 51 actions)."""
    register()
    with initialize_config_dir(config_dir=str(CONF), version_base=None):
        return compose(config_name="config", overrides=[f"physiology={physiology}", *overrides])


def _rollout(experiment: str, policy_name: str, bodies: list[str], overrides=()):
    cfg = _compose([f"+experiment={experiment}", "train.device=cpu", *overrides], _physiology(policy_name))
    env = build_env(run_settings(cfg), "cpu", body_specs=bodies, num_envs=len(bodies) * len(PHASES), random_start=False,
                    max_episode_length=10**9)
    env.set_start_phases(np.repeat(PHASES, len(bodies)))
    env.set_theta(env.theta_np.copy())  # each body's shape θ, not sampled
    policy, _, meta = load_policy(resolve_checkpoint(policy_name), device="cpu")
    assert (meta["num_obs"], meta["num_actions"]) == (env.num_obs, env.num_actions)
    return env, rollout_policy(env, policy, int(round(SECONDS / env.frame_dt)))


def _assert_walks(env, rollout, bodies: list[str], mpjpe_bound_mm) -> None:
    """Every env walks the whole rollout; ``mpjpe_bound_mm``: one bound, or one per phase of ``PHASES``."""
    bounds = np.broadcast_to(np.asarray(mpjpe_bound_mm, dtype=float), (len(PHASES),))
    pelvis, head = skeleton.body_index("pelvis"), skeleton.body_index("head")
    ref_pos = rollout.reference_pos
    for i in range(env.num_envs):
        name = f"{env.bodies.names[i]} from phase {PHASES[i // len(bodies)]:.2f}"
        assert not rollout.done[:, i].any(), f"{name}: terminated at frame {np.argmax(rollout.done[:, i])}"
        # Independent fall check: pelvis and head stay above 75 % of the reference's heights.
        for b in (pelvis, head):
            sim_z, ref_z = rollout.body_pos[:, i, b, 2], ref_pos[:, i, b, 2]
            assert np.all(sim_z > 0.75 * ref_z), f"{name}: {skeleton.BODY_NAMES[b]} fell to {sim_z.min():.2f} m"
        err_mm = 1000.0 * np.linalg.norm(rollout.body_pos[:, i] - ref_pos[:, i], axis=-1).mean()
        bound = bounds[i // len(bodies)]
        assert err_mm < bound, f"{name}: MPJPE {err_mm:.1f} mm >= {bound} mm"
        # It walks, not stands: the pelvis travels forward with the reference (≈ 1 m/s for the walk).
        travel = rollout.body_pos[-1, i, pelvis, 0] - rollout.body_pos[0, i, pelvis, 0]
        ref_travel = ref_pos[-1, i, pelvis, 0] - ref_pos[0, i, pelvis, 0]
        assert travel > 0.8 * ref_travel > 0.0, f"{name}: travelled {travel:.2f} m of the reference's {ref_travel:.2f}"


def test_shipped_policy_keeps_bodies_walking_from_three_phases():
    """The default, ``walk_shape`` (physiology=shape, the default), on the presets and two heavy sweep bodies."""
    assert _physiology("pretrained") == "shape"
    env, rollout = _rollout("population", "pretrained", SHAPE_BODIES)
    _assert_walks(env, rollout, SHAPE_BODIES, SHAPE_MPJPE_BOUND_MM)


def test_stride_policy_keeps_walking_with_the_stride_pace():
    """``pretrained:walk_stride`` under physiology=stride (its reference's stride follows the chosen pace)."""
    assert _physiology("pretrained:walk_stride") == "stride"
    env, rollout = _rollout("population", "pretrained:walk_stride", SHAPE_BODIES)
    assert env.stride_pace
    _assert_walks(env, rollout, SHAPE_BODIES, STRIDE_MPJPE_BOUND_MM)


def test_muscle_population_policy_keeps_walking_with_the_muscle_physiology():
    """``pretrained:walk_population``, the earlier default, kept by name, in the physiology it was trained with."""
    assert _physiology("pretrained:walk_population") == "muscle"
    env, rollout = _rollout("population", "pretrained:walk_population", BODIES)
    _assert_walks(env, rollout, BODIES, MPJPE_BOUND_MM)


def test_earlier_population_policy_keeps_walking_with_the_similar_physiology():
    """``pretrained:walk_population_similar``, kept for comparison, in the pipeline it was trained with."""
    assert _physiology("pretrained:walk_population_similar") == "similar"
    env, rollout = _rollout("population", "pretrained:walk_population_similar", BODIES)
    _assert_walks(env, rollout, BODIES, SIMILAR_MPJPE_BOUND_MM)


def test_theta_conditioned_policy_keeps_walking_at_shape_theta():
    """``pretrained:walk_theta`` at each body's shape θ. Measured (CPU, these 5 s and phases): base, large_1
    and large_2 walk from all three; small_1 falls from clip time 0 (docs/TRAINING.md), so it is not part
    of this guard."""
    bodies = ["base", "large_1", "large_2"]
    env, rollout = _rollout("theta_population", "pretrained:walk_theta", bodies)
    _assert_walks(env, rollout, bodies, THETA_MPJPE_BOUND_MM)


@pytest.mark.parametrize("clip,bodies,bound", [("walk", BODIES, WALK_RUN_WALK_MPJPE_BOUND_MM),
                                                ("run", ["base", "small_2"], WALK_RUN_RUN_MPJPE_BOUND_MM)])
def test_walk_run_policy_keeps_walking_and_running(clip, bodies, bound):
    """``pretrained:walk_run`` (trained on the library [walk, run]) in each of its clips: the walk for base,
    small_1 and large_2, the run for the bodies that ran from every start phase at shipping (base, small_2;
    the others ran from 6-8 of 9, docs/TRAINING.md), each from three phases, forward as fast as the clip."""
    assert _physiology("pretrained:walk_run") == "muscle"
    env, rollout = _rollout("population", "pretrained:walk_run", bodies, [f"motion.clip={clip}"])
    _assert_walks(env, rollout, bodies, bound)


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
    monkeypatch.setattr(policy_index, "directory", lambda: damaged)
    pretrained.index.cache_clear()
    try:
        with pytest.raises(CheckpointError, match="sha256"):
            resolve_checkpoint("pretrained")
    finally:
        pretrained.index.cache_clear()


def test_the_guard_fails_when_the_action_layout_changes():
    """The same check on a changed control law (PD offsets twice as large per action unit): the walk is
    lost within a second, and the check says so."""
    cfg = _compose(["+experiment=population", "train.device=cpu", "control.action_scale=1.0"],
                   _physiology("pretrained"))
    env = build_env(run_settings(cfg), "cpu", body_specs=BODIES[:1], num_envs=1, random_start=False,
                    max_episode_length=10**9)
    policy, _, _ = load_policy(resolve_checkpoint("pretrained"), device="cpu")
    rollout = rollout_policy(env, policy, int(round(2.0 / env.frame_dt)))
    assert rollout.done[:, 0].any(), "a doubled action scale should make the shipped policy fall"


def test_a_shipped_policy_is_evaluated_in_its_own_physiology(tmp_path):
    """``evaluate.py checkpoint=pretrained:NAME`` refuses another physiology than NAME's (the action size is the
    same for muscle and shape, so nothing else would notice), naming both and the fix; its own physiology and a
    file path pass. The real evaluate.py refuses before any env is built."""
    import subprocess
    import sys

    from shapeverse_warp.errors import ConfigError
    from shapeverse_warp.evaluation import check_pretrained_physiology

    with pytest.raises(ConfigError, match=r"walk_population was trained with physiology=muscle.*physiology=shape.*"
                                          r"add physiology=muscle"):
        check_pretrained_physiology("pretrained:walk_population", "shape")
    with pytest.raises(ConfigError, match=r"walk_shape was trained with physiology=shape"):
        check_pretrained_physiology("pretrained", "muscle")
    check_pretrained_physiology("pretrained:walk_population", "muscle")
    check_pretrained_physiology("pretrained", "shape")
    check_pretrained_physiology(str(resolve_checkpoint("pretrained:walk_population")), "shape")
    done = subprocess.run([sys.executable, str(CONF.parent / "evaluate.py"), "+experiment=population",
                           "checkpoint=pretrained:walk_run", "train.device=cpu", f"hydra.run.dir={tmp_path / 'out'}"],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode != 0
    assert "walk_run was trained with physiology=muscle" in done.stderr + done.stdout
    assert not (tmp_path / "out" / "evaluation.json").exists()
