"""Clutch stage: the torque–displacement curve of eq. (1), the kiss point, and wear.

Three estimators, all pure functions over numpy arrays returning frozen dataclasses:

- :func:`fit_points` -- least squares of eq. (1) through calibration points (the paper's
  section 4.1), with the kiss point fixed or fitted (separable least squares).
- :func:`find_kiss_point` -- the kiss point from a neutral-gear test with the clutch closing
  slowly (the paper's Figure 3), corrected for the tone wheel's lag and the shaft's drag.
- :func:`fit_wear_trend` -- a linear trend of the wear offset against time and start-up count,
  and when it reaches a limit.

Positions are in mm, torques in N*m, times in s, input-shaft speed readings in rpm (the
canonical unit of :data:`amtlog.units.INPUT_SPEED`).  The method is written up in
docs/clutch.md.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from amtlog import units
from amtlog.config import ClutchCurve
from amtlog.errors import FitError

FloatArray = NDArray[np.float64]

# Two-sided 95% Student t quantiles t_{0.975, nu} for nu = 1..30; beyond, a Cornish-Fisher series.
_T975 = (
    12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228,
    2.201, 2.179, 2.160, 2.145, 2.131, 2.120, 2.110, 2.101, 2.093, 2.086,
    2.080, 2.074, 2.069, 2.064, 2.060, 2.056, 2.052, 2.048, 2.045, 2.042,
)  # fmt: skip


def t975(dof: int) -> float:
    """Student t quantile for a two-sided 95% interval with ``dof`` degrees of freedom."""
    if dof < 1:
        return math.inf
    if dof <= len(_T975):
        return _T975[dof - 1]
    z = 1.959964
    return z + (z**3 + z) / (4 * dof) + (5 * z**5 + 16 * z**3 + 3 * z) / (96 * dof**2)


# --- calibration points ---------------------------------------------------------------------


@dataclass(frozen=True)
class ClutchFit:
    """Result of :func:`fit_points`.

    ``coefficients`` are mu'*K1, mu'*K2, mu'*K3 (N*m/mm^k) of eq. (1)/(10); ``k_coefficients``
    are K1..K3 (N*m/mm^k divided by mu') when a friction coefficient was given.
    ``covariance`` is over (c1, c2, c3) with the kiss point fixed, over (c1, c2, c3, kiss) with
    it fitted.  ``rmse_nm`` is the root mean square residual (N*m) over the ``points``.
    ``position_range_mm`` is the calibrated range (lowest, highest point position).
    """

    coefficients: tuple[float, float, float]
    kiss_point_mm: float
    kiss_point_ci95_mm: tuple[float, float] | None
    rmse_nm: float
    points: int
    covariance: tuple[tuple[float, ...], ...]
    dof: int
    position_range_mm: tuple[float, float]
    k_coefficients: tuple[float, float, float] | None = None
    friction: float | None = None
    kiss_point_fitted: bool = False
    warnings: tuple[str, ...] = ()

    def curve(self, wear_offset_mm: float = 0.0) -> ClutchCurve:
        """The fitted curve as a :class:`~amtlog.config.ClutchCurve`.

        With ``wear_offset_mm`` the fitted kiss point is split into the new clutch's kiss point
        (``kiss_point_mm - wear_offset_mm``) and the offset, so ``engage_mm`` stays the fit's.
        """
        return ClutchCurve(
            coefficients=self.coefficients,
            kiss_point_mm=self.kiss_point_mm - wear_offset_mm,
            wear_offset_mm=wear_offset_mm,
        )

    def torque_nm(self, x_mm: ArrayLike) -> FloatArray:
        """Fitted clutch torque (N*m) at ``x_mm`` (mm)."""
        return self.curve().torque_nm(x_mm)


def _cubic_design(d: FloatArray) -> FloatArray:
    dp = np.clip(d, 0.0, None)
    return np.column_stack([dp, dp**2, dp**3])


def _lstsq(a: FloatArray, y: FloatArray) -> tuple[FloatArray, float]:
    coef, *_ = np.linalg.lstsq(a, y, rcond=None)
    r = y - a @ coef
    return np.asarray(coef, dtype=np.float64), float(r @ r)


def _nnls(a: FloatArray, y: FloatArray) -> FloatArray:
    """Non-negative least squares (Lawson-Hanson active set) for a handful of columns."""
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


def _is_rising(coef: FloatArray, d_lo: float, d_hi: float) -> bool:
    """Slope >= 0 from the kiss point up, and > 0 over the calibrated range [d_lo, d_hi]."""
    d = np.linspace(0.0, d_hi, 401)
    slope = coef[0] + d * (2 * coef[1] + d * 3 * coef[2])
    inside = d >= d_lo
    return bool(np.all(slope >= 0) and np.all(slope[inside] > 0))


def _fit_fixed(
    x: FloatArray, y: FloatArray, kiss: float, constrain: bool
) -> tuple[FloatArray, float]:
    a = _cubic_design(x - kiss)
    if constrain:
        coef = _nnls(a, y)
        r = y - a @ coef
        return coef, float(r @ r)
    return _lstsq(a, y)


def _fit_physical(x: FloatArray, y: FloatArray, kiss: float) -> tuple[FloatArray, float, bool]:
    """Least squares at a given kiss point; with c >= 0 when the plain fit does not rise."""
    coef, rss = _fit_fixed(x, y, kiss, constrain=False)
    if _is_rising(coef, float(x.min()) - kiss, float(x.max()) - kiss):
        return coef, rss, False
    coef, rss = _fit_fixed(x, y, kiss, constrain=True)
    return coef, rss, True


def _covariance(jac: FloatArray, rss: float, dof: int) -> FloatArray:
    s2 = rss / dof if dof > 0 else math.nan
    return np.asarray(np.linalg.pinv(jac.T @ jac) * s2, dtype=np.float64)


def _as_tuple(m: FloatArray) -> tuple[tuple[float, ...], ...]:
    return tuple(tuple(float(v) for v in row) for row in m)


def _check_points(x: FloatArray, y: FloatArray, n_params: int) -> None:
    if x.shape != y.shape or x.ndim != 1:
        raise FitError("clutch_position and clutch_torque must be 1-D and of equal length")
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y))):
        raise FitError("calibration points contain NaN or infinite values")
    what = "3 coefficients and the kiss point" if n_params == 4 else "3 coefficients"
    if np.unique(x).size < n_params:
        raise FitError(
            f"{np.unique(x).size} distinct calibration positions cannot determine the {what}; "
            f"need at least {n_params + 1} points"
        )
    if x.size <= n_params:
        raise FitError(
            f"{x.size} calibration points cannot determine the {what} with an uncertainty; "
            f"need at least {n_params + 1} points"
        )
    slope = np.polyfit(x, y, 1)[0]
    if not slope > 0:
        raise FitError(
            f"clutch_torque does not rise with clutch_position (linear slope {slope:.3g} N*m/mm)"
        )


def fit_points(
    position_mm: ArrayLike,
    torque_nm: ArrayLike,
    kiss_point_mm: float | None = None,
    friction: float | None = None,
) -> ClutchFit:
    """Fit eq. (1), T_c = c1 d + c2 d^2 + c3 d^3 with d = x - x_kiss, to calibration points.

    Parameters
    ----------
    position_mm : (n,) array
        Clutch actuator position of each half-engagement point (mm).
    torque_nm : (n,) array
        Clutch torque measured at that point (N*m).
    kiss_point_mm : float, optional
        The kiss point (mm), measured first without load (the paper's section 4.1).  Without it
        the kiss point is fitted too: separable least squares, the c's linear given the kiss
        point, with a 95% interval from the profile of the residual sum of squares.
    friction : float, optional
        mu' of eq. (1); when given, ``k_coefficients`` = coefficients / mu'.

    The curve must be physical: zero at the kiss point and rising over the calibrated range.
    When the unconstrained fit is not, the fit is redone with c1, c2, c3 >= 0 and a warning;
    when the points cannot support a rising curve at all, :class:`~amtlog.errors.FitError`.

    Examples
    --------
    >>> x = np.array([11.0, 11.5, 12.0, 12.5, 13.0])
    >>> f = fit_points(x, ClutchCurve().torque_nm(x), kiss_point_mm=10.0)
    >>> [round(c, 4) for c in f.coefficients]
    [17.2431, 21.0131, 0.2839]
    """
    x = np.asarray(position_mm, dtype=np.float64).ravel()
    y = np.asarray(torque_nm, dtype=np.float64).ravel()
    if friction is not None and not friction > 0:
        raise FitError(f"friction coefficient must be > 0, got {friction}")
    fitted = kiss_point_mm is None
    n_params = 4 if fitted else 3
    _check_points(x, y, n_params)
    warnings: list[str] = []
    ci: tuple[float, float] | None = None
    if kiss_point_mm is not None:
        kiss = float(kiss_point_mm)
        below = (x <= kiss) & (np.abs(y) > max(1.0, 0.02 * float(np.max(np.abs(y)))))
        if np.any(below):
            i = int(np.argmax(below))
            raise FitError(
                f"calibration point at {x[i]:.4g} mm carries {y[i]:.4g} N*m but lies at or below "
                f"the kiss point {kiss:.4g} mm"
            )
        coef, rss = _fit_fixed(x, y, kiss, constrain=False)
        if not _is_rising(coef, float(x.min()) - kiss, float(x.max()) - kiss):
            coef, rss = _fit_fixed(x, y, kiss, constrain=True)
            warnings.append(
                "the least-squares curve does not rise over the calibrated range; "
                "refitted with coefficients >= 0"
            )
        jac = _cubic_design(x - kiss)
    else:
        kiss, coef, rss, ci, w = _fit_free(x, y)
        warnings.extend(w)
        d = np.clip(x - kiss, 0.0, None)
        slope = coef[0] + d * (2 * coef[1] + d * 3 * coef[2])
        jac = np.column_stack([_cubic_design(x - kiss), -slope * (d > 0)])
    if not np.any(coef > 0) or not _is_rising(coef, float(x.min()) - kiss, float(x.max()) - kiss):
        raise FitError("the calibration points cannot support a clutch curve rising from zero")
    dof = x.size - n_params
    cov = _covariance(jac, rss, dof)
    c = (float(coef[0]), float(coef[1]), float(coef[2]))
    k = None if friction is None else (c[0] / friction, c[1] / friction, c[2] / friction)
    return ClutchFit(
        coefficients=c,
        kiss_point_mm=float(kiss),
        kiss_point_ci95_mm=ci,
        rmse_nm=math.sqrt(rss / x.size),
        points=int(x.size),
        covariance=_as_tuple(cov),
        dof=dof,
        position_range_mm=(float(x.min()), float(x.max())),
        k_coefficients=k,
        friction=friction,
        kiss_point_fitted=fitted,
        warnings=tuple(warnings),
    )


def _fit_free(
    x: FloatArray, y: FloatArray
) -> tuple[float, FloatArray, float, tuple[float, float] | None, list[str]]:
    """Kiss point free: profile the residual over the kiss point, the c's linear given it.

    The profile is of the physical fit (rising from the kiss point), so its 95% interval does
    not reach kiss points that only a curve dipping below zero could support.
    """
    warnings: list[str] = []
    x_lo, x_hi = float(x.min()), float(x.max())
    span = x_hi - x_lo
    lower = x_lo - 3.0 * span - 1.0
    # A cubic with a free shift is a general cubic in x, so the unconstrained optimum sits at
    # one of the real roots of the ordinary cubic fit: the largest one below the points, from
    # which the curve rises over the whole range, is the physical kiss point.
    poly = np.polyfit(x, y, 3)
    roots = np.roots(poly)
    cands = sorted(
        (float(r.real) for r in roots if abs(r.imag) < 1e-9 * max(1.0, abs(r.real))),
        reverse=True,
    )
    kiss: float | None = None
    for r in cands:
        if lower <= r < x_lo:
            coef, _ = _fit_fixed(x, y, r, constrain=False)
            if _is_rising(coef, x_lo - r, x_hi - r):
                kiss = r
            break  # only the largest root below the points can give a curve >= 0 over them

    def rss_at(k: float) -> float:
        return _fit_physical(x, y, k)[1]

    if kiss is None:
        kiss = _minimize_1d(rss_at, lower, x_lo)
    coef, rss, constrained = _fit_physical(x, y, kiss)
    if constrained:
        warnings.append(
            "no rising cubic through the points crosses zero below them; kiss point fitted with "
            "coefficients >= 0"
        )
    dof = x.size - 4
    thresh = rss * (1.0 + t975(dof) ** 2 / dof)
    lo = _crossing(rss_at, kiss, lower, thresh)
    hi = _crossing(rss_at, kiss, x_lo, thresh)
    if lo is None:
        warnings.append(f"kiss point poorly determined: its 95% interval reaches {lower:.4g} mm")
    if hi is None:
        warnings.append(
            f"kiss point poorly determined: its 95% interval reaches the lowest point {x_lo:.4g} mm"
        )
    ci = (lower if lo is None else lo, x_lo if hi is None else hi)
    return kiss, coef, rss, ci, warnings


def _minimize_1d(f: Callable[[float], float], a: float, b: float, n: int = 200) -> float:
    """Grid then golden-section minimum of ``f`` on [a, b]."""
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


def _crossing(f: Callable[[float], float], start: float, end: float, level: float) -> float | None:
    """First point from ``start`` towards ``end`` where ``f`` rises to ``level`` (None if never)."""
    grid = np.linspace(start, end, 100)
    prev = start
    for g in grid[1:]:
        if f(float(g)) >= level:
            a, b = prev, float(g)
            for _ in range(60):
                m = (a + b) / 2
                if f(m) >= level:
                    b = m
                else:
                    a = m
            return (a + b) / 2
        prev = float(g)
    return None


def curve_band(fit: ClutchFit, x_mm: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Fitted torque and its 95% confidence band (delta method) at ``x_mm``.

    Returns ``(torque_nm, lower_nm, upper_nm)``, each shaped like ``x_mm``.  The band is for the
    mean curve (where the true curve lies), not for a new measurement.
    """
    x = np.asarray(x_mm, dtype=np.float64)
    d = np.clip(x - fit.kiss_point_mm, 0.0, None)
    c1, c2, c3 = fit.coefficients
    t = d * (c1 + d * (c2 + d * c3))
    grads = [d, d**2, d**3]
    if fit.kiss_point_fitted:
        grads.append(-(c1 + d * (2 * c2 + d * 3 * c3)) * (d > 0))
    g = np.stack([np.ravel(v) for v in grads], axis=-1)
    cov = np.asarray(fit.covariance, dtype=np.float64)
    var = np.einsum("ij,jk,ik->i", g, cov, g).reshape(x.shape)
    half = t975(fit.dof) * np.sqrt(np.clip(var, 0.0, None))
    return t, t - half, t + half


# Re-exported so callers can spell the point-file columns without reaching into units.
POSITION_COLUMN = units.CLUTCH_POSITION
TORQUE_COLUMN = units.CLUTCH_TORQUE
