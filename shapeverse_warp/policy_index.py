"""The index of the shipped policies (``shapeverse_warp/data/policies/index.json``): their names, read without
torch or the runner.

:mod:`shapeverse_warp.validation` checks ``checkpoint=pretrained:<name>`` and ``train.init=pretrained:<name>``
against it before anything is built; :mod:`shapeverse_warp.rl.pretrained` resolves a name to its checked file.
"""

from __future__ import annotations

import json
from functools import lru_cache
from importlib import resources
from pathlib import Path

from shapeverse_warp.errors import CheckpointError

PREFIX = "pretrained"


def directory() -> Path:
    """The folder of the shipped policies and their ``index.json``."""
    return Path(str(resources.files("shapeverse_warp") / "data" / "policies"))


@lru_cache(maxsize=1)
def index() -> dict:
    """The parsed ``index.json``: ``{"default": name, "policies": {name: provenance}}``."""
    path = directory() / "index.json"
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


def is_known(spec: str) -> bool:
    """True when ``pretrained`` / ``pretrained:<name>`` names a policy of the index (the default for ``pretrained``)."""
    return (spec.partition(":")[2] or index()["default"]) in names()


def choices() -> str:
    """The shipped policies as they are written on the command line, comma separated."""
    return ", ".join(PREFIX + ":" + name for name in names())
