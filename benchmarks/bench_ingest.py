"""Benchmark: MCAP ingest against the mcap package's own reader, measured in the same run.

Builds (once, cached in ``$TMPDIR/amtlog-bench/``) a multi-rate JSON MCAP like a long
recording: speeds at 100 Hz on /tcu/speeds, clutch position at 100 Hz 3 ms out of phase on
/tcu/clutch, gear on /tcu/gear only when it changes; zstd chunks.  Then times, each in its own
process (whole process: interpreter start, imports, read), the median of ``--runs`` runs:

- ``mcap bare``  the mcap reader iterating every message without decoding (the baseline);
- ``json.loads`` the same loop decoding each message into Python lists (a first script);
- ``amtlog``     ``amtlog.io.ingest.load_recording`` (read, convert, align onto the 10 ms grid).

Run:  .venv/bin/python benchmarks/bench_ingest.py [--messages 1300000] [--runs 3]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

BARE = """
import sys
import tempfile
from mcap.reader import make_reader
with open(sys.argv[1], "rb") as f:
    n = sum(1 for _ in make_reader(f).iter_messages())
print(n)
"""

NAIVE = """
import json, sys
from collections import defaultdict
from mcap.reader import make_reader
cols = defaultdict(list)
with open(sys.argv[1], "rb") as f:
    for _schema, channel, message in make_reader(f).iter_messages():
        d = json.loads(message.data)
        cols[channel.topic + "/time"].append(message.log_time)
        for k, v in d.items():
            cols[channel.topic + "/" + k].append(v)
print(sum(len(v) for v in cols.values()))
"""

AMTLOG = """
import sys
import tempfile
from amtlog.io.ingest import load_recording
rec = load_recording(sys.argv[1])
print(rec.frame.height)
"""


def build(path: Path, messages: int) -> None:
    """A multi-rate recording with about ``messages`` messages (two 100 Hz topics + gear)."""
    import math

    from mcap.writer import CompressionType, Writer

    n = messages // 2
    tmp = path.with_suffix(".tmp")
    with tmp.open("wb") as f:
        w = Writer(f, compression=CompressionType.ZSTD)
        w.start(profile="", library="amtlog-bench")
        sid = w.register_schema("tcu", "jsonschema", b'{"type": "object"}')
        speeds = w.register_channel("/tcu/speeds", "json", sid)
        clutch = w.register_channel("/tcu/clutch", "json", sid)
        gear_ch = w.register_channel("/tcu/gear", "json", sid)
        t0 = 1_700_000_000_000_000_000
        gear = -1
        for i in range(n):
            t = t0 + i * 10_000_000
            phase = (i % 1500) / 1500.0  # a 15 s start-up cycle
            motor = 1487.0 + 3.0 * math.sin(i * 0.01)
            out = max(0.0, min(1.0, (phase - 0.2) * 3.0)) * 104.0
            g = 0 if phase < 0.1 else 1 + (i // 1500) % 4
            w.add_message(
                speeds,
                t,
                json.dumps(
                    {
                        "motor_speed": round(motor, 2),
                        "input_speed": round(out * 14.28, 1),
                        "output_speed": round(out, 2),
                    }
                ).encode(),
                t,
            )
            tc = t + 3_000_000
            pos = round(10.0 + 8.0 * max(0.0, min(1.0, (phase - 0.15) * 2.0)), 3)
            w.add_message(clutch, tc, json.dumps({"clutch_position": pos}).encode(), tc)
            if g != gear:
                gear = g
                w.add_message(gear_ch, t, json.dumps({"gear": g}).encode(), t)
        w.finish()
    tmp.replace(path)


def run(script: str, path: Path) -> tuple[float, int]:
    """Wall time (s) and peak RSS (KiB) of one process running ``script`` on ``path``."""
    start = time.perf_counter()
    proc = subprocess.Popen(
        [sys.executable, "-c", script, str(path)], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE
    )
    _pid, status, usage = os.wait4(proc.pid, 0)
    elapsed = time.perf_counter() - start
    if status != 0:
        err = proc.stderr.read().decode() if proc.stderr else ""
        raise SystemExit(f"benchmark process failed:\n{err}")
    return elapsed, int(usage.ru_maxrss)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--messages", type=int, default=1_300_000)
    ap.add_argument("--runs", type=int, default=3)
    args = ap.parse_args()

    data = Path(tempfile.gettempdir()) / "amtlog-bench"
    data.mkdir(exist_ok=True)
    path = data / f"multirate_{args.messages}.mcap"
    if not path.exists():
        print(f"building {path.name} ...", file=sys.stderr)
        build(path, args.messages)

    cases = [
        ("mcap bare iteration", BARE),
        ("naive json.loads loop", NAIVE),
        ("amtlog load_recording", AMTLOG),
    ]
    results: list[tuple[str, float, int]] = []
    for name, script in cases:
        runs = [run(script, path) for _ in range(args.runs)]
        results.append((name, statistics.median(r[0] for r in runs), max(r[1] for r in runs)))

    size_mb = path.stat().st_size / 1e6
    print(
        f"machine: {platform.machine()} {platform.processor() or ''}, {os.cpu_count()} cores,"
        f" {platform.system()} {platform.release()}, Python {platform.python_version()}"
    )
    print(
        f"file: {path.name}, {args.messages} messages on 3 topics, zstd, {size_mb:.1f} MB;"
        f" median of {args.runs} runs, each a whole process"
    )
    base = results[0][1]
    print(f"{'case':<26}{'time (s)':>10}{'ratio':>9}{'peak RSS (MiB)':>16}")
    for name, t, rss in results:
        print(f"{name:<26}{t:>10.3f}{t / base:>9.3f}{rss / 1024:>16.0f}")


if __name__ == "__main__":
    main()
