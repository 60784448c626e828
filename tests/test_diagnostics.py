"""Residual diagnostics against cases with known answers (amtlog.diagnostics)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from amtlog.diagnostics import (
    ResidualDiagnostics,
    _fast_sums,
    _gls_sums,
    acf,
    default_lags,
    diagnose,
    dominant_frequency,
    effective_sample_size,
    lag1_autocorr,
    ljung_box,
    newey_west_cov,
    xcorr_max,
)
from amtlog.numerics import t975


def ar1(n: int, rho: float, rng: np.random.Generator) -> np.ndarray:
    """A stationary AR(1) series with unit innovations."""
    e = rng.normal(size=n)
    out = np.empty(n)
    out[0] = e[0] / math.sqrt(1 - rho**2)
    for i in range(1, n):
        out[i] = rho * out[i - 1] + e[i]
    return out


def irregular_instants(n: int, span_s: float, rng: np.random.Generator) -> np.ndarray:
    """Instants like tone-wheel readings: spacing that varies by a factor of three."""
    dt = rng.uniform(0.5, 1.5, n)
    t = np.cumsum(dt)
    return np.asarray((t - t[0]) * span_s / (t[-1] - t[0]), dtype=np.float64)


def test_acf_and_ljung_box_by_hand() -> None:
    r = np.array([1.0, 2.0, -1.0, 0.5, -2.0, 1.5])
    x = r - r.mean()
    c0 = x @ x
    expected = [1.0, (x[1:] @ x[:-1]) / c0, (x[2:] @ x[:-2]) / c0]
    assert_allclose(acf(r, 2), expected, rtol=1e-13)
    assert_allclose(acf(r, 40)[:3], expected, rtol=1e-13)  # the FFT path agrees
    q, p = ljung_box(r, lags=2)
    assert_allclose(q, 6 * 8 * (expected[1] ** 2 / 5 + expected[2] ** 2 / 4), rtol=1e-13)
    assert_allclose(p, math.exp(-q / 2), rtol=1e-12)  # chi-square on 2 dof
    assert default_lags(1000) == 20 and default_lags(50) == 10 and default_lags(3) == 1


def test_white_noise_gives_uniform_ljung_box_p_values() -> None:
    ps = np.array([ljung_box(np.random.default_rng(s).normal(size=300))[1] for s in range(400)])
    below = np.mean(ps < 0.05)
    # binomial(400, 0.05): mean 20, sd 4.4; a 3-sd band
    assert 0.05 - 3 * 0.0109 <= below <= 0.05 + 3 * 0.0109
    counts = np.histogram(ps, bins=4, range=(0, 1))[0]
    chi2 = float(np.sum((counts - 100) ** 2 / 100))
    assert chi2 < 16.27, counts  # chi-square(3) 0.999 quantile


def test_ar1_residuals_are_not_white() -> None:
    r = ar1(1000, 0.6, np.random.default_rng(7))
    assert abs(lag1_autocorr(r) - 0.6) < 0.08  # sd of the estimate ~0.025
    assert ljung_box(r)[1] < 1e-6
    # n (1 - rho) / (1 + rho) = 250; the Bartlett window's bias keeps it somewhat above
    n_eff = effective_sample_size(r)
    assert 150 < n_eff < 450
    assert effective_sample_size(np.random.default_rng(8).normal(size=1000)) > 800


def test_sinusoid_at_irregular_instants_gives_its_frequency() -> None:
    for seed in range(5):
        rng = np.random.default_rng(seed)
        t = irregular_instants(1500, 4.0, rng)
        r = 0.8 * np.sin(2 * np.pi * 3.7 * t + seed) + rng.normal(0, 1, t.size)
        osc = dominant_frequency(t, r, 0.5, 25.0)
        assert abs(osc.frequency_hz - 3.7) < 0.05
        assert osc.false_alarm_p < 1e-10
        assert 0.15 < osc.power < 0.4  # amplitude^2/2 over the variance: 0.32/1.32 = 0.24


def test_white_noise_gives_a_large_false_alarm_probability() -> None:
    faps = []
    for seed in range(60):
        rng = np.random.default_rng(100 + seed)
        t = irregular_instants(800, 2.0, rng)
        faps.append(dominant_frequency(t, rng.normal(size=t.size), 0.5, 25.0).false_alarm_p)
    faps_a = np.array(faps)
    # Baluev's value is an upper bound: at most about 5% of white records fall below 0.05
    assert np.mean(faps_a < 0.05) <= 0.12
    assert np.median(faps_a) > 0.3


def test_fast_periodogram_sums_match_direct_sums() -> None:
    rng = np.random.default_rng(4)
    t = irregular_instants(700, 1.7, rng)
    y = rng.normal(size=t.size)
    df = 1 / (5 * 1.7)
    s1, sy = _fast_sums(t, y, df, 400)
    k = np.arange(400 + 1)
    d1, dy, _ = _gls_sums(t, y, np.asarray(k * df, dtype=np.float64))
    assert_allclose(s1, d1, atol=3e-5)
    assert_allclose(sy, dy, atol=3e-5)


def _coverage(prewhiten: bool, seed: int, reps: int, n: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    truth = np.array([1.0, 2.0])
    hits_hac = np.zeros(2)
    hits_ols = np.zeros(2)
    tq = t975(n - 2)
    for _ in range(reps):
        x = np.column_stack([np.ones(n), ar1(n, 0.7, rng)])
        y = x @ truth + ar1(n, 0.7, rng)
        theta = np.linalg.lstsq(x, y, rcond=None)[0]
        hac = newey_west_cov(x, y - x @ theta, prewhiten=prewhiten)
        miss = np.abs(theta - truth)
        hits_hac += miss <= tq * np.sqrt(np.diag(hac.cov_honest))
        hits_ols += miss <= tq * np.sqrt(np.diag(hac.cov_ols))
    return hits_hac / reps, hits_ols / reps


def test_newey_west_intervals_cover_under_ar1_errors() -> None:
    # regressor and errors both AR(1) with rho 0.7, as smooth start-up signals are
    hac, ols = _coverage(prewhiten=True, seed=11, reps=300, n=500)
    assert np.all((hac >= 0.91) & (hac <= 0.98)), hac  # measured 0.930, 0.937
    assert np.all(ols < 0.85), ols  # plain OLS: 0.55, 0.75
    plain, _ = _coverage(prewhiten=False, seed=12, reps=200, n=500)
    assert np.all(plain > ols + 0.05), plain  # without prewhitening: better, still short


def test_newey_west_without_lags_is_the_white_covariance() -> None:
    rng = np.random.default_rng(5)
    x = np.column_stack([np.ones(50), rng.normal(size=50), rng.normal(size=50)])
    u = rng.normal(size=50) * (1 + np.abs(x[:, 1]))
    hac = newey_west_cov(x, u, lags=0, prewhiten=False)
    bread = np.linalg.inv(x.T @ x)
    white = bread @ (x.T * u**2) @ x @ bread * 50 / 47
    assert_allclose(hac.cov_hac, white, rtol=1e-12)
    assert_allclose(hac.cov_ols, bread * (u @ u) / 47, rtol=1e-12)
    assert np.all(np.diag(hac.cov_honest) >= np.diag(hac.cov_ols) * (1 - 1e-12))
    assert hac.effective_observations <= 50


def test_xcorr_finds_a_lagged_copy_of_the_input() -> None:
    rng = np.random.default_rng(6)
    u = np.convolve(rng.normal(size=620), np.ones(5) / 5, mode="valid")[:600]
    for lag in (7, -3):
        r = np.roll(u, lag) + rng.normal(0, 0.2, u.size)
        xc = xcorr_max(r, u, 20)
        assert xc.lag == lag
        assert xc.value > 0.5 and xc.p_value < 1e-10
    independent = xcorr_max(rng.normal(size=600), u, 20)
    assert abs(independent.value) < 4 * independent.bound
    assert independent.p_value > 1e-3


def test_diagnose_white_and_oscillating_residuals() -> None:
    rng = np.random.default_rng(9)
    t = irregular_instants(1200, 3.0, rng)
    u = np.cumsum(rng.normal(size=t.size))
    white = diagnose(rng.normal(size=t.size), t, u, n_params=2)
    assert isinstance(white, ResidualDiagnostics)
    assert abs(white.chi2_per_dof - 1) < 0.15
    assert abs(white.lag1_autocorr) < 0.1
    assert white.ljung_box_lags == 20 and white.observations == 1200
    assert white.effective_observations > 900
    ring = diagnose(np.sin(2 * np.pi * 5.2 * t) + rng.normal(0, 0.5, t.size), t, u, n_params=2)
    assert abs(ring.oscillation_hz - 5.2) < 0.05 and ring.oscillation_p < 1e-10
    assert ring.ljung_box_p < 1e-6 and ring.lag1_autocorr > 0.5
    doc = json.loads(json.dumps(ring.to_json()))
    assert set(doc) == set(ResidualDiagnostics.__dataclass_fields__)


def test_to_json_has_no_nan() -> None:
    d = diagnose(np.array([0.1, -0.2]), np.array([0.0, 0.1]), np.array([1.0, 2.0]), n_params=2)
    doc = d.to_json()
    assert doc["chi2_per_dof"] is None and doc["observations"] == 2
    json.dumps(doc, allow_nan=False)


def test_bad_input_is_refused() -> None:
    with pytest.raises(ValueError, match="finite"):
        ljung_box(np.array([1.0, np.nan, 2.0]))
    with pytest.raises(ValueError, match="differ in length"):
        xcorr_max(np.ones(5), np.ones(4), 2)
