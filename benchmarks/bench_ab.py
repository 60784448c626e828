"""Benchmark: two checkouts of amtlog timed against each other on the MCAP read paths.

``--before`` and ``--after`` are source trees (a detached worktree of main and the branch,
say); each command runs as a whole process, ``python -m amtlog ...`` with the tree first on
``PYTHONPATH`` (the built C extension copied into a tree that lacks it).  In every round
each case runs once on each tree, the order of the two alternating from round to round, so a
stretch of load on the shared machine falls on both alike.  The table gives the median CPU
seconds (user + system, every thread) and wall seconds of each, and after / before.

The cases: ``amtlog estimate`` on the MCAP layouts of :mod:`bench_layouts` (built there,
cached in ``$TMPDIR/amtlog-bench/layouts/``), on a file without chunk indexes and one without
chunks (the full scan; written here once), with a bed that names each channel's topic, the
whole-file read (``load_recording``) and ``amtlog info``.

Run:  .venv/bin/python benchmarks/bench_ab.py --before /tmp/main-copy --after . [--runs 3]
      [--only topics,unchunked]
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
PY = sys.executable
sys.path.insert(0, str(HERE))

from bench_layouts import build  # noqa: E402
from bench_scale import tiled, topics_toml  # noqa: E402

LOAD = "import sys; from amtlog.config import load_bed; from amtlog.io.ingest import load_recording; load_recording(sys.argv[1], load_bed(sys.argv[2]))"  # noqa: E501


def write_scanned(folder: Path) -> dict[str, Path]:
    """The 0.25 h recording without chunk indexes, and without chunks (read by the full scan)."""
    import mcap.writer as mw
    from mcap.writer import IndexType

    from amtlog.simulate import write_mcap

    files = {
        "256k zstd no-chunk-index": folder / "0.25h_256k_zstd_nochunkindex.mcap",
        "unchunked": folder / "0.25h_unchunked.mcap",
    }
    if all(p.exists() for p in files.values()):
        return files
    _cfg, sim = tiled(0.25)
    original = mw.Writer
    options = ({"index_types": IndexType.NONE}, {"use_chunking": False})
    try:
        for path, opts in zip(files.values(), options, strict=True):

            class Writer(original):
                def __init__(self, *a: object, _o: dict[str, object] = opts, **k: object):
                    super().__init__(*a, **{**k, **_o})

            mw.Writer = Writer
            write_mcap(sim, path)
    finally:
        mw.Writer = original
    return files


def run(tree: Path, cmd: list[str]) -> tuple[float, float]:
    """(CPU s, wall s) of one process of ``tree``'s amtlog."""
    env = {**os.environ, "PYTHONPATH": str(tree)}
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t = time.perf_counter()
    proc = subprocess.run(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    wall = time.perf_counter() - t
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if proc.returncode:
        raise SystemExit(f"{tree}: {' '.join(cmd)}: exit {proc.returncode}")
    return after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime, wall


def main() -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--before", type=Path, required=True)
    ap.add_argument("--after", type=Path, required=True)
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument(
        "--only", default="", help="only the cases whose name contains one of these (a,b)"
    )
    a = ap.parse_args()
    trees = {"before": a.before.resolve(), "after": a.after.resolve()}
    for tree in trees.values():
        subprocess.run([PY, "-m", "compileall", "-q", str(tree / "amtlog")], check=True)
    folder = Path(os.environ.get("TMPDIR", tempfile.gettempdir())) / "amtlog-bench" / "layouts"
    layouts, bed, _truth = build(folder, 0.25, False)
    files = {k: layouts[k] for k in ("16k zstd", "16k lz4 no-msg-index", "256k zstd", "1m lz4")}
    files["4m zstd no-msg-index"] = layouts["4m zstd no-msg-index"]
    files.update(write_scanned(folder))
    bed_topics = folder / "bed_topics.toml"
    bed_topics.write_text(bed.read_text() + topics_toml())
    am = [PY, "-m", "amtlog"]
    cases = {f"estimate {k}": [*am, "estimate", str(p), "--bed", str(bed), "--json"]
             for k, p in files.items()}  # fmt: skip
    for k in ("16k zstd", "1m lz4"):
        cases[f"estimate {k}, topics"] = [
            *am, "estimate", str(files[k]), "--bed", str(bed_topics), "--json"
        ]  # fmt: skip
    cases["load_recording 256k zstd"] = [PY, "-c", LOAD, str(files["256k zstd"]), str(bed)]
    cases["load_recording unchunked"] = [PY, "-c", LOAD, str(files["unchunked"]), str(bed)]
    for k in ("16k zstd", "256k zstd"):
        cases[f"info {k}"] = [*am, "info", str(files[k]), "--bed", str(bed), "--json"]
    if a.only:
        cases = {k: v for k, v in cases.items() if any(w in k for w in a.only.split(","))}
    got: dict[str, dict[str, list[tuple[float, float]]]] = {
        c: {t: [] for t in trees} for c in cases
    }
    for r in range(a.runs):
        order = list(trees) if r % 2 == 0 else list(reversed(trees))
        for name, cmd in cases.items():
            for t in order:
                got[name][t].append(run(trees[t], cmd))
        print(f"round {r + 1} of {a.runs} done", file=sys.stderr)
    med = statistics.median
    print(
        f"\n{os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f}; median of {a.runs}"
        f" rounds, the two trees alternating; before {trees['before']}, after {trees['after']}"
    )
    print(f"{'case':40} {'cpu before':>10} {'cpu after':>9} {'ratio':>6} {'wall b':>7} "
          f"{'wall a':>7} {'ratio':>6}")  # fmt: skip
    ratios = []
    for name, res in got.items():
        cb, ca = (med(c for c, _ in res[t]) for t in trees)
        wb, wa = (med(w for _, w in res[t]) for t in trees)
        ratios.append(ca / cb)
        print(f"{name:40} {cb:10.2f} {ca:9.2f} {ca / cb:6.3f} {wb:7.2f} {wa:7.2f} {wa / wb:6.3f}")
    print(f"CPU after / before: geometric mean {statistics.geometric_mean(ratios):.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
