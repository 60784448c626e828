"""Benchmark: ``amtlog estimate`` of the CSV recording against ``polars.read_csv``, two checkouts.

Issue 13, item 2: the estimate of the 2 h CSV within 2 x ``polars.read_csv`` of the same file,
and the numpy fallback's cost per start-up halved.  ``--before`` and ``--after`` are source
trees (a detached worktree of main, say, and the branch), each with its C extension built
(``python setup.py build_ext --inplace`` there); every command is a whole process, ``python
-P -m amtlog ...`` with the tree first on ``PYTHONPATH`` (``-P``: not the working
directory).  In every
round each case runs once, the order alternating from round to round, so a stretch of load on
the shared machine falls on all alike.  CPU seconds are user + system of the process, every
thread; wall seconds the elapsed time (GNU time).

The cases, on each tree: the estimate with the C kernel (as the CLI runs it: ``--jobs`` the
cores, so the start-ups on that many threads, and ``-j 1``), with the numpy one
(``AMTLOG_PURE_PYTHON=1``), and amtlog's reading alone (the blocks and the start-ups'
windows, no estimate); and once ``polars.read_csv``.  The cost per start-up is (estimate -
reading) / start-ups.  The two trees' JSON documents are compared: the same bytes, or how
many numbers differ and by how much.

The recording is bench_scale's (built there, cached in ``$TMPDIR/amtlog-bench/scale/``).

Run:  .venv/bin/python benchmarks/bench_csv.py --before /tmp/main-copy --after . [--runs 3]
      [--hours 2]
"""

from __future__ import annotations

import argparse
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
sys.path.insert(0, str(HERE))
from bench_scale import READ_AMTLOG, READ_CSV, _gnu_time, build  # noqa: E402

PY = sys.executable


def _numbers(doc: Any, out: list[float]) -> None:
    if isinstance(doc, dict):
        for k in sorted(doc):
            _numbers(doc[k], out)
    elif isinstance(doc, list):
        for v in doc:
            _numbers(v, out)
    elif isinstance(doc, float):
        out.append(doc)


def compare(a: Path, b: Path) -> str:
    """How the two JSON documents differ: 'the same bytes', or the numbers that differ."""
    if a.read_bytes() == b.read_bytes():
        return "the same bytes"
    da, db = json.loads(a.read_text()), json.loads(b.read_text())
    da.pop("amtlog_version", None)
    db.pop("amtlog_version", None)
    na: list[float] = []
    nb: list[float] = []
    _numbers(da, na)
    _numbers(db, nb)
    if len(na) != len(nb):
        return f"other shapes ({len(na)} and {len(nb)} numbers)"
    diff = [
        abs(x - y) / max(abs(x), abs(y))
        for x, y in zip(na, nb, strict=True)
        if x != y and not (math.isnan(x) and math.isnan(y))
    ]
    strip = [json.dumps(_without_numbers(d), sort_keys=True) for d in (da, db)]
    rest = "the rest the same" if strip[0] == strip[1] else "and other fields differ"
    if not diff:
        return f"the same numbers, {rest}"
    return f"{len(diff)} of {len(na)} numbers differ, at most {max(diff):.1e} relative; {rest}"


def _without_numbers(doc: Any) -> Any:
    if isinstance(doc, dict):
        return {k: _without_numbers(v) for k, v in doc.items()}
    if isinstance(doc, list):
        return [_without_numbers(v) for v in doc]
    return None if isinstance(doc, float) else doc


def main() -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--before", required=True, type=Path)
    ap.add_argument("--after", required=True, type=Path)
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--hours", type=float, default=2.0)
    a = ap.parse_args()
    trees = {"before": a.before.resolve(), "after": a.after.resolve()}
    for tree in trees.values():
        subprocess.run([PY, "-m", "compileall", "-q", str(tree / "amtlog")], check=True)
    folder = Path(os.environ.get("TMPDIR", tempfile.gettempdir())) / "amtlog-bench" / "scale"
    p = build(folder, a.hours)
    csv, bed = str(p["csv"]), str(p["bed"])
    startups = len(json.loads(p["truth"].read_text())["startups"])
    out = Path(tempfile.mkdtemp(prefix="bench-csv-"))
    # -P: the working directory is not put first on sys.path (it may be one of the trees)
    est = ["-P", "-m", "amtlog", "estimate", csv, "--bed", bed, "--json"]
    # (name, tree or None, command, environment additions, stdout file)
    cases: list[tuple[str, str | None, list[str], dict[str, str], Path | None]] = [
        ("polars.read_csv", None, [PY, "-c", READ_CSV, csv], {}, None)
    ]
    for tag in trees:
        cases += [
            (f"estimate, C ({tag})", tag, [PY, *est], {}, out / f"c-{tag}.json"),
            (f"estimate, C, -j 1 ({tag})", tag, [PY, *est, "-j", "1"], {}, out / f"c1-{tag}.json"),
            (
                f"estimate, numpy ({tag})",
                tag,
                [PY, *est],
                {"AMTLOG_PURE_PYTHON": "1"},
                out / f"np-{tag}.json",
            ),
            (f"reading alone ({tag})", tag, [PY, "-P", "-c", READ_AMTLOG, csv, bed], {}, None),
        ]
    got: dict[str, list[tuple[float, float]]] = {c[0]: [] for c in cases}
    for r in range(a.runs):
        order = cases if r % 2 == 0 else cases[::-1]
        for name, tag, cmd, env, stdout in order:
            prefix: tuple[str, ...] = ("env", *(f"{k}={v}" for k, v in env.items()))
            if tag is not None:
                prefix += (f"PYTHONPATH={trees[tag]}",)
            wall, _, rc, cpu = _gnu_time(cmd, stdout, prefix if len(prefix) > 1 else ())
            if rc != 0:
                print(f"{name}: exit {rc}", file=sys.stderr)
            got[name].append((wall, cpu))
            print(f"round {r + 1}: {name}: {wall:.2f} s, {cpu:.2f} CPU s", file=sys.stderr)
    med = {
        n: (statistics.median(w for w, _ in v), statistics.median(c for _, c in v))
        for n, v in got.items()
    }
    base_w, base_c = med["polars.read_csv"]
    print(
        f"\nmachine: {platform.machine()}, {os.cpu_count()} cores, Python "
        f"{platform.python_version()}, load average {os.getloadavg()[0]:.1f}; {a.hours:g} h CSV "
        f"({p['csv'].stat().st_size / 2**20:.0f} MiB, {startups} start-ups); median of {a.runs}"
    )
    print(f"{'case':34} {'wall s':>7} {'/ read_csv':>10} {'CPU s':>7} {'/ read_csv':>10}  rounds")
    for name, (w, c) in med.items():
        rounds = ", ".join(f"{x:.2f}/{y:.2f}" for x, y in got[name])
        print(f"{name:34} {w:7.2f} {w / base_w:10.2f} {c:7.2f} {c / base_c:10.2f}  {rounds}")
    print("\nper start-up, (estimate - reading alone) / start-ups, wall and CPU ms:")
    for kind in ("C", "C, -j 1", "numpy"):
        row = []
        for tag in trees:
            ew, ec = med[f"estimate, {kind} ({tag})"]
            rw, rc_ = med[f"reading alone ({tag})"]
            row.append((1e3 * (ew - rw) / startups, 1e3 * (ec - rc_) / startups))
        (bw, bc), (aw, ac) = row
        print(
            f"  {kind:8} before {bw:6.2f} / {bc:6.2f}  after {aw:6.2f} / {ac:6.2f}  "
            f"after / before {aw / bw:.2f} (wall), {ac / bc:.2f} (CPU)"
        )
    print("\nthe JSON, after against before:")
    for kind, stem in (("C", "c"), ("C, -j 1", "c1"), ("numpy", "np")):
        print(f"  {kind:8} {compare(out / f'{stem}-before.json', out / f'{stem}-after.json')}")
    print(f"  C, -j 1 against C (after): {compare(out / 'c1-after.json', out / 'c-after.json')}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
