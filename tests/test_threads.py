"""A recording's start-ups on several threads (amtlog.estimate.threads): the same results, in
the same order, as on one; errors where their start-up is; no thread left behind."""

from __future__ import annotations

import threading
from pathlib import Path
from typing import Any

import pytest

from amtlog.config import Bed, load_bed
from amtlog.estimate import kernels
from amtlog.estimate.threads import in_order, useful_threads
from amtlog.pipeline import estimate_file
from amtlog.simulate import (
    Departures,
    SimConfig,
    StartupSpec,
    bed_toml,
    simulate,
    write_csv,
)

STARTS = (
    StartupSpec(1, 1285.2),
    StartupSpec(3, 1000.0, ramp_mm_s=0.8),
    StartupSpec(2, 600.0, ramp_mm_s=1.4),
    StartupSpec(4, 1800.0, ramp_mm_s=0.6),
)

# each departure makes some start-ups run other paths: the candidates and the lag profile
# (clock offset, viscous, compliance), the Stribeck search and profile, the glitch screening
CASES: dict[str, dict[str, Any]] = {
    "clean": {},
    "stribeck": {"stribeck_frac": 0.2, "stribeck_speed_rad_s": 1.0},
    "clock": {"clock_offset_s": 0.03},
    "viscous": {"viscous_frac": 0.2},
    "compliance": {"compliance_hz": 4.0},
    "filter": {"speed_filter_s": 0.02},
    "glitches": {"glitches": 3},
}


def _recording(tmp_path: Path, name: str) -> tuple[str, Bed]:
    cfg = SimConfig(startups=STARTS, seed=9, departures=Departures(**CASES[name]))
    sim = simulate(cfg)
    path = tmp_path / f"{name}.csv"
    write_csv(sim, path)
    bed = tmp_path / "bed.toml"
    bed.write_text(bed_toml(cfg))
    return str(path), load_bed(bed)


@pytest.mark.parametrize("name", sorted(CASES))
def test_threads_give_the_serial_results(tmp_path: Path, name: str) -> None:
    path, bed = _recording(tmp_path, name)
    serial = estimate_file(path, bed, "joint", detail=True, block_s=20.0)
    for threads in (2, 3):
        got = estimate_file(path, bed, "joint", detail=True, block_s=20.0, threads=threads)
        assert got.to_json() == serial.to_json()  # every number, flag and warning: the same bits
        for a, b in zip(got.startups, serial.startups, strict=True):
            assert (a.history is None) == (b.history is None)
            if a.history is not None and b.history is not None:
                assert a.history.equals(b.history)
            assert a.trace is not None and b.trace is not None and a.trace.equals(b.trace)


def test_in_order_keeps_the_order_and_raises_in_place() -> None:
    before = threading.active_count()
    got = [(i, r) for i, r in in_order(lambda x: x * x, range(50), 3)]
    assert got == [(i, i * i) for i in range(50)]

    def bad(x: int) -> int:
        if x == 7:
            raise ValueError("seven")
        return x

    seen: list[int] = []

    def run() -> None:
        for i, _ in in_order(bad, range(50), 2):
            seen.append(i)

    with pytest.raises(ValueError, match="seven"):
        run()
    assert seen == list(range(7))
    # stopped early: every worker thread has ended
    it = in_order(lambda x: x, range(1000), 2)
    assert next(it) == (0, 0)
    it.close()
    assert threading.active_count() == before


def test_threads_only_with_the_c_kernel() -> None:
    assert useful_threads(4) == (4 if kernels.C_MODULE is not None else 1)
    assert useful_threads(0) == 1
