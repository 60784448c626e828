"""The seed paper's arithmetic, reproduced."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose

from amtlog.config import PAPER_RATIOS, ClutchCurve
from amtlog.estimate import paper_inertia, paper_load_torque, paper_observations
from amtlog.rls import rls, wls
from amtlog.simulate import J_IN_KGM2, J_OUT_KGM2


def test_eq2_paper_number() -> None:
    # section 4.1: 100 N*m at half engagement, eta 0.9, i 14.28 -> 1285.20 N*m
    assert paper_load_torque(100.0, 0.9, 14.28) == pytest.approx(1285.20, rel=1e-12)
    # eq. (2) is linear in each factor
    assert paper_load_torque(50.0, 0.9, 14.28) == pytest.approx(1285.20 / 2, rel=1e-12)


def test_eq10_curve_and_inverse() -> None:
    c = ClutchCurve()
    d = 1.8
    expected = 17.2431 * d + 21.0131 * d**2 + 0.2839 * d**3
    assert_allclose(c.torque_nm(10.0 + d), expected)
    assert c.torque_nm(9.0) == 0.0  # below the kiss point: no torque
    x100 = c.position_mm(100.0)
    assert_allclose(c.torque_nm(x100), 100.0, rtol=1e-12)
    assert 11.7 < x100 < 11.9
    worn = ClutchCurve(wear_offset_mm=0.3)
    assert_allclose(worn.position_mm(100.0), x100 + 0.3)


def test_equivalent_inertia_matches_paper() -> None:
    # J_eq = J_out + J_in i^2 gives the paper's 167.53 (1st) and 148.36 (3rd) kg*m^2
    assert round(J_OUT_KGM2 + J_IN_KGM2 * PAPER_RATIOS[1] ** 2, 2) == 167.53
    assert round(J_OUT_KGM2 + J_IN_KGM2 * PAPER_RATIOS[3] ** 2, 2) == 148.36


def test_paper_errors_quoted() -> None:
    # the paper's RLS estimates, 159.49 (1st) and 151.10 kg*m^2 (3rd), are off by its quoted
    # 4.80 % and 1.85 % from the equivalent inertias of amtlog's drive-line constants
    for gear, estimate, error_pct in ((1, 159.49, 4.80), (3, 151.10, 1.85)):
        true = J_OUT_KGM2 + J_IN_KGM2 * PAPER_RATIOS[gear] ** 2
        assert round(100 * abs(estimate - true) / true, 2) == error_pct


def test_momentum_observation_eq3_by_hand() -> None:
    dt = 0.01
    t = np.linspace(0.0, 5 * dt, 6)
    tc = np.array([100.0, 110.0, 120.0, 130.0, 140.0, 150.0])
    n_o = np.array([10.0, 10.0, 12.0, 12.0, 12.0, 15.0])
    idx = np.array([0, 2, 5])
    m, h = paper_observations(t, tc, n_o, idx, load_nm=1000.0, efficiency=0.9, ratio=10.0, dt_s=dt)
    # obs 1: k=0, l=2: ((100+120)/2 + 110) * 9 - 1000*2, times dt
    assert_allclose(m[0], ((100 + 120) / 2 + 110) * 9 * dt - 1000 * 2 * dt)
    # obs 2: k=2, l=5: ((120+150)/2 + 130 + 140) * 9 - 1000*3
    assert_allclose(m[1], ((120 + 150) / 2 + 130 + 140) * 9 * dt - 1000 * 3 * dt)
    assert_allclose(h, [math.pi * 2 / 30, math.pi * 3 / 30])


def test_paper_inertia_recovers_noiseless() -> None:
    h = np.linspace(0.1, 0.5, 18)
    m = 167.53 * h
    j, hist = paper_inertia(m, h)
    assert j is not None
    assert_allclose(j, 167.53)
    assert hist is not None and hist.height == 18
    # RLS is started from the batch of the first four: nothing before observation 4
    assert np.isnan(hist["inertia_rls_kgm2"][2])
    assert_allclose(hist["inertia_rls_kgm2"][3], 167.53)
    # without the history, the same final estimate (the recursion ends at the batch one)
    j2, none = paper_inertia(m * (1 + 0.01 * np.sin(h * 40)), h, detail=False)
    j3, _ = paper_inertia(m * (1 + 0.01 * np.sin(h * 40)), h)
    assert none is None and j2 is not None and j3 is not None
    assert_allclose(j2, j3, rtol=1e-12)


@settings(max_examples=40, deadline=None)
@given(
    n=st.integers(min_value=6, max_value=40),
    seed=st.integers(min_value=0, max_value=10_000),
    n_init=st.integers(min_value=3, max_value=6),
)
def test_recursive_equals_batch(n: int, seed: int, n_init: int) -> None:
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(n, 3))
    y = x @ np.array([1.0, -2.0, 0.5]) + rng.normal(0, 0.1, n)
    q = rng.uniform(0.5, 2.0, n)
    hist = rls(x, y, q, n_init)
    for m in range(n_init - 1, n):
        theta, cov, ssr = wls(x[: m + 1], y[: m + 1], q[: m + 1])
        assert_allclose(hist.theta[m], theta, rtol=1e-7, atol=1e-9)
        assert_allclose(hist.cov[m], cov, rtol=1e-6, atol=1e-10)
        assert_allclose(hist.ssr[m], ssr, rtol=1e-6, atol=1e-9)


@settings(max_examples=30, deadline=None)
@given(n=st.integers(min_value=2, max_value=60), seed=st.integers(min_value=0, max_value=10_000))
def test_kalman_whitening_is_cholesky_whitening(n: int, seed: int) -> None:
    from amtlog.rls import whiten_random_walk

    rng = np.random.default_rng(seed)
    q = rng.uniform(0.1, 2.0, n)
    walk = np.cumsum(rng.uniform(0.0, 1.0, n))
    sigma = np.diag(q) + walk[np.minimum.outer(np.arange(n), np.arange(n))]
    z = rng.normal(size=(n, 3))
    chol = np.linalg.cholesky(sigma)
    assert_allclose(whiten_random_walk(z, q, walk), np.linalg.solve(chol, z), rtol=1e-8, atol=1e-10)


@settings(max_examples=30, deadline=None)
@given(n=st.integers(min_value=6, max_value=50), seed=st.integers(min_value=0, max_value=10_000))
def test_vectorised_history_equals_rls(n: int, seed: int) -> None:
    from amtlog.rls import wls_history

    rng = np.random.default_rng(seed)
    x = rng.normal(size=(n, 3))
    y = x @ np.array([0.5, 1.0, -1.0]) + rng.normal(0, 0.2, n)
    a = rls(x, y, np.ones(n), 6)
    b = wls_history(x, y, 6)
    assert_allclose(b.theta[5:], a.theta[5:], rtol=1e-7, atol=1e-9)
    assert_allclose(b.ssr[5:], a.ssr[5:], rtol=1e-6, atol=1e-8)


def test_history_with_a_singular_start_is_nan_there() -> None:
    """Noise-free observations whose first few are collinear: no estimate until they stop
    being so (it raised LinAlgError, an internal error, on such data)."""
    from amtlog.rls import wls_history

    x = np.column_stack([np.ones(10), np.r_[np.zeros(5), np.arange(1.0, 6.0)]])
    y = 2.0 + 3.0 * x[:, 1]
    h = wls_history(x, y, 2)
    assert np.isnan(h.theta[:5]).all()  # the second regressor is 0 there: singular
    assert_allclose(h.theta[5:], np.tile([2.0, 3.0], (5, 1)), rtol=1e-9)
