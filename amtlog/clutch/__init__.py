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
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from amtlog import units
from amtlog.config import Bed, ClutchCurve
from amtlog.errors import BadInput, FitError, InputNotFound, MissingChannel
from amtlog.io import MCAP_MAGIC
from amtlog.io.fileio import atomic_write
from amtlog.numerics import levenberg_marquardt, minimize_1d, nnls, t975
from amtlog.recording import Recording, Stream
from amtlog.segment import LOCK_TOL_REL, LOCK_TOL_RPM, Startup, find_startups

FloatArray = NDArray[np.float64]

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
        coef = nnls(a, y)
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
        kiss = minimize_1d(rss_at, lower, x_lo)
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


# --- kiss-point test ------------------------------------------------------------------------


@dataclass(frozen=True)
class KissPoint:
    """One kiss-point test (gear in neutral, clutch closing slowly): where torque starts.

    ``kiss_point_mm`` is where the clutch starts to carry torque (the curve's zero, eq. (1)'s
    x_ce + dx_ce); ``onset_mm`` is where the input shaft starts to turn, later by the position
    needed to overcome the shaft's static drag ``drag_nm``; ``first_reading_mm`` is where the
    tone wheel first showed a speed, later again (two tooth edges are needed).
    ``wear_offset_mm`` is ``kiss_point_mm`` minus the new clutch's kiss point (None without it).
    """

    kiss_point_mm: float
    kiss_point_ci95_mm: tuple[float, float]
    onset_mm: float
    first_reading_mm: float
    t_kiss_s: float
    t_onset_s: float
    t_first_reading_s: float
    t_start_s: float
    t_end_s: float
    ramp_mm_s: float
    drag_nm: float
    drag_nm_per_rad_s: float
    inertia_kgm2: float
    readings: int
    rmse_rpm: float
    wear_offset_mm: float | None = None
    warnings: tuple[str, ...] = ()


def _edge_times(s: FloatArray, tau: FloatArray, dt: float) -> tuple[FloatArray, int]:
    """Tooth-edge instants behind readings updated at samples ``s`` with periods ``tau``.

    An edge is somewhere in the sample interval before the update.  While the periods are longer
    than a sample interval every edge shows up, so consecutive edges are exactly ``tau`` apart:
    the chain pins all of them down to the intersection of their intervals.  Returns the edge
    times and how many readings the chain covered.
    """
    e = s - np.minimum(tau, dt) / 2.0
    n = 0
    while n < min(s.size, 60) and tau[n] > dt * 1.05 and (n == 0 or s[n] - s[n - 1] <= tau[n] + dt):
        n += 1
    if n >= 2:
        cum = np.concatenate([[0.0], np.cumsum(tau[1:n])])  # e_k = e_0 + cum_k
        lo = float(np.max(s[:n] - dt - cum))
        hi = float(np.min(s[:n] - cum))
        e0 = (lo + hi) / 2.0 if lo <= hi else float(np.mean(s[:n] - dt / 2.0 - cum))
        e[:n] = e0 + cum
    return e, n


@dataclass(frozen=True)
class _Ramp:
    t_ref_s: float
    x_ref_mm: float
    rate_mm_s: float
    sigma_mm: float

    def x(self, t: FloatArray | float) -> FloatArray:
        return np.asarray(self.x_ref_mm + self.rate_mm_s * (np.asarray(t) - self.t_ref_s))

    def t_at(self, x_mm: float) -> float:
        return self.t_ref_s + (x_mm - self.x_ref_mm) / self.rate_mm_s


def _fit_ramp(t: FloatArray, x: FloatArray) -> _Ramp:
    tr = float(np.mean(t))
    a = np.column_stack([np.ones_like(t), t - tr])
    (x0, r), rss = _lstsq(a, x)
    return _Ramp(tr, float(x0), float(r), math.sqrt(rss / max(t.size - 2, 1)))


class _ShaftModel:
    """Input shaft in neutral: J w' = T_c(x(t) - x_kiss) - D - B w once T_c exceeds D.

    Given (x_kiss, D, B/J) the speed is linear in 1/J, which is solved for in closed form.
    """

    def __init__(
        self,
        ramp: _Ramp,
        coefficients: tuple[float, float, float],
        e: FloatArray,
        tau: FloatArray,
        w: FloatArray,
        t0: float,
        inertia_kgm2: float | None = None,
    ) -> None:
        self.inertia_kgm2 = inertia_kgm2
        self.ramp, self.coefficients = ramp, coefficients
        self.e, self.tau, self.w = e, tau, w
        self.h = 5e-4
        self.grid = np.arange(t0, float(e.max()) + 2 * self.h, self.h)
        self.xg = ramp.x(self.grid)

    def unit_response(self, kiss: float, drag: float, beta: float) -> tuple[FloatArray, float]:
        """Predicted readings for 1/J = 1 and the onset time."""
        c = ClutchCurve(self.coefficients, kiss_point_mm=kiss)
        g = c.torque_nm(self.xg) - drag
        on = int(np.argmax(g > 0)) if np.any(g > 0) else self.grid.size - 1
        g[:on] = 0.0
        tg = self.grid - self.grid[on]
        decay = np.exp(-beta * tg)
        u = decay * np.cumsum(g / np.where(decay > 0, decay, 1.0)) * self.h
        theta = np.concatenate([[0.0], np.cumsum(0.5 * (u[1:] + u[:-1]) * self.h)])
        th1 = np.interp(self.e, self.grid, theta)
        th0 = np.interp(self.e - self.tau, self.grid, theta)
        # onset between grid points where g crosses the drag, linearly
        t_on = float(self.grid[on])
        if on > 0:
            g0 = c.torque_nm(self.xg[on - 1]) - drag
            g1 = g[on]
            t_on = float(self.grid[on - 1] + self.h * (-g0) / max(g1 - g0, 1e-300))
        return np.asarray((th1 - th0) / self.tau), t_on

    def residuals(self, p: FloatArray) -> tuple[FloatArray, float, float]:
        pred, t_on = self.unit_response(float(p[0]), float(p[1]), float(p[2]))
        den = float(pred @ pred)
        if self.inertia_kgm2 is not None:
            inv_j = 1.0 / self.inertia_kgm2
        else:
            inv_j = float(pred @ self.w) / den if den > 0 else 0.0
        return self.w - inv_j * pred, inv_j, t_on


def find_kiss_point(
    t_s: ArrayLike,
    clutch_position_mm: ArrayLike,
    input_speed_stream_t: ArrayLike,
    input_speed_stream_v: ArrayLike,
    input_teeth: int,
    *,
    curve: ClutchCurve | None = None,
    max_fraction: float = 0.8,
    inertia_kgm2: float | None = None,
) -> KissPoint:
    """Kiss point from one kiss-point test (the paper's Figure 3).

    Parameters
    ----------
    t_s, clutch_position_mm : (n,) arrays
        Clutch actuator position (mm) and its sample times (s) over the test: gear in neutral,
        clutch closing slowly (a straight ramp) from open until the input shaft turns.
    input_speed_stream_t, input_speed_stream_v : (m,) arrays
        The input-shaft tone wheel's native samples: times (s) and readings (rpm).
    input_teeth : int
        Teeth of the input tone wheel.
    curve : ClutchCurve, optional
        The new clutch (shape of eq. (1) and its kiss point); the shape carries the fit from
        where the shaft turns back to where the torque starts, and ``wear_offset_mm`` is the
        kiss point found minus ``curve.kiss_point_mm``.  Default: the paper's clutch.
    max_fraction : float
        Readings up to this fraction of the test's highest reading are used (the shaft locks to
        the motor at the end).

    Method: each reading is the mean speed over its last tooth period, ending at a tooth edge
    somewhere in the sample interval before it changed; chained periods pin the edges down.
    The readings are fitted with the shaft's physics, J w' = T_c(x(t) - x_kiss) - D - B w
    after T_c first exceeds the static drag D, x(t) the fitted ramp, T_c of the curve's shape:
    unknowns x_kiss, D, B/J (Levenberg-Marquardt) and 1/J (linear).  See docs/clutch.md.
    """
    tx = np.asarray(t_s, dtype=np.float64).ravel()
    xx = np.asarray(clutch_position_mm, dtype=np.float64).ravel()
    ts = np.asarray(input_speed_stream_t, dtype=np.float64).ravel()
    vs = np.asarray(input_speed_stream_v, dtype=np.float64).ravel()
    base = curve if curve is not None else ClutchCurve()
    where = f"kiss-point test at {tx[0]:.2f}-{tx[-1]:.2f} s" if tx.size else "kiss-point test"
    if tx.size < 3 or ts.size < 3:
        raise FitError(f"{where}: too few samples")
    warnings: list[str] = []
    dt = float(np.median(np.diff(ts)))
    nz = np.nonzero(vs > 0)[0]
    if nz.size == 0:
        raise FitError(f"{where}: the input shaft never turns (input_speed stays 0)")
    if nz[0] == 0:
        raise FitError(f"{where}: the input shaft is already turning at the start of the test")
    v_max = float(vs.max())
    change = np.concatenate([[False], vs[1:] != vs[:-1]]) & (vs > 0)
    change &= np.arange(vs.size) >= nz[0]
    idx = np.nonzero(change)[0]
    high = np.nonzero(vs > max_fraction * v_max)[0]
    if high.size:  # up to the first reading near the top: lock-up, then the clutch reopens
        idx = idx[idx < high[0]]
    if idx.size < 6:
        raise FitError(f"{where}: only {idx.size} input_speed readings before lock-up; need 6")
    s = ts[idx]
    w = units.rpm_to_rad_s(vs[idx])
    tau = 2.0 * math.pi / (input_teeth * w)
    e, chained = _edge_times(s, tau, dt)
    t_first = float(s[0])
    # the ramp over the part of the test that matters: up to 3 s before the first reading
    m = (tx >= t_first - 3.0) & (tx <= float(s[-1]))
    if np.count_nonzero(m) < 3:
        raise FitError(f"{where}: no clutch_position samples around the onset")
    ramp = _fit_ramp(tx[m], xx[m])
    if not ramp.rate_mm_s > 0:
        raise FitError(f"{where}: the clutch does not close (position falls or holds)")
    model = _ShaftModel(ramp, base.coefficients, e, tau, w, float(tx[m][0]), inertia_kgm2)

    # With the inertia known, the drag is identified by how fast the shaft speeds up once it
    # turns; without it, drag and kiss point trade off (ill-conditioned), so the static drag is
    # taken as nil and the kiss point is where the shaft starts to turn.
    free = [0, 1, 2] if inertia_kgm2 is not None else [0, 2]
    full0 = np.array([0.0, 0.0, 0.05])

    def expand(q: FloatArray) -> FloatArray:
        full = full0.copy()
        full[free] = q
        return full

    def f(q: FloatArray) -> FloatArray:
        return model.residuals(expand(q))[0]

    x_first = float(ramp.x(t_first))
    steps = np.array([2e-3, 0.02, 0.005])[free]
    lower = np.array([-np.inf, 0.0, 0.0])[free]
    best: tuple[float, FloatArray, FloatArray] | None = None
    for back in (0.05, 0.15, 0.3):  # onset a little before the first reading
        q0 = np.array([x_first - back, 0.3, 0.05])[free]
        q, jm = levenberg_marquardt(f, q0, steps=steps, lower=lower)
        rq = f(q)
        cost = float(rq @ rq)
        if best is None or cost < best[0]:
            best = (cost, q, jm)
    assert best is not None
    cost, q, jm = best
    p = expand(q)
    r, inv_j, t_on = model.residuals(p)
    kiss, drag, beta = float(p[0]), float(p[1]), float(p[2])
    if inertia_kgm2 is None:
        dx = 1.0 / base.coefficients[0] if base.coefficients[0] > 0 else math.nan
        warnings.append(
            f"{where}: input-shaft inertia not given, so the static drag is taken as 0 and the "
            f"kiss point is where the shaft starts to turn (each N*m of drag: {dx:.3f} mm late)"
        )
    dof = max(r.size - len(free) - (inertia_kgm2 is None), 1)
    s2 = cost / dof
    cov = np.linalg.pinv(jm.T @ jm) * s2
    se_kiss = math.sqrt(max(float(cov[0, 0]), 0.0) + (ramp.sigma_mm / math.sqrt(np.sum(m))) ** 2)
    half = t975(dof) * se_kiss
    if chained < 3:
        warnings.append(f"{where}: fewer than 3 slow tooth periods; edge times are approximate")
    if not inv_j > 0:
        raise FitError(f"{where}: the input shaft's speed does not follow the clutch ramp")
    inertia = 1.0 / inv_j
    onset = float(ramp.x(t_on))
    return KissPoint(
        kiss_point_mm=kiss,
        kiss_point_ci95_mm=(kiss - half, kiss + half),
        onset_mm=onset,
        first_reading_mm=x_first,
        t_kiss_s=ramp.t_at(kiss),
        t_onset_s=t_on,
        t_first_reading_s=t_first,
        t_start_s=float(tx[0]),
        t_end_s=float(tx[-1]),
        ramp_mm_s=ramp.rate_mm_s,
        drag_nm=drag,
        drag_nm_per_rad_s=beta * inertia,
        inertia_kgm2=inertia,
        readings=int(r.size),
        rmse_rpm=float(units.rad_s_to_rpm(math.sqrt(cost / r.size))),
        wear_offset_mm=kiss - base.kiss_point_mm,
        warnings=tuple(warnings),
    )


# --- several tests, wear trend --------------------------------------------------------------


@dataclass(frozen=True)
class WearTrend:
    """Linear trend of the wear offset (mm) against time (s) and start-up count.

    ``t_limit_s`` / ``startups_limit`` are when the trend reaches ``limit_mm``; None when there
    is no limit or the offset is not rising.
    """

    points: int
    offset_mm_per_s: float
    offset_at_t0_mm: float
    offset_mm_per_startup: float | None
    offset_at_start0_mm: float | None
    limit_mm: float | None
    t_limit_s: float | None
    startups_limit: float | None


def fit_wear_trend(
    t_s: ArrayLike,
    wear_offset_mm: ArrayLike,
    startups: ArrayLike | None = None,
    max_wear_offset_mm: float | None = None,
) -> WearTrend:
    """Straight lines of wear offset against time and start-up count; when they reach a limit.

    Examples
    --------
    >>> w = fit_wear_trend([0.0, 100.0, 200.0], [0.1, 0.2, 0.3], [0, 10, 20], 0.5)
    >>> round(w.t_limit_s, 6), round(w.startups_limit, 6)
    (400.0, 40.0)
    """
    t = np.asarray(t_s, dtype=np.float64).ravel()
    y = np.asarray(wear_offset_mm, dtype=np.float64).ravel()
    if t.size != y.size:
        raise FitError("wear trend: times and wear offsets differ in length")
    if t.size < 2 or np.unique(t).size < 2:
        raise FitError(f"wear trend: needs kiss-point tests at 2 or more times, got {t.size}")

    def line(u: FloatArray) -> tuple[float, float]:
        slope, icpt = np.polyfit(u, y, 1)
        return float(slope), float(icpt)

    def reach(slope: float, icpt: float) -> float | None:
        if max_wear_offset_mm is None or not slope > 0:
            return None
        return (max_wear_offset_mm - icpt) / slope

    st, it = line(t)
    sn: float | None = None
    iu: float | None = None
    n_lim: float | None = None
    if startups is not None:
        n = np.asarray(startups, dtype=np.float64).ravel()
        if n.size != y.size:
            raise FitError("wear trend: start-up counts and wear offsets differ in length")
        if np.unique(n).size >= 2:
            sn, iu = line(n)
            n_lim = reach(sn, iu)
    return WearTrend(
        points=int(t.size),
        offset_mm_per_s=st,
        offset_at_t0_mm=it,
        offset_mm_per_startup=sn,
        offset_at_start0_mm=iu,
        limit_mm=max_wear_offset_mm,
        t_limit_s=reach(st, it),
        startups_limit=n_lim,
    )


@dataclass(frozen=True)
class KissTests:
    """Every kiss-point test found in one recording, and the wear trend across them."""

    path: str
    tests: tuple[KissPoint, ...]
    startups_before: tuple[int, ...]
    trend: WearTrend | None
    warnings: tuple[str, ...] = ()

    @property
    def kiss_point_mm(self) -> float:
        """The latest test's kiss point (mm): the clutch as it is now."""
        return self.tests[-1].kiss_point_mm

    @property
    def wear_offset_mm(self) -> float:
        w = self.tests[-1].wear_offset_mm
        return 0.0 if w is None else w


MIN_RAMP_MM_S = 0.05
MAX_RAMP_MM_S = 2.0
MIN_RAMP_S = 1.5


def kiss_test_windows(
    position: tuple[FloatArray, FloatArray],
    gear: tuple[FloatArray, FloatArray],
    step_s: float = 0.05,
) -> list[tuple[float, float]]:
    """(start, end) times (s) where the gear is in neutral and the clutch closes slowly.

    ``position`` and ``gear`` are (times, values) of the native streams.
    """
    tp, xp = position
    tg, gv = gear
    if tp.size < 2:
        return []
    grid = np.arange(float(tp[0]), float(tp[-1]), step_s)
    half = 0.5
    rate = (np.interp(grid + half, tp, xp) - np.interp(grid - half, tp, xp)) / (2 * half)
    gi = np.searchsorted(tg, grid, side="right") - 1
    g = np.where(gi >= 0, gv[np.clip(gi, 0, None)], np.nan) if tg.size else np.full(grid.size, 0.0)
    ok = (g == 0) & (rate >= MIN_RAMP_MM_S) & (rate <= MAX_RAMP_MM_S)
    out: list[tuple[float, float]] = []
    i = 0
    while i < grid.size:
        if not ok[i]:
            i += 1
            continue
        j = i
        while j + 1 < grid.size and ok[j + 1]:
            j += 1
        if grid[j] - grid[i] >= MIN_RAMP_S:
            out.append((float(grid[i]), float(grid[j])))
        i = j + 1
    return out


def find_kiss_tests(
    rec: Recording,
    curve: ClutchCurve,
    input_teeth: int,
    *,
    inertia_kgm2: float | None = None,
    max_wear_offset_mm: float | None = None,
    startup_times_s: ArrayLike | None = None,
) -> KissTests:
    """Find and evaluate every kiss-point test in a recording (gear 0, clutch closing slowly).

    ``curve`` is the new clutch (the bed's [clutch]); ``startup_times_s`` the start times of the
    recording's start-ups, for the wear trend against start-up count.
    """
    for name in (units.CLUTCH_POSITION, units.INPUT_SPEED, units.GEAR):
        if not rec.has(name):
            raise MissingChannel(f"{rec.path}: no {name} channel, needed for a kiss-point test")
    pos = rec.streams[units.CLUTCH_POSITION]
    spd = rec.streams[units.INPUT_SPEED]
    gear = rec.streams[units.GEAR]
    windows = kiss_test_windows((pos.t, pos.v), (gear.t, gear.v))
    if not windows:
        raise FitError(
            f"{rec.path}: no kiss-point test (gear 0 with the clutch closing at "
            f"{MIN_RAMP_MM_S}-{MAX_RAMP_MM_S} mm/s for {MIN_RAMP_S} s or more)"
        )
    warnings: list[str] = []
    tests: list[KissPoint] = []
    for ta, tb in windows:
        mp = (pos.t >= ta) & (pos.t <= tb)
        ms = (spd.t >= ta) & (spd.t <= tb + 0.5)
        try:
            kp = find_kiss_point(
                pos.t[mp],
                pos.v[mp],
                spd.t[ms],
                spd.v[ms],
                input_teeth,
                curve=curve,
                inertia_kgm2=inertia_kgm2,
            )
        except FitError as exc:
            warnings.append(f"{rec.path}: {exc.message}")
            continue
        tests.append(kp)
        warnings.extend(kp.warnings)
    if not tests:
        raise FitError(f"{rec.path}: no usable kiss-point test ({'; '.join(warnings)})")
    starts = np.sort(np.asarray([] if startup_times_s is None else startup_times_s, dtype=float))
    before = tuple(int(np.searchsorted(starts, k.t_kiss_s)) for k in tests)
    trend = None
    if len(tests) >= 2:
        trend = fit_wear_trend(
            [k.t_kiss_s for k in tests],
            [k.wear_offset_mm or 0.0 for k in tests],
            before if startup_times_s is not None else None,
            max_wear_offset_mm,
        )
    return KissTests(rec.path, tuple(tests), before, trend, tuple(warnings))


# --- recordings with a clutch_torque channel, several recordings ----------------------------

TORQUE_POINTS = ("slipping", "half-engagement")
# Slipping samples below this measured torque are dropped: the cubic's kiss point is fitted, and
# a sample at or below the kiss point (torque 0 plus noise) does not belong to the cubic branch.
SLIP_MIN_TORQUE_NM = 5.0
# Samples this close to lock-up are dropped: the clutch stops slipping, and the transmitted
# torque falls below the capacity T_c(x).
SLIP_LOCK_MARGIN_S = 0.05


def clutch_torque_points(
    rec: Recording,
    startups: Sequence[Startup],
    *,
    mode: str = "slipping",
    above_mm: float | None = None,
    min_torque_nm: float | None = SLIP_MIN_TORQUE_NM,
) -> tuple[FloatArray, FloatArray, tuple[int, ...]]:
    """(clutch position (mm), clutch torque (N*m)) points on the curve T_c(x), from start-ups.

    The clutch_torque channel is the torque the clutch *transmits*; it equals the capacity
    T_c(x) of eq. (1) only while the clutch slips.  ``mode``:

    - ``"slipping"``: every clutch_torque sample of each start-up from the gear engagement to
      ``SLIP_LOCK_MARGIN_S`` before lock-up (or the start-up's end) at which the input shaft
      turns slower than the motor (by more than the lock-up tolerance of
      :mod:`amtlog.segment`), the measured torque exceeds ``min_torque_nm`` (when given) and
      the clutch position exceeds ``above_mm`` (when given).  Before breakaway the drive line stands
      still while the motor turns, so the clutch slips there too: those samples carry the
      curve from the kiss point up to the breakaway torque.
    - ``"half-engagement"``: one point per start-up, at its half-engagement event.

    Returns the positions, the torques and the indices of the start-ups that gave points.
    """
    if mode not in TORQUE_POINTS:
        raise ValueError(f"mode must be one of {TORQUE_POINTS}, got {mode!r}")
    if not rec.has(units.CLUTCH_TORQUE):
        raise MissingChannel(f"{rec.path}: no {units.CLUTCH_TORQUE} channel")
    tq = rec.streams[units.CLUTCH_TORQUE]
    pos = rec.streams[units.CLUTCH_POSITION]
    xs: list[FloatArray] = []
    ys: list[FloatArray] = []
    used: list[int] = []
    for st in startups:
        if st.t_half_engagement_s is None:
            continue
        if mode == "half-engagement":
            xs.append(np.interp([st.t_half_engagement_s], pos.t, pos.v))
            ys.append(np.interp([st.t_half_engagement_s], tq.t, tq.v))
            used.append(st.index)
            continue
        t_end = st.t_end_s if st.t_lockup_s is None else st.t_lockup_s - SLIP_LOCK_MARGIN_S
        m = (tq.t >= st.t_start_s) & (tq.t <= t_end)
        t = tq.t[m]
        if t.size == 0:
            continue
        x = np.interp(t, pos.t, pos.v)
        y = tq.v[m]
        w_in = _held(rec.streams[units.INPUT_SPEED], t)
        w_m = np.interp(t, rec.streams[units.MOTOR_SPEED].t, rec.streams[units.MOTOR_SPEED].v)
        tol = np.maximum(LOCK_TOL_RPM, LOCK_TOL_REL * np.abs(w_m))
        keep = (w_m - w_in > tol) & np.isfinite(x) & np.isfinite(y)
        if min_torque_nm is not None:
            keep &= y > min_torque_nm
        if above_mm is not None:
            keep &= x > above_mm
        if np.any(keep):
            xs.append(x[keep])
            ys.append(y[keep])
            used.append(st.index)
    if not xs:
        return np.empty(0), np.empty(0), ()
    return np.concatenate(xs), np.concatenate(ys), tuple(used)


def fit_clutch_torque(
    rec: Recording,
    starts: Sequence[Startup],
    mode: str,
    new: ClutchCurve,
    kiss_point_mm: float | None,
) -> tuple[ClutchFit, FloatArray, FloatArray, tuple[int, ...]]:
    """The curve through a recording's clutch_torque points; the kiss point fixed when given.

    Slipping samples are chosen by position, not by measured torque: a torque threshold keeps
    the samples whose noise happens to be high near it, which pulls the fitted kiss point
    early.  Without a known kiss point a first fit on samples above ``SLIP_MIN_TORQUE_NM``
    says where the curve reaches it; the fit then uses every sample beyond that position.
    """

    def points(**kw: Any) -> tuple[FloatArray, FloatArray, tuple[int, ...]]:
        x, y, used = clutch_torque_points(rec, starts, mode=mode, **kw)
        if x.size == 0:
            raise FitError(f"no {mode} clutch_torque points in any start-up")
        return x, y, used

    if mode == "half-engagement":
        x, y, used = points(min_torque_nm=None)
        return fit_points(x, y, kiss_point_mm=kiss_point_mm), x, y, used
    if kiss_point_mm is not None:
        shape = ClutchCurve(new.coefficients, kiss_point_mm=kiss_point_mm)
        x, y, used = points(above_mm=shape.position_mm(SLIP_MIN_TORQUE_NM), min_torque_nm=None)
        return fit_points(x, y, kiss_point_mm=kiss_point_mm), x, y, used
    x, y, _ = points()
    first = fit_points(x, y)
    x, y, used = points(above_mm=first.curve().position_mm(SLIP_MIN_TORQUE_NM), min_torque_nm=None)
    return fit_points(x, y), x, y, used


def _held(s: Stream, t: FloatArray) -> FloatArray:
    """A held (tone-wheel) stream's value at ``t``: the last sample at or before it."""
    i = np.searchsorted(s.t, t, side="right") - 1
    return np.where(i >= 0, s.v[np.clip(i, 0, None)], 0.0)


@dataclass(frozen=True)
class WearPoint:
    """One measurement of the kiss point, placed on the recordings' common axes.

    ``t_s`` is recorded time: the time in its recording plus the durations of the recordings
    before it on the command line; ``startups`` is how many start-ups came before it, counted
    the same way.  ``source`` is ``"kiss-test"`` or ``"clutch-torque"`` (a curve fitted to
    the clutch_torque channel with its kiss point free).
    """

    path: str
    source: str
    t_s: float
    startups: int
    kiss_point_mm: float
    kiss_point_ci95_mm: tuple[float, float] | None
    wear_offset_mm: float


@dataclass(frozen=True)
class RecordingClutch:
    """What one recording said about the clutch.

    ``t_offset_s`` / ``startup_offset`` place it after the recordings before it; ``torque_fit``
    is the curve fitted to its clutch_torque points (``torque_position_mm`` /
    ``torque_nm``), with the kiss point fixed at its kiss-point test when it has one.
    """

    path: str
    t_offset_s: float
    duration_s: float
    startup_offset: int
    startups: int
    kiss_tests: KissTests | None
    torque_fit: ClutchFit | None
    torque_position_mm: FloatArray
    torque_nm: FloatArray
    torque_startups: tuple[int, ...]
    warnings: tuple[str, ...] = ()


@dataclass(frozen=True)
class RecordingsFit:
    """Result of :func:`fit_recordings`: the clutch as it is now, and how it got there.

    ``curve`` is the clutch file's content: the new clutch's kiss point, the wear offset of the
    latest wear point and the coefficients of the latest clutch_torque fit (the bed's without
    one).  ``fit`` is that latest clutch_torque fit (None without one); ``wear`` every kiss-point
    measurement in recorded-time order; ``trend`` the linear trend through them (2 or more).
    """

    curve: ClutchCurve
    kiss_point_mm: float
    kiss_point_ci95_mm: tuple[float, float] | None
    wear_offset_mm: float
    fit: ClutchFit | None
    recordings: tuple[RecordingClutch, ...]
    wear: tuple[WearPoint, ...]
    trend: WearTrend | None
    torque_points: str
    warnings: tuple[str, ...] = ()

    @property
    def source(self) -> str:
        """Where the kiss point comes from: ``"kiss-test"`` or ``"clutch-torque"``."""
        return self.wear[-1].source


def fit_recordings(
    recordings: Iterable[Recording],
    bed: Bed,
    *,
    inertia_kgm2: float | None = None,
    torque_points: str = "slipping",
    use_torque: bool = True,
) -> RecordingsFit:
    """Kiss point, wear offset and curve from recordings, in the order given.

    Each recording contributes its kiss-point tests (:func:`find_kiss_tests`, with the input
    inertia ``inertia_kgm2``, default the bed's ``input_inertia_kgm2``) and, with
    ``use_torque`` and a clutch_torque channel, a curve fitted to its
    :func:`clutch_torque_points` (kiss point fixed at the recording's latest kiss-point test
    when it has one, fitted otherwise).  The recordings carry no absolute time, so they are
    taken in the order given and placed end to end: time and start-up count run on across
    them.  A recording with neither is skipped with a warning; none with either is a
    :class:`~amtlog.errors.FitError`.

    ``recordings`` are taken one at a time and not kept: an iterator that reads each file
    as it is asked for holds one recording in memory, however many there are.
    """
    if torque_points not in TORQUE_POINTS:
        raise ValueError(f"torque_points must be one of {TORQUE_POINTS}, got {torque_points!r}")
    j_in = inertia_kgm2 if inertia_kgm2 is not None else bed.input_inertia_kgm2
    new = bed.clutch
    warnings: list[str] = []
    reasons: list[str] = []
    out: list[RecordingClutch] = []
    wear: list[WearPoint] = []
    t_off = 0.0
    n_off = 0
    for rec in recordings:
        rw: list[str] = []
        starts = find_startups(rec, bed)
        kt: KissTests | None = None
        try:
            kt = find_kiss_tests(
                rec,
                new,
                bed.input_teeth,
                inertia_kgm2=j_in,
                startup_times_s=[s.t_start_s for s in starts],
            )
            rw.extend(kt.warnings)
        except FitError as exc:
            kt_reason = exc.message
        else:
            kt_reason = ""
        fit: ClutchFit | None = None
        x = y = np.empty(0)
        used: tuple[int, ...] = ()
        torque_reason = ""
        if not use_torque:
            pass
        elif not rec.has(units.CLUTCH_TORQUE):
            torque_reason = f"{rec.path}: no {units.CLUTCH_TORQUE} channel"
        else:
            kiss = kt.kiss_point_mm if kt is not None else None
            try:
                fit, x, y, used = fit_clutch_torque(rec, starts, torque_points, new, kiss)
                rw.extend(f"{rec.path}: {w}" for w in fit.warnings)
            except FitError as exc:
                torque_reason = f"{rec.path}: clutch_torque fit: {exc.message}"
        if kt is None and fit is None:
            why = "; ".join(r for r in (kt_reason, torque_reason) if r)
            warnings.append(f"{rec.path}: skipped, no kiss-point test and no clutch curve ({why})")
            reasons.append(why)
        else:
            if use_torque and torque_reason:  # a kiss-point test, but no curve from this one
                rw.append(f"{torque_reason}; kiss-point test only")
            warnings.extend(rw)
        if kt is not None:
            for k, before in zip(kt.tests, kt.startups_before, strict=True):
                wear.append(
                    WearPoint(
                        rec.path,
                        "kiss-test",
                        t_off + k.t_kiss_s,
                        n_off + before,
                        k.kiss_point_mm,
                        k.kiss_point_ci95_mm,
                        k.kiss_point_mm - new.kiss_point_mm,
                    )
                )
        elif fit is not None:
            first = next(s for s in starts if s.index == used[0])
            wear.append(
                WearPoint(
                    rec.path,
                    "clutch-torque",
                    t_off + first.t_start_s,
                    n_off + first.index,
                    fit.kiss_point_mm,
                    fit.kiss_point_ci95_mm,
                    fit.kiss_point_mm - new.kiss_point_mm,
                )
            )
        out.append(
            RecordingClutch(
                rec.path,
                t_off,
                rec.duration_s,
                n_off,
                len(starts),
                kt,
                fit,
                x,
                y,
                used,
                tuple(rw),
            )
        )
        t_off += rec.duration_s
        n_off += len(starts)
        del rec  # not held while the next one is read
    if not wear:
        what = "kiss-point test" if not use_torque else "kiss-point test nor clutch_torque channel"
        raise FitError(f"no recording holds a usable {what} ({'; '.join(reasons)})")
    wear.sort(key=lambda w: w.t_s)
    trend = None
    if len({w.t_s for w in wear}) >= 2:
        trend = fit_wear_trend(
            [w.t_s for w in wear],
            [w.wear_offset_mm for w in wear],
            [w.startups for w in wear],
            bed.limits.max_wear_offset_mm,
        )
    fits = [r.torque_fit for r in out if r.torque_fit is not None]
    latest_fit = fits[-1] if fits else None
    now = wear[-1]
    curve = ClutchCurve(
        coefficients=latest_fit.coefficients if latest_fit is not None else new.coefficients,
        kiss_point_mm=new.kiss_point_mm,
        wear_offset_mm=now.wear_offset_mm,
    )
    return RecordingsFit(
        curve=curve,
        kiss_point_mm=now.kiss_point_mm,
        kiss_point_ci95_mm=now.kiss_point_ci95_mm,
        wear_offset_mm=now.wear_offset_mm,
        fit=latest_fit,
        recordings=tuple(out),
        wear=tuple(wear),
        trend=trend,
        torque_points=torque_points,
        warnings=tuple(warnings),
    )


def is_points_file(path: str | Path) -> bool:
    """Whether ``path`` is a calibration-points CSV (no ``time`` column) and not a recording."""
    p = Path(path)
    if not p.is_file():
        raise InputNotFound(f"{p}: no such file")
    try:
        with p.open("rb") as fh:
            head = fh.read(4096)
    except OSError as exc:
        raise BadInput(f"{p}: cannot read: {exc}") from None
    if head.startswith(MCAP_MAGIC[:5]):  # any MCAP version
        return False
    for raw in head.decode("utf-8", errors="replace").splitlines():
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        cols = [c.strip().strip('"') for c in line.split(",")]
        return units.TIME not in cols
    return False


# --- files ----------------------------------------------------------------------------------


def read_points(path: str | Path) -> tuple[FloatArray, FloatArray]:
    """Calibration points from a CSV with columns clutch_position (mm), clutch_torque (N*m)."""
    import polars as pl

    p = Path(path)
    if not p.is_file():
        raise InputNotFound(f"{p}: no such file")
    try:
        df = pl.read_csv(p, comment_prefix="#", infer_schema_length=None)
    except (pl.exceptions.PolarsError, OSError, UnicodeDecodeError) as exc:
        raise BadInput(f"{p}: not a readable CSV: {str(exc).splitlines()[0]}") from None
    cols = []
    for name in (POSITION_COLUMN, TORQUE_COLUMN):
        if name not in df.columns:
            raise MissingChannel(f"{p}: no column {name!r} (columns: {', '.join(df.columns)})")
        try:
            col = df[name].cast(pl.Float64, strict=True).to_numpy()
        except pl.exceptions.PolarsError:
            raise BadInput(f"{p}: column {name!r} is not numeric") from None
        cols.append(np.asarray(col, dtype=np.float64))
    x, y = cols
    keep = np.isfinite(x) & np.isfinite(y)
    if not np.any(keep):
        raise BadInput(f"{p}: no rows with both {POSITION_COLUMN} and {TORQUE_COLUMN}")
    return x[keep], y[keep]


def plot_fit(fit: ClutchFit, x_mm: ArrayLike, torque_nm: ArrayLike, path: str | Path) -> None:
    """PNG of the points, the fitted curve and its 95% band (written atomically)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    x = np.asarray(x_mm, dtype=np.float64)
    lo = min(fit.kiss_point_mm, float(x.min())) - 0.3
    grid = np.linspace(lo, float(x.max()) + 0.2, 300)
    t, b_lo, b_hi = curve_band(fit, grid)
    fig, ax = plt.subplots(figsize=(7, 4.5), dpi=110)
    ax.fill_between(grid, b_lo, b_hi, alpha=0.25, label="95% band")
    ax.plot(grid, t, label="fit, eq. (1)")
    ax.plot(x, np.asarray(torque_nm), "o", label=f"points ({fit.points})")
    ax.axvline(fit.kiss_point_mm, ls="--", lw=0.8, color="grey")
    ax.set_xlabel("clutch position x (mm)")
    ax.set_ylabel("clutch torque $T_c$ (N·m)")
    ax.set_title(f"clutch curve, kiss point {fit.kiss_point_mm:.3f} mm, RMSE {fit.rmse_nm:.2f} N·m")
    ax.legend()
    ax.grid(alpha=0.3)
    _save(fig, path)


def plot_wear(res: RecordingsFit, path: str | Path) -> None:
    """PNG of the wear offsets (95% intervals) and their trend against recorded time and
    start-up count, and the latest clutch_torque fit with its points when there is one."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import MaxNLocator

    rc = next((r for r in reversed(res.recordings) if r.torque_fit is not None), None)
    panels = 3 if rc is not None else 2
    fig, axes = plt.subplots(1, panels, figsize=(5.0 * panels, 4.2), dpi=110)
    tr = res.trend
    # recorded time in the unit its span reads in: seconds, hours or days
    t_max = max([w.t_s for w in res.wear] + [0.0])
    t_unit, t_scale = (
        ("d", 86400.0) if t_max > 2 * 86400 else ("h", 3600.0) if t_max > 7200 else ("s", 1.0)
    )
    for ax, axis in zip(axes[:2], ("t", "n"), strict=True):
        for source, fmt in (("kiss-test", "o"), ("clutch-torque", "s")):
            pts = [w for w in res.wear if w.source == source]
            if not pts:
                continue
            u = np.array([w.t_s / t_scale if axis == "t" else w.startups for w in pts], dtype=float)
            v = np.array([w.wear_offset_mm for w in pts])
            err = np.array(
                [
                    0.0
                    if w.kiss_point_ci95_mm is None
                    else (w.kiss_point_ci95_mm[1] - w.kiss_point_ci95_mm[0]) / 2
                    for w in pts
                ]
            )
            ax.errorbar(u, v, yerr=err, fmt=fmt, capsize=3, label=f"{source} (95%)")
        if tr is not None:
            if axis == "t":
                u_end = tr.t_limit_s if tr.t_limit_s is not None else max(w.t_s for w in res.wear)
                uu = np.linspace(0.0, max(u_end, 1e-9), 50)
                ax.plot(uu / t_scale, tr.offset_at_t0_mm + tr.offset_mm_per_s * uu, label="trend")
            elif tr.offset_mm_per_startup is not None and tr.offset_at_start0_mm is not None:
                n_end = (
                    tr.startups_limit
                    if tr.startups_limit is not None
                    else max(w.startups for w in res.wear)
                )
                uu = np.linspace(0.0, max(n_end, 1.0), 50)
                ax.plot(uu, tr.offset_at_start0_mm + tr.offset_mm_per_startup * uu, label="trend")
            if tr.limit_mm is not None:
                ax.axhline(tr.limit_mm, ls="--", color="red", lw=0.8, label="limit")
        if axis == "t":
            ax.set_xlabel(f"recorded time t ({t_unit})")
        else:
            ax.set_xlabel("start-ups before N")
            ax.xaxis.set_major_locator(MaxNLocator(integer=True))  # no half start-ups
        ax.set_ylabel("wear offset Δx (mm)")
        ax.legend(fontsize=9)
        ax.grid(alpha=0.3)
    if rc is not None:
        ax = axes[2]
        fit = rc.torque_fit
        assert fit is not None
        x = rc.torque_position_mm
        step = max(1, x.size // 2000)
        ax.plot(
            x[::step], rc.torque_nm[::step], ".", ms=2, alpha=0.5, label=f"points ({fit.points})"
        )
        grid = np.linspace(min(fit.kiss_point_mm, float(x.min())) - 0.3, float(x.max()) + 0.2, 300)
        t, b_lo, b_hi = curve_band(fit, grid)
        ax.fill_between(grid, b_lo, b_hi, alpha=0.25, label="95% band")
        ax.plot(grid, t, label="fit, eq. (1)")
        ax.axvline(fit.kiss_point_mm, ls="--", lw=0.8, color="grey")
        ax.set_xlabel("clutch position x (mm)")
        ax.set_ylabel("clutch torque $T_c$ (N·m)")
        ax.set_title(Path(rc.path).name, fontsize=10)
        ax.legend(fontsize=9)
        ax.grid(alpha=0.3)
    fig.tight_layout()
    _save(fig, path)


def _save(fig: Any, path: str | Path) -> None:
    import matplotlib.pyplot as plt

    def write(tmp: Path) -> None:
        fig.savefig(tmp, format="png")

    try:
        atomic_write(path, write)
    finally:
        plt.close(fig)
