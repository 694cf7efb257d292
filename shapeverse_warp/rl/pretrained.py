"""Trained policies shipped with the package: ``checkpoint=pretrained`` / ``checkpoint=pretrained:<name>``.

The files live in ``shapeverse_warp/data/policies/`` with ``index.json``, which records for each policy where
it came from (commit, command, device, iterations, samples, its evaluation table) and its sha256.
A policy depends on the observation layout, action layout, PD law, physics settings and body model it
was trained with; ``tests/test_shipped_policy.py`` keeps the shipped ones walking. The index is read by
:mod:`shapeverse_warp.policy_index` (below ``validation``, which checks the names without torch); this module
adds the file and its sha256.
"""

from __future__ import annotations

import hashlib
from functools import lru_cache
from pathlib import Path

from shapeverse_warp import policy_index
from shapeverse_warp.errors import CheckpointError
from shapeverse_warp.policy_index import index, is_pretrained, names

__all__ = ["index", "is_pretrained", "names", "pretrained_path", "provenance"]


def provenance(name: str | None = None) -> dict:
    """The index entry of a shipped policy (the default one when ``name`` is None)."""
    table = index()
    name = name or table["default"]
    if name not in table["policies"]:
        raise CheckpointError(f"checkpoint: pretrained:{name} is not a shipped policy; "
                              f"choose one of {policy_index.choices()}")
    return {"name": name, **table["policies"][name]}


def pretrained_path(spec: str) -> Path:
    """The file of ``pretrained`` (the default policy) or ``pretrained:<name>``, its sha256 checked.

    Raises:
        CheckpointError: an unknown name (the message lists the shipped ones), a missing file or a file
            whose sha256 differs from the index.
    """
    _, _, name = spec.partition(":")
    entry = provenance(name or None)
    path = policy_index.directory() / entry["file"]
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
