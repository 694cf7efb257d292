"""A short table of benchmark JSON lines (stdin): one row per record, the keys that tell variants apart.

    grep -h '^{' out/*.txt | python benchmarks/summarize.py
"""

from __future__ import annotations

import json
import sys

COLUMNS = (
    ("benchmark", 22), ("commit", 8), ("variant", 18), ("envs", 6), ("env_steps_per_s", 11),
    ("raw_env_steps_per_s", 11), ("ratio", 6), ("samples_per_s", 10), ("collect_s_median", 8),
    ("learn_s_median", 8), ("contacts_per_world", 6), ("constraint_rows_per_world_max", 5), ("sane", 5),
)


def _cell(value, width: int) -> str:
    if value is None:
        return "-".rjust(width)
    if isinstance(value, float):
        value = f"{value:,.0f}" if abs(value) >= 100 else f"{value:.3g}"
    return str(value)[:width].rjust(width)


def main() -> int:
    print(" ".join(name[:width].rjust(width) for name, width in COLUMNS))
    for line in sys.stdin:
        line = line.strip()
        if not line.startswith("{"):
            continue
        try:
            record = json.loads(line)
        except json.JSONDecodeError:
            continue
        print(" ".join(_cell(record.get(name), width) for name, width in COLUMNS))
        if "error" in record:
            print("   error:", record["error"][:200])
        if "kernel_share" in record:
            print("   kernel share:", record["kernel_share"], f"({record.get('kernel_ms_per_step')} ms/step)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
