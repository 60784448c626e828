"""Special functions against published tables and closed forms (amtlog.numerics)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose

from amtlog import numerics
from amtlog.numerics import (
    Z975,
    betainc_reg,
    chi2_sf,
    gammainc_reg,
    gammaincc_reg,
    normal_quantile,
    t975,
    t975_array,
    t_cdf,
    t_quantile,
)
from amtlog.numerics import _t_upper as _t_upper  # the exact inversion, to check the series

# Student t critical values t_{0.975, dof}, as printed (3 decimals) in the NIST/SEMATECH
# e-Handbook of Statistical Methods, table 1.3.6.7.2, and in Abramowitz & Stegun table 26.10.
T975_TABLE = {
    1: 12.706, 2: 4.303, 3: 3.182, 4: 2.776, 5: 2.571, 6: 2.447, 7: 2.365, 8: 2.306,
    9: 2.262, 10: 2.228, 11: 2.201, 12: 2.179, 13: 2.160, 14: 2.145, 15: 2.131, 16: 2.120,
    17: 2.110, 18: 2.101, 19: 2.093, 20: 2.086, 21: 2.080, 22: 2.074, 23: 2.069, 24: 2.064,
    25: 2.060, 26: 2.056, 27: 2.052, 28: 2.048, 29: 2.045, 30: 2.042, 40: 2.021, 50: 2.009,
    60: 2.000, 80: 1.990, 100: 1.984, 120: 1.980, 200: 1.972, math.inf: 1.960,
}  # fmt: skip

# the same tables' one-sided 5% (p = 0.95) and 0.5% (p = 0.995) columns
T_TABLE_OTHER = {
    (0.95, 1): 6.314, (0.95, 2): 2.920, (0.95, 5): 2.015, (0.95, 10): 1.812,
    (0.95, 30): 1.697, (0.95, 100): 1.660, (0.95, math.inf): 1.645,
    (0.995, 1): 63.657, (0.995, 2): 9.925, (0.995, 5): 4.032, (0.995, 10): 3.169,
    (0.995, 30): 2.750, (0.995, 100): 2.626, (0.995, math.inf): 2.576,
}  # fmt: skip

# chi-square critical values (x, dof) -> upper-tail probability, NIST table 1.3.6.7.4
CHI2_TABLE = {
    (2.706, 1): 0.10, (3.841, 1): 0.05, (6.635, 1): 0.01, (5.991, 2): 0.05,
    (7.815, 3): 0.05, (11.070, 5): 0.05, (18.307, 10): 0.05, (23.209, 10): 0.01,
    (31.410, 20): 0.05, (43.773, 30): 0.05, (124.342, 100): 0.05, (135.807, 100): 0.01,
}  # fmt: skip


@pytest.mark.parametrize(("dof", "value"), sorted(T975_TABLE.items()))
def test_t975_matches_the_published_table(dof: float, value: float) -> None:
    assert abs(t975(dof) - value) <= 5e-4 + 1e-12


@pytest.mark.parametrize(("key", "value"), sorted(T_TABLE_OTHER.items()))
def test_t_quantile_other_levels_match_the_table(key: tuple[float, float], value: float) -> None:
    p, dof = key
    assert abs(t_quantile(p, dof) - value) <= 5e-4 + 1e-12


def test_t_quantile_closed_forms() -> None:
    # dof 1 is Cauchy, dof 2 has t = (2p - 1) / sqrt(2 p (1 - p)); dof 4 checks the Newton path
    for p in (0.55, 0.8, 0.975, 0.999):
        assert_allclose(t_quantile(p, 1), math.tan(math.pi * (p - 0.5)), rtol=1e-13)
        assert_allclose(t_quantile(p, 2), (2 * p - 1) / math.sqrt(2 * p * (1 - p)), rtol=1e-13)
        # dof 4: F(t) = 1/2 + (3/4) s - s^3/4 with s = t / sqrt(4 + t^2)
        t = t_quantile(p, 4)
        s = t / math.sqrt(4 + t * t)
        assert_allclose(0.5 + 0.75 * s - 0.25 * s**3, p, rtol=1e-12)
    assert t_quantile(0.5, 7.3) == 0.0
    assert_allclose(t_quantile(0.025, 9.0), -t_quantile(0.975, 9.0), rtol=1e-15)


def test_t_cdf_closed_forms() -> None:
    for t in (-30.0, -2.0, -0.1, 0.0, 0.7, 3.0, 1e4):
        assert_allclose(t_cdf(t, 1), 0.5 + math.atan(t) / math.pi, rtol=1e-13, atol=1e-16)
        assert_allclose(t_cdf(t, 2), 0.5 + t / (2 * math.sqrt(2 + t * t)), rtol=1e-13, atol=1e-16)


def test_limits_of_dof() -> None:
    assert t975(math.inf) == Z975
    assert_allclose(t975(1e12), Z975 + (Z975**3 + Z975) / 4e12, rtol=1e-15)
    assert t975(0) == math.inf  # no degrees of freedom: no finite interval
    assert t975(-3) == math.inf
    assert math.isnan(t975(math.nan))
    # the series used for large dof agrees with the exact inversion where it takes over
    for p, dof in ((0.975, 500.0), (0.995, 500.0), (0.9999, 1000.0), (1e-9, 1e4), (0.6, 1e4)):
        q = min(p, 1 - p)
        assert_allclose(abs(t_quantile(p, dof)), _t_upper(q, dof), rtol=5e-13)


def test_t975_array_matches_scalar() -> None:
    dof = np.array([1.0, 2.0, 3.0, 2.5, 10.0, 30.0, 200.0, 1000.0, 4.0, 7.3, 0.0, np.inf, np.nan])
    expected = [t975(float(d)) for d in dof]
    assert_allclose(t975_array(dof), expected, rtol=1e-15)
    long = np.arange(1.0, 3001.0) - 0.5  # non-integer, as an effective dof is
    assert_allclose(t975_array(long)[[0, 9, 2999]], [t975(0.5), t975(9.5), t975(2999.5)])
    ints = np.arange(1.0, 5001.0)
    assert_allclose(
        t975_array(ints)[[0, 1, 29, 4999]],
        [12.7062047, 4.3026527, 2.0422725, t975(5000.0)],
        rtol=1e-7,
    )


def test_normal_quantile() -> None:
    assert_allclose(normal_quantile(0.975), 1.959963984540054, rtol=1e-15)
    assert_allclose(normal_quantile(0.95), 1.6448536269514722, rtol=1e-14)
    assert_allclose(normal_quantile(0.995), 2.5758293035489004, rtol=1e-14)
    assert_allclose(normal_quantile(1e-10), -6.361340902404056, rtol=1e-13)
    assert normal_quantile(0.5) == 0.0
    with pytest.raises(ValueError, match=r"probability must be in \[0, 1\]"):
        normal_quantile(1.5)


@pytest.mark.parametrize(("key", "p"), sorted(CHI2_TABLE.items()))
def test_chi2_sf_matches_the_published_table(key: tuple[float, float], p: float) -> None:
    x, dof = key
    # the table's x has 3 decimals; the tail moves by pdf * 5e-4 over that rounding
    assert_allclose(chi2_sf(x, dof), p, rtol=1.5e-3)


def test_chi2_sf_closed_forms() -> None:
    for x in (0.01, 0.5, 2.0, 9.0, 40.0, 200.0):
        assert_allclose(chi2_sf(x, 2), math.exp(-x / 2), rtol=1e-13)
        assert_allclose(chi2_sf(x, 1), math.erfc(math.sqrt(x / 2)), rtol=1e-12)
        assert_allclose(gammainc_reg(1.0, x) + gammaincc_reg(1.0, x), 1.0, rtol=1e-15)
    assert chi2_sf(0.0, 3) == 1.0


def test_betainc_closed_forms() -> None:
    for x in (0.0, 0.1, 0.5, 0.93, 1.0):
        assert_allclose(betainc_reg(2.5, 1.0, x), x**2.5, rtol=1e-13, atol=1e-300)
        assert_allclose(betainc_reg(1.0, 3.5, x), 1 - (1 - x) ** 3.5, rtol=1e-13, atol=1e-300)
        assert_allclose(betainc_reg(3.0, 7.0, x), 1 - betainc_reg(7.0, 3.0, 1 - x), atol=1e-14)


probs = st.floats(min_value=1e-9, max_value=1 - 1e-9)
dofs = st.floats(min_value=1.0, max_value=1e6)


@settings(max_examples=200, deadline=None)
@given(p=probs, dof=dofs)
def test_t_cdf_round_trips_the_quantile(p: float, dof: float) -> None:
    t = t_quantile(p, dof)
    tail = t_cdf(t, dof) if p < 0.5 else 1.0 - t_cdf(t, dof)
    assert_allclose(tail, min(p, 1.0 - p), rtol=1e-9)


@settings(max_examples=200, deadline=None)
@given(p1=probs, p2=probs, dof=dofs)
def test_t_quantile_is_monotone_in_p(p1: float, p2: float, dof: float) -> None:
    lo, hi = sorted((p1, p2))
    # up to the rounding of the last bits: hypothesis found t_quantile(1e-9, 2.5) one ulp above
    # t_quantile(1e-9 + 2e-25, 2.5) (the inverse is solved to machine precision, not beyond)
    a, b = t_quantile(lo, dof), t_quantile(hi, dof)
    assert a <= b + 1e-12 * max(abs(a), abs(b))


@settings(max_examples=200, deadline=None)
@given(p=probs, d1=dofs, d2=dofs)
def test_t_quantile_tails_shrink_with_dof(p: float, d1: float, d2: float) -> None:
    lo, hi = sorted((d1, d2))
    # |t| falls with dof towards the normal's |z|; 1e-12 allows the rounding of equal values
    a, b = abs(t_quantile(p, lo)), abs(t_quantile(p, hi))
    assert b <= a * (1 + 1e-12)
    assert b >= abs(normal_quantile(p)) * (1 - 1e-12)


def test_docstring_examples_run() -> None:
    import doctest

    import amtlog.diagnostics
    import amtlog.numerics

    for module in (amtlog.numerics, amtlog.diagnostics):
        result = doctest.testmod(module, optionflags=doctest.NORMALIZE_WHITESPACE)
        assert result.failed == 0 and result.attempted > 0, module.__name__


# --- solvers, against analytic answers --------------------------------------------------------


def test_nnls_is_least_squares_when_the_unconstrained_answer_is_positive() -> None:
    rng = np.random.default_rng(3)
    a = rng.normal(size=(20, 3))
    x_true = np.array([1.0, 2.0, 0.5])
    y = a @ x_true
    np.testing.assert_allclose(numerics.nnls(a, y), x_true, rtol=1e-10)


def test_nnls_clamps_a_negative_coefficient_to_zero_and_refits_the_rest() -> None:
    # orthogonal columns: the answer is each projection, clipped at zero
    a = np.array([[1.0, 0.0], [0.0, 2.0], [0.0, 0.0]])
    y = np.array([3.0, -4.0, 1.0])
    np.testing.assert_allclose(numerics.nnls(a, y), [3.0, 0.0], atol=1e-15)
    # correlated columns: with x2 = 0 the best x1 is (a1 . y) / (a1 . a1)
    a = np.array([[1.0, 1.0], [1.0, 0.0], [1.0, -1.0]])
    y = np.array([0.0, 1.0, 5.0])  # unconstrained: x = (2, -2.5)
    np.testing.assert_allclose(numerics.nnls(a, y), [2.0, 0.0], atol=1e-12)


def test_minimize_1d_finds_the_vertex_and_the_lower_of_two_minima() -> None:
    # a parabola's vertex, to the sqrt(eps)-relative resolution a comparison of values can give
    got = numerics.minimize_1d(lambda x: (x - 1.234) ** 2 + 7.0, -5.0, 5.0)
    assert got == pytest.approx(1.234, abs=1e-6)
    # minima at -1 (value 0) and near +1 (value 0.5): the grid finds the lower
    x = numerics.minimize_1d(lambda x: (x * x - 1.0) ** 2 + 0.25 * (x + 1.0), -2.0, 2.0)
    assert x == pytest.approx(-1.0, abs=0.05)
    # at a bound when f is monotonic there
    assert numerics.minimize_1d(lambda x: x, 2.0, 3.0) == pytest.approx(2.0, abs=1e-6)


def test_levenberg_marquardt_fits_an_exponential_decay_exactly() -> None:
    t = np.linspace(0.0, 4.0, 30)
    y = 3.0 * np.exp(-1.7 * t) + 0.2

    def residual(p: np.ndarray) -> np.ndarray:
        return np.asarray(p[0] * np.exp(-p[1] * t) + p[2] - y)

    p, jac = numerics.levenberg_marquardt(
        residual, np.array([1.0, 0.5, 0.0]), steps=np.full(3, 1e-6), lower=np.full(3, -10.0)
    )
    np.testing.assert_allclose(p, [3.0, 1.7, 0.2], rtol=1e-5)
    # the Jacobian returned is the residual's at the answer: d r / d p2 is 1 everywhere
    np.testing.assert_allclose(jac[:, 2], 1.0, rtol=1e-6)


def test_levenberg_marquardt_stops_at_the_bound() -> None:
    # min (p - 2)^2 with p >= 3: the answer is the bound
    p, _ = numerics.levenberg_marquardt(
        lambda p: np.asarray(p - 2.0),
        np.array([5.0]),
        steps=np.array([1e-6]),
        lower=np.array([3.0]),
    )
    assert p[0] == pytest.approx(3.0, abs=1e-9)
