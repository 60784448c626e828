"""Types of the C extension built from amtlog/_jointfit.c (optional; see setup.py).

Every array argument is a C-contiguous float64 array (``numpy.ascontiguousarray(a,
dtype=numpy.float64)``; a TypeError otherwise).  The numpy references, which give the same
numbers operation by operation, are in amtlog/estimate/ (named in each docstring);
amtlog/estimate/kernels.py is the one place that calls these.
"""

import numpy as np
from numpy.typing import NDArray

_F64 = NDArray[np.float64]

def fit(
    t_edge: _F64,
    window: _F64,
    speed: _F64,
    latency: _F64,
    x_t: _F64,
    x_v: _F64,
    x_period_s: float,
    c1: float,
    c2: float,
    c3: float,
    engage_mm: float,
    eta_ratio: float,
    t_half_s: float,
    t_start_s: float,
    sigma_x_mm: float,
    fine_dt_s: float,
    lr_limit: float,
    detail: bool,
    /,
) -> tuple[
    bool, float, float, float, float, float, float, int, float, float, float,
    bytes | None, bytes | None,
]:  # fmt: skip
    """The joint fit of one start-up (``amtlog.estimate.core.constant_fit_numpy``).

    Returns (ok, a, b, cov00, cov01, cov11, ssr, p, lr, t_break_s, x_break_mm, xw, yw); xw
    (n x p) and yw are the bytes of float64 arrays with ``detail``, else None.
    """

def model_fit(
    t_edge: _F64,
    window: _F64,
    speed: _F64,
    latency: _F64,
    x_t: _F64,
    x_v: _F64,
    x_period_s: float,
    c1: float,
    c2: float,
    c3: float,
    engage_mm: float,
    gain: float,
    t_ref_s: float,
    t_start_s: float,
    sigma_x_mm: float,
    fine_dt_s: float,
    lag_s: float,
    viscous: bool,
    constrained: bool,
    refine: int,
    rounds: int,
    /,
) -> tuple[float, float, float, float, bytes, float, bytes, bytes, float, float] | None:
    """One load model's fit of one start-up at one clutch lag
    (``amtlog.estimate.loadmodel.Problem.fit_numpy``, with ``rounds`` rounds of weights for
    the constrained fit): the constant or the viscous load (``viscous``), free or with the
    breakaway constraint (``constrained``), the clutch position's clock ``lag_s`` behind.

    None where there is no fit (singular, no breakaway crossing, a slope a <= 0).  Else
    (a, b, c, d, cov, ssr, residuals, design, t_break_s, x_break_mm): the free form's
    parameters (d = 0 without the viscous term; c from the constraint when constrained),
    and the bytes of float64 arrays: cov (p x p, unscaled), the whitened residuals (n) and
    regressors (n x p), p = 3 free or 2 constrained, plus 1 with the viscous term.
    """

def readings(
    out_t: _F64,
    out_v: _F64,
    out_period_s: float,
    out_teeth: float,
    in_t: _F64 | None,
    in_v: _F64 | None,
    in_period_s: float,
    in_teeth: float,
    ratio: float,
    rpm_per_rad_s: float,
    t_lo_s: float,
    t_hi_s: float,
    /,
) -> bytes:
    """Both tone wheels' readings in (t_lo, t_hi]: the bytes of a (6, n) float64 table
    (``amtlog.estimate.readings.output_speed_readings_numpy``)."""

def paper(
    t: _F64,
    n_out: _F64,
    x: _F64,
    h: int,
    end: int,
    c1: float,
    c2: float,
    c3: float,
    engage_mm: float,
    eta: float,
    ratio: float,
    dt_s: float,
    load_nm: float,
    /,
) -> tuple[float, float, int]:
    """The paper's eqs. (2)-(9) on grid rows [h, end): (load_nm, inertia_kgm2, m)
    (``amtlog.estimate.paper.paper_numpy``)."""

def stribeck_fit(
    t_edge: _F64,
    window: _F64,
    speed: _F64,
    latency: _F64,
    x_t: _F64,
    x_v: _F64,
    x_period_s: float,
    c1: float,
    c2: float,
    c3: float,
    engage_mm: float,
    gain: float,
    t_ref_s: float,
    t_start_s: float,
    sigma_x_mm: float,
    fine_dt_s: float,
    lag_s: float,
    speed_rad_s: float,
    refine: int,
    rounds: int,
    /,
) -> tuple[float, float, float, float, bytes, float, bytes, bytes, float, float] | None:
    """The breakaway-constrained Stribeck fit of one start-up at one w_s = ``speed_rad_s``
    (> 0) and clutch lag (``amtlog.estimate.stribeck.fit_at_numpy``, its free fit's weights
    refined ``refine`` times and ``rounds`` rounds of the constrained fit).

    None where there is no fit.  Else what :func:`model_fit` returns, with (a, b, c, e) the
    free form's parameters (e = dT/J) and p = 3, the fitted (a, b, e).
    """

def stribeck_fits(
    t_edge: _F64,
    window: _F64,
    speed: _F64,
    latency: _F64,
    x_t: _F64,
    x_v: _F64,
    x_period_s: float,
    c1: float,
    c2: float,
    c3: float,
    engage_mm: float,
    gain: float,
    t_ref_s: float,
    t_start_s: float,
    sigma_x_mm: float,
    fine_dt_s: float,
    lag_s: float,
    speeds: _F64,
    refine: int,
    rounds: int,
    /,
) -> list[tuple[float, float, float, float, bytes, float, bytes, bytes, float, float] | None]:
    """:func:`stribeck_fit` at each w_s of ``speeds`` (each > 0): the grid laid once, its
    Stribeck column anew for each; the same numbers as one call each."""

def stribeck_score(
    t_edge: _F64,
    window: _F64,
    speed: _F64,
    latency: _F64,
    x_t: _F64,
    x_v: _F64,
    x_period_s: float,
    c1: float,
    c2: float,
    c3: float,
    engage_mm: float,
    gain: float,
    t_ref_s: float,
    t_start_s: float,
    sigma_x_mm: float,
    fine_dt_s: float,
    lag_s: float,
    a: float,
    b: float,
    t_break_s: float,
    speeds: _F64,
    /,
) -> float:
    """The largest one-sided score statistic for a Stribeck excess over ``speeds`` (w_s,
    rad/s; 1 to 12 of them) at the breakaway-constrained constant fit (a, b) whose breakaway
    instant is ``t_break_s`` (``amtlog.estimate.stribeck.score_numpy``)."""

def glitches(
    v: _F64, floor: float, rel_floor: float, k: float, half: int, max_glitches: int, /
) -> bytes:
    """Which samples of ``v`` are glitches (``amtlog.outliers.glitches``, the same arithmetic):
    the bytes of a bool array, 1 for a glitch."""

def diagnostics(
    resid: _F64,
    t: _F64,
    u: _F64,
    lags: int,
    maxlag: int,
    f_min_hz: float,
    f_max_hz: float,
    oversample: float,
    /,
) -> tuple[float, float, float, float, int, float, float, int]:
    """The numbers behind ``amtlog.diagnostics.diagnose`` (its ``Core``) for n >= 4 residuals
    at instants ``t`` and the input ``u``: (Ljung-Box Q over ``lags`` lags, lag-1
    autocorrelation, effective sample size, cross-correlation peak within +-``maxlag`` and its
    lag, Lomb-Scargle peak (Hz) on the band and its power, status: 0 a peak, 1 no band, 2
    constant residuals)."""

def hac(x: _F64, u: _F64, p: int, /) -> bytes | None:
    """``amtlog.diagnostics.newey_west_cov(x, u).cov_hac`` of the design ``x`` (n x p, p 1 to
    4, n > p + 1) and residuals ``u`` (n): the bytes of the p x p covariance, or None where
    numpy is to decide (a singular or nearly rank-deficient design)."""

def release_scratch() -> None:
    """Give back the calling thread's scratch area and FFT twiddles (one set per thread, kept
    between calls): a thread done with the fits calls it before it ends."""
