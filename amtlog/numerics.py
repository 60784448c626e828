"""Special functions (Student t, normal, chi-square) and small solvers (numpy + math only).

amtlog has no scipy, so the few distribution functions its intervals and residual tests need
live here, once:

- :func:`t_quantile` / :func:`t975` / :func:`t975_array` -- Student t quantiles for any real
  ``dof > 0`` (``inf`` gives the normal), found by Newton's method on the t tail written as a
  regularized incomplete beta function (:func:`betainc_reg`, a Lentz continued fraction); for
  large ``dof`` (500 and up for the usual p, 1e4 and up for any) the Cornish-Fisher series
  (Abramowitz & Stegun 26.7.5), which is more exact there than the long continued fraction;
- :func:`normal_quantile` (Acklam's rational start, refined by a Halley step on ``erfc``);
- :func:`chi2_sf` from the regularized incomplete gamma functions :func:`gammainc_reg` /
  :func:`gammaincc_reg` (series below ``x = a + 1``, continued fraction above, as in Numerical
  Recipes section 6.2).

All are accurate to about 1e-12 relative; tests check them against published tables.

and the small solvers more than one estimator uses (tests/test_numerics.py checks each against
analytic answers):

- :func:`nnls` -- non-negative least squares (Lawson-Hanson), the clutch curve's coefficients;
- :func:`minimize_1d` -- grid then golden section, the clutch curve's free kiss point;
- :func:`levenberg_marquardt` -- bounded nonlinear least squares, the kiss-point test's model.

>>> round(t975(3), 3), round(t975(30), 3), round(t975(math.inf), 3)
(3.182, 2.042, 1.96)
>>> round(chi2_sf(3.841, 1), 4)
0.05
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]

Z975 = 1.959963984540054  # the normal's 0.975 quantile
_EPS = 1e-15
_TINY = 1e-300
_MAX_ITER = 10_000


# --- normal ---------------------------------------------------------------------------------


def normal_cdf(x: float) -> float:
    """Standard normal distribution function Phi(x)."""
    return 0.5 * math.erfc(-x / math.sqrt(2.0))


def normal_sf(x: float) -> float:
    """Standard normal upper tail 1 - Phi(x), accurate far into the tail."""
    return 0.5 * math.erfc(x / math.sqrt(2.0))


_A = (-39.69683028665376, 220.9460984245205, -275.9285104469687, 138.3577518672690,
      -30.66479806614716, 2.506628277459239)  # fmt: skip
_B = (-54.47609879822406, 161.5858368580409, -155.6989798598866, 66.80131188771972,
      -13.28068155288572)  # fmt: skip
_C = (-7.784894002430293e-03, -3.223964580411365e-01, -2.400758277161838, -2.549732539343734,
      4.374664141464968, 2.938163982698783)  # fmt: skip
_D = (7.784695709041462e-03, 3.224671290700398e-01, 2.445134137142996, 3.754408661907416)


def normal_quantile(p: float) -> float:
    """Standard normal quantile Phi^-1(p); ``p = 0`` gives -inf, ``p = 1`` inf.

    >>> round(normal_quantile(0.975), 10)
    1.9599639845
    """
    if not 0.0 <= p <= 1.0:
        raise ValueError(f"probability must be in [0, 1], got {p}")
    if p == 0.0:
        return -math.inf
    if p == 1.0:
        return math.inf
    if p > 0.5:
        return -normal_quantile(1.0 - p)  # 1 - p is exact for p in [0.5, 1]
    if p < 0.02425:
        q = math.sqrt(-2.0 * math.log(p))
        num = ((((_C[0] * q + _C[1]) * q + _C[2]) * q + _C[3]) * q + _C[4]) * q + _C[5]
        x = num / ((((_D[0] * q + _D[1]) * q + _D[2]) * q + _D[3]) * q + 1.0)
    else:
        q = p - 0.5
        r = q * q
        num = ((((_A[0] * r + _A[1]) * r + _A[2]) * r + _A[3]) * r + _A[4]) * r + _A[5]
        x = num * q / (((((_B[0] * r + _B[1]) * r + _B[2]) * r + _B[3]) * r + _B[4]) * r + 1.0)
    for _ in range(2):  # Halley steps: Acklam's 1e-9 to full precision
        e = normal_cdf(x) - p
        u = e * math.sqrt(2.0 * math.pi) * math.exp(0.5 * x * x)
        x -= u / (1.0 + 0.5 * x * u)
    return x


# --- gamma and beta -------------------------------------------------------------------------


def _stirling_tail(x: float) -> float:
    """lgamma(x) - ((x - 1/2) ln x - x + ln(2 pi)/2), for x >= 20 (error < 1e-16)."""
    x2 = x * x
    return (1.0 / 12.0 - (1.0 / 360.0 - (1.0 / 1260.0 - 1.0 / (1680.0 * x2)) / x2) / x2) / x


def _lgamma_ratio(a: float, b: float) -> float:
    """lgamma(a) - lgamma(a + b) without the cancellation lgamma suffers for large ``a``."""
    if a < 20.0:
        return math.lgamma(a) - math.lgamma(a + b)
    s = a + b
    return (
        -(a - 0.5) * math.log1p(b / a) - b * math.log(s) + b + _stirling_tail(a) - _stirling_tail(s)
    )


def _lbeta(a: float, b: float) -> float:
    """ln B(a, b), the larger argument through :func:`_lgamma_ratio`."""
    small, large = min(a, b), max(a, b)
    return math.lgamma(small) + _lgamma_ratio(large, small)


def _betacf(a: float, b: float, x: float) -> float:
    """Continued fraction for I_x(a, b) (modified Lentz; Numerical Recipes' betacf)."""
    qab, qap, qam = a + b, a + 1.0, a - 1.0
    c = 1.0
    d = 1.0 - qab * x / qap
    d = 1.0 / (d if abs(d) > _TINY else _TINY)
    h = d
    for m in range(1, _MAX_ITER):
        m2 = 2 * m
        for aa in (
            m * (b - m) * x / ((qam + m2) * (a + m2)),
            -(a + m) * (qab + m) * x / ((a + m2) * (qap + m2)),
        ):
            d = 1.0 + aa * d
            d = 1.0 / (d if abs(d) > _TINY else _TINY)
            c = 1.0 + aa / c
            c = c if abs(c) > _TINY else _TINY
            delta = d * c
            h *= delta
        if abs(delta - 1.0) < _EPS:
            return h
    raise ArithmeticError(f"incomplete beta continued fraction did not converge (a={a}, b={b})")


def _betainc(a: float, b: float, x: float, y: float) -> float:
    """I_x(a, b) with ``y = 1 - x`` given separately (it is often known more exactly)."""
    if x <= 0.0:
        return 0.0
    if y <= 0.0:
        return 1.0
    log_front = a * math.log(x) + b * math.log(y) - _lbeta(a, b)
    if x < (a + 1.0) / (a + b + 2.0):
        return math.exp(log_front) * _betacf(a, b, x) / a
    return 1.0 - math.exp(log_front) * _betacf(b, a, y) / b


def betainc_reg(a: float, b: float, x: float) -> float:
    """Regularized incomplete beta function I_x(a, b) = B(x; a, b) / B(a, b).

    ``a, b > 0``, ``0 <= x <= 1``.

    >>> round(betainc_reg(2.0, 3.0, 0.4), 6)  # 1 - (1-x)^3 (1 + 3x) = 0.5248
    0.5248
    """
    if not (a > 0.0 and b > 0.0):
        raise ValueError(f"incomplete beta needs a, b > 0, got a={a}, b={b}")
    if not 0.0 <= x <= 1.0:
        raise ValueError(f"incomplete beta needs 0 <= x <= 1, got {x}")
    return _betainc(a, b, x, 1.0 - x)


def _gamma_series(a: float, x: float) -> float:
    """P(a, x) by its power series (converges fast for x < a + 1)."""
    ap, term = a, 1.0 / a
    total = term
    for _ in range(_MAX_ITER):
        ap += 1.0
        term *= x / ap
        total += term
        if abs(term) < abs(total) * _EPS:
            return total * math.exp(-x + a * math.log(x) - math.lgamma(a))
    raise ArithmeticError(f"incomplete gamma series did not converge (a={a}, x={x})")


def _gamma_cf(a: float, x: float) -> float:
    """Q(a, x) by its continued fraction (modified Lentz; for x >= a + 1)."""
    b = x + 1.0 - a
    c = 1.0 / _TINY
    d = 1.0 / b
    h = d
    for i in range(1, _MAX_ITER):
        an = -i * (i - a)
        b += 2.0
        d = an * d + b
        d = 1.0 / (d if abs(d) > _TINY else _TINY)
        c = b + an / c
        c = c if abs(c) > _TINY else _TINY
        delta = d * c
        h *= delta
        if abs(delta - 1.0) < _EPS:
            return h * math.exp(-x + a * math.log(x) - math.lgamma(a))
    raise ArithmeticError(f"incomplete gamma continued fraction did not converge (a={a}, x={x})")


def _gamma_pq(a: float, x: float) -> tuple[float, float]:
    """(P(a, x), Q(a, x)), each from the expansion that is exact for it."""
    if not a > 0.0:
        raise ValueError(f"incomplete gamma needs a > 0, got {a}")
    if not x >= 0.0:
        raise ValueError(f"incomplete gamma needs x >= 0, got {x}")
    if x == 0.0 or math.isinf(x):
        return (0.0, 1.0) if x == 0.0 else (1.0, 0.0)
    if x < a + 1.0:
        p = _gamma_series(a, x)
        return p, 1.0 - p
    q = _gamma_cf(a, x)
    return 1.0 - q, q


def gammainc_reg(a: float, x: float) -> float:
    """Regularized lower incomplete gamma function P(a, x) = gamma(a, x) / Gamma(a)."""
    return _gamma_pq(a, x)[0]


def gammaincc_reg(a: float, x: float) -> float:
    """Regularized upper incomplete gamma function Q(a, x) = 1 - P(a, x), exact in the tail."""
    return _gamma_pq(a, x)[1]


def chi2_sf(x: float, dof: float) -> float:
    """Upper tail P(X > x) of the chi-square distribution with ``dof > 0`` degrees of freedom.

    >>> round(chi2_sf(18.307, 10), 4)
    0.05
    """
    if not dof > 0.0:
        raise ValueError(f"chi-square needs dof > 0, got {dof}")
    if math.isnan(x):
        return math.nan
    if x <= 0.0:
        return 1.0
    return gammaincc_reg(0.5 * dof, 0.5 * x)


# --- Student t ------------------------------------------------------------------------------


def _t_tail(t: float, dof: float) -> float:
    """P(T > t) for t >= 0: I_{v/(v+t^2)}(v/2, 1/2) / 2."""
    tt = t * t
    return 0.5 * _betainc(0.5 * dof, 0.5, dof / (dof + tt), tt / (dof + tt))


def _t_log_density(t: float, dof: float) -> float:
    return (
        -0.5 * (dof + 1.0) * math.log1p(t * t / dof) - 0.5 * math.log(dof) - _lbeta(0.5 * dof, 0.5)
    )


def t_cdf(t: float, dof: float) -> float:
    """Student t distribution function P(T <= t) for real ``dof > 0`` (``inf``: the normal)."""
    if not dof > 0.0:
        raise ValueError(f"Student t needs dof > 0, got {dof}")
    if math.isinf(dof):
        return normal_cdf(t)
    if math.isnan(t):
        return math.nan
    if math.isinf(t):
        return 1.0 if t > 0 else 0.0
    tail = _t_tail(abs(t), dof)
    return 1.0 - tail if t >= 0 else tail


def _cornish_fisher(z: float, dof: float) -> float:
    """Abramowitz & Stegun 26.7.5: the t quantile as a series in 1/dof about the normal's z."""
    z2 = z * z
    g1 = z * (z2 + 1.0) / 4.0
    g2 = z * ((5.0 * z2 + 16.0) * z2 + 3.0) / 96.0
    g3 = z * (((3.0 * z2 + 19.0) * z2 + 17.0) * z2 - 15.0) / 384.0
    g4 = z * ((((79.0 * z2 + 776.0) * z2 + 1482.0) * z2 - 1920.0) * z2 - 945.0) / 92160.0
    return z + (g1 + (g2 + (g3 + g4 / dof) / dof) / dof) / dof


def _series_dof(z: float) -> float:
    """The dof from which the Cornish-Fisher series is within 1e-13 of the exact quantile.

    Its error falls as dof^-5 and grows with |z|; measured against :func:`_t_upper`.
    """
    if abs(z) <= 2.6:
        return 500.0
    return 1000.0 if abs(z) <= 4.0 else 1e4


def _t_upper(q: float, dof: float) -> float:
    """The t > 0 with P(T > t) = q, 0 < q < 1/2.

    Newton's method on the tail, which is convex and falling for t > 0: an iterate below the
    root stays below it and rises to it; the normal quantile is a lower bound for every dof.
    """
    z = -normal_quantile(q)
    t = _cornish_fisher(z, dof) if dof >= 3.0 else z + z * (z * z + 1.0) / (4.0 * dof)
    last = math.inf
    for _ in range(100):
        step = (_t_tail(t, dof) - q) / math.exp(_t_log_density(t, dof))
        t_new = max(t + step, z)
        # Newton's steps shrink quadratically until the tail's rounding (~1e-13 relative at
        # large dof, from the long continued fraction) stops them shrinking: then t is done.
        # (Far below the root of a heavy tail they grow, so that test waits until they're small.)
        size = abs(t_new - t)
        if size <= 1e-14 * t or (size >= last and size < 1e-9 * t):
            return t_new if size < last else t
        t, last = t_new, size
    raise ArithmeticError(f"t quantile did not converge (q={q}, dof={dof})")


def t_quantile(p: float, dof: float) -> float:
    """Student t quantile: the t with P(T <= t) = ``p``, for real ``dof > 0``.

    ``dof = inf`` gives the normal quantile.  ``dof <= 0`` gives the limit as dof falls to 0:
    -inf, 0 or inf for p below, at or above 1/2 (no degrees of freedom leave no finite interval).

    >>> round(t_quantile(0.975, 1), 4), round(t_quantile(0.995, 10), 3)
    (12.7062, 3.169)
    """
    if not 0.0 <= p <= 1.0:
        raise ValueError(f"probability must be in [0, 1], got {p}")
    if math.isnan(dof):
        return math.nan
    if p == 0.5:
        return 0.0
    if dof <= 0.0 or p in (0.0, 1.0):
        return math.copysign(math.inf, p - 0.5)
    if p > 0.5:
        return _t_quantile_upper(1.0 - p, float(dof))
    return -_t_quantile_upper(p, float(dof))


@functools.lru_cache(maxsize=4096)
def _t_quantile_upper(q: float, dof: float) -> float:
    if math.isinf(dof):
        return -normal_quantile(q)
    z = -normal_quantile(q)
    if dof >= _series_dof(z):
        return _cornish_fisher(z, dof)
    if dof == 1.0:
        return 1.0 / math.tan(math.pi * q)  # Cauchy: tan(pi (1/2 - q)), exact for small q
    if dof == 2.0:
        return (1.0 - 2.0 * q) / math.sqrt(2.0 * q * (1.0 - q))
    return _t_upper(q, dof)


def t975(dof: float) -> float:
    """Two-sided 95% Student t quantile t_{0.975, dof} (real ``dof``; ``<= 0`` gives inf).

    >>> round(t975(10), 3)
    2.228
    """
    return t_quantile(0.975, dof)


@functools.lru_cache(maxsize=8)
def _t975_integer_table(size: int) -> FloatArray:
    """t975(1..size), read-only; histories ask for every integer dof up to their length."""
    table = np.array([t975(float(d)) for d in range(1, size + 1)])
    table.flags.writeable = False
    return table


def t975_array(dof: ArrayLike) -> FloatArray:
    """:func:`t975` element by element, fast for arrays of thousands (histories).

    Integer dof come from a table computed once per power-of-two size; other values are computed
    once per distinct value.  ``dof <= 0`` gives inf, nan gives nan.
    """
    v = np.asarray(dof, dtype=np.float64)
    out = np.full(v.shape, np.nan)
    ok = np.isfinite(v) & (v > 0)
    out[v <= 0] = math.inf
    out[v == math.inf] = Z975
    if not ok.any():
        return out
    vals = v[ok]
    res = np.empty(vals.shape)
    integer = (vals == np.round(vals)) & (vals <= 65536)
    if integer.any():
        top = int(vals[integer].max())
        table = _t975_integer_table(1 << max(top - 1, 1).bit_length())
        res[integer] = table[vals[integer].astype(np.int64) - 1]
    if (~integer).any():
        uniq, inverse = np.unique(vals[~integer], return_inverse=True)
        res[~integer] = np.array([t975(float(u)) for u in uniq])[inverse]
    out[ok] = res
    return out


# --- solvers --------------------------------------------------------------------------------


def nnls(a: FloatArray, y: FloatArray) -> FloatArray:
    """Non-negative least squares: x >= 0 minimising |a x - y| (Lawson-Hanson active set).

    For a handful of columns (the clutch curve's three coefficients).

    >>> nnls(np.eye(2), np.array([1.0, -2.0])).tolist()
    [1.0, 0.0]
    """
    n = a.shape[1]
    x = np.zeros(n)
    passive = np.zeros(n, dtype=bool)
    for _ in range(3 * n + 10):
        w = a.T @ (y - a @ x)
        if passive.all() or not np.any((w > 1e-12 * max(1.0, float(np.abs(w).max()))) & ~passive):
            break
        j = int(np.argmax(np.where(passive, -np.inf, w)))
        passive[j] = True
        while True:
            z = np.zeros(n)
            z[passive], *_ = np.linalg.lstsq(a[:, passive], y, rcond=None)
            if np.all(z[passive] > 0):
                x = z
                break
            neg = passive & (z <= 0)
            alpha = float(np.min(x[neg] / (x[neg] - z[neg])))
            x = x + alpha * (z - x)
            passive &= x > 1e-15
            x[~passive] = 0.0
    return x


def minimize_1d(f: Callable[[float], float], a: float, b: float, n: int = 200) -> float:
    """The minimum of ``f`` on [a, b]: the best of ``n`` grid points, then golden section
    between its neighbours (80 steps), so a function with several minima gives the lowest one
    the grid resolves.

    >>> round(minimize_1d(lambda x: (x - 0.3) ** 2, -1.0, 2.0), 9)
    0.3
    """
    grid = np.linspace(a, b, n)
    vals = np.array([f(float(g)) for g in grid])
    i = int(np.argmin(vals))
    lo, hi = float(grid[max(i - 1, 0)]), float(grid[min(i + 1, n - 1)])
    g = (math.sqrt(5) - 1) / 2
    c, d = hi - g * (hi - lo), lo + g * (hi - lo)
    fc, fd = f(c), f(d)
    for _ in range(80):
        if fc < fd:
            hi, d, fd = d, c, fc
            c = hi - g * (hi - lo)
            fc = f(c)
        else:
            lo, c, fc = c, d, fd
            d = lo + g * (hi - lo)
            fd = f(d)
    return (lo + hi) / 2


def levenberg_marquardt(
    f: Callable[[FloatArray], FloatArray],
    p0: FloatArray,
    steps: FloatArray,
    lower: FloatArray,
    iters: int = 60,
) -> tuple[FloatArray, FloatArray]:
    """Minimise |f(p)|^2 with p >= lower (Levenberg-Marquardt, bounds by projection).

    ``f`` gives the residual vector; the Jacobian is by forward differences with ``steps``
    (one per parameter, also the scale of convergence: a step below 1e-3 of it ends the
    search).  Returns p and the Jacobian at it.
    """
    p = np.maximum(p0.astype(np.float64), lower)
    r = f(p)
    cost = float(r @ r)
    lam = 1e-3

    def jac(p: FloatArray, r: FloatArray) -> FloatArray:
        cols = []
        for i in range(p.size):
            q = p.copy()
            q[i] += steps[i]
            cols.append((f(q) - r) / steps[i])
        return np.column_stack(cols)

    jm = jac(p, r)
    for _ in range(iters):
        jtj = jm.T @ jm
        grad = jm.T @ r
        accepted = False
        for _ in range(12):
            a = jtj + lam * np.diag(np.diag(jtj) + 1e-12)
            try:
                dp = -np.linalg.solve(a, grad)
            except np.linalg.LinAlgError:
                lam *= 10
                continue
            q = np.maximum(p + dp, lower)
            rq = f(q)
            cq = float(rq @ rq)
            if cq < cost:
                accepted = True
                done = cost - cq < 1e-10 * cost or np.all(np.abs(q - p) < 1e-3 * steps)
                p, r, cost = q, rq, cq
                lam = max(lam / 3, 1e-9)
                break
            lam *= 4
        if not accepted:
            break
        jm = jac(p, r)
        if done:
            break
    return p, jm


def fuse_inverse_variance(
    values: Sequence[float], sds: Sequence[float]
) -> tuple[float, float, float | None]:
    """Inverse-variance weighted mean of estimates with standard deviations ``sds`` (> 0), its
    standard deviation, and the scatter's chi^2/dof (None for one estimate).  The standard
    deviation is widened by the Birge ratio sqrt(max(1, chi^2/dof)): estimates that scatter
    beyond their own intervals do not make a fused interval that is too narrow.

    >>> m, sd, chi2 = fuse_inverse_variance([10.0, 12.0], [1.0, 1.0])
    >>> round(m, 6), round(sd, 6), chi2
    (11.0, 1.0, 2.0)
    """
    w = [1.0 / s**2 for s in sds]
    sw = sum(w)
    mean = sum(wi * v for wi, v in zip(w, values, strict=True)) / sw
    sd = 1.0 / math.sqrt(sw)
    chi2 = None
    if len(w) > 1:
        chi2 = sum(wi * (v - mean) ** 2 for wi, v in zip(w, values, strict=True)) / (len(w) - 1)
        sd *= math.sqrt(max(1.0, chi2))
    return mean, sd, chi2
