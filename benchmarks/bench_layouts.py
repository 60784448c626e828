"""Benchmark: amtlog estimate on every MCAP layout, against the official reader and a floor.

One recording (``--hours``, default 0.25 h; ``--hours 2`` is issue 13's size) is written, once
and cached in ``$TMPDIR/amtlog-bench/layouts/``, by the official Python ``mcap`` writer with
16 KiB, 256 KiB, 1 MiB (its default) and 4 MiB chunks, zstd and lz4, with and without message
index records (chunk indexes always), and with the Foxglove SDK's defaults when
``foxglove-sdk`` is installed.  (The TypeScript writer is not available on this machine.)
Every file holds the same messages.

For each file, in rounds (every case of every file once a round, so a stretch of load on the
shared machine falls on all of them alike), whole processes are timed:

- ``bare``      the official reader's bare iteration (``make_reader(f).iter_messages()``);
- ``floor``     a physical floor: a process that imports polars, zstandard and lz4, then reads
                and decompresses every chunk and runs one ``polars.read_ndjson`` over all the
                payloads.  Finding the chunks and the payloads is done in Python, message by
                message, and is *not* counted: the floor is the process's wall time less
                that part (so interpreter start, imports, reading, decompression and parse);
- ``estimate``  ``amtlog estimate FILE --bed BED --json``, run through ``amtlog.cli.main`` with
                the per-start-up estimator (``amtlog.pipeline.estimate_window``) timed from
                inside, so its own cost per start-up, and its share of the ratio, is known.

It prints one table: every target of issue 13 that this benchmark measures, with the measured
ratio and a verdict, and checks every start-up's estimate against the simulator's truth.

With ``--before TREE`` (a source tree: a detached worktree of main, say, with its C
extension built or copied in), that tree's ``amtlog estimate`` is timed too, in the same
rounds (``PYTHONPATH=TREE``, run from a scratch folder so that no other checkout comes
first), and its ratios are printed beside this tree's.

Run:  .venv/bin/python benchmarks/bench_layouts.py [--hours 0.25] [--runs 2] [--only 16k]
      [--before /tmp/main-copy]

The default (0.25 h, 2 rounds, 17 files) took about 5 minutes on the loaded 2-core machine of
docs/performance.md; ``--hours 2`` is issue 13's size.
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
from typing import Any

HERE = Path(__file__).resolve().parent
PY = sys.executable

from bench_ingest import BARE  # noqa: E402
from bench_scale import check_accuracy, tiled  # noqa: E402
from results import target  # noqa: E402

KIB = 1024
CHUNKS = {"16k": 16 * KIB, "256k": 256 * KIB, "1m": 1024 * KIB, "4m": 4096 * KIB}

FLOOR = r"""
import json, struct, sys, time
t0, c0 = time.perf_counter(), time.process_time()
import polars as pl, zstandard, lz4.frame
t_imp, c_imp = time.perf_counter() - t0, time.process_time() - c0
path = sys.argv[1]
with open(path, "rb") as f:
    data = f.read()
# the chunks, found by walking the top-level records (not timed: the summary would do)
pos, chunks = 8, []
while pos + 9 <= len(data) - 8:
    op, ln = struct.unpack_from("<BQ", data, pos)
    if op == 0x06:
        chunks.append((pos, ln))
    pos += 9 + ln
t1, c1 = time.perf_counter(), time.process_time()
raws = []
with open(path, "rb") as f:
    for pos, ln in chunks:
        f.seek(pos + 9)
        body = f.read(ln)
        usize, clen = struct.unpack_from("<Q", body, 16)[0], struct.unpack_from("<I", body, 28)[0]
        comp = body[32:32 + clen].decode()
        dlen = struct.unpack_from("<Q", body, 32 + clen)[0]
        blob = body[40 + clen:40 + clen + dlen]
        if comp == "zstd":
            raws.append(zstandard.ZstdDecompressor().decompress(blob, max_output_size=usize))
        elif comp == "lz4":
            raws.append(lz4.frame.decompress(blob))
        else:
            raws.append(bytes(blob))
t_dec, c_dec = time.perf_counter() - t1, time.process_time() - c1
payloads = []
keys = {}
for raw in raws:  # not timed: locating every message in Python
    off = 0
    while off + 9 <= len(raw):
        op, ln = struct.unpack_from("<BQ", raw, off)
        if op == 0x05:
            p = raw[off + 31:off + 9 + ln]
            payloads.append(p)
            cid = struct.unpack_from("<H", raw, off + 9)[0]
            if cid not in keys:
                keys[cid] = list(json.loads(p))
        off += 9 + ln
text = b"\n".join(payloads)
schema = {k: pl.Float64 for ks in keys.values() for k in ks}
t2, c2 = time.perf_counter(), time.process_time()
df = pl.read_ndjson(text, schema=schema)
t_parse, c_parse = time.perf_counter() - t2, time.process_time() - c2
untimed = time.perf_counter() - t0 - t_imp - t_dec - t_parse
untimed_cpu = time.process_time() - c0 - c_imp - c_dec - c_parse
print(json.dumps({"imports_s": t_imp, "decompress_s": t_dec, "parse_s": t_parse,
                  "untimed_s": untimed, "untimed_cpu_s": untimed_cpu, "chunks": len(chunks),
                  "messages": df.height}))
"""

# amtlog estimate, with the estimator's own time measured inside the process
ESTIMATE = r"""
import json, os, sys, time
import amtlog.pipeline as pipeline
from amtlog.cli import main
inner = pipeline.estimate_window
spent = [0.0, 0]
def timed(*a, **k):
    t = time.perf_counter()
    try:
        return inner(*a, **k)
    finally:
        spent[0] += time.perf_counter() - t
        spent[1] += 1
pipeline.estimate_window = timed
try:
    main(sys.argv[1:])
except SystemExit as e:
    code = e.code
else:
    code = 0
with open(os.environ["AMTLOG_BENCH_SPENT"], "w") as f:
    json.dump({"estimate_s": spent[0], "startups": spent[1]}, f)
sys.exit(code)
"""


def build(folder: Path, hours: float, foxglove: bool) -> tuple[dict[str, Path], Path, Path]:
    """The layouts' files, the bed file and the truth (written once, then cached)."""
    from amtlog.simulate import bed_toml, write_mcap, write_truth

    tag = f"{hours:g}h"
    files: dict[str, Path] = {}
    for cname in CHUNKS:
        for comp in ("zstd", "lz4"):
            for idx in (True, False):
                files[f"{cname} {comp}{'' if idx else ' no-msg-index'}"] = (
                    folder / f"{tag}_{cname}_{comp}_{'idx' if idx else 'noidx'}.mcap"
                )
    if foxglove:
        files["foxglove-sdk defaults"] = folder / f"{tag}_foxglove.mcap"
    bed, truth = folder / "bed.toml", folder / f"{tag}.truth.json"
    if all(p.exists() for p in (*files.values(), bed, truth)):
        return files, bed, truth
    folder.mkdir(parents=True, exist_ok=True)
    cfg, sim = tiled(hours)
    print(f"building {tag}: {len(sim.truth['startups'])} start-ups", file=sys.stderr)
    for name, p in files.items():
        if p.exists():
            continue
        if name.startswith("foxglove"):
            write_foxglove(sim, p)
            continue
        cname, comp = name.split()[:2]
        write_mcap(
            sim, p, compression=comp, chunk_size=CHUNKS[cname], message_indexes="no-" not in name
        )
    write_truth(sim, truth)
    bed.write_text(bed_toml(cfg))
    return files, bed, truth


def write_foxglove(sim: Any, path: Path) -> None:
    """The same messages through the Foxglove SDK's MCAP writer, with its default options."""
    import foxglove

    from amtlog import simulate

    ctx = foxglove.Context()
    tmp = path.with_suffix(".part")
    writer = foxglove.open_mcap(tmp, allow_overwrite=True, context=ctx)
    channels = {}
    for topic, fields in simulate._SCHEMAS.items():
        schema = {"type": "object", "properties": {f: {"type": "number"} for f in fields}}
        channels[topic] = foxglove.Channel(
            topic,
            message_encoding="json",
            schema=foxglove.Schema(
                name=topic.strip("/").replace("/", "."),
                encoding="jsonschema",
                data=json.dumps(schema).encode(),
            ),
            context=ctx,
        )
    for topic, t_ns, data in simulate.mcap_messages(sim):
        channels[topic].log(data, log_time=t_ns)
    writer.close()
    tmp.replace(path)


def wall_of(
    cmd: list[str], env: dict[str, str] | None = None, cwd: str | None = None
) -> tuple[float, float, str]:
    """(wall s, CPU s (user + system, every thread), stdout) of one whole process."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t = time.perf_counter()
    proc = subprocess.run(
        cmd,
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
        env=env,
        cwd=cwd,
        check=False,
    )
    wall = time.perf_counter() - t
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if proc.returncode:
        raise SystemExit(f"{cmd[-5:]}: exit {proc.returncode}")
    cpu = after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime
    return wall, cpu, proc.stdout


def main() -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--hours", type=float, default=0.25, help="recording length (2: issue 13's)")
    ap.add_argument("--runs", type=int, default=2, help="rounds; the median is reported")
    ap.add_argument(
        "--only", default="", help="only layouts whose name contains one of these (a,b)"
    )
    ap.add_argument(
        "--before", type=Path, default=None, help="another source tree, timed in the same rounds"
    )
    a = ap.parse_args()
    subprocess.run([PY, "-m", "compileall", "-q", str(HERE.parent / "amtlog")], check=True)
    before_tree = a.before.resolve() if a.before is not None else None
    if before_tree is not None:
        subprocess.run([PY, "-m", "compileall", "-q", str(before_tree / "amtlog")], check=True)
    try:
        import foxglove  # noqa: F401

        have_fox = True
    except ImportError:
        have_fox = False
    folder = Path(os.environ.get("TMPDIR", tempfile.gettempdir())) / "amtlog-bench" / "layouts"
    files, bed, truth = build(folder, a.hours, have_fox)
    only = [w for w in a.only.split(",") if w] or [""]
    files = {k: v for k, v in files.items() if any(w in k for w in only)}
    # per layout and case: (wall s, CPU s) of each round
    got: dict[str, dict[str, list[tuple[float, float]]]] = {
        k: {"bare": [], "floor": [], "est": [], "before": []} for k in files
    }
    own: dict[str, list[float]] = {k: [] for k in files}
    chunks: dict[str, int] = {}
    acc: dict[str, dict[str, Any]] = {}
    n_startups = 0
    with tempfile.TemporaryDirectory() as tmp:
        spent = Path(tmp) / "spent.json"
        env = {**os.environ, "AMTLOG_BENCH_SPENT": str(spent)}
        for r in range(a.runs):
            for name, path in files.items():
                w, c, _ = wall_of([PY, "-c", BARE, str(path)])
                got[name]["bare"].append((w, c))
                w, c, out = wall_of([PY, "-c", FLOOR, str(path)])
                d = json.loads(out)
                chunks[name] = d["chunks"]
                # the process less its untimed parts (finding the payloads in Python)
                got[name]["floor"].append((w - d["untimed_s"], c - d["untimed_cpu_s"]))
                est = [PY, "-c", ESTIMATE, "estimate", str(path), "--bed", str(bed), "--json"]
                w, c, out = wall_of(est, env=env, cwd=tmp)
                got[name]["est"].append((w, c))
                if before_tree is not None:
                    env_b = {**env, "PYTHONPATH": str(before_tree)}
                    w_b, c_b, out_b = wall_of(est, env=env_b, cwd=tmp)
                    got[name]["before"].append((w_b, c_b))
                    if out_b != out:
                        print(f"{name}: the two trees' estimates differ", file=sys.stderr)
                s = json.loads(spent.read_text())
                own[name].append(s["estimate_s"])
                n_startups = s["startups"]
                if r == 0:
                    res = Path(tmp) / "est.json"
                    res.write_text(out)
                    acc[name] = check_accuracy(res, truth)
            print(f"round {r + 1} of {a.runs} done", file=sys.stderr)
    med = statistics.median
    print(
        f"\nmachine: {platform.machine()}, {os.cpu_count()} cores, Python "
        f"{platform.python_version()}, load average {os.getloadavg()[0]:.1f}; recording "
        f"{a.hours:g} h, {n_startups} start-ups; median of {a.runs} rounds; whole processes"
    )
    print("the TypeScript writer's default layout: not measured (no TypeScript writer here)")
    had = before_tree is not None
    print(
        f"{'layout':24} {'MiB':>5} {'chunks':>6} {'bare s':>6} {'est/bare':>8} {'cpu':>5} "
        f"{'est/floor':>9} {'cpu':>5} {'own/bare':>8} {'ms/start-up':>11} {'<= 0.3':>7}"
        + (f" {'before':>7} {'cpu':>5}" if had else "")
    )
    worst = {"bare": 0.0, "bare_cpu": 0.0, "floor": 0.0, "floor_cpu": 0.0}
    for name, path in files.items():
        g = got[name]
        b, fl, e = (med(w for w, _ in g[k]) for k in ("bare", "floor", "est"))
        bc, flc, ec = (med(c for _, c in g[k]) for k in ("bare", "floor", "est"))
        o = med(own[name])
        ratios = {"bare": e / b, "bare_cpu": ec / bc, "floor": e / fl, "floor_cpu": ec / flc}
        for k, v in ratios.items():
            worst[k] = max(worst[k], v)
        print(
            f"{name:24} {path.stat().st_size / 2**20:5.1f} {chunks[name]:6d} {b:6.2f} "
            f"{ratios['bare']:8.3f} {ratios['bare_cpu']:5.2f} {ratios['floor']:9.2f} "
            f"{ratios['floor_cpu']:5.2f} {o / b:8.3f} {1000 * o / max(n_startups, 1):11.2f} "
            f"{'met' if ratios['bare'] <= 0.3 else 'NOT met':>7}"
            + (
                f" {med(w for w, _ in g['before']) / b:7.3f} "
                f"{med(c for _, c in g['before']) / bc:5.2f}"
                if had
                else ""
            )
        )
    print(
        "cpu: the same ratio in CPU seconds (user + system, all threads), less moved by the "
        "other sessions on the machine;\nown/bare: the estimator's own share of est/bare "
        "(amtlog.pipeline.estimate_window, wall); ms/start-up: its wall time per start-up"
        + (f";\nbefore: est/bare of {before_tree}, timed in the same rounds" if had else "")
    )
    bad = [
        n
        for n, d in acc.items()
        if d["ok"] != d["truth"] or d["inertia_max_pct"] > 1.0 or d["load_max_pct"] > 1.0
    ]
    acc0 = next(iter(acc.values()))
    print(f"\n{'target (every layout, the worst one)':46} {'got':>13}  verdict")
    rows = [
        (
            "estimate / bare iteration <= 0.3",
            f"{worst['bare']:.3f} ({worst['bare_cpu']:.2f})",
            worst["bare"] <= 0.3,
        ),
        ("  aim 0.15", f"{worst['bare']:.3f}", worst["bare"] <= 0.15),
        (
            "estimate / floor, aim <= 2",
            f"{worst['floor']:.2f} ({worst['floor_cpu']:.2f})",
            worst["floor"] <= 2.0,
        ),
        ("every start-up ok and within 1 %", f"{len(acc) - len(bad)}/{len(acc)}", not bad),
    ]
    for label, value, ok in rows:
        print(f"{label:46} {value:>13}  {'met' if ok else 'NOT met'}")
        target(label.strip(), value, ok, note=f"worst of {len(files)} layouts, {a.hours:g} h")
    print("(in brackets: the same in CPU seconds)")
    print(
        f"accuracy (first layout): {acc0['ok']}/{acc0['truth']} ok, inertia error median "
        f"{acc0['inertia_median_pct']:.2f} %, max {acc0['inertia_max_pct']:.2f} %, "
        f"load torque max {acc0['load_max_pct']:.2f} %"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
