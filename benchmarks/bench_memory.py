"""Benchmark: peak memory of every command on a long recording, each under a memory cap
(issue 13, item 3).

Uses bench_scale's recording (20 simulated start-ups tiled, 100 Hz, JSON MCAP, zstd; built
once and cached in ``$TMPDIR/amtlog-bench/scale/``) of ``--hours`` hours (default 24, or
``$AMTLOG_BENCH_MEMORY_HOURS``: ``make bench`` may want less), and runs each command as a
whole process in a cgroup-v1 memory group of ``--cap-mib`` (default 384; swap included;
benchmarks/memcap.py, which falls back to RLIMIT_AS where no cgroup can be made):

- ``amtlog estimate REC --json`` (reads in blocks);
- ``amtlog info REC --json`` (reads in blocks: rates and gaps from streaming statistics);
- ``amtlog fit-clutch REC --bed BED`` (reads the recording whole: not yet bounded);
- ``amtlog report`` on the estimate's result of the recording (``--format html``).

For each: exit code (137: killed at the cap), wall time, the process's peak RSS and the
cgroup's peak (children and page cache included).  The report's own benchmark on 480
start-ups is bench_report.py.

Run:  .venv/bin/python benchmarks/bench_memory.py [--hours 24] [--cap-mib 384]
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
BIN = Path(sys.executable).parent
AMTLOG = str(BIN / "amtlog")
PY = sys.executable

from bench_scale import build  # noqa: E402
from memcap import run_capped  # noqa: E402

GROUP = "amtlog-bench-memory"


def main() -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    default_h = float(os.environ.get("AMTLOG_BENCH_MEMORY_HOURS", "24"))
    ap.add_argument("--hours", type=float, default=default_h)
    ap.add_argument("--cap-mib", type=int, default=384)
    a = ap.parse_args()
    subprocess.run([PY, "-m", "compileall", "-q", str(HERE.parent / "amtlog")], check=True)
    folder = Path(os.environ.get("TMPDIR", tempfile.gettempdir())) / "amtlog-bench" / "scale"
    p = build(folder, a.hours)
    rec, bed = str(p["mcap"]), str(p["bed"])
    res = folder / f"estimate_{a.hours:g}h.json"
    page = folder / f"report_{a.hours:g}h.html"
    cases = [
        ("estimate --json", [AMTLOG, "estimate", rec, "--bed", bed, "--json"], res),
        ("info --json", [AMTLOG, "info", rec, "--json"], None),
        ("fit-clutch", [AMTLOG, "fit-clutch", rec, "--bed", bed, "--json"], None),
        ("report --format html", [AMTLOG, "report", str(res), "--format", "html", "--out",
                                  str(page)], None),
    ]  # fmt: skip
    print(
        f"\nmachine: {platform.machine()}, {os.cpu_count()} cores, Python "
        f"{platform.python_version()}, load average {os.getloadavg()[0]:.1f}; recording "
        f"{a.hours:g} h ({p['mcap'].stat().st_size / 2**20:.0f} MiB JSON MCAP on disk); "
        f"each command under {a.cap_mib} MiB"
    )
    print(f"{'command':22} {'exit':>5} {'wall s':>8} {'peak MiB':>9} {'cgroup MiB':>11}  verdict")
    worst = 0
    for name, cmd, out in cases:
        r = run_capped(cmd, a.cap_mib, GROUP, out)
        cg = math.nan if r.group_peak_mib is None else r.group_peak_mib
        killed = r.exit_code in (137, -9)
        ok = not killed and r.peak_mib <= a.cap_mib
        worst |= not ok
        note = "" if r.how == "cgroup" else f" ({r.how})"
        print(
            f"{name:22} {r.exit_code:>5} {r.wall_s:8.1f} {r.peak_mib:9.0f} {cg:11.0f}  "
            f"{'met' if ok else 'NOT met (killed at the cap)' if killed else 'NOT met'}{note}"
        )
    print(
        "exit codes other than 0 and 137: the command's own answer (fit-clutch: 5 when the "
        "recording holds no kiss-point test nor clutch_torque, as the simulated one)"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
