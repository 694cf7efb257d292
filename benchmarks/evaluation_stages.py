"""Per-stage wall-clock of one ``evaluate.py`` run, and its longest silence.

Runs the evaluation, stamps every line it prints (tqdm's carriage-return updates count as lines: a bar that
moves is output) and times the stages between the evaluation's own log lines: start-up (launch to "building"),
env build, rollout, USD stage, preview.png, preview.gif, report, and exit (the last line to the process's end).
The longest silence is the longest time without a line, with the line that ended it. One JSON line (device,
CPU count, load average at launch, commit, command, stages, total, silence) is printed and appended to
``benchmarks/results/<date>-cpu.jsonl``.

    python benchmarks/evaluation_stages.py [--src DIR] [--commit SHA] [--tag NAME] [--no-save] -- \\
        +experiment=population checkpoint=pretrained:walk_shape export.random_bodies=50 ...

``--src``: the source tree to run (default: this one), e.g. an older commit's ``git archive`` for a before/after
pair on the same machine; ``--commit`` names it when it is not a git checkout.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

RESULTS = Path(__file__).resolve().parent / "results"
ROOT = Path(__file__).resolve().parents[1]

STAGES = (
    ("start-up", "evaluation: building"),
    ("env build", "evaluation: rolling out"),
    ("rollout", "evaluation: writing the USD stage"),
    ("USD stage", "drawing preview.png"),
    ("preview.png", "drawing preview.gif"),
    ("preview.gif", "evaluation: writing the biomechanics report"),
    ("report", "evaluation written"),
)
"""(stage, the first line after it): a stage runs from the previous stage's end to its own end line."""


def stamped_run(command: list[str], cwd: Path, env: dict) -> tuple[list[tuple[float, str]], float, int]:
    """Run ``command``; ([(seconds since launch, line)], total seconds, exit status)."""
    start = time.time()
    process = subprocess.Popen(command, cwd=cwd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, bufsize=0)
    lines, buffer = [], b""
    while True:
        byte = process.stdout.read(1)
        if not byte:
            break
        if byte in (b"\n", b"\r"):
            if buffer.strip():
                lines.append((time.time() - start, buffer.decode(errors="replace")))
            buffer = b""
        else:
            buffer += byte
    if buffer.strip():
        lines.append((time.time() - start, buffer.decode(errors="replace")))
    status = process.wait()
    return lines, time.time() - start, status


def stage_times(lines: list[tuple[float, str]], total: float) -> dict:
    """Seconds per stage of :data:`STAGES` (a stage whose end line never came is left out) and the exit."""
    ends = {}
    for stage, marker in STAGES:
        ends[stage] = next((t for t, line in lines if marker in line), None)
    out, previous = {}, 0.0
    for stage, _ in STAGES:
        if ends[stage] is not None:
            out[stage] = round(ends[stage] - previous, 1)
            previous = ends[stage]
    out["exit"] = round(total - (lines[-1][0] if lines else 0.0), 1)
    return out


def longest_silence(lines: list[tuple[float, str]], total: float) -> tuple[float, str]:
    """(the longest time without a line [s], the line that ended it; "<exit>" for the process's end)."""
    gaps, previous = [], 0.0
    for t, line in lines:
        gaps.append((t - previous, line[:100]))
        previous = t
    gaps.append((total - previous, "<exit>"))
    gap, line = max(gaps)
    return round(gap, 1), line


def commit_of(src: Path) -> str | None:
    try:
        return subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=src, capture_output=True, text=True,
                              check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return None


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--src", type=Path, default=ROOT, help="source tree to run evaluate.py from")
    parser.add_argument("--commit", help="the commit --src holds (default: git rev-parse in --src)")
    parser.add_argument("--tag", default="", help="a name for the row (e.g. before / after)")
    parser.add_argument("--no-save", action="store_true", help="print the row only")
    parser.add_argument("overrides", nargs="*", help="evaluate.py's overrides (after --)")
    args = parser.parse_args()
    src = args.src.resolve()
    load = os.getloadavg()
    with tempfile.TemporaryDirectory() as out:
        command = [sys.executable, "evaluate.py", *args.overrides, f"hydra.run.dir={out}"]
        env = {**os.environ, "PYTHONPATH": str(src)}
        lines, total, status = stamped_run(command, src, env)
    gap, before = longest_silence(lines, total)
    row = {
        "benchmark": "evaluation_stages",
        "tag": args.tag,
        "date": datetime.date.today().isoformat(),
        "device": "cpu",
        "cpu_count": os.cpu_count(),
        "processor": platform.processor() or platform.machine(),
        "load_average_at_launch": [round(x, 2) for x in load],
        "commit": args.commit or commit_of(src),
        "command": "python evaluate.py " + " ".join(args.overrides),
        "exit_status": status,
        "stages_s": stage_times(lines, total),
        "total_s": round(total, 1),
        "longest_silence_s": gap,
        "silence_ended_by": before,
    }
    print(json.dumps(row))
    if not args.no_save:
        RESULTS.mkdir(exist_ok=True)
        with open(RESULTS / f"{row['date']}-cpu.jsonl", "a") as f:
            f.write(json.dumps(row) + "\n")
    return status


if __name__ == "__main__":
    sys.exit(main())
