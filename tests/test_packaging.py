"""The wheel installs `kernels/` as `shapeverse_warp.kernels` and ships the data files (pip install .)."""

import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_wheel_contains_kernels_and_data(tmp_path):
    result = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(tmp_path), str(ROOT)],
                            capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stderr[-2000:]
    (wheel,) = tmp_path.glob("shapeverse_warp-*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    for name in ("shapeverse_warp/kernels/math.py", "shapeverse_warp/kernels/twins/math.py",
                 "shapeverse_warp/kernels/reward.py", "shapeverse_warp/body/data/shape_space_v1.npz",
                 "shapeverse_warp/motion/data/walk.npz", "shapeverse_warp/motion/data/run.npz",
                 "shapeverse_warp/motion/data/LICENSE-DeepMimic", "shapeverse_warp/motion/data/walk_mocap.bvh",
                 "shapeverse_warp/motion/data/LICENSE-CMU", "shapeverse_warp/motion/data/PROVENANCE.json"):
        assert name in names, name
    assert not any(n.startswith("kernels/") for n in names), "kernels/ must not install as a top-level package"
    for name in ("shapeverse_warp/viewer/app.py", "shapeverse_warp/io/usd_read.py",
                 "shapeverse_warp/body/collision.py"):
        assert name in names, name


def test_editable_or_installed_package_resolves_kernels():
    import shapeverse_warp.kernels as k
    import shapeverse_warp.kernels.twins.math as rm

    assert Path(k.__file__).parent.name == "kernels"
    assert hasattr(rm, "quat_mul")
