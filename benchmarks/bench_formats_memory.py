"""Benchmark: peak memory of ``estimate`` and ``info`` on the formats read whole (Parquet,
MDF4), against the JSON MCAP read in blocks, at several recording lengths (issue 12, item 9).

The recording is bench_scale's (20 simulated start-ups tiled, 100 Hz); Parquet is written by
polars and MDF4 by asammdf as tests/writers.py writes them (a channel group per topic), and
cached in ``$TMPDIR/amtlog-bench/formats/``.  Each command is one whole process, its peak
RSS taken by GNU time.  Memory of a format read whole grows with the recording; the table
gives the slope (MiB per recorded hour) between the shortest and the longest length.

Run:  .venv/bin/python benchmarks/bench_formats_memory.py [--hours 0.5,2,8]
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "tests"))
AMTLOG = str(Path(sys.executable).parent / "amtlog")

from bench_scale import tiled, timed  # noqa: E402


def build(folder: Path, hours: float) -> dict[str, Path]:
    import writers as W

    from amtlog.simulate import bed_toml, write_mcap

    paths = {k: folder / f"run_{hours:g}h.{k}" for k in ("mcap", "parquet", "mf4")}
    paths["bed"] = folder / "bed.toml"
    if all(p.exists() for p in paths.values()):
        return paths
    folder.mkdir(parents=True, exist_ok=True)
    cfg, sim = tiled(hours)
    print(f"building {hours:g} h ({sim.t[-1] / 3600:.2f} h)", file=sys.stderr)
    write_mcap(sim, paths["mcap"], chunk_size=1 << 20)
    W.write_parquet(sim, paths["parquet"])
    W.write_mdf(sim, paths["mf4"])
    paths["bed"].write_text(bed_toml(cfg))
    return paths


def main() -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--hours", default="0.5,2,8", help="recording lengths (h), comma-separated")
    a = ap.parse_args()
    hours = [float(h) for h in a.hours.split(",")]
    folder = Path(os.environ.get("TMPDIR", tempfile.gettempdir())) / "amtlog-bench" / "formats"
    peaks: dict[tuple[str, str], dict[float, float]] = {}
    print(f"\n{'format':8} {'command':9} " + " ".join(f"{h:>7g} h" for h in hours) + "  MiB/h")
    for h in hours:
        p = build(folder, h)
        for fmt in ("mcap", "parquet", "mf4"):
            for cmd in ("estimate", "info"):
                args = [AMTLOG, cmd, str(p[fmt]), "--json"]
                if cmd == "estimate":
                    args += ["--bed", str(p["bed"])]
                _wall, mib, _cpu = timed(args)
                peaks.setdefault((fmt, cmd), {})[h] = mib
    for (fmt, cmd), by in peaks.items():
        lo, hi = min(hours), max(hours)
        slope = (by[hi] - by[lo]) / (hi - lo) if hi > lo else float("nan")
        cells = " ".join(f"{by[h]:>9.0f}" for h in hours)
        print(f"{fmt:8} {cmd:9} {cells}  {slope:5.0f}")
    print("(peak RSS, MiB; mcap: JSON MCAP, read in blocks by both commands)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
