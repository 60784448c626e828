"""Benchmark: peak memory of every command on a long recording, each under a memory cap
(issue 13, item 3).

Uses bench_scale's recording (20 simulated start-ups tiled, 100 Hz, JSON MCAP, zstd; built
once and cached in ``$TMPDIR/amtlog-bench/scale/``) of ``--hours`` hours (default 24, or
``$AMTLOG_BENCH_MEMORY_HOURS``: ``make bench`` may want less), and runs each command as a
whole process in a cgroup-v1 memory group of ``--cap-mib`` (default 384; swap included;
benchmarks/memcap.py, which falls back to RLIMIT_AS where no cgroup can be made):

- ``amtlog estimate REC --out DIR`` (reads in blocks; writes every observation's history and
  estimates.mcap in bounded memory too; ``estimate --json`` alone is bench_scale's
  ``--huge-hours`` case);
- ``amtlog info REC --json`` (reads in blocks: rates and gaps from streaming statistics);
- ``amtlog fit-clutch REC --bed BED`` (reads in blocks: amtlog/clutch/blocks.py), on REC
  (no kiss-point test nor clutch_torque: exit 7 once read) and on a recording of the same
  length with a kiss-point test and the clutch_torque channel in every tile of 20 start-ups
  (``fit-clutch`` then fits 20 start-ups' slipping samples a tile; cached beside REC);
- ``amtlog report`` on that results folder (``--format html``: the summary figures and those
  of the flagged start-ups);
- ``amtlog estimate --out`` on bench_report's recording of ``--startups`` start-ups (default
  480, 1.72 h; its observation histories are streamed into the result files).

For each: exit code (137: killed at the cap), wall time, the process's peak RSS and the
cgroup's peak (children and page cache included); a command meets the target when it ran to
its end under the cap and its own peak RSS is at most the cap (the cgroup's peak counts the
page cache, which the kernel takes back before it kills anything).  The report's own
benchmark on 480 start-ups is bench_report.py.

Run:  .venv/bin/python benchmarks/bench_memory.py [--hours 24] [--cap-mib 384] [--only fit,info]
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

from bench_report import build as build_startups  # noqa: E402
from bench_scale import build  # noqa: E402
from memcap import run_capped, unique_group  # noqa: E402
from results import target  # noqa: E402

GROUP = unique_group("amtlog-bench-memory")  # two runs at once must not share a cap


def build_clutch(folder: Path, hours: float) -> tuple[Path, Path]:
    """(recording, bed) of bench_scale's start-ups with a kiss-point test and clutch_torque
    in every tile, worn 0.3 mm, tiled to ``hours``."""
    from amtlog.config import ClutchCurve
    from amtlog.simulate import SimConfig, bed_toml, simulate, startup_plan, tile, write_mcap

    rec, bed = folder / f"clutch_{hours:g}h.mcap", folder / "clutch_bed.toml"
    if rec.exists() and bed.exists():
        return rec, bed
    cfg = SimConfig(
        startups=startup_plan(
            20, [1, 2, 3, 4, 1], [500.0, 900.0, 1285.2, 1600.0, 2000.0, 1100.0], [0.5, 1.0, 1.5]
        ),
        clutch=ClutchCurve(wear_offset_mm=0.3),
        kiss_tests=1,
        clutch_torque=True,
        seed=7,
    )
    base = simulate(cfg)
    copies = max(1, math.ceil(hours * 3600.0 / (base.t[-1] + cfg.sample_dt_s)))
    sim = tile(base, copies)
    print(f"building clutch {hours:g} h: {len(sim.truth['startups'])} start-ups", file=sys.stderr)
    folder.mkdir(parents=True, exist_ok=True)
    tmp = rec.with_suffix(".tmp")
    write_mcap(sim, tmp, chunk_size=1 << 20)
    tmp.rename(rec)
    bed.write_text(bed_toml(cfg, extra="max_wear_offset_mm = 1.0\n"))
    return rec, bed


def main() -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    default_h = float(os.environ.get("AMTLOG_BENCH_MEMORY_HOURS", "24"))
    ap.add_argument("--hours", type=float, default=default_h)
    ap.add_argument("--cap-mib", type=int, default=384)
    ap.add_argument("--startups", type=int, default=480, help="for estimate --out")
    ap.add_argument("--only", default="", help="run the commands whose names hold one of these "
                    "comma-separated words (report needs estimate --out's result)")  # fmt: skip
    a = ap.parse_args()
    subprocess.run([PY, "-m", "compileall", "-q", str(HERE.parent / "amtlog")], check=True)
    folder = Path(os.environ.get("TMPDIR", tempfile.gettempdir())) / "amtlog-bench" / "scale"
    p = build(folder, a.hours)
    rec, bed = str(p["mcap"]), str(p["bed"])
    res = folder / f"memory-results-{a.hours:g}h"
    page = folder / f"report_{a.hours:g}h.html"
    many, many_bed = build_startups(folder.parent / "report", a.startups)
    worn, worn_bed = build_clutch(folder, a.hours)
    many_out = folder.parent / "report" / "memory-results"
    cases = [
        ("estimate --out", [AMTLOG, "estimate", rec, "--bed", bed, "--out", str(res)], None),
        ("info --json", [AMTLOG, "info", rec, "--json"], None),
        ("fit-clutch", [AMTLOG, "fit-clutch", rec, "--bed", bed, "--json"], None),
        ("fit-clutch (clutch)", [AMTLOG, "fit-clutch", str(worn), "--bed", str(worn_bed),
                                 "--json"], None),
        ("report --format html", [AMTLOG, "report", str(res), "--format", "html", "--out",
                                  str(page)], None),
        (f"estimate --out ({a.startups})", [AMTLOG, "estimate", str(many), "--bed",
                                            str(many_bed), "--out", str(many_out)], None),
    ]  # fmt: skip
    print(
        f"\nmachine: {platform.machine()}, {os.cpu_count()} cores, Python "
        f"{platform.python_version()}, load average {os.getloadavg()[0]:.1f}; recording "
        f"{a.hours:g} h ({p['mcap'].stat().st_size / 2**20:.0f} MiB JSON MCAP on disk); "
        f"each command under {a.cap_mib} MiB"
    )
    print(f"{'command':22} {'exit':>5} {'wall s':>8} {'peak MiB':>9} {'cgroup MiB':>11}  verdict")
    words = [w for w in a.only.split(",") if w]
    worst = 0
    for name, cmd, out in cases:
        if words and not any(w in name for w in words):
            continue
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
        length = f"{a.startups} start-ups" if name.endswith(f"({a.startups})") else f"{a.hours:g} h"
        target(f"{name} under {a.cap_mib} MiB ({length})",
               f"exit {r.exit_code}, peak {r.peak_mib:.0f} MiB, {r.wall_s:.0f} s", ok,
               note=f"{r.how}; cgroup peak {cg:.0f} MiB with the page cache")  # fmt: skip
    print(
        "exit codes other than 0 and 137: the command's own answer (fit-clutch: 7 when the "
        "recording holds no kiss-point test nor clutch_torque, as the simulated one)"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
