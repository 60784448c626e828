"""The numpy load-model fits of many problems at once (loadmodel.fit_numpy_many, the lag
profile's) against each problem fitted alone, the batched whitening against the single one, and
the clutch sides of many lags against each laid alone; on either backend (the numpy reference
runs on both)."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from slips import slips_of

from amtlog.config import Bed
from amtlog.estimate import loadmodel
from amtlog.rls import whiten_random_walk, whiten_random_walk_many
from amtlog.simulate import Departures, SimConfig, StartupSpec, simulate


@settings(max_examples=30, deadline=None)
@given(
    rows=st.integers(min_value=1, max_value=9),
    n=st.integers(min_value=1, max_value=80),
    seed=st.integers(min_value=0, max_value=10_000),
)
def test_whitening_many_is_each_alone(rows: int, n: int, seed: int) -> None:
    # up to a few rows each is whitened alone (bit for bit); beyond, in blocks: the same to
    # rounding
    rng = np.random.default_rng(seed)
    q = rng.uniform(1e-6, 2.0, (rows, n))
    walk = np.cumsum(rng.uniform(0.0, 1.0, (rows, n)) * (rng.uniform(size=(rows, n)) < 0.7), axis=1)
    z = rng.normal(size=(rows, n, 3))
    keep = z.copy()
    got = whiten_random_walk_many(z, q, walk)
    assert np.array_equal(z, keep)  # its input is left alone
    for i in range(rows):
        alone = whiten_random_walk(z[i], q[i], walk[i])
        if rows <= 4:
            assert np.array_equal(got[i], alone)
        else:
            scale = np.max(np.abs(alone), axis=0)
            assert np.all(np.abs(got[i] - alone) <= 1e-13 * scale)


def _slip(viscous_frac: float) -> loadmodel.Slip:
    sim = simulate(
        SimConfig(
            startups=(StartupSpec(2, 1100.0),),
            seed=4,
            departures=Departures(viscous_frac=viscous_frac),
        )
    )
    (slip,) = slips_of(sim, Bed())
    return slip


@pytest.mark.parametrize("viscous", [False, True])
@pytest.mark.parametrize("constrained", [False, True])
def test_fits_of_many_lags_are_each_alone(viscous: bool, constrained: bool) -> None:
    slip = _slip(0.15)
    lags = np.arange(-loadmodel.LAG_LIMIT_S, loadmodel.LAG_LIMIT_S + 1e-9, loadmodel.LAG_STEP_S)
    many = loadmodel.fit_numpy_many(
        [loadmodel.Problem(slip, float(lag)) for lag in lags], viscous, constrained
    )
    assert sum(f is not None for f in many) > lags.size // 2
    # the same to rounding: the whitening of many runs in blocks (rls.whiten_random_walk_many)
    for lag, f in zip(lags, many, strict=True):
        alone = loadmodel.Problem(slip, float(lag)).fit_numpy(viscous, constrained)
        assert (f is None) == (alone is None)
        if f is None or alone is None:
            continue
        for name in ("theta", "cov", "residuals", "design"):
            x, y = getattr(alone, name), getattr(f, name)
            scale = np.max(np.abs(x), axis=0)
            worst = float(np.max(np.abs(y - x) / scale))
            assert worst <= 1e-9, f"{name}: {worst:.2e}"
        assert f.ssr == pytest.approx(alone.ssr, rel=1e-11)
        assert f.t_breakaway_s == pytest.approx(alone.t_breakaway_s, rel=1e-12)
        assert f.lag_s == alone.lag_s


def test_a_crossing_by_the_running_peak_is_the_plain_one() -> None:
    slip = _slip(0.0)
    for lag in (-0.1, 0.0, 0.05):
        pb = loadmodel.Problem(slip, lag)
        for level in (-1.0, 0.0, 1.0, 250.0, 900.0, float(pb.drive.max()), 1e9, float("nan")):
            want = loadmodel.crossing(pb.tf, pb.drive, level, pb.moving)
            got = pb._crossing(level)
            assert got == want or (np.isnan(got) and np.isnan(want))


def test_clutch_sides_of_many_lags_are_each_alone() -> None:
    slip = _slip(0.15)
    side = loadmodel._ReadingsSide(slip)
    lags = [-0.12, -0.03, 0.0, 0.05, 0.11]
    for lag, many in zip(lags, loadmodel._lagged_sides(slip, side, lags), strict=True):
        (alone,) = loadmodel._lagged_sides(slip, side, [lag])
        for name in ("xf", "drive", "big_f", "walk", "x3", "drive_obs", "s_obs", "peak"):
            assert np.array_equal(getattr(many, name), getattr(alone, name)), name


def test_many_lags_where_some_lose_their_breakaway(monkeypatch: pytest.MonkeyPatch) -> None:
    # a lag whose breakaway crossing fails in a later round keeps its round before, and the
    # others go on, in the stack as alone
    slip = _slip(0.15)
    lags = [-0.06, -0.02, 0.0, 0.03, 0.08]

    def problems() -> list[loadmodel.Problem]:
        out = [loadmodel.Problem(slip, lag) for lag in lags]
        for k, pb in enumerate(out[::2]):
            calls = [0]
            plain = pb._crossing

            def failing(
                level: float, plain: Any = plain, calls: list[int] = calls, k: int = k
            ) -> float:
                calls[0] += 1
                return float("nan") if calls[0] == 3 + 4 * k else plain(level)

            monkeypatch.setattr(pb, "_crossing", failing)
        return out

    many = loadmodel.fit_numpy_many(problems(), False, True)
    alone = [loadmodel.fit_numpy_many([pb], False, True)[0] for pb in problems()]
    for f, a in zip(many, alone, strict=True):
        assert (f is None) == (a is None)
        if f is not None and a is not None:
            assert f.ssr == pytest.approx(a.ssr, rel=1e-11)
            np.testing.assert_allclose(f.theta, a.theta, rtol=1e-9)
