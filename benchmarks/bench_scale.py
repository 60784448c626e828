"""Benchmark: amtlog estimate on a long recording, against baselines timed in the same run.

Builds (once, cached in ``$TMPDIR/amtlog-bench/scale/``) a recording of ``--hours`` hours at
100 Hz by tiling a simulated set of 20 start-ups (gears 1-4, loads 500-2000 N*m, ramps
0.5-1.5 mm/s): as multi-rate JSON MCAP (zstd; speeds, clutch, gear topics) and as CSV.
Then times whole processes (interpreter start and imports included), the median of ``--runs``
taken in rounds (every case once a round, so a stretch of load on the shared machine falls on
all cases alike), with peak memory (max RSS).  amtlog's bytecode is compiled first, as an
installed package has it.  The cases:

- ``mcap bare``     the mcap package's reader iterating every message without decoding;
- ``json.loads``    a first script: iterate and json.loads each message into lists (1 run);
- ``polars csv``    a process that only runs polars.read_csv on the CSV;
- ``amtlog ...``    estimate (MCAP, CSV; and with ``--out``, which adds every observation's
                    history and every trace) end to end, info, and ``--help``;
- ``numpy fit``     estimate of the CSV with AMTLOG_PURE_PYTHON=1: the joint fit in numpy, as
                    where amtlog/_jointfit.c was not built.

It prints ratios against the baselines, checks that every start-up was found and estimated
within the accuracy targets, and the peak-memory curve over recording length
(``--memory-curve``, MCAP and CSV).  ``--huge-hours H`` also estimates an H-hour recording in a
memory cgroup of ``--cap-mib`` (cgroup v1; skipped where none can be made), and runs
``amtlog info`` (which reads in blocks too, since issue 13) in the same cgroup: a recording
several times larger than the memory it is given.

Run:  .venv/bin/python benchmarks/bench_scale.py [--hours 2] [--runs 3] [--memory-curve 0.5,2,8]
        [--huge-hours 24 --cap-mib 768]
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import platform
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
BIN = Path(sys.executable).parent
AMTLOG = str(BIN / "amtlog")
PY = sys.executable

# the same baselines as the ingest benchmark (this folder is on sys.path when run as a script)
from bench_ingest import BARE, NAIVE  # noqa: E402
from results import target  # noqa: E402

READ_CSV = """
import sys
import polars as pl
print(pl.read_csv(sys.argv[1]).height)
"""

# amtlog's reading of a CSV alone: the blocks and the start-ups' windows, no estimate
READ_AMTLOG = """
import sys
from amtlog.config import load_bed
from amtlog.io.ingest import iter_blocks
from amtlog.windows import startup_windows
bed = load_bed(sys.argv[2])
print(sum(1 for _ in startup_windows(iter_blocks(sys.argv[1], bed), bed, sys.argv[1])))
"""


def tiled(hours: float, copies: int | None = None) -> tuple[Any, Any]:
    """(config, simulation) of the benchmark's recording: 20 simulated start-ups (gears 1-4,
    loads 500-2000 N*m, ramps 0.5-1.5 mm/s) tiled to at least ``hours`` hours (or ``copies``
    times)."""
    from amtlog.simulate import SimConfig, simulate, startup_plan, tile

    cfg = SimConfig(
        startups=startup_plan(
            20,
            [1, 2, 3, 4, 1],
            [500.0, 900.0, 1285.2, 1600.0, 2000.0, 1100.0],
            [0.5, 1.0, 1.5, 0.8],
        ),
        seed=7,
    )
    base = simulate(cfg)
    if copies is None:
        copies = max(1, math.ceil(hours * 3600.0 / (base.t[-1] + cfg.sample_dt_s)))
    return cfg, tile(base, copies)


def build(folder: Path, hours: float) -> dict[str, Path]:
    from amtlog.simulate import bed_toml, write_csv, write_mcap, write_truth

    tag = f"{hours:g}h"
    paths = {k: folder / f"run_{tag}.{k}" for k in ("mcap", "csv")}
    paths["truth"] = folder / f"run_{tag}.truth.json"
    paths["bed"] = folder / "bed.toml"
    if all(p.exists() for p in paths.values()):
        return paths
    folder.mkdir(parents=True, exist_ok=True)
    cfg, sim = tiled(hours)
    print(
        f"building {tag}: {len(sim.truth['startups'])} start-ups, {sim.t[-1] / 3600:.2f} h",
        file=sys.stderr,
    )
    write_mcap(sim, paths["mcap"], chunk_size=1 << 20)
    write_csv(sim, paths["csv"])
    write_truth(sim, paths["truth"])
    paths["bed"].write_text(bed_toml(cfg))
    return paths


def topics_toml() -> str:
    """[channels] tables naming the topic of every channel the simulator writes."""
    from amtlog import simulate, units

    out = []
    for ch in units.CHANNELS:
        topic = next((t for t, fields in simulate._SCHEMAS.items() if ch.name in fields), None)
        if topic is not None:
            out.append(f'\n[channels.{ch.name}]\ntopic = "{topic}"\nfield = "{ch.name}"\n')
    return "".join(out)


def timed(
    cmd: list[str], stdout: Path | None = None, prefix: tuple[str, ...] = ()
) -> tuple[float, float, float]:
    """(wall seconds, peak RSS MiB, CPU seconds) of one whole process, via GNU time."""
    wall, mib, _, cpu = _gnu_time(cmd, stdout, prefix)
    return wall, mib, cpu


def _gnu_time(
    cmd: list[str], stdout: Path | None = None, prefix: tuple[str, ...] = ()
) -> tuple[float, float, int, float]:
    """(wall s, peak RSS MiB, exit code, CPU s: user + system, every thread) of
    ``prefix + [/usr/bin/time ...] + cmd``."""
    with tempfile.NamedTemporaryFile("r", suffix=".time") as tf:
        out = stdout.open("w") if stdout else subprocess.DEVNULL
        try:
            proc = subprocess.run(
                [*prefix, "/usr/bin/time", "-o", tf.name, "-f", "%e %M %U %S", *cmd],
                stdout=out,
                stderr=subprocess.DEVNULL,
                check=False,
            )
        finally:
            if stdout:
                out.close()  # type: ignore[union-attr]
        text = Path(tf.name).read_text().split()
    if len(text) >= 4:
        wall, kb, cpu = float(text[-4]), float(text[-3]), float(text[-2]) + float(text[-1])
    else:
        wall = kb = cpu = math.nan
    return wall, kb / 1024.0, proc.returncode, cpu


def check_accuracy(estimate_json: Path, truth_json: Path) -> dict[str, Any]:
    doc = json.loads(estimate_json.read_text())
    truth = json.loads(truth_json.read_text())["startups"]
    found = doc["recordings"][0]["startups"]
    ok = [s for s in found if s["status"] == "ok"]
    errs_j, errs_t = [], []
    for s, tr in zip(found, truth, strict=False):
        if s["status"] == "ok":
            errs_j.append(abs(s["inertia_kgm2"] / tr["inertia_kgm2"] - 1) * 100)
            errs_t.append(abs(s["load_torque_nm"] / tr["load_torque_nm"] - 1) * 100)
    return {
        "truth": len(truth),
        "found": len(found),
        "ok": len(ok),
        "inertia_max_pct": max(errs_j) if errs_j else float("nan"),
        "inertia_median_pct": statistics.median(errs_j) if errs_j else float("nan"),
        "load_max_pct": max(errs_t) if errs_t else float("nan"),
    }


# cgroup v1 memory controller; a group of this run's own (two runs at once must not share a cap)
CGROUP = Path(f"/sys/fs/cgroup/memory/amtlog-bench-scale-{os.getpid()}")


def capped(
    cmd: list[str], cap_mib: int, stdout: Path | None = None, group: Path = CGROUP
) -> tuple[float, float, int, float] | None:
    """(wall s, peak MiB, exit code, CPU s) of ``cmd`` in a memory cgroup (``group``, one per
    benchmark: they may run at once) limited to ``cap_mib`` (swap included), or None where no
    such cgroup can be made here.  (An address-space cap, ``ulimit -v``, does not do: polars'
    allocator reserves far more than it uses.)"""
    try:
        group.mkdir(exist_ok=True)
        for name in ("memory.limit_in_bytes", "memory.memsw.limit_in_bytes"):
            if (group / name).exists():
                (group / name).write_text(str(cap_mib * 2**20))
    except OSError:
        return None
    shell = f'echo $$ > {group / "cgroup.procs"}; exec "$@"'
    got = _gnu_time(cmd, stdout, ("bash", "-c", shell, "bash"))
    with contextlib.suppress(OSError):
        group.rmdir()  # this run's own group, empty once the command ended
    return got


def main() -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--hours", type=float, default=2.0)
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--memory-curve", default="0.5,2", help="hours, comma-separated ('' to skip)")
    ap.add_argument("--skip-naive", action="store_true", help="skip the slow json.loads baseline")
    ap.add_argument(
        "--huge-hours",
        type=float,
        default=0.0,
        help="also estimate a recording this long in a memory cgroup of --cap-mib (0: skip)",
    )
    ap.add_argument("--cap-mib", type=int, default=384)
    a = ap.parse_args()
    # amtlog timed as installed: its bytecode compiled (pip compiles an installed package; an
    # editable install is compiled on first import, unless PYTHONDONTWRITEBYTECODE is set)
    subprocess.run([PY, "-m", "compileall", "-q", str(HERE.parent / "amtlog")], check=True)
    probe = "from amtlog.estimate import BACKEND; print(BACKEND)"
    fit_impl = subprocess.run([PY, "-c", probe], capture_output=True, text=True).stdout.strip()
    folder = Path(os.environ.get("TMPDIR", tempfile.gettempdir())) / "amtlog-bench" / "scale"
    p = build(folder, a.hours)
    mcap, csv, bed = str(p["mcap"]), str(p["csv"]), str(p["bed"])
    bed_topics = folder / "bed_topics.toml"
    bed_topics.write_text(p["bed"].read_text() + topics_toml())
    out_json = folder / "estimate_out.json"
    pure = ("env", "AMTLOG_PURE_PYTHON=1")
    est = [AMTLOG, "estimate"]
    with tempfile.TemporaryDirectory() as out_dir:
        # (name, command, stdout, prefix, runs)
        cases: list[tuple[str, list[str], Path | None, tuple[str, ...], int]] = [
            ("mcap bare iteration", [PY, "-c", BARE, mcap], None, (), a.runs),
            ("polars.read_csv", [PY, "-c", READ_CSV, csv], None, (), a.runs),
            ("amtlog estimate (MCAP)", [*est, mcap, "--bed", bed, "--json"], out_json, (), a.runs),
            (
                "amtlog estimate (CSV)",
                [*est, csv, "--bed", bed, "--json"],
                folder / "estimate_csv.json",
                (),
                a.runs,
            ),
            ("amtlog read (CSV, no estimate)³", [PY, "-c", READ_AMTLOG, csv, bed], None, (),
             a.runs),
            ("amtlog estimate (CSV, numpy fit)²", [*est, csv, "--bed", bed, "--json"], None, pure,
             a.runs),
            ("amtlog estimate (MCAP, topics)¹", [*est, mcap, "--bed", str(bed_topics), "--json"],
             None, (), a.runs),
            ("amtlog estimate --out (MCAP)", [*est, mcap, "--bed", bed, "--out", out_dir], None,
             (), a.runs),
            ("amtlog info (MCAP)", [AMTLOG, "info", mcap, "--json"], None, (), a.runs),
            ("amtlog --help", [AMTLOG, "--help"], None, (), max(a.runs, 5)),
        ]  # fmt: skip
        if not a.skip_naive:
            cases.insert(1, ("json.loads per message", [PY, "-c", NAIVE, mcap], None, (), 1))
        # in rounds, every case once per round: a stretch of load on the shared machine then
        # falls on all of them alike, not on one case's runs (and its ratio)
        got: dict[str, list[tuple[float, float, float]]] = {c[0]: [] for c in cases}
        for r in range(max(c[4] for c in cases)):
            for name, cmd, stdout, prefix, runs in cases:
                if r < runs:
                    got[name].append(timed(cmd, stdout, prefix))
    rows = [
        (
            name,
            statistics.median(w for w, _, _ in res),
            max(m for _, m, _ in res),
            statistics.median(c for _, _, c in res),
        )
        for name, res in got.items()
    ]
    est_mcap = next(r[1:3] for r in rows if r[0] == "amtlog estimate (MCAP)")
    est_csv = next(r[1:3] for r in rows if r[0] == "amtlog estimate (CSV)")
    acc = check_accuracy(out_json, p["truth"])
    acc_csv = check_accuracy(folder / "estimate_csv.json", p["truth"])
    base_mcap = next(r[1] for r in rows if r[0] == "mcap bare iteration")
    base_mcap_cpu = next(r[3] for r in rows if r[0] == "mcap bare iteration")
    base_csv = next(r[1] for r in rows if r[0] == "polars.read_csv")
    read_csv_amtlog = next(r[1] for r in rows if r[0].startswith("amtlog read (CSV"))
    size_mb = p["mcap"].stat().st_size / 2**20
    print(
        f"\nmachine: {platform.machine()}, {os.cpu_count()} cores, "
        f"Python {platform.python_version()}, "
        f"load average {os.getloadavg()[0]:.1f}; recording {a.hours:g} h, "
        f"MCAP {size_mb:.0f} MiB, "
        f"CSV {p['csv'].stat().st_size / 2**20:.0f} MiB; median of {a.runs}, in rounds; "
        f"joint fit in {fit_impl}, bytecode compiled"
    )
    print(
        f"{'case':34} {'wall s':>8} {'peak MiB':>9} {'/ mcap bare':>12} {'/ read_csv':>11}"
        f" {'cpu s':>7} {'cpu / bare':>10}"
    )
    for name, wall, mem, cpu in rows:
        print(
            f"{name:34} {wall:8.2f} {mem:9.0f} {wall / base_mcap:12.3f} {wall / base_csv:11.2f}"
            f" {cpu:7.2f} {cpu / base_mcap_cpu:10.3f}"
        )
    print("cpu s: user + system seconds, every thread (less moved by the machine's other load)")
    print("¹ the same, with a bed file that names each channel's topic: nothing to search for")
    print("² AMTLOG_PURE_PYTHON=1: the joint fit in numpy (what runs where the C one is not built)")
    print("³ the CSV read in blocks and cut into start-up windows, as estimate does, no estimate")
    print(
        f"\ntargets: estimate(MCAP) <= 0.3 x mcap bare (got {est_mcap[0] / base_mcap:.3f}); "
        f"estimate(CSV) <= 2 x read_csv (got {est_csv[0] / base_csv:.2f}; reading alone "
        f"{read_csv_amtlog / base_csv:.2f}); "
        f"peak < 1024 MiB (got {max(est_mcap[1], est_csv[1]):.0f})"
    )
    for label, acc_d in (("MCAP", acc), ("CSV", acc_csv)):
        print(
            f"accuracy {label}: {acc_d['found']}/{acc_d['truth']} start-ups found, "
            f"{acc_d['ok']} ok; inertia error median {acc_d['inertia_median_pct']:.2f} %, "
            f"max {acc_d['inertia_max_pct']:.2f} %; load torque max {acc_d['load_max_pct']:.2f} %"
        )
    note = f"{a.hours:g} h, median of {a.runs}"
    numpy_fit = next(r[1] for r in rows if r[0].startswith("amtlog estimate (CSV, numpy"))
    est_mcap_cpu = next(r[3] for r in rows if r[0] == "amtlog estimate (MCAP)")
    target(
        "estimate (MCAP) / mcap bare iteration <= 0.3",
        f"{est_mcap[0] / base_mcap:.3f}",
        est_mcap[0] / base_mcap <= 0.3,
        note=f"{note}; in CPU seconds {est_mcap_cpu / base_mcap_cpu:.3f}",
    )
    target(
        "estimate (CSV) / polars.read_csv <= 2",
        f"{est_csv[0] / base_csv:.2f}",
        est_csv[0] / base_csv <= 2.0,
        note=f"{note}; reading alone {read_csv_amtlog / base_csv:.2f}",
    )
    target(
        "estimate (CSV), numpy fit / C fit",
        f"{numpy_fit / est_csv[0]:.2f}",
        None,
        note="for reference: the halving of the numpy fallback has no baseline here",
    )
    target(
        "estimate peak < 1024 MiB",
        f"{max(est_mcap[1], est_csv[1]):.0f} MiB",
        max(est_mcap[1], est_csv[1]) < 1024,
        note=note,
    )
    for label, acc_d in (("MCAP", acc), ("CSV", acc_csv)):
        good = acc_d["found"] == acc_d["truth"] == acc_d["ok"]
        worst = max(acc_d["inertia_max_pct"], acc_d["load_max_pct"])
        target(
            f"accuracy ({label}): every start-up ok, within 2 %, median < 0.5 %",
            f"{acc_d['ok']}/{acc_d['truth']} ok, max {worst:.2f} %, median "
            f"{acc_d['inertia_median_pct']:.2f} %",
            good and worst <= 2.0 and acc_d["inertia_median_pct"] < 0.5,
            issue=3,
            note=note,
        )
    curve = [float(h) for h in a.memory_curve.split(",") if h.strip()]
    if curve:
        print("\npeak memory against recording length (amtlog estimate --json, one run each)")
        print(f"{'hours':>6} {'MCAP s':>8} {'MCAP MiB':>9} {'CSV s':>8} {'CSV MiB':>8}")
        for h in curve:
            ph = build(folder, h)
            wm, mm, _ = timed([AMTLOG, "estimate", str(ph["mcap"]), "--bed", bed, "--json"])
            wc, mc, _ = timed([AMTLOG, "estimate", str(ph["csv"]), "--bed", bed, "--json"])
            print(f"{h:6g} {wm:8.2f} {mm:9.0f} {wc:8.2f} {mc:8.0f}")
    if a.huge_hours > 0:
        ph = build(folder, a.huge_hours)
        res = folder / f"estimate_{a.huge_hours:g}h.json"
        cap = a.cap_mib
        size = ph["mcap"].stat().st_size / 2**20
        cmd = [AMTLOG, "estimate", str(ph["mcap"]), "--bed", bed, "--json"]
        got = capped(cmd, cap, res)
        if got is None:
            print(f"\n{a.huge_hours:g} h recording: skipped (no memory cgroup can be made here)")
            return 0
        whole = capped([AMTLOG, "info", str(ph["mcap"]), "--json"], cap)
        print(
            f"\n{a.huge_hours:g} h recording (MCAP {size:.0f} MiB on disk) in a memory cgroup "
            f"of {cap} MiB:"
        )
        print(f"  amtlog estimate: exit {got[2]}, {got[0]:.1f} s, peak {got[1]:.0f} MiB")
        target(
            f"estimate of {a.huge_hours:g} h under {cap} MiB",
            f"exit {got[2]}, peak {got[1]:.0f} MiB, {got[0]:.0f} s",
            got[2] == 0 and got[1] <= cap,
        )
        if whole is not None:
            print(
                f"  amtlog info (reads in blocks, streaming statistics): exit {whole[2]}"
                f"{' (killed: it does not fit)' if whole[2] else ''}, peak {whole[1]:.0f} MiB"
            )
        if got[2] == 0:
            acc_h = check_accuracy(res, ph["truth"])
            print(
                f"  {acc_h['found']}/{acc_h['truth']} start-ups found, {acc_h['ok']} ok; "
                f"inertia error median {acc_h['inertia_median_pct']:.2f} %, "
                f"max {acc_h['inertia_max_pct']:.2f} %"
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
