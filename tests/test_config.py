"""Hydra configuration: every experiment composes, schemas mirror the runtime settings, sizes follow the
device, and the main job runs end to end at a tiny size."""

import dataclasses
import subprocess
import sys
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from shapeverse_warp.config import GROUPS, register
from shapeverse_warp.env.imitation_env import EnvConfig, RewardConfig
from shapeverse_warp.rl.ppo import PPOConfig
from shapeverse_warp.sim.world import ControlConfig, SimConfig

ROOT = Path(__file__).resolve().parents[1]
CONF = ROOT / "conf"
EXPERIMENTS = sorted(p.stem for p in (CONF / "experiment").glob("*.yaml"))
EXPECTED_BODIES = {
    "average": ["base"],
    "small_bmi": ["base", "small_1", "small_2"],
    "large_bmi": ["base", "large_1", "large_2"],
    "population": ["base", "small_1", "small_2", "large_1", "large_2"],
    "run": ["base", "small_1", "small_2", "large_1", "large_2"],
    "theta_population": ["base", "small_1", "small_2", "large_1", "large_2"],
    "range": ["base", "small_1", "small_2", "large_1", "large_2"],
}


def _compose(overrides):
    register()
    with initialize_config_dir(config_dir=str(CONF), version_base=None):
        return compose(config_name="config", overrides=overrides)


def test_experiment_is_not_in_the_defaults_list():
    defaults = OmegaConf.load(CONF / "config.yaml").defaults
    assert not any("experiment" in str(entry) for entry in defaults)
    assert set(EXPERIMENTS) == set(EXPECTED_BODIES)


@pytest.mark.parametrize("name", EXPERIMENTS)
def test_every_experiment_composes(name):
    cfg = _compose([f"+experiment={name}", "train.device=cpu"])
    assert list(cfg.body.bodies) == EXPECTED_BODIES[name]
    assert cfg.motion.clip == ("run" if name == "run" else "walk")
    for group in GROUPS:
        assert group in cfg
    # Resolved completely, with the CPU sizes chosen by the config.
    plain = OmegaConf.to_container(cfg, resolve=True)
    assert plain["env"]["num_envs"] == plain["train"]["num_envs"] == 16
    # Every group builds its runtime settings object.
    from shapeverse_warp.config import run_settings

    s = run_settings(cfg)
    assert isinstance(s.sim, SimConfig) and isinstance(s.ppo, PPOConfig)


def test_sizes_follow_the_device():
    cuda = OmegaConf.to_container(_compose(["train.device=cuda:0"]), resolve=True)
    cpu = OmegaConf.to_container(_compose(["train.device=cpu"]), resolve=True)
    assert cuda["train"]["num_envs"] == 4096 and cpu["train"]["num_envs"] == 16
    assert cuda["train"]["max_iterations"] > cpu["train"]["max_iterations"]


@pytest.mark.parametrize("runtime, group", [(SimConfig, "sim"), (ControlConfig, "control"),
                                            (RewardConfig, "reward"), (EnvConfig, "env"), (PPOConfig, "ppo")])
def test_schemas_mirror_the_runtime_settings(runtime, group):
    schema = GROUPS[group]
    assert [f.name for f in dataclasses.fields(schema)] == [f.name for f in dataclasses.fields(runtime)]
    schema_defaults = OmegaConf.to_container(OmegaConf.structured(schema))
    for f in dataclasses.fields(runtime):
        value = f.default if f.default is not dataclasses.MISSING else f.default_factory()
        assert schema_defaults[f.name] == (list(value) if isinstance(value, tuple) else value), f.name


def test_unknown_key_and_wrong_type_fail_at_composition():
    from hydra.errors import ConfigCompositionException

    with pytest.raises(ConfigCompositionException, match="no_such_key"):
        _compose(["env.no_such_key=1"])
    with pytest.raises(ConfigCompositionException, match="max_iterations"):
        _compose(["train.max_iterations=abc"])


def test_main_job_runs_end_to_end_tiny(tmp_path):
    """`python train.py` at a tiny size writes the resolved config, checkpoints, metrics and the evaluation
    (USD stage, preview, report)."""
    run_dir = tmp_path / "run"
    result = subprocess.run(
        [sys.executable, "train.py", "+experiment=large_bmi", "train.device=cpu", "train.num_envs=3",
         "train.max_iterations=2", "train.save_interval=1", "ppo.num_steps_per_env=8", "export.seconds=0.5",
         "train.progress_bar=false", f"hydra.run.dir={run_dir}"],
        cwd=ROOT, capture_output=True, text=True, timeout=600,
    )
    assert result.returncode == 0, result.stderr[-3000:]
    for name in (".hydra/config.yaml", "metrics.csv", "checkpoints/latest", "checkpoints/model_2.pt",
                 "evaluation/rollout.usdc", "evaluation/preview.png", "evaluation/report.md",
                 "evaluation/metrics.json"):
        assert (run_dir / name).is_file(), name
    assert (run_dir / "checkpoints/latest").read_text().strip() == "model_2.pt"
    header = (run_dir / "metrics.csv").read_text().splitlines()[0].split(",")
    for column in ("env/reward/pose", "env/reward/energy", "env/termination/tracking", "perf/samples_per_s"):
        assert column in header
    from shapeverse_warp.io.usd_read import open_stage

    stage = open_stage(run_dir / "evaluation/rollout.usdc")
    characters = stage.GetPrimAtPath("/World/Characters").GetChildren()
    assert len(characters) == 3
