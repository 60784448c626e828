"""`make bench`: every benchmark, then one table of every target with its measured value and
verdict.

Each benchmark prints its own tables as it runs and records its targets as JSON lines
(benchmarks/results.py) in ``$TMPDIR/amtlog-bench/results/run-<UTC time>.jsonl``; at the end
this script prints them all in one table (target, measured, verdict), with the machine it ran
on and the commit, and writes that table as Markdown beside the JSON lines (``.md``).  With
``--docs docs/performance.md`` it also replaces the part of that file between the
``<!-- bench:latest -->`` and ``<!-- /bench:latest -->`` markers with it.

A benchmark that fails, or records no target, shows as a row of its own, so a table with no
NOT met row is a run in which every benchmark ran to its end.

Run:  .venv/bin/python benchmarks/run_all.py [--only bench_report,bench_memory] [--docs FILE]
      .venv/bin/python benchmarks/run_all.py --gather RUN.jsonl [--docs FILE]
"""

from __future__ import annotations

import argparse
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from results import ENV, read, verdict  # noqa: E402

BENCHES = [
    ["accuracy.py", "--runs", "60"],
    ["mismatch.py"],
    ["clutch_accuracy.py"],
    ["bench_ingest.py"],
    ["bench_decode.py"],
    ["bench_layouts.py"],
    ["bench_dask.py", "--recordings", "200", "--runs", "3"],
    ["bench_scale.py", "--hours", "2", "--memory-curve", "0.5,2,8", "--huge-hours", "24"],
    ["bench_report.py", "--startups", "480", "--runs", "3", "--all"],
    # 24 h unless AMTLOG_BENCH_MEMORY_HOURS says less (bench_scale builds the 24 h file)
    ["bench_memory.py"],
]
# benchmarks that print tables for reference and record no target
NO_TARGETS = {"clutch_accuracy.py", "bench_ingest.py", "bench_decode.py"}
BEGIN, END = "<!-- bench:latest -->", "<!-- /bench:latest -->"


def machine() -> str:
    """The machine, as docs/performance.md names it."""
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    mem = ""
    try:
        kb = int(Path("/proc/meminfo").read_text().split()[1])
        mem = f", {kb / 2**20:.0f} GiB RAM"
    except (OSError, ValueError, IndexError):
        pass
    return (
        f"{platform.machine()} ({cpu}), {os.cpu_count()} cores{mem}, {platform.system()} "
        f"{platform.release()}, Python {platform.python_version()}"
    )


def commit() -> str:
    try:
        out = subprocess.run(
            ["git", "-C", str(HERE), "log", "-1", "--format=%h %cd", "--date=short"],
            capture_output=True,
            text=True,
            check=True,
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "-C", str(HERE), "status", "--porcelain", "--untracked-files=no"],
            capture_output=True,
            text=True,
            check=True,
        ).stdout.strip()
        return out + (" (with uncommitted changes)" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def table(rows: list[dict[str, Any]], ran: list[tuple[str, int, float]]) -> list[str]:
    """The Markdown table: a row per target, and one per benchmark that failed or recorded
    none."""
    out = [
        "| benchmark | issue | target | measured | verdict |",
        "| --- | ---: | --- | --- | --- |",
    ]
    for r in rows:
        note = f" ({r['note']})" if r.get("note") else ""
        cells = [r["bench"], str(r["issue"]), r["target"], f"{r['measured']}{note}"]
        cells = [c.replace("|", "\\|") for c in cells]  # a cell's own bars (|error|)
        out.append(f"| {' | '.join(cells)} | {verdict(r['ok'])} |")
    for name, rc, _wall in ran:
        if rc != 0:
            out.append(f"| {name} | | ran to its end | exit {rc} | NOT met |")
        elif name not in NO_TARGETS and not any(r["bench"] == name for r in rows):
            out.append(f"| {name} | | records its targets | none recorded | NOT met |")
    return out


def replace_block(doc: Path, block: list[str]) -> None:
    text = doc.read_text(encoding="utf-8")
    i, j = text.find(BEGIN), text.find(END)
    if i < 0 or j < i:
        raise SystemExit(f"{doc}: no {BEGIN} ... {END} markers to replace between")
    new = text[: i + len(BEGIN)] + "\n" + "\n".join(block) + "\n" + text[j:]
    doc.write_text(new, encoding="utf-8")


def main() -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--only", default="", help="comma-separated words: run the benchmarks "
                    "whose file name holds one of them")  # fmt: skip
    ap.add_argument("--docs", type=Path, help="replace the marked block of this file")
    ap.add_argument("--gather", type=Path, help="run nothing: the table of these JSON lines "
                    "(benchmarks run by hand with $AMTLOG_BENCH_RESULTS set)")  # fmt: skip
    a = ap.parse_args()
    if a.gather is not None:
        block = [f"Machine: {machine()}; commit {commit()}.", "", *table(read(a.gather), [])]
        print("\n".join(block))
        if a.docs is not None:
            replace_block(a.docs, block)
        return 0
    words = [w for w in a.only.split(",") if w]
    folder = Path(os.environ.get("TMPDIR", tempfile.gettempdir())) / "amtlog-bench" / "results"
    folder.mkdir(parents=True, exist_ok=True)
    started = time.gmtime()
    stamp = time.strftime("%Y%m%dT%H%M%SZ", started)
    jsonl = folder / f"run-{stamp}.jsonl"
    env = {**os.environ, ENV: str(jsonl)}
    ran: list[tuple[str, int, float]] = []
    rc = 0
    t0 = time.perf_counter()
    for args in BENCHES:
        script = HERE / args[0]
        if not script.exists() or (words and not any(w in args[0] for w in words)):
            continue
        print(f"\n=== {' '.join(args)} ===", flush=True)
        t = time.perf_counter()
        code = subprocess.call([sys.executable, str(script), *args[1:]], env=env)
        ran.append((args[0], code, time.perf_counter() - t))
        rc |= code
    rows = read(jsonl)
    spent = ", ".join(f"{n} {w / 60:.0f} min" for n, _, w in ran)
    head = [
        f"`make bench` of {time.strftime('%Y-%m-%d %H:%M', started)} UTC, commit {commit()}, "
        f"{(time.perf_counter() - t0) / 60:.0f} min in all ({spent}).",
        "",
        f"Machine: {machine()}; load average at the end {os.getloadavg()[0]:.1f} "
        f"(shared with other sessions: only the ratios against baselines timed in the same run "
        f"mean much).",
        "",
    ]
    block = [*head, *table(rows, ran)]
    md = jsonl.with_suffix(".md")
    md.write_text("\n".join(block) + "\n", encoding="utf-8")
    print("\n=== every target ===\n")
    print("\n".join(block))
    print(f"\n(recorded in {jsonl}; the table in {md})")
    if a.docs is not None:
        replace_block(a.docs, block)
        print(f"(and in {a.docs})")
    return rc


if __name__ == "__main__":
    raise SystemExit(main())
