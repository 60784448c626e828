"""The numpy Stribeck fits of many w_s and lags at once (stribeck_stack.fits_many_numpy, the
Stribeck profile's where C was not built) against each fitted alone
(stribeck.fit_at_numpy, the reference); on either backend (the numpy reference runs on both)."""

from __future__ import annotations

import numpy as np
import pytest
from slips import slips_of

from amtlog.config import Bed
from amtlog.estimate import loadmodel, stribeck, stribeck_stack
from amtlog.simulate import Departures, SimConfig, StartupSpec, simulate


def _slips(frac: float) -> list[loadmodel.Slip]:
    starts = (StartupSpec(1, 1285.2), StartupSpec(3, 1000.0, ramp_mm_s=0.8))
    sim = simulate(SimConfig(startups=starts, seed=5, departures=Departures(stribeck_frac=frac)))
    return slips_of(sim, Bed())


def _same(alone: loadmodel.ModelFit | None, got: loadmodel.ModelFit | None) -> None:
    assert (alone is None) == (got is None)
    if alone is None or got is None:
        return
    # the whitened design and the covariance to 1e-8 of each column's scale, as the C fit is
    # held to (tests/test_jointfit.py): the design moves by 2e-9 when the readings move by 2e-16
    for name in ("theta", "cov", "residuals", "design"):
        x, y = np.asarray(getattr(alone, name)), np.asarray(getattr(got, name))
        scale = np.max(np.abs(x), axis=0)
        worst = float(np.max(np.abs(y - x) / scale))
        assert worst <= 1e-8, f"{name}: {worst:.2e}"
    assert got.ssr == pytest.approx(alone.ssr, rel=1e-9)
    assert got.t_breakaway_s == pytest.approx(alone.t_breakaway_s, rel=1e-10)
    assert got.inertia_kgm2 == pytest.approx(alone.inertia_kgm2, rel=1e-9)
    assert (got.lag_s, got.stribeck_speed_rad_s) == (alone.lag_s, alone.stribeck_speed_rad_s)


@pytest.mark.parametrize("frac", [0.0, 0.3])
def test_many_speeds_and_lags_are_each_alone(frac: float) -> None:
    # the profile's grid and a w_s between (one lag, as stribeck.profile fits it), and the lag
    # scan's three w_s at many lags in one stack (as stribeck.lagged_candidate fits them)
    fitted = 0
    for slip in _slips(frac):
        pb = loadmodel.Problem(slip, 0.0)
        speeds = (*stribeck.SPEEDS_RAD_S, 0.77)
        got = stribeck_stack.fits_numpy(pb, stribeck.Columns(pb), speeds)
        for w, f in zip(speeds, got, strict=True):
            fresh = loadmodel.Problem(slip, 0.0)
            _same(stribeck.fit_at_numpy(fresh, stribeck.Columns(fresh), w), f)
            fitted += f is not None
        lags = [-0.1, -0.04, 0.0, 0.02, 0.08]
        pbs = [loadmodel.Problem(slip, lag) for lag in lags]
        near = stribeck.SPEEDS_RAD_S[3:8:2]
        todo = [(p, stribeck.Columns(p), w) for p in pbs for w in near]
        for (p, _, w), f in zip(todo, stribeck_stack.fits_many_numpy(todo), strict=True):
            fresh = loadmodel.Problem(slip, p.lag_s)
            _same(stribeck.fit_at_numpy(fresh, stribeck.Columns(fresh), w), f)
            fitted += f is not None
    assert fitted > 40


def test_a_stack_of_problems_of_other_lengths_fits_each_alone() -> None:
    a, b = _slips(0.3)
    todo = [
        (p, stribeck.Columns(p), w)
        for p in (loadmodel.Problem(a, 0.0), loadmodel.Problem(b, 0.01))
        for w in (1.0, 2.0)
    ]
    assert todo[0][0].y.size != todo[2][0].y.size
    for (p, cols, w), f in zip(todo, stribeck_stack.fits_many_numpy(todo), strict=True):
        _same(stribeck.fit_at_numpy(p, cols, w), f)
    assert stribeck_stack.fits_many_numpy([]) == []
