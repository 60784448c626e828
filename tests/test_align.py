"""Alignment onto the analysis grid: held values are not moved in time, interpolation is exact."""

from __future__ import annotations

import numpy as np
import polars as pl
from hypothesis import given, settings
from hypothesis import strategies as st

from amtlog import align, units
from amtlog.recording import Stream


def s(t: list[float] | np.ndarray, v: list[float] | np.ndarray) -> Stream:
    return Stream(np.asarray(t, dtype=np.float64), np.asarray(v, dtype=np.float64))


def test_grid_reaches_the_last_sample() -> None:
    np.testing.assert_allclose(align.grid(0.03, 0.01), [0.0, 0.01, 0.02, 0.03])
    np.testing.assert_allclose(align.grid(0.0349, 0.01), [0.0, 0.01, 0.02, 0.03])
    assert align.grid(0.0, 0.01).tolist() == [0.0]


def test_held_speed_appears_at_or_after_its_sample_never_before() -> None:
    # tone-wheel updates at 5 ms and 25 ms
    f = align.align({units.INPUT_SPEED: s([0.005, 0.025], [100.0, 200.0])}, 0.01)
    assert f[units.TIME].to_list() == [0.0, 0.01, 0.02]
    # before the first sample: 0 (no tooth edge seen), then each value from its instant on
    assert f[units.INPUT_SPEED].to_list() == [0.0, 100.0, 100.0]


def test_sample_on_a_grid_instant_counts_at_that_instant() -> None:
    # times made relative from ns log_times: 0.29 is not bit-equal to 29 * 0.01
    t = (np.array([0, 290_000_000, 300_000_000]) - 0) / 1e9
    f = align.align({units.OUTPUT_SPEED: s(t, [1.0, 2.0, 3.0])}, 0.01)
    v = f[units.OUTPUT_SPEED].to_numpy()
    assert v[28] == 1.0 and v[29] == 2.0 and v[30] == 3.0


def test_gear_before_first_sample_takes_the_first_value_and_is_int() -> None:
    f = align.align(
        {units.GEAR: s([0.02, 0.05], [2.0, 0.0]), units.MOTOR_SPEED: s([0.0, 0.07], [0.0, 7.0])},
        0.01,
    )
    assert f.schema[units.GEAR] == pl.Int64
    assert f[units.GEAR].to_list() == [2, 2, 2, 2, 2, 0, 0, 0]
    assert f.columns == [units.TIME, units.MOTOR_SPEED, units.GEAR]


def test_three_ms_phase_is_interpolated_exactly() -> None:
    # clutch position sampled at 100 Hz, 3 ms after the grid: a ramp x = 2 t + 1 (mm)
    t = 0.003 + np.arange(200) * 0.01
    f = align.align(
        {units.CLUTCH_POSITION: s(t, 2.0 * t + 1.0), units.MOTOR_SPEED: s([0.0, 2.0], [0.0, 0.0])},
        0.01,
    )
    g = f[units.TIME].to_numpy()
    x = f[units.CLUTCH_POSITION].to_numpy()
    inside = (g >= t[0]) & (g <= t[-1])
    np.testing.assert_allclose(x[inside], 2.0 * g[inside] + 1.0, rtol=0, atol=1e-12)
    assert x[0] == 2.0 * t[0] + 1.0  # held at the first sample before it


def test_gap_stats() -> None:
    t = np.concatenate([np.arange(100) * 0.01, 1.5 + np.arange(10) * 0.01])
    g = align.gap_stats(t)
    assert g.samples == 110 and g.gaps == 1
    np.testing.assert_allclose(g.rate_hz, 100.0)
    np.testing.assert_allclose(g.longest_gap_s, 1.5 - 0.99)
    assert align.gap_stats(t, event=True).gaps == 0
    assert align.gap_stats(np.array([1.0])).rate_hz == 0.0


@settings(max_examples=60, deadline=None)
@given(
    st.lists(st.integers(1, 50), min_size=1, max_size=40),
    st.integers(0, 9),
)
def test_held_value_never_comes_from_the_future(steps: list[int], phase_ms: int) -> None:
    # sample instants on a 1 ms lattice, held onto a 10 ms grid
    t_ms = phase_ms + np.cumsum([0, *steps])
    stream = s(t_ms / 1000.0, np.arange(t_ms.size, dtype=np.float64) + 1.0)
    f = align.align({units.OUTPUT_SPEED: stream}, 0.01)
    g_ms = np.rint(f[units.TIME].to_numpy() * 1000).astype(int)
    v = f[units.OUTPUT_SPEED].to_numpy()
    for gk, vk in zip(g_ms, v, strict=True):
        expected = np.count_nonzero(t_ms <= gk)  # value k+1 is the k-th sample's
        assert vk == float(expected)


def test_samples_on_the_grid_pass_through_unchanged() -> None:
    t = np.arange(50) * 0.01 + 1e-12  # a CSV's times, parsed from text
    v = np.sin(np.arange(50.0))
    f = align.align({units.INPUT_SPEED: s(t, v), units.MOTOR_SPEED: s(t, v)}, 0.01)
    g = f[units.TIME].to_numpy()
    np.testing.assert_array_equal(f[units.INPUT_SPEED].to_numpy(), v)
    np.testing.assert_array_equal(align.hold(s(t, v), g, 0.0), v)  # same as the general rule
    np.testing.assert_allclose(align.interpolate(s(t, v), g), v, atol=1e-9)
