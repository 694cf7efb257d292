"""One source for every default: the settings dataclasses of settings.py (config.py's schemas are generated from them).

The YAML group files hold only hydra wiring (interpolations) and what a non-default group option changes, so a
Python user of the API and a hydra user of ``train.py`` get the same run. Three checks:

* every experiment composes to the settings it composed before the group files were reduced (the snapshot
  ``tests/data/composed_settings.json``, written by ``tests/config_snapshot.py`` from the earlier files);
* no group file restates or contradicts a default: the option the defaults list selects holds only the
  wiring listed here, another option of a group only values that differ from the defaults;
* the default run's settings objects equal the dataclasses' own defaults, field by field, except that wiring.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pytest
import yaml
from config_snapshot import CONF, DEVICES, cases, snapshot
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from shapeverse_warp.config import GROUPS, register
from shapeverse_warp.settings import (
    BodyConfig,
    ControlConfig,
    EnvConfig,
    ExportConfig,
    MotionConfig,
    PPOConfig,
    RewardConfig,
    SimConfig,
    TrainConfig,
)

SNAPSHOT = Path(__file__).parent / "data" / "composed_settings.json"

WIRING = {
    "env": {"num_envs": "${train.num_envs}", "seed": "${train.seed}"},
    "train": {"num_envs": "${sv.by_device:${train.device},4096,16}",
              "max_iterations": "${sv.by_device:${train.device},1500,150}",
              "save_interval": "${sv.by_device:${train.device},50,10}"},
}
"""group -> key -> the interpolation a group's default file (or, for ``train``, its schema) holds: sizes and seeds
that follow the run's."""

RUNTIME = {"body": BodyConfig, "motion": MotionConfig, "sim": SimConfig, "control": ControlConfig,
           "reward": RewardConfig, "env": EnvConfig, "ppo": PPOConfig, "train": TrainConfig, "export": ExportConfig}


def _differences(expected, got, where=""):
    """Every path at which two plain values differ, as 'path: expected X, got Y'."""
    if isinstance(expected, dict) and isinstance(got, dict):
        out = []
        for key in sorted(set(expected) | set(got)):
            path = f"{where}.{key}" if where else key
            if key not in got:
                out.append(f"{path}: missing now (was {expected[key]!r})")
            elif key not in expected:
                out.append(f"{path}: new key ({got[key]!r})")
            else:
                out += _differences(expected[key], got[key], path)
        return out
    if type(expected) is not type(got) and not (isinstance(expected, (int, float)) and isinstance(got, (int, float))
                                                 and not isinstance(got, bool) and not isinstance(expected, bool)):
        return [f"{where}: expected {expected!r} ({type(expected).__name__}), got {got!r} ({type(got).__name__})"]
    if isinstance(expected, list):
        if len(expected) != len(got):
            return [f"{where}: expected {expected!r}, got {got!r}"]
        return [d for i, (a, b) in enumerate(zip(expected, got)) for d in _differences(a, b, f"{where}[{i}]")]
    return [] if expected == got else [f"{where}: expected {expected!r}, got {got!r}"]


def test_the_checker_sees_a_difference():
    assert _differences({"ppo": {"learning_rate": 5e-5}}, {"ppo": {"learning_rate": 3e-4}}) == [
        "ppo.learning_rate: expected 5e-05, got 0.0003"]
    assert _differences({"a": [1, 2]}, {"a": [1, 2], "b": 0}) == ["b: new key (0)"]
    assert _differences({"a": None}, {"a": {}}) != []


def test_every_experiment_composes_the_settings_it_composed_before():
    expected = json.loads(SNAPSHOT.read_text())
    assert set(expected) == set(cases()), "a case was added or removed: regenerate the snapshot deliberately"
    got = json.loads(json.dumps(snapshot()))  # the same plain form as the file (tuples become lists)
    problems = _differences(expected, got)
    assert not problems, "composed settings changed:\n" + "\n".join(problems[:40])


def _group_files():
    for path in sorted(CONF.glob("*/*.yaml")):
        if path.parent.name != "experiment":
            yield path


def _default_options() -> dict[str, str]:
    """group -> the option conf/config.yaml's defaults list selects (``motion: walk``, ``physiology: muscle``)."""
    entries = yaml.safe_load((CONF / "config.yaml").read_text())["defaults"]
    return {key: value for entry in entries if isinstance(entry, dict) for key, value in entry.items()}


def _schema_defaults(group: str) -> dict:
    return OmegaConf.to_container(OmegaConf.structured(GROUPS[group]))


@pytest.mark.parametrize("path", list(_group_files()), ids=lambda p: f"{p.parent.name}/{p.name}")
def test_no_group_file_restates_a_default(path):
    data = yaml.safe_load(path.read_text()) or {}
    data.pop("defaults", None)
    package_global = path.read_text().lstrip().startswith("# @package _global_")
    by_group = data if package_global else {path.parent.name: data}
    for group, values in by_group.items():
        assert group in GROUPS, f"{path}: {group} is not a config group"
        defaults = _schema_defaults(group)
        for key, value in (values or {}).items():
            assert key in defaults, f"{path}: {group}.{key} is not a setting"
            if _default_options().get(path.parent.name) == path.stem:
                assert WIRING.get(group, {}).get(key) == value, (
                    f"{path}: {group}.{key} = {value!r} in a default file; the default lives in the dataclass "
                    f"({defaults[key]!r}); move a change of it to the dataclass or to an experiment")
            else:
                assert value != defaults[key], (
                    f"{path}: {group}.{key} = {value!r} restates the default; delete it from the file")


@pytest.mark.parametrize("device", DEVICES)
def test_the_default_run_is_the_dataclass_defaults(device):
    from shapeverse_warp.config import run_settings

    register()
    with initialize_config_dir(config_dir=str(CONF), version_base=None):
        cfg = compose(config_name="config", overrides=[f"train.device={device}"])
    composed = run_settings(cfg)
    for group, runtime in RUNTIME.items():
        default = runtime()
        for f in dataclasses.fields(runtime):
            if f.name in WIRING.get(group, {}) or (group, f.name) == ("train", "device"):  # the override above
                continue
            got, expected = getattr(getattr(composed, group), f.name), getattr(default, f.name)
            # (a composed tuple field arrives as a list: OmegaConf has no tuples)
            assert (list(got) if isinstance(got, tuple) else got) == (
                list(expected) if isinstance(expected, tuple) else expected), f"{group}.{f.name}"
    plain = OmegaConf.to_container(cfg, resolve=True)
    for group in ("body", "motion", "train", "export"):
        defaults = _schema_defaults(group)
        for key, value in defaults.items():
            if key not in WIRING.get(group, {}) and (group, key) != ("train", "device"):  # the override above
                assert plain[group][key] == value, f"{group}.{key}"


@pytest.mark.parametrize("device", DEVICES)
def test_the_sizes_that_follow_the_device_have_one_table(device):
    """``train.num_envs``, ``max_iterations`` and ``save_interval`` come from ``settings.BY_DEVICE`` alone: the
    CUDA value on CUDA, the CPU value (``TrainConfig``'s own default) on the CPU."""
    from shapeverse_warp.config import run_settings
    from shapeverse_warp.settings import BY_DEVICE

    register()
    with initialize_config_dir(config_dir=str(CONF), version_base=None):
        cfg = compose(config_name="config", overrides=[f"train.device={device}"])
    train = run_settings(cfg).train
    for key, (cuda, cpu) in BY_DEVICE.items():
        assert getattr(train, key) == (cuda if device.startswith("cuda") else cpu), key
        assert getattr(TrainConfig(), key) == cpu, key


def test_kl_bounded_false_gives_the_full_ppo_step():
    """A run from a trained policy takes ``train.finetune`` on top of ``ppo`` (the KL-bounded update);
    ``train.finetune={}`` cannot turn that off (hydra merges a mapping into the defaults, measured here), and
    ``train.kl_bounded=false`` does: the ppo group as it is."""
    from shapeverse_warp.config import run_settings

    register()
    with initialize_config_dir(config_dir=str(CONF), version_base=None):
        merged = run_settings(compose(config_name="config", overrides=["train.finetune={}"]))
        full = run_settings(compose(config_name="config", overrides=["train.kl_bounded=false"]))
    assert merged.train.finetune["schedule"] == "adaptive"  # {} merged, not emptied
    bounded = merged.finetuned()
    assert bounded.ppo.schedule == "adaptive" and bounded.ppo.max_kl == 0.002
    plain = full.finetuned()
    assert plain.ppo_finetune == {} and plain.ppo == full.ppo
    assert plain.ppo.schedule == "fixed" and plain.ppo.max_kl is None
