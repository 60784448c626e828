"""Benchmark: decode speed per MCAP message encoding, amtlog against the official readers.

Builds (once, cached in ``$TMPDIR/amtlog-bench/``) one simulated recording tiled to
``--copies`` times its length, written with the official writers of each encoding
(tests/writers.py): JSON, protobuf (a custom message per topic; DoubleValue per channel),
ROS 2 CDR (custom msgs; std_msgs/Float64 per channel).  Then times, in this process, the
median of ``--runs`` runs of reading every numeric field amtlog maps:

- ``official``  mcap's ``make_reader(..., decoder_factories=[...]).iter_decoded_messages()``,
  the fields taken from each decoded message into lists (JSON: ``json.loads`` per message);
- ``amtlog``    ``amtlog.io.mcap.decoded.read_fields`` (the reader ``load_recording`` uses).

and checks that both read the same numbers.

Run:  .venv/bin/python benchmarks/bench_decode.py [--copies 20] [--runs 3]
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "tests"))

import writers as W  # noqa: E402

from amtlog.io.mcap.decoded import read_fields  # noqa: E402
from amtlog.io.mcap.reader import FieldRequest  # noqa: E402
from amtlog.simulate import SimConfig, StartupSpec, simulate, tile, write_mcap  # noqa: E402

LAYOUTS: dict[str, tuple[str, Callable[[Any, Path], str] | None, dict[str, str]]] = {
    # name: (encoding, writer, topic field -> path read)
    "json": ("json", None, {}),
    "protobuf custom": (
        "protobuf",
        W.write_protobuf_custom,
        {"clutch_position": "actuator.position"},
    ),
    "protobuf DoubleValue": ("protobuf", W.write_protobuf_wrappers, {}),
    "ros2 custom msg": ("cdr", W.write_ros2_custom, {"clutch_position": "position"}),
    "ros2 std_msgs/Float64": ("cdr", W.write_ros2_std, {}),
}
FIELDS = ["motor_speed", "input_speed", "output_speed", "clutch_position", "gear"]


def _paths(layout: str) -> list[str]:
    _enc, _w, rename = LAYOUTS[layout]
    if "DoubleValue" in layout:
        return ["value"]
    if "Float64" in layout:
        return ["data"]
    return [rename.get(f, f) for f in FIELDS]


def build(d: Path, copies: int) -> dict[str, Path]:
    d.mkdir(parents=True, exist_ok=True)
    sim = None
    out = {}
    for name, (_enc, writer, _r) in LAYOUTS.items():
        p = d / f"decode-{copies}-{name.replace(' ', '_').replace('/', '_')}.mcap"
        out[name] = p
        if p.exists():
            continue
        if sim is None:
            cfg = SimConfig(
                startups=(StartupSpec(1, 1285.2, 1.0), StartupSpec(3, 1000.0, 0.8)), seed=5
            )
            sim = tile(simulate(cfg), copies)
        tmp = p.with_suffix(".tmp")
        if writer is None:
            write_mcap(sim, tmp)
        else:
            writer(sim, tmp)
        tmp.rename(p)
    return out


def official(p: Path, paths: list[str]) -> tuple[int, float]:
    """Messages decoded and the sum of every value read (to compare)."""
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory as PbFactory
    from mcap_ros2.decoder import DecoderFactory as Ros2Factory

    cols: dict[str, list[float]] = {}
    n = 0
    with p.open("rb") as f:
        reader = make_reader(f, decoder_factories=[PbFactory(), Ros2Factory()])
        if reader.get_summary() is not None and all(
            c.message_encoding == "json"
            for c in reader.get_summary().channels.values()  # type: ignore[union-attr]
        ):
            for _s, ch, m in reader.iter_messages():
                d = json.loads(m.data)
                n += 1
                for k in paths:
                    if k in d:
                        cols.setdefault(ch.topic + k, []).append(d[k])
        else:
            for _s, ch, _m, msg in reader.iter_decoded_messages():
                n += 1
                for k in paths:
                    o = msg
                    for part in k.split("."):
                        o = getattr(o, part, None)
                        if o is None:
                            break
                    if o is not None:
                        cols.setdefault(ch.topic + k, []).append(float(o))
    return n, float(sum(np.sum(np.asarray(v, dtype=np.float64)) for v in cols.values()))


def ours(p: Path, paths: list[str]) -> tuple[int, float]:
    data = read_fields(p, [FieldRequest(k) for k in paths])
    n = sum(data.message_counts.values())
    return n, float(sum(np.sum(s.values) for s in data.samples))


def timed(fn: Callable[[], tuple[int, float]], runs: int) -> tuple[float, tuple[int, float]]:
    times, out = [], (0, 0.0)
    for _ in range(runs):
        t = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times), out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--copies", type=int, default=20)
    ap.add_argument("--runs", type=int, default=3)
    args = ap.parse_args()
    files = build(Path(tempfile.gettempdir()) / "amtlog-bench", args.copies)
    print(f"{'layout':24s} {'messages':>9s} {'official s':>11s} {'amtlog s':>9s} {'x faster':>9s}")
    rc = 0
    for name, p in files.items():
        paths = _paths(name)
        t_off, (n_off, sum_off) = timed(lambda p=p, paths=paths: official(p, paths), args.runs)
        t_us, (n_us, sum_us) = timed(lambda p=p, paths=paths: ours(p, paths), args.runs)
        same = n_off == n_us and np.isclose(sum_off, sum_us, rtol=1e-12)
        if not same:
            rc = 1
        print(
            f"{name:24s} {n_us:9d} {t_off:11.3f} {t_us:9.3f} {t_off / t_us:9.1f}"
            + ("" if same else f"  DIFFERENT: {n_off} {sum_off} vs {n_us} {sum_us}")
        )
    return rc


if __name__ == "__main__":
    raise SystemExit(main())
