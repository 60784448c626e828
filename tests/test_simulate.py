"""The simulator's sensors and truth."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from numpy.testing import assert_allclose

from amtlog.simulate import SimConfig, StartupSpec, simulate, tone_wheel


def test_tone_wheel_reading_rules() -> None:
    # shaft at rest for 1 s, then a constant 2*pi rad/s (1 rev/s); 10 teeth -> an edge per 0.1 s
    t = np.arange(0, 3.0, 1e-4)
    w = np.where(t >= 1.0, 2 * math.pi, 0.0)
    ts = np.arange(0, 3.0, 0.01)
    r = tone_wheel(t, w, 10, ts)
    edges = 1.0 + 0.1 * np.arange(1, 21)
    # zero until two edges have passed after standstill
    assert np.all(r[ts < edges[1] - 1e-3] == 0.0)
    # then the mean speed over the last tooth period, held between edges
    steady = (ts > edges[2]) & (ts < 2.9)
    assert_allclose(r[steady], 2 * math.pi, rtol=1e-3)
    assert len(np.unique(np.round(r[steady], 6))) <= 3


def test_tone_wheel_times_out_after_half_a_second() -> None:
    t = np.arange(0, 3.0, 1e-4)
    w = np.where(t < 1.0, 2 * math.pi, 0.0)  # turning, then stopped at 1 s
    ts = np.arange(0, 3.0, 0.01)
    r = tone_wheel(t, w, 10, ts)
    assert r[(ts > 0.5) & (ts < 1.0)].min() > 0
    assert np.all(r[ts > 1.0 + 0.5 + 0.01] == 0.0)


def test_deterministic_per_seed_and_truth() -> None:
    cfg = SimConfig(startups=(StartupSpec(1, 1285.2),), seed=4)
    a, b = simulate(cfg), simulate(cfg)
    for k in a.samples:
        assert np.array_equal(a.samples[k], b.samples[k])
    st = a.truth["startups"][0]
    assert round(st["inertia_kgm2"], 2) == 167.53
    assert st["clutch_torque_breakaway_nm"] == 1285.2 / (0.9 * 14.28)
    assert st["t_ramp_start_s"] < st["t_breakaway_s"] < st["t_lockup_s"] < st["t_stop_s"]
    c = simulate(SimConfig(startups=(StartupSpec(1, 1285.2),), seed=5))
    assert not np.array_equal(a.samples["clutch_position"], c.samples["clutch_position"])


def test_wear_moves_breakaway_position() -> None:
    from amtlog.config import ClutchCurve

    new = simulate(SimConfig(startups=(StartupSpec(1, 1285.2),), seed=1))
    worn = simulate(
        SimConfig(
            startups=(StartupSpec(1, 1285.2),), clutch=ClutchCurve(wear_offset_mm=0.3), seed=1
        )
    )
    dx = worn.truth["startups"][0]["x_breakaway_mm"] - new.truth["startups"][0]["x_breakaway_mm"]
    assert_allclose(dx, 0.3, atol=1e-9)


def test_tile_repeats_samples_and_truth() -> None:
    from amtlog.simulate import tile

    sim = simulate(SimConfig(startups=(StartupSpec(1, 1285.2),), seed=4))
    long = tile(sim, 3)
    assert long.t.size == 3 * sim.t.size
    assert np.all(np.diff(long.t) > 0)
    starts = long.truth["startups"]
    assert [s["index"] for s in starts] == [0, 1, 2]
    span = sim.t[-1] + sim.config.sample_dt_s
    assert_allclose(starts[2]["t_breakaway_s"] - starts[0]["t_breakaway_s"], 2 * span)
    assert starts[1]["inertia_kgm2"] == starts[0]["inertia_kgm2"]


def test_mcap_without_message_indexes_reads_the_same(tmp_path: Path) -> None:
    """write_mcap(message_indexes=False): chunk indexes but no message index record, and
    amtlog reads the same samples from it."""
    from mcap.reader import make_reader

    from amtlog.io.ingest import load_recording
    from amtlog.simulate import write_mcap

    sim = simulate(SimConfig(startups=(StartupSpec(gear=1, load_nm=900.0, ramp_mm_s=1.0),), seed=3))
    paths = {}
    for idx in (True, False):
        paths[idx] = tmp_path / f"{idx}.mcap"
        write_mcap(sim, paths[idx], chunk_size=16 * 1024, message_indexes=idx)
    for idx, p in paths.items():
        with p.open("rb") as f:
            summary = make_reader(f).get_summary()
        assert summary is not None and summary.chunk_indexes
        assert all(bool(ci.message_index_offsets) == idx for ci in summary.chunk_indexes)
    a, b = (load_recording(paths[i]).streams for i in (True, False))
    assert a.keys() == b.keys()
    for k in a:
        np.testing.assert_array_equal(a[k].t, b[k].t)
        np.testing.assert_array_equal(a[k].v, b[k].v)
