"""Residual diagnostics of a fitted regression: whiteness, input cross-correlation, oscillation.

In the spirit of the System Identification Toolbox's ``resid``: residuals of a model that is
right are white (no autocorrelation) and independent of the input.  Pure functions over numpy
arrays; :func:`diagnose` gathers them into a :class:`ResidualDiagnostics`.

- :func:`acf`, :func:`lag1_autocorr`, :func:`ljung_box` -- whiteness (portmanteau test);
- :func:`effective_sample_size` -- how many independent observations the residuals are worth;
- :func:`newey_west_cov` -- a covariance of least-squares coefficients that stays honest when
  the errors are autocorrelated (HAC, Bartlett kernel, Newey-West 1994 bandwidth);
- :func:`xcorr_max` -- the largest normalised cross-correlation of residuals with an input;
- :func:`dominant_frequency` -- a Lomb-Scargle periodogram for irregular sampling instants,
  with Baluev's (2008) false-alarm probability.

The formulas and lag rules are written up in docs/method.md ("Residual diagnostics").

>>> rng = np.random.default_rng(0)
>>> q, p = ljung_box(rng.normal(size=500))
>>> p > 0.01
True
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from amtlog.numerics import chi2_sf, normal_sf

FloatArray = NDArray[np.float64]


def _vector(r: ArrayLike, name: str = "residuals") -> FloatArray:
    v = np.asarray(r, dtype=np.float64).ravel()
    if not np.all(np.isfinite(v)):
        raise ValueError(f"{name} must be finite")
    return v


# --- whiteness ------------------------------------------------------------------------------


def default_lags(n: int) -> int:
    """Ljung-Box lags for ``n`` residuals: min(20, n // 5), at least 1.

    20 lags cover the correlation a compliant drive line or a misfit leaves over tens of
    readings; n // 5 keeps the statistic's chi-square approximation good for short records.
    """
    return max(1, min(20, n // 5))


def acf(r: ArrayLike, nlags: int) -> FloatArray:
    """Sample autocorrelation rho_0..rho_nlags of ``r`` (mean removed; rho_0 = 1).

    rho_k = sum_{t>=k} (r_t - mean)(r_{t-k} - mean) / sum_t (r_t - mean)^2, the usual biased
    estimator (divides every lag by the same sum), which keeps the sequence positive definite.
    Constant input gives nan beyond lag 0.

    >>> acf([1.0, -1.0, 1.0, -1.0], 1).round(2)
    array([ 1.  , -0.75])
    """
    x = _vector(r)
    n = x.size
    if nlags < 0:
        raise ValueError(f"nlags must be >= 0, got {nlags}")
    x = x - x.mean()
    top = min(nlags, n - 1)
    if top <= 32:  # a few dot products beat two FFTs
        c = np.array([x[k:] @ x[: n - k] for k in range(top + 1)])
    else:
        size = 1 << (2 * n - 1).bit_length()
        f = np.fft.rfft(x, size)
        c = np.fft.irfft(f.real**2 + f.imag**2, size)[: top + 1]
    out = np.full(nlags + 1, np.nan)
    if c[0] > 0:
        out[: c.size] = c / c[0]
        out[c.size :] = 0.0
    out[0] = 1.0
    return out


def lag1_autocorr(r: ArrayLike) -> float:
    """Lag-1 autocorrelation of ``r`` (about 0 for white residuals, -1..1)."""
    return float(acf(r, 1)[1])


def ljung_box(r: ArrayLike, lags: int | None = None, fitted: int = 0) -> tuple[float, float]:
    """Ljung-Box portmanteau statistic Q and its p-value.

    Q = n (n + 2) sum_{k=1}^{h} rho_k^2 / (n - k), compared with chi-square on h - ``fitted``
    degrees of freedom (``fitted``: ARMA parameters estimated from these residuals; regression
    coefficients do not count).  ``lags`` h defaults to :func:`default_lags`.  A small p-value
    says the residuals are not white.
    """
    x = _vector(r)
    n = x.size
    h = default_lags(n) if lags is None else int(lags)
    if not 1 <= h < n:
        raise ValueError(f"Ljung-Box needs 1 <= lags < n = {n}, got {h}")
    dof = h - fitted
    if dof < 1:
        raise ValueError(f"Ljung-Box needs lags > fitted, got lags={h}, fitted={fitted}")
    rho = acf(x, h)[1:]
    if not np.all(np.isfinite(rho)):
        return math.nan, math.nan
    q = float(n * (n + 2) * np.sum(rho**2 / (n - np.arange(1, h + 1))))
    return q, chi2_sf(q, dof)


def _bartlett_long_run(c: FloatArray, lags: int) -> float:
    """sum over |k| <= lags of (1 - |k|/(lags+1)) c_k, from the one-sided sequence c_0..c_lags."""
    k = np.arange(1, lags + 1)
    return float(c[0] + 2.0 * np.sum((1.0 - k / (lags + 1.0)) * c[1 : lags + 1]))


def effective_sample_size(r: ArrayLike, lags: int | None = None) -> float:
    """Independent observations the ``n`` residuals are worth, for their mean: n / tau.

    tau = 1 + 2 sum_{k=1}^{L} (1 - k/(L+1)) rho_k (Bartlett-weighted autocorrelations, the
    same kernel and automatic bandwidth L as :func:`newey_west_cov`), clipped to [1, n]:
    negatively correlated residuals are never counted as more than n observations.  For AR(1)
    residuals with coefficient rho this approaches n (1 - rho) / (1 + rho).
    """
    x = _vector(r)
    n = x.size
    if n < 2:
        return float(n)
    lag = newey_west_lags(x[:, None] - x.mean()) if lags is None else int(lags)
    lag = min(lag, n - 1)
    rho = acf(x, lag)
    if not np.all(np.isfinite(rho)):
        return float(n)
    tau = _bartlett_long_run(rho, lag)
    return float(n / min(max(tau, 1.0), n))


# --- HAC covariance -------------------------------------------------------------------------


def newey_west_lags(scores: ArrayLike) -> int:
    """Bartlett-kernel bandwidth by Newey & West's (1994) plug-in rule, per column, the largest.

    For each column h_t of ``scores`` (n, k): autocovariances s_j up to the pilot lag
    n_L = floor(4 (n/100)^(2/9)); s0 = s_0 + 2 sum s_j, s1 = 2 sum j s_j;
    gamma = 1.1447 ((s1/s0)^2)^(1/3); lag = floor(gamma n^(1/3)), at most n - 1.  Taking the
    largest over columns keeps the rule free of the columns' scales.
    """
    h = np.asarray(scores, dtype=np.float64)
    if h.ndim == 1:
        h = h[:, None]
    n = h.shape[0]
    if n < 3:
        return 0
    pilot = min(int(4.0 * (n / 100.0) ** (2.0 / 9.0)), n - 1)
    best = 0
    j = np.arange(1, pilot + 1)
    for col in h.T:
        s = np.array([col[k:] @ col[: n - k] for k in range(pilot + 1)]) / n
        s0 = float(s[0] + 2.0 * np.sum(s[1:]))
        s1 = float(2.0 * np.sum(j * s[1:]))
        if not s0 > 0:
            best = max(best, pilot)
            continue
        gamma = 1.1447 * ((s1 / s0) ** 2) ** (1.0 / 3.0)
        best = max(best, int(gamma * n ** (1.0 / 3.0)))
    return int(min(best, n - 1))


@dataclass(frozen=True)
class HacCovariance:
    """Result of :func:`newey_west_cov` (units: those of the coefficients, squared).

    ``cov_hac`` is the Newey-West covariance, ``cov_ols`` the plain s^2 (X^T X)^-1 with
    s^2 = RSS / (n - p); ``lags`` the Bartlett bandwidth used; ``observations`` n;
    ``prewhitened`` whether the scores were VAR(1)-prewhitened.
    """

    cov_hac: FloatArray
    cov_ols: FloatArray
    lags: int
    observations: int
    prewhitened: bool

    @property
    def variance_inflation(self) -> FloatArray:
        """diag(cov_hac) / diag(cov_ols), per coefficient (about 1 for white residuals)."""
        return np.asarray(np.diag(self.cov_hac) / np.diag(self.cov_ols), dtype=np.float64)

    @property
    def cov_honest(self) -> FloatArray:
        """The covariance to report: HAC, but never narrower than OLS for any coefficient.

        Each coefficient's variance is the larger of the two; correlations are the HAC ones.
        """
        sd_h = np.sqrt(np.clip(np.diag(self.cov_hac), 0.0, None))
        sd = np.maximum(sd_h, np.sqrt(np.diag(self.cov_ols)))
        with np.errstate(invalid="ignore", divide="ignore"):
            corr = self.cov_hac / np.outer(sd_h, sd_h)
        corr = np.where(np.isfinite(corr), corr, np.eye(corr.shape[0]))
        return np.asarray(corr * np.outer(sd, sd), dtype=np.float64)

    @property
    def effective_observations(self) -> float:
        """n divided by the largest variance inflation (at least 1): what the interval rests on."""
        return float(self.observations / max(1.0, float(np.max(self.variance_inflation))))


def _bartlett_sum(h: FloatArray, lag: int) -> FloatArray:
    """sum_{|l|<=lag} (1 - |l|/(lag+1)) sum_t h_t h_{t-l}^T (positive semi-definite)."""
    s = h.T @ h
    for k in range(1, lag + 1):
        g = h[k:].T @ h[:-k]
        s += (1.0 - k / (lag + 1.0)) * (g + g.T)
    return np.asarray(s, dtype=np.float64)


_PREWHITEN_MAX = 0.97  # Andrews & Monahan's bound on the VAR(1) prewhitening filter


def newey_west_cov(
    x: ArrayLike, resid: ArrayLike, lags: int | None = None, prewhiten: bool = True
) -> HacCovariance:
    """Newey-West (HAC) covariance of the least-squares coefficients of design ``x`` (n, p).

    cov = n/(n-p) (X^T X)^-1 S (X^T X)^-1, S the long-run covariance of the scores
    h_t = x_t u_t by the Bartlett kernel, sum_{|l|<=L} (1 - |l|/(L+1)) sum_t h_t h_{t-l}^T.
    With ``prewhiten`` (Andrews & Monahan 1992) the scores are first filtered by a VAR(1),
    e_t = h_t - A h_{t-1} (A's singular values capped at 0.97), the kernel sum is taken over
    e_t and recoloured, S = (I - A)^-1 S_e (I - A)^-T: with AR(1)-like errors this brings the
    coverage of 95% intervals from ~91% to ~93-95% (tests/test_diagnostics.py).  ``lags`` L
    defaults to :func:`newey_west_lags` on the (prewhitened) scores.  ``resid`` u are the
    least-squares residuals y - X theta.  The plain OLS covariance is returned alongside so the
    caller can take the larger (:attr:`HacCovariance.cov_honest`).

    >>> rng = np.random.default_rng(1)
    >>> x = np.column_stack([np.ones(200), rng.normal(size=200)])
    >>> hac = newey_west_cov(x, rng.normal(size=200))
    >>> bool(abs(hac.variance_inflation - 1).max() < 0.5)
    True
    """
    xm = np.asarray(x, dtype=np.float64)
    u = _vector(resid)
    if xm.ndim != 2 or xm.shape[0] != u.size:
        raise ValueError(f"design must be (n, p) with n = {u.size} residuals, got {xm.shape}")
    n, p = xm.shape
    if n <= p + 1:
        raise ValueError(f"need more observations than coefficients + 1, got n={n}, p={p}")
    bread = np.linalg.inv(xm.T @ xm)
    h = xm * u[:, None]
    if prewhiten:
        a = np.linalg.lstsq(h[:-1], h[1:], rcond=None)[0].T
        left, sv, right = np.linalg.svd(a)
        a = (left * np.minimum(sv, _PREWHITEN_MAX)) @ right
        e = h[1:] - h[:-1] @ a.T
        lag = newey_west_lags(e) if lags is None else min(int(lags), n - 2)
        color = np.linalg.inv(np.eye(p) - a)
        s = color @ _bartlett_sum(e, lag) @ color.T
    else:
        lag = newey_west_lags(h) if lags is None else min(int(lags), n - 1)
        s = _bartlett_sum(h, lag)
    cov_hac = bread @ s @ bread * (n / (n - p))
    cov_ols = bread * float(u @ u) / (n - p)
    return HacCovariance(
        cov_hac=np.asarray(cov_hac, dtype=np.float64),
        cov_ols=np.asarray(cov_ols, dtype=np.float64),
        lags=lag,
        observations=n,
        prewhitened=prewhiten,
    )


# --- cross-correlation with an input --------------------------------------------------------


@dataclass(frozen=True)
class CrossCorrelation:
    """Result of :func:`xcorr_max`.

    ``value`` is the normalised cross-correlation (-1..1) of largest magnitude; ``lag`` its lag
    in samples (positive: the residual follows the input, r_t ~ u_{t-lag}); ``bound`` the 95%
    band 1.96/sqrt(n) for one lag; ``p_value`` the chance that white residuals independent of
    the input give a peak this large over all 2 maxlag + 1 lags (Sidak over normal tails).
    """

    value: float
    lag: int
    bound: float
    p_value: float


def xcorr_max(r: ArrayLike, u: ArrayLike, maxlag: int) -> CrossCorrelation:
    """Largest normalised cross-correlation of residuals ``r`` with input ``u`` over lags ±maxlag.

    c_k = sum_t (r_t - mean r)(u_{t-k} - mean u) / sqrt(sum (r - mean r)^2 sum (u - mean u)^2).
    Under the null (r white, independent of u) each c_k is about N(0, 1/n).

    >>> u = np.sin(np.arange(300) * 0.3) + np.random.default_rng(2).normal(0, 0.3, 300)
    >>> xcorr_max(np.roll(u, 4), u, 10).lag
    4
    """
    x, y = _vector(r), _vector(u, "input")
    if x.size != y.size:
        raise ValueError(f"residuals and input differ in length: {x.size} and {y.size}")
    n = x.size
    maxlag = min(int(maxlag), n - 1)
    if maxlag < 0 or n < 2:
        raise ValueError("xcorr_max needs n >= 2 and maxlag >= 0")
    x = x - x.mean()
    y = y - y.mean()
    norm = math.sqrt(float(x @ x) * float(y @ y))
    if not norm > 0:
        return _cross_correlation(math.nan, 0, n, maxlag)
    size = 1 << (2 * n - 1).bit_length()
    c = np.fft.irfft(np.fft.rfft(x, size) * np.conj(np.fft.rfft(y, size)), size)
    # c[k] = sum_t x_{t+k} y_t: lag k >= 0 at c[k], lag -k at c[size - k]
    lags = np.arange(-maxlag, maxlag + 1)
    vals = c[lags % size] / norm
    i = int(np.argmax(np.abs(vals)))
    return _cross_correlation(float(vals[i]), int(lags[i]), n, maxlag)


def _cross_correlation(value: float, lag: int, n: int, maxlag: int) -> CrossCorrelation:
    """:func:`xcorr_max`'s result for the peak ``value`` at ``lag`` of n residuals over lags
    +-``maxlag`` (nan: residuals or input constant)."""
    bound = 1.959963984540054 / math.sqrt(n)
    if math.isnan(value):
        return CrossCorrelation(math.nan, 0, bound, math.nan)
    one = 2.0 * normal_sf(abs(value) * math.sqrt(n))
    m = 2 * maxlag + 1
    p = -math.expm1(m * math.log1p(-one)) if one < 1.0 else 1.0
    return CrossCorrelation(value, lag, bound, min(1.0, p))


# --- oscillation: Lomb-Scargle --------------------------------------------------------------


@dataclass(frozen=True)
class Oscillation:
    """Result of :func:`dominant_frequency`.

    ``frequency_hz`` the periodogram's peak; ``power`` its normalised power (0..1: the fraction
    of the residuals' variance a sinusoid at that frequency explains); ``false_alarm_p`` the
    chance that white noise gives a peak this high anywhere in the band (Baluev 2008).
    """

    frequency_hz: float
    power: float
    false_alarm_p: float


def _gls_sums(
    tc: FloatArray, y: FloatArray, freqs: FloatArray
) -> tuple[NDArray[np.complex128], NDArray[np.complex128], NDArray[np.complex128]]:
    """Direct sums (1/n) sum exp(i w t), (1/n) sum y exp(i w t), (1/n) sum exp(2 i w t)."""
    phase = 2.0 * np.pi * np.outer(freqs, tc)
    c, s = np.cos(phase), np.sin(phase)  # real cos/sin: several times faster than complex exp
    n = tc.size
    s1 = (c.sum(axis=1) + 1j * s.sum(axis=1)) / n
    sy = (c @ y + 1j * (s @ y)) / n
    s2 = ((2.0 * np.einsum("ij,ij->i", c, c) - n) + 2j * np.einsum("ij,ij->i", c, s)) / n
    c128 = np.complex128
    return np.asarray(s1, dtype=c128), np.asarray(sy, dtype=c128), np.asarray(s2, dtype=c128)


def _gls_power(
    s1: NDArray[np.complex128], sy: NDArray[np.complex128], s2: NDArray[np.complex128], yy: float
) -> FloatArray:
    """Generalised (floating-mean) Lomb-Scargle power, Zechmeister & Kuerster (2009) eq. (5).

    ``y`` has zero mean; yy = mean(y^2).  P = (SS YC^2 + CC YS^2 - 2 CS YC YS) / (yy D).
    """
    c, s = s1.real, s1.imag
    yc, ys = sy.real, sy.imag
    cc = 0.5 * (1.0 + s2.real) - c * c
    ss = 0.5 * (1.0 - s2.real) - s * s
    cs = 0.5 * s2.imag - c * s
    d = cc * ss - cs * cs
    with np.errstate(invalid="ignore", divide="ignore"):
        p = (ss * yc * yc + cc * ys * ys - 2.0 * cs * yc * ys) / (yy * d)
    return np.asarray(np.where(d > 1e-12, np.clip(p, 0.0, 1.0), 0.0), dtype=np.float64)


def _extirpolate(x: FloatArray, g: FloatArray, size: int) -> FloatArray:
    """Spread rows of values ``g`` (m, n) at real grid positions ``x`` onto ``size`` nodes.

    Press & Rybicki (1989): each value goes to the 6 nearest nodes (periodically) with Lagrange
    weights, so that sum_m G_m f(m) = sum_j g_j f(x_j) for any f smooth on the grid (exactly so
    for polynomials of degree 5).
    """
    order = 6
    base = np.floor(x).astype(np.int64) - (order // 2 - 1)
    d = x - base  # in [2, 3): the value sits between the middle two nodes
    k = np.arange(order)
    diff = d[None, :] - k[:, None]  # (order, n)
    # w_o = prod_{k != o} (d - k) / (o - k), from prefix and suffix products (no division by 0)
    before = np.vstack([np.ones_like(d), np.cumprod(diff[:-1], axis=0)])
    after = np.vstack([np.cumprod(diff[:0:-1], axis=0)[::-1], np.ones_like(d)])
    denom = np.array([math.prod(o - j for j in range(order) if j != o) for o in range(order)])
    w = before * after / denom[:, None]
    idx = ((base[None, :] + k[:, None]) % size).ravel()
    return np.stack([np.bincount(idx, weights=(w * row).ravel(), minlength=size) for row in g])


def _fast_sums(
    tc: FloatArray, y: FloatArray, df: float, kmax: int
) -> tuple[NDArray[np.complex128], NDArray[np.complex128]]:
    """(1/n) sum exp(2 pi i k df t) and (1/n) sum y exp(...) for k = 0..kmax, via one FFT."""
    size = 1 << (8 * (kmax + 1) - 1).bit_length()  # 8+ nodes a cycle at the top frequency
    x = (tc * df * size) % size
    n = tc.size
    grids = _extirpolate(x, np.stack([np.ones(n), y]), size)
    # sum_m G_m exp(+2 pi i k m / size) for real G is the conjugate of its real FFT
    sums = np.conj(np.fft.rfft(grids, axis=1)[:, : kmax + 1]) / n
    return sums[0], sums[1]


def _baluev_fap(z: float, n: int, bandwidth_hz: float, t: FloatArray) -> float:
    """Baluev (2008) false-alarm probability of a peak of normalised power ``z``.

    fap = 1 - (1 - fap_1) exp(-tau): fap_1 = (1 - z)^((n-3)/2) for one frequency, and
    tau = gamma_H W (1 - z)^((n-4)/2) sqrt((n-1) z / 2) the expected number of upcrossings,
    W = bandwidth T_eff, T_eff = sqrt(4 pi var(t)), gamma_H = sqrt(2/(n-1)) Gamma((n-1)/2) /
    Gamma((n-2)/2) (floating mean: n - 1 dof under the null, n - 3 with the sinusoid).
    """
    nh, nk = n - 1, n - 3
    if not 0.0 <= z < 1.0 or nk < 1:
        return 0.0 if z >= 1.0 else math.nan
    log1mz = math.log1p(-z)
    fap1 = math.exp(0.5 * nk * log1mz)  # P ~ Beta(1, (n-3)/2) at one frequency
    gamma_h = math.sqrt(2.0 / nh) * math.exp(math.lgamma(0.5 * nh) - math.lgamma(0.5 * (nh - 1)))
    w = bandwidth_hz * math.sqrt(4.0 * math.pi * float(np.var(t)))
    tau = gamma_h * w * math.exp(0.5 * (nk - 1) * log1mz) * math.sqrt(0.5 * nh * z)
    return float(min(1.0, -math.expm1(-tau) + fap1 * math.exp(-tau)))


OVERSAMPLE = 5.0  # the Lomb-Scargle grid's points per 1/T


def dominant_frequency(
    t: ArrayLike, r: ArrayLike, f_min: float, f_max: float, oversample: float = OVERSAMPLE
) -> Oscillation:
    """The strongest sinusoid in residuals ``r`` sampled at irregular instants ``t`` (s).

    A generalised (floating-mean) Lomb-Scargle periodogram on f_min..f_max (Hz), on a grid of
    spacing 1/(``oversample`` T) (T the record's span), evaluated by Press & Rybicki's
    extirpolation and one FFT; the peak is refined by a parabola through its neighbours and its
    power computed exactly there.  The false-alarm probability is Baluev's (2008), for the
    band searched.

    >>> rng = np.random.default_rng(3)
    >>> t = np.sort(rng.uniform(0, 2, 800))
    >>> osc = dominant_frequency(t, np.sin(2 * np.pi * 3.7 * t) + rng.normal(0, 1, 800), 0.5, 25)
    >>> round(osc.frequency_hz, 1), osc.false_alarm_p < 1e-6
    (3.7, True)
    """
    tt, y = _vector(t, "instants"), _vector(r)
    if tt.size != y.size:
        raise ValueError(f"instants and residuals differ in length: {tt.size} and {y.size}")
    n = tt.size
    span = float(tt.max() - tt.min()) if n else 0.0
    if n < 5 or not span > 0 or not 0 <= f_min < f_max:
        return _oscillation(math.nan, math.nan, _NO_BAND, tt, f_min, f_max)
    tc = tt - tt.min()
    y = y - y.mean()
    yy = float(y @ y) / n
    if not yy > 0:
        return _oscillation(math.nan, 0.0, _CONSTANT, tt, f_min, f_max)
    df = 1.0 / (oversample * span)
    k_lo = max(1, math.floor(f_min / df))
    k_hi = max(k_lo + 1, math.ceil(f_max / df))
    s1, sy = _fast_sums(tc, y, df, 2 * k_hi)
    k = np.arange(k_lo, k_hi + 1)
    power = _gls_power(s1[k], sy[k], s1[2 * k], yy)
    i = int(np.argmax(power))
    shift = 0.0
    if 0 < i < k.size - 1:  # a parabola through the peak and its neighbours
        a, b, c = power[i - 1], power[i], power[i + 1]
        if a - 2 * b + c < 0:
            shift = float(np.clip(0.5 * (a - c) / (a - 2 * b + c), -0.5, 0.5))
    cands = np.array([k[i] * df, (k[i] + shift) * df])
    exact = _gls_power(*_gls_sums(tc, y, cands), yy)  # the exact power, for the false alarm
    j = int(np.argmax(exact))
    return _oscillation(float(cands[j]), float(exact[j]), _PEAK, tt, f_min, f_max)


# what a periodogram came to (the C kernel says it by these codes too, amtlog/_jointfit.c)
_PEAK, _NO_BAND, _CONSTANT = 0, 1, 2


def _oscillation(
    f_hz: float, power: float, status: int, t: FloatArray, f_min: float, f_max: float
) -> Oscillation:
    """:func:`dominant_frequency`'s result: the peak ``f_hz`` of normalised ``power`` and its
    false-alarm probability over the band, or no periodogram (``status``)."""
    if status == _NO_BAND:
        return Oscillation(math.nan, math.nan, math.nan)
    if status == _CONSTANT:
        return Oscillation(math.nan, 0.0, 1.0)
    return Oscillation(f_hz, power, _baluev_fap(power, t.size, f_max - f_min, t))


# --- all together ---------------------------------------------------------------------------


@dataclass(frozen=True)
class ResidualDiagnostics:
    """Residual diagnostics of one start-up's fit (see :func:`diagnose`).

    - ``chi2_per_dof``: sum r^2 / (n - n_params) of the whitened residuals (1 when the noise
      model is right; dimensionless);
    - ``lag1_autocorr``: lag-1 autocorrelation (about 0 when white; -1..1);
    - ``ljung_box_p``: Ljung-Box p-value over ``ljung_box_lags`` lags (small: not white);
    - ``observations``: n; ``effective_observations``: :func:`effective_sample_size`;
    - ``input_xcorr``: largest normalised cross-correlation with the input (-1..1) at
      ``input_xcorr_lag`` samples, ``input_xcorr_p`` its p-value over all lags searched;
    - ``oscillation_hz``: the residuals' Lomb-Scargle peak (Hz), ``oscillation_power`` its
      normalised power (0..1), ``oscillation_p`` its false-alarm probability.
    """

    chi2_per_dof: float
    lag1_autocorr: float
    ljung_box_p: float
    ljung_box_lags: int
    observations: int
    effective_observations: float
    input_xcorr: float
    input_xcorr_lag: int
    input_xcorr_p: float
    oscillation_hz: float
    oscillation_power: float
    oscillation_p: float

    def to_json(self) -> dict[str, Any]:
        """The fields as a JSON-safe dict: nan and inf become None."""
        out: dict[str, Any] = {}
        for key, value in asdict(self).items():
            if isinstance(value, float) and not math.isfinite(value):
                out[key] = None
            else:
                out[key] = value
        return out


def default_maxlag(n: int) -> int:
    """Cross-correlation lags searched each way: min(25, n // 4) (``resid`` shows 25)."""
    return max(0, min(25, n // 4))


# the numbers behind diagnose() in one call, from (residuals, instants, input, Ljung-Box lags,
# cross-correlation lags, band): (Ljung-Box Q, lag-1 autocorrelation, effective sample size,
# cross-correlation peak and its lag, periodogram peak and its power, what the periodogram came
# to); the C kernel's (amtlog.estimate.kernels), where diagnose() computes them one by one
Core = Callable[
    [FloatArray, FloatArray, FloatArray, int, int, float, float],
    tuple[float, float, float, float, int, float, float, int],
]


def diagnose(
    resid: ArrayLike,
    t: ArrayLike,
    u: ArrayLike,
    n_params: int,
    *,
    f_min_hz: float | None = None,
    f_max_hz: float | None = None,
    maxlag: int | None = None,
    core: Core | None = None,
) -> ResidualDiagnostics:
    """All residual diagnostics of one fit.

    ``resid`` are the whitened residuals (unit variance if the noise model is right), ``t``
    their instants (s), ``u`` the input at those instants (e.g. the clutch torque, N*m),
    ``n_params`` the coefficients fitted.  The oscillation band defaults to 2/T .. min(25 Hz,
    half the mean sampling rate) (T the span: at least two cycles in the record; 25 Hz is three
    times the 2-8 Hz first modes of belt drive lines); ``maxlag`` to :func:`default_maxlag`.
    ``core`` computes the statistics in one call (:data:`Core`) instead of the functions of
    this module.
    """
    r = _vector(resid)
    tt = _vector(t, "instants")
    uu = _vector(u, "input")
    n = r.size
    if not n == tt.size == uu.size:
        raise ValueError(
            f"residuals, instants and input differ in length: {n}, {tt.size}, {uu.size}"
        )
    dof = n - n_params
    chi2 = float(r @ r) / dof if dof > 0 else math.nan
    nan = math.nan
    if n < 4:
        return ResidualDiagnostics(chi2, nan, nan, 0, n, float(n), nan, 0, nan, nan, nan, nan)
    lags = default_lags(n)
    ml = default_maxlag(n) if maxlag is None else maxlag
    span = float(tt.max() - tt.min())
    lo = 2.0 / span if f_min_hz is None and span > 0 else (f_min_hz or 0.0)
    hi = min(25.0, 0.5 * (n - 1) / span) if f_max_hz is None and span > 0 else (f_max_hz or 0.0)
    if core is None:
        _, lb_p = ljung_box(r, lags)
        xc = xcorr_max(r, uu, ml)
        osc = dominant_frequency(tt, r, lo, hi)
        lag1, ess = lag1_autocorr(r), effective_sample_size(r)
    else:
        if ml < 0:
            raise ValueError("xcorr_max needs n >= 2 and maxlag >= 0")
        q, lag1, ess, xc_value, xc_lag, f_hz, power, status = core(r, tt, uu, lags, ml, lo, hi)
        lb_p = chi2_sf(q, lags)
        xc = _cross_correlation(xc_value, xc_lag, n, min(ml, n - 1))
        osc = _oscillation(f_hz, power, status, tt, lo, hi)
    return ResidualDiagnostics(
        chi2_per_dof=chi2,
        lag1_autocorr=lag1,
        ljung_box_p=lb_p,
        ljung_box_lags=lags,
        observations=n,
        effective_observations=ess,
        input_xcorr=xc.value,
        input_xcorr_lag=xc.lag,
        input_xcorr_p=xc.p_value,
        oscillation_hz=osc.frequency_hz,
        oscillation_power=osc.power,
        oscillation_p=osc.false_alarm_p,
    )
