"""What ``train.py`` composes, as plain data: the resolved config and the runtime settings objects of every
experiment (and of the default run and ``physiology=similar``) on both device branches of the config.

``tests/data/composed_settings.json`` holds this snapshot as the configuration composed it before the YAML
group files were reduced to what an experiment changes; ``tests/test_config_defaults.py`` compares today's
composition against it field by field. Regenerate only for an intended change of a run's settings:
``python tests/config_snapshot.py > tests/data/composed_settings.json`` (one line per case and device).
"""

from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path

CONF = Path(__file__).resolve().parents[1] / "conf"
DEVICES = ("cpu", "cuda:0")


def cases() -> dict[str, list[str]]:
    """case name -> hydra overrides (the device override is added per device)."""
    found = {"default": [], "physiology=similar": ["physiology=similar"], "physiology=muscle": ["physiology=muscle"]}
    for path in sorted((CONF / "experiment").glob("*.yaml")):
        found[f"+experiment={path.stem}"] = [f"+experiment={path.stem}"]
    return found


def _plain(value):
    if dataclasses.is_dataclass(value):
        return {f.name: _plain(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    return value


SETTINGS_GROUPS = ("sim", "control", "reward", "env", "ppo", "ppo_finetune")
"""The groups of the settings tree the snapshot holds (body, motion, train and export are in its ``config``)."""


def _settings(run) -> dict:
    return {group: _plain(getattr(run, group)) for group in SETTINGS_GROUPS}


def snapshot() -> dict:
    """{case: {device: {"config": resolved config, "settings": ..., "settings_finetune": ...}}}."""
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    from shapeverse_warp.config import register, run_settings

    register()
    result = {}
    with initialize_config_dir(config_dir=str(CONF), version_base=None):
        for name, overrides in cases().items():
            result[name] = {}
            for device in DEVICES:
                cfg = compose(config_name="config", overrides=[*overrides, f"train.device={device}"])
                run = run_settings(cfg)
                result[name][device] = {
                    "config": OmegaConf.to_container(cfg, resolve=True),
                    "settings": _settings(run),
                    "settings_finetune": _settings(run.finetuned()),
                }
    return result


def dumps(data: dict) -> str:
    """The snapshot as JSON with one line per case and device (a reviewable diff when it must change)."""
    lines = []
    for case_index, (case, devices) in enumerate(sorted(data.items())):
        entries = [f"  {json.dumps(device)}: {json.dumps(value, sort_keys=True)}"
                   for device, value in sorted(devices.items())]
        comma = "," if case_index < len(data) - 1 else ""
        lines.append(f" {json.dumps(case)}: {{\n" + ",\n".join(entries) + f"\n }}{comma}")
    return "{\n" + "\n".join(lines) + "\n}\n"


if __name__ == "__main__":
    sys.stdout.write(dumps(snapshot()))
