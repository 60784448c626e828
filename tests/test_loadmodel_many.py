"""The numpy load-model fits of many problems at once (loadmodel.fit_numpy_many, the lag
profile's) against each problem fitted alone, and the batched whitening against the single one;
on either backend (the numpy reference runs on both)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from amtlog import estimate, units
from amtlog.config import Bed
from amtlog.estimate import joint, loadmodel, readings
from amtlog.rls import whiten_random_walk, whiten_random_walk_many
from amtlog.segment import find_startups
from amtlog.simulate import Departures, SimConfig, StartupSpec, simulate, to_recording


@settings(max_examples=30, deadline=None)
@given(
    rows=st.integers(min_value=1, max_value=9),
    n=st.integers(min_value=1, max_value=80),
    seed=st.integers(min_value=0, max_value=10_000),
)
def test_whitening_many_is_each_alone(rows: int, n: int, seed: int) -> None:
    # above a few rows the variance recursion runs as array steps, below as plain floats: the
    # same numbers, bit for bit
    rng = np.random.default_rng(seed)
    q = rng.uniform(1e-6, 2.0, (rows, n))
    walk = np.cumsum(rng.uniform(0.0, 1.0, (rows, n)) * (rng.uniform(size=(rows, n)) < 0.7), axis=1)
    z = rng.normal(size=(rows, n, 3))
    keep = z.copy()
    got = whiten_random_walk_many(z, q, walk)
    assert np.array_equal(z, keep)  # its input is left alone
    for i in range(rows):
        assert np.array_equal(got[i], whiten_random_walk(z[i], q[i], walk[i]))


def _slip(viscous_frac: float) -> loadmodel.Slip:
    sim = simulate(
        SimConfig(
            startups=(StartupSpec(2, 1100.0),),
            seed=4,
            departures=Departures(viscous_frac=viscous_frac),
        )
    )
    rec, bed = to_recording(sim), Bed()
    (s,) = find_startups(rec, bed)
    assert s.t_half_engagement_s is not None and s.t_lockup_s is not None
    ratio, eta = bed.ratios[s.gear], bed.efficiency[s.gear]
    r = readings.output_speed_readings_numpy(rec, bed, ratio, s.t_start_s, s.t_end_s)
    r = r.upto(s.t_lockup_s - joint.LOCK_MARGIN_S)
    xs = rec.streams[units.CLUTCH_POSITION]
    sigma = estimate.position_noise_mm(xs, s.t_half_engagement_s - 1.0, s.t_lockup_s)
    return loadmodel.Slip(
        r, xs, bed.clutch, eta * ratio, s.t_half_engagement_s, s.t_start_s, sigma
    )  # fmt: skip


@pytest.mark.parametrize("viscous", [False, True])
@pytest.mark.parametrize("constrained", [False, True])
def test_fits_of_many_lags_are_each_alone(viscous: bool, constrained: bool) -> None:
    slip = _slip(0.15)
    lags = np.arange(-loadmodel.LAG_LIMIT_S, loadmodel.LAG_LIMIT_S + 1e-9, loadmodel.LAG_STEP_S)
    many = loadmodel.fit_numpy_many(
        [loadmodel.Problem(slip, float(lag)) for lag in lags], viscous, constrained
    )
    assert sum(f is not None for f in many) > lags.size // 2
    for lag, f in zip(lags, many, strict=True):
        alone = loadmodel.Problem(slip, float(lag)).fit_numpy(viscous, constrained)
        assert (f is None) == (alone is None)
        if f is None or alone is None:
            continue
        for name in ("theta", "cov", "residuals", "design"):
            np.testing.assert_allclose(getattr(f, name), getattr(alone, name), rtol=1e-13)
        assert f.ssr == pytest.approx(alone.ssr, rel=1e-13)
        assert (f.t_breakaway_s, f.lag_s) == (alone.t_breakaway_s, alone.lag_s)


def test_a_crossing_by_the_running_peak_is_the_plain_one() -> None:
    slip = _slip(0.0)
    for lag in (-0.1, 0.0, 0.05):
        pb = loadmodel.Problem(slip, lag)
        for level in (-1.0, 0.0, 1.0, 250.0, 900.0, float(pb.drive.max()), 1e9, float("nan")):
            want = loadmodel.crossing(pb.tf, pb.drive, level, pb.moving)
            got = pb._crossing(level)
            assert got == want or (np.isnan(got) and np.isnan(want))
