"""Examples run in their tiny modes."""

import importlib.util
from pathlib import Path

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def _load(name):
    spec = importlib.util.spec_from_file_location(name, EXAMPLES / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_example_population_tiny(device, tmp_path):
    module = _load("example_population")
    usd = tmp_path / "population.usda"
    example = module.main(["--tiny", "--device", device, "--usd", str(usd)])
    example.test_final()
    assert usd.exists()
    heights = example.pelvis_height
    # Held: pelvis exactly on its hold height; released: it moves.
    assert abs(heights[example.hold_frames - 1] - heights[0]).max() < 1e-3
    assert abs(heights[-1] - heights[example.hold_frames - 1]).max() > 1e-3
