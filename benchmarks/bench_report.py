"""Benchmark: `amtlog report --format html` on hundreds of start-ups, against the estimate of
the same recording timed in the same run (issue 13, item 4).

Builds (once, cached in ``$TMPDIR/amtlog-bench/report/``) one recording of ``--startups``
start-ups (bench_scale's 20 simulated start-ups, gears 1-4, loads 500-2000 N*m, ramps
0.5-1.5 mm/s, tiled; 480 start-ups is about 1.7 h at 100 Hz, JSON MCAP, 1 MiB zstd chunks).
Then, in rounds (each case once a round, so a stretch of load on the shared machine falls on
both alike), it times whole processes:

- ``amtlog estimate REC --bed BED --out RES`` (what the report reads: estimate.json and
  observations.parquet);
- ``amtlog report RES --format html --out report.html`` with the defaults (the summary
  figures, the figures of at most 12 flagged start-ups, ``--jobs`` = the cores), in a memory
  cgroup of ``--cap-mib`` (benchmarks/memcap.py).

and prints the targets: the page's size (<= 10 MB), report time / estimate time (<= 1), the
report's peak memory (<= 384 MiB: its own RSS, and the cgroup's, which adds the figure
workers and the page cache), and that it ran to the end under the cap.  ``--all`` also times
``--figures all`` in each round (every start-up drawn, as light SVG panels), into its own
page, with the same targets, and reads the resolution and the smallest font of its panels
from the page's markup.

Run:  .venv/bin/python benchmarks/bench_report.py [--startups 480] [--runs 3] [--all]
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
BIN = Path(sys.executable).parent
AMTLOG = str(BIN / "amtlog")
PY = sys.executable
PER_TILE = 20  # start-ups in bench_scale's simulated set

from bench_scale import tiled  # noqa: E402
from memcap import Run, run_capped, unique_group  # noqa: E402
from results import target  # noqa: E402


def build(folder: Path, startups: int) -> tuple[Path, Path]:
    """(recording, bed) of ``startups`` start-ups (rounded up to whole tiles of 20)."""
    from amtlog.simulate import bed_toml, write_mcap

    copies = max(1, math.ceil(startups / PER_TILE))
    rec, bed = folder / f"run_{copies * PER_TILE}.mcap", folder / "bed.toml"
    if rec.exists() and bed.exists():
        return rec, bed
    folder.mkdir(parents=True, exist_ok=True)
    cfg, sim = tiled(0.0, copies)
    print(f"building {len(sim.truth['startups'])} start-ups, {sim.t[-1] / 3600:.2f} h",
          file=sys.stderr)  # fmt: skip
    tmp = rec.with_suffix(".tmp")
    write_mcap(sim, tmp, chunk_size=1 << 20)
    tmp.rename(rec)
    bed.write_text(bed_toml(cfg))
    return rec, bed


def verdict(ok: bool) -> str:
    return "met" if ok else "NOT met"


def panel_markup(text: str) -> tuple[int, int, float, float]:
    """(panels, images, the largest panel in kB, the smallest font in pt) of a page."""
    import re

    from amtlog.report.panels import UNITS_PER_IN

    svgs = re.findall(r"<svg.*?</svg>", text, flags=re.S)
    sizes = [float(v) for v in re.findall(r'font-size="([0-9.]+)"', "".join(svgs))]
    big = max((len(s.encode()) for s in svgs), default=0) / 1e3
    return len(svgs), text.count("<img "), big, min(sizes, default=math.nan) / UNITS_PER_IN * 72


def all_targets(runs: list[Run], page: Path, t_est: float, a: argparse.Namespace) -> None:
    """The targets of ``--figures all``, from its runs and its page."""
    from amtlog.report.panels import UNITS_PER_IN

    killed = any(r.exit_code in (137, -9) for r in runs)
    t = statistics.median(r.wall_s for r in runs)
    mem = max(max(r.peak_mib, r.group_peak_mib or 0.0) for r in runs)
    exits = sorted({r.exit_code for r in runs})
    written = page.exists() and not killed
    mb = page.stat().st_size / 1e6 if written else math.nan
    n_svg, n_img, big_kb, font_pt = panel_markup(page.read_text("utf-8")) if written else (
        0, 0, math.nan, math.nan)  # fmt: skip
    own = max(r.peak_mib for r in runs)
    print(
        f"\n--figures all: {t:.2f} s (median of {len(runs)}), peak {own:.0f} MiB (cgroup "
        f"{max(r.group_peak_mib or math.nan for r in runs):.0f}), exits {exits}, "
        f"{mb:.2f} MB, {n_svg} panels (largest {big_kb:.1f} kB), {n_img} images"
    )
    note = f"{a.startups} start-ups, --figures all, median of {len(runs)}; {n_svg} panels"
    if killed:  # the time is that of a killed process
        note = f"{a.startups} start-ups, --figures all: killed at the cap"
    for name, got, ok in (
        ("HTML <= 10 MB", "not written" if not written else f"{mb:.2f} MB",
         written and mb <= a.max_html_mb),
        ("report time <= estimate time",
         f"killed after {t / t_est:.2f}" if killed else f"{t / t_est:.2f}",
         not killed and t <= t_est),
        (f"report peak <= {a.cap_mib} MiB", f"{mem:.0f} MiB" + (" (at the cap)"
         if killed else ""), not killed and mem <= a.cap_mib),
        (f"report runs under a {a.cap_mib} MiB cap", f"exit {exits}", not killed),
        ("figures >= 100 dpi, fonts >= 9 pt", f"{UNITS_PER_IN} dpi, {font_pt:.1f} pt",
         written and UNITS_PER_IN >= 100 and font_pt >= 9),
    ):  # fmt: skip
        print(f"{name:36} {got:>14}  {verdict(ok)}")
        target(name, got, ok, note=note)


def main() -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--startups", type=int, default=480)
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--cap-mib", type=int, default=384)
    ap.add_argument("--max-html-mb", type=float, default=10.0)
    ap.add_argument("--all", action="store_true", help="also time --figures all, each round")
    a = ap.parse_args()
    subprocess.run([PY, "-m", "compileall", "-q", str(HERE.parent / "amtlog")], check=True)
    folder = Path(os.environ.get("TMPDIR", tempfile.gettempdir())) / "amtlog-bench" / "report"
    rec, bed = build(folder, a.startups)
    res = folder / "results"
    page = folder / "report.html"
    est_cmd = [AMTLOG, "estimate", str(rec), "--bed", str(bed), "--out", str(res)]
    rep_cmd = [AMTLOG, "report", str(res), "--format", "html", "--out", str(page)]
    page_all = folder / "report-all.html"
    all_cmd = [AMTLOG, "report", str(res), "--format", "html", "--out", str(page_all),
               "--figures", "all"]  # fmt: skip
    est: list[Run] = []
    rep: list[Run] = []
    rep_all: list[Run] = []
    cg = unique_group("amtlog-bench-report")
    page_all.unlink(missing_ok=True)  # a killed run must not be read as the page of another
    for _ in range(a.runs):
        est.append(run_capped(est_cmd, None, cg))
        if est[-1].exit_code != 0:
            print(f"estimate failed (exit {est[-1].exit_code}): {' '.join(est_cmd)}")
            return 1
        rep.append(run_capped(rep_cmd, a.cap_mib, cg))
        if a.all:
            rep_all.append(run_capped(all_cmd, a.cap_mib, cg))
    html_mb = page.stat().st_size / 1e6
    text = page.read_text(encoding="utf-8")
    n_img = text.count("<img ")
    t_est = statistics.median(r.wall_s for r in est)
    t_rep = statistics.median(r.wall_s for r in rep)
    peak = max(r.peak_mib for r in rep)
    group = [r.group_peak_mib for r in rep if r.group_peak_mib is not None]
    exits = sorted({r.exit_code for r in rep})
    print(
        f"\nmachine: {platform.machine()}, {os.cpu_count()} cores, Python "
        f"{platform.python_version()}, load average {os.getloadavg()[0]:.1f}; "
        f"{a.startups} start-ups ({rec.stat().st_size / 2**20:.0f} MiB MCAP); median of "
        f"{a.runs}, in rounds; the report under {a.cap_mib} MiB ({rep[0].how})"
    )
    print(f"{'case':40} {'wall s':>8} {'peak MiB':>9}")
    print(f"{'amtlog estimate --out':40} {t_est:8.2f} {max(r.peak_mib for r in est):9.0f}")
    print(f"{'amtlog report --format html':40} {t_rep:8.2f} {peak:9.0f}")
    if group:
        print(f"{'  the cgroup (workers, page cache)':40} {'':8} {max(group):9.0f}")
    print(f"page: {html_mb:.2f} MB, {n_img} images; report exit codes {exits} (1: a check "
          "failed, as it should for the simulated night's fast ramps)")  # fmt: skip
    from amtlog.report.plots import DPI, RC

    fonts = min(v for k, v in RC.items() if k.endswith("size"))
    mem = max([peak, *group])
    rows = [
        ("HTML <= 10 MB", f"{html_mb:.2f} MB", html_mb <= a.max_html_mb),
        ("report time <= estimate time", f"{t_rep / t_est:.2f}", t_rep <= t_est),
        (f"report peak <= {a.cap_mib} MiB", f"{mem:.0f} MiB", mem <= a.cap_mib),
        (f"report runs under a {a.cap_mib} MiB cap", f"exit {exits}", 137 not in exits),
        ("figures >= 100 dpi, fonts >= 9 pt", f"{DPI} dpi, {fonts} pt", DPI >= 100 and fonts >= 9),
    ]
    print(f"\n{'target':36} {'got':>14}  verdict")
    note = f"{a.startups} start-ups, median of {a.runs}"
    for name, got, ok in rows:
        print(f"{name:36} {got:>14}  {verdict(ok)}")
        target(name, got, ok, note=note)
    if a.all:
        all_targets(rep_all, page_all, t_est, a)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
