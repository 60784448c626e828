"""Benchmark: `amtlog estimate --dask local:2` against `--jobs 2` and `--jobs 1`, in one run.

Builds (once, cached in ``$TMPDIR/amtlog-bench/dask/N/``) ``--recordings`` small simulated
recordings (two start-ups each: gears 1 and 3, loads 600-1800 N*m) as JSON MCAP, with their
bed.  Then times whole processes (interpreter start, imports and, for Dask, the LocalCluster's
start included), every case once a round for ``--runs`` rounds (a stretch of load on the
shared machine falls on all cases alike), and prints the median wall time of each, the Dask
overhead against ``--jobs 2`` (target: within 15 %) as the ratio of the medians and as the
median of each round's ratio, and whether every run wrote the same estimate.json and
startups.csv.  Beside the wall time it gives the CPU time (user + system) of each run's
whole process tree, which a shared machine's load disturbs less: this process adopts the
orphans a run leaves (the fork server; Linux's child subreaper) and waits for them, so the
time of every process a run started is counted.  The cases: ``--dask local:2`` (workers forked
from a preloaded fork server, the default), the same with the workers spawned
(``AMTLOG_DASK_START=spawn``: distributed's own default, as before), ``--jobs 2`` and
``--jobs 1``.

Run:  .venv/bin/python benchmarks/bench_dask.py [--recordings 200] [--runs 3]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from results import target

BIN = Path(sys.executable).parent
AMTLOG = str(BIN / "amtlog")
DASK = "--dask local:2"
CASES: dict[str, tuple[list[str], dict[str, str]]] = {
    DASK: (["--dask", "local:2"], {}),
    "--dask local:2, spawned": (["--dask", "local:2"], {"AMTLOG_DASK_START": "spawn"}),
    "--jobs 2": (["-j", "2"], {}),
    "--jobs 1": (["-j", "1"], {}),
}
TARGET_OVERHEAD = 0.15


def build(folder: Path, n: int) -> Path:
    from amtlog.simulate import SimConfig, StartupSpec, bed_toml, simulate, write_mcap

    folder.mkdir(parents=True, exist_ok=True)
    cfg = SimConfig(startups=(StartupSpec(1, 1000.0, 1.0),))
    for k in range(n):
        p = folder / f"rec{k:04d}.mcap"
        if p.exists():
            continue
        load = 600.0 + 1200.0 * ((k * 37) % 100) / 100
        cfg = SimConfig(
            startups=(StartupSpec(1, load, 1.0), StartupSpec(3, load * 0.9, 0.8)), seed=k
        )
        write_mcap(simulate(cfg), p)
    bed = folder / "bed.toml"
    if not bed.exists():
        bed.write_text(bed_toml(cfg))
    return bed


def _out(root: Path, case: str) -> Path:
    return root / ("out-" + "".join(ch for ch in case if ch.isalnum()))


def _subreaper() -> bool:
    """Adopt the orphans of the runs (PR_SET_CHILD_SUBREAPER), to count their CPU time."""
    import ctypes

    try:
        return int(ctypes.CDLL(None, use_errno=True).prctl(36, 1, 0, 0, 0)) == 0
    except (OSError, AttributeError):
        return False


def _reap_all() -> None:
    """Wait for every child left (adopted orphans): their CPU time is then counted."""
    while True:
        try:
            os.waitpid(-1, 0)
        except ChildProcessError:
            return


def _cpu_s() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def _load() -> str:
    return " ".join(f"{x:.1f}" for x in os.getloadavg())


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--recordings", type=int, default=200)
    ap.add_argument("--runs", type=int, default=3)
    args = ap.parse_args()
    root = Path(tempfile.gettempdir()) / "amtlog-bench" / "dask" / str(args.recordings)
    data = root / "recordings"
    t0 = time.perf_counter()
    bed = build(data, args.recordings)
    print(f"{args.recordings} recordings in {data} ({time.perf_counter() - t0:.1f} s to build)")
    print(f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, {platform.machine()},"
          f" {os.cpu_count()} cores, Python {platform.python_version()},"
          f" load average {_load()}")  # fmt: skip
    whole_tree = _subreaper()
    times: dict[str, list[float]] = {c: [] for c in CASES}
    cpu: dict[str, list[float]] = {c: [] for c in CASES}
    for r in range(args.runs):
        for case, (flags, env) in CASES.items():
            cmd = [AMTLOG, "estimate", str(data), "--bed", str(bed), *flags]
            c0 = _cpu_s()
            t = time.perf_counter()
            subprocess.run(
                [*cmd, "-o", str(_out(root, case))],
                check=True,
                stdout=subprocess.DEVNULL,
                env={**os.environ, "PYTHONWARNINGS": "ignore", **env},
            )
            times[case].append(time.perf_counter() - t)
            _reap_all()
            cpu[case].append(_cpu_s() - c0)
            print(
                f"  round {r + 1}: {case:24s} {times[case][-1]:7.1f} s, CPU {cpu[case][-1]:6.1f} s",
                flush=True,
            )
    print(f"load average at the end: {_load()}")
    med = {c: statistics.median(v) for c, v in times.items()}
    mcpu = {c: statistics.median(v) for c, v in cpu.items()}
    tree = "whole process tree" if whole_tree else "without orphans: no subreaper here"
    print()
    print(f"| case ({args.recordings} recordings, median of {args.runs} rounds) | wall (s) "
          f"| recordings/s | wall / `--jobs 2` | CPU (s, {tree}) | CPU / `--jobs 2` |")  # fmt: skip
    print("| --- | ---: | ---: | ---: | ---: | ---: |")
    for c, v in med.items():
        print(f"| `{c}` | {v:.1f} | {args.recordings / v:.2f} | {v / med['--jobs 2']:.2f} "
              f"| {mcpu[c]:.1f} | {mcpu[c] / mcpu['--jobs 2']:.2f} |")  # fmt: skip
    overhead = med[DASK] / med["--jobs 2"] - 1
    paired = statistics.median(d / j for d, j in zip(times[DASK], times["--jobs 2"], strict=True))
    verdict = "within" if overhead <= TARGET_OVERHEAD else "OVER"
    print(f"\nDask overhead against --jobs 2: {overhead * 100:+.1f} % ({verdict} the 15 % target);"
          f" median of the rounds' ratios {(paired - 1) * 100:+.1f} %")  # fmt: skip
    for c, v in times.items():
        print(f"  {c}: wall " + " / ".join(f"{x:.1f}" for x in v) + " s, CPU "
              + " / ".join(f"{x:.1f}" for x in cpu[c]) + " s")  # fmt: skip
    outs = [_out(root, c) for c in CASES]
    docs = [json.loads((o / "estimate.json").read_text()) for o in outs]
    csvs = [(o / "startups.csv").read_text() for o in outs]
    same = all(d == docs[0] for d in docs) and all(c == csvs[0] for c in csvs)
    n_startups = sum(len(r["startups"]) for r in docs[0]["recordings"])
    print(f"same estimate.json and startups.csv in all runs: {same} ({n_startups} start-ups)")
    note = f"{args.recordings} recordings, median of {args.runs}"
    target("--dask local:2 within 15 % of --jobs 2", f"{overhead * 100:+.1f} %",
           overhead <= TARGET_OVERHEAD, issue=12, note=note)  # fmt: skip
    target("the same results in every run", str(same), same, issue=12, note=note)
    return 0 if same else 1


if __name__ == "__main__":
    raise SystemExit(main())
