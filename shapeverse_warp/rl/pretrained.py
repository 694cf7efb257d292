"""Trained policies shipped with the package: ``checkpoint=pretrained`` / ``checkpoint=pretrained:<name>``.

The files live in ``shapeverse_warp/data/policies/`` with ``index.json``, which records for each policy
where it came from (commit, command, device, iterations, samples, its evaluation table) and its sha256.
A policy depends on the observation layout, action layout, PD law, physics settings and body model it
was trained with; ``tests/test_shipped_policy.py`` keeps the shipped ones walking.
"""

from __future__ import annotations

import hashlib
import json
from functools import lru_cache
from importlib import resources
from pathlib import Path

from shapeverse_warp.errors import CheckpointError

PREFIX = "pretrained"


def _directory() -> Path:
    return Path(str(resources.files("shapeverse_warp") / "data" / "policies"))


@lru_cache(maxsize=1)
def index() -> dict:
    """The parsed ``index.json``: ``{"default": name, "policies": {name: provenance}}``."""
    path = _directory() / "index.json"
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise CheckpointError(f"{path}: cannot read the index of shipped policies ({exc})") from exc


def names() -> list[str]:
    """Names of the shipped policies."""
    return sorted(index()["policies"])


def is_pretrained(spec) -> bool:
    """True for ``pretrained`` and ``pretrained:<name>``."""
    return isinstance(spec, str) and (spec == PREFIX or spec.startswith(PREFIX + ":"))


def provenance(name: str | None = None) -> dict:
    """The index entry of a shipped policy (the default one when ``name`` is None)."""
    table = index()
    name = name or table["default"]
    if name not in table["policies"]:
        raise CheckpointError(f"checkpoint: pretrained:{name} is not a shipped policy; "
                              f"choose one of {', '.join('pretrained:' + n for n in names())}")
    return {"name": name, **table["policies"][name]}


def pretrained_path(spec: str) -> Path:
    """The file of ``pretrained`` (the default policy) or ``pretrained:<name>``, its sha256 checked.

    Raises:
        CheckpointError: an unknown name (the message lists the shipped ones), a missing file or a file
            whose sha256 differs from the index.
    """
    _, _, name = spec.partition(":")
    entry = provenance(name or None)
    path = _directory() / entry["file"]
    if not path.is_file():
        raise CheckpointError(f"{path}: shipped policy {entry['name']!r} is missing from the installation")
    digest = _sha256(path)
    if digest != entry["sha256"]:
        raise CheckpointError(f"{path}: sha256 {digest[:12]}… does not match the index ({entry['sha256'][:12]}…); "
                              "the file is damaged or was replaced without updating index.json")
    return path


@lru_cache(maxsize=8)
def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()
