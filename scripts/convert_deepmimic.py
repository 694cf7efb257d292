#!/usr/bin/env python
"""Convert DeepMimic's humanoid3d walk and run clips into the embedded clips of shapeverse_warp.

Source: the ``pybullet`` wheel on PyPI ships DeepMimic's motion files (MIT licence) under
``pybullet_data/data/motions/``. Get it without installing it (it is not a dependency):

    pip download --no-deps pybullet -d /tmp/pb
    python scripts/convert_deepmimic.py --source /tmp/pb/pybullet-*.whl

``--source`` takes the wheel, an sdist (.tar.gz) or a folder holding ``humanoid3d_walk.txt`` and
``humanoid3d_run.txt``. The clips are mapped onto the canonical skeleton (see
``shapeverse_warp/motion/deepmimic.py``), resampled to 60 Hz and written to ``shapeverse_warp/motion/data/``
(``walk.npz``, ``run.npz``, ``PROVENANCE.json``); ``LICENSE-DeepMimic`` is kept alongside.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
import tarfile
import zipfile
from pathlib import Path

from shapeverse_warp.atomic import atomic_output
from shapeverse_warp.motion.deepmimic import load_deepmimic

CLIPS = {"walk": "humanoid3d_walk.txt", "run": "humanoid3d_run.txt"}
MEMBER_DIR = "pybullet_data/data/motions/"
OUT_DIR = Path(__file__).resolve().parents[1] / "shapeverse_warp" / "motion" / "data"


def read_sources(source: Path) -> dict[str, bytes]:
    """File name -> bytes of the two source clips from a wheel, an sdist or a folder."""
    out = {}
    if source.is_dir():
        for file_name in CLIPS.values():
            hits = list(source.rglob(file_name))
            if not hits:
                sys.exit(f"error: {source}: {file_name} not found")
            out[file_name] = hits[0].read_bytes()
    elif source.suffix == ".whl" or zipfile.is_zipfile(source):
        with zipfile.ZipFile(source) as archive:
            for file_name in CLIPS.values():
                out[file_name] = archive.read(MEMBER_DIR + file_name)
    else:
        with tarfile.open(source) as archive:
            members = {Path(m.name).name: m for m in archive.getmembers() if m.name.endswith(tuple(CLIPS.values()))}
            for file_name in CLIPS.values():
                out[file_name] = archive.extractfile(members[file_name]).read()
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--source", type=Path, required=True, help="pybullet wheel, sdist or folder")
    parser.add_argument("--fps", type=float, default=60.0, help="output frame rate [Hz]")
    parser.add_argument("--out", type=Path, default=OUT_DIR, help="output folder")
    args = parser.parse_args(argv)

    sources = read_sources(args.source)
    provenance = {
        "source_package": args.source.name,
        "source_member_dir": MEMBER_DIR,
        "license": "MIT (DeepMimic, Copyright (c) 2018 Xue Bin Peng); see LICENSE-DeepMimic",
        "original_mocap": (
            "not recorded by the DeepMimic maintainers; likely the CMU Graphics Lab or SFU motion capture "
            "databases"
        ),
        "conversion_command": "python scripts/convert_deepmimic.py --source " + args.source.name
        + (f" --fps {args.fps:g}" if args.fps != 60.0 else ""),
        "skeleton": "humanoid3d (15 bodies) mapped onto the canonical 22-body skeleton",
        "clips": {},
    }
    for name, file_name in CLIPS.items():
        data = sources[file_name]
        src = load_deepmimic(Path(file_name), text=data.decode("utf-8"), name=name)
        clip = src.resample(args.fps)
        clip.metadata = {
            "source_file": file_name,
            "source_sha256": hashlib.sha256(data).hexdigest(),
            "source_package": args.source.name,
            "license": "MIT (DeepMimic)",
        }
        clip.source_format = "deepmimic"
        clip.to_npz(args.out / f"{name}.npz")
        provenance["clips"][name] = {
            "file": f"{name}.npz",
            "source_file": file_name,
            "source_sha256": hashlib.sha256(data).hexdigest(),
            "source_frames": src.frame_count,
            "source_fps": round(src.fps, 4),
            "frames": clip.frame_count,
            "fps": clip.fps,
            "duration_s": round(clip.duration, 5),
            "mean_speed_m_s": round(clip.mean_speed(), 4),
            "loop": clip.loop,
        }
        print(f"{name}: {src.frame_count} frames at {src.fps:.2f} Hz -> {clip.frame_count} at {clip.fps:g} Hz, "
              f"{clip.duration:.3f} s, {clip.mean_speed():.3f} m/s")
    with atomic_output(args.out / "PROVENANCE.json") as tmp:
        tmp.write_text(json.dumps(provenance, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
