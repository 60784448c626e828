"""`make bench`: every benchmark, each printing its own table of ratios against baselines."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
BENCHES = [
    ["accuracy.py", "--runs", "60"],
    ["mismatch.py"],
    ["clutch_accuracy.py"],
    ["bench_ingest.py"],
    ["bench_decode.py"],
    ["bench_layouts.py"],
    ["bench_dask.py", "--recordings", "200", "--runs", "3"],
    ["bench_scale.py", "--hours", "2", "--memory-curve", "0.5,2,8", "--huge-hours", "24"],
    ["bench_report.py", "--startups", "480", "--runs", "3"],
    # 24 h unless AMTLOG_BENCH_MEMORY_HOURS says less (bench_scale builds the 24 h file)
    ["bench_memory.py"],
]


def main() -> int:
    rc = 0
    for args in BENCHES:
        script = HERE / args[0]
        if not script.exists():
            continue
        print(f"\n=== {' '.join(args)} ===", flush=True)
        rc |= subprocess.call([sys.executable, str(script), *args[1:]])
    return rc


if __name__ == "__main__":
    raise SystemExit(main())
