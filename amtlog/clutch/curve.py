"""The clutch curve of eq. (1): fitted to calibration points (:func:`fit_points`) or to the
clutch_torque samples of recordings (:func:`fit_clutch_torque`), and its 95% band.

Positions are in mm, torques in N*m.  docs/clutch.md has the method.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from amtlog import units
from amtlog.config import ClutchCurve
from amtlog.errors import FitError, MissingChannel
from amtlog.memory import give_back
from amtlog.numerics import FloatArray, minimize_1d, nnls, t975
from amtlog.recording import Recording, Stream
from amtlog.segment import LOCK_TOL_REL, LOCK_TOL_RPM, Startup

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


def _cubic_design(x: FloatArray, kiss: float) -> FloatArray:
    """The (n, 3) design [d, d^2, d^3] of eq. (1), d = max(x - kiss, 0).

    Built in place, the cube a stretch at a time: a day of slipping clutch_torque samples is
    4.5 M points, whose column_stack of three temporaries peaked at 250 MB more than the
    design.  The same floats as ``np.column_stack([dp, dp**2, dp**3])``: the difference,
    clip and square are exact wherever they are computed, and the cube is taken on
    contiguous stretches whose lengths are a multiple of any vector width, as on the whole.
    """
    a = np.empty((x.size, 3), dtype=np.float64)
    d = a[:, 0]
    np.subtract(x, kiss, out=d)
    np.clip(d, 0.0, None, out=d)
    np.square(d, out=a[:, 1])  # dp**2 is np.square
    step = 1 << 16
    for i in range(0, x.size, step):
        cube = d[i : i + step].copy()
        np.power(cube, 3, out=cube)
        a[i : i + step, 2] = cube
    return a


def _lstsq(a: FloatArray, y: FloatArray) -> tuple[FloatArray, float]:
    coef, *_ = np.linalg.lstsq(a, y, rcond=None)
    r = a @ coef
    np.subtract(y, r, out=r)  # y - a @ coef without a second temporary of the points
    return np.asarray(coef, dtype=np.float64), float(r @ r)


def _is_rising(coef: FloatArray, d_lo: float, d_hi: float) -> bool:
    """Slope >= 0 from the kiss point up, and > 0 over the calibrated range [d_lo, d_hi]."""
    d = np.linspace(0.0, d_hi, 401)
    slope = coef[0] + d * (2 * coef[1] + d * 3 * coef[2])
    inside = d >= d_lo
    return bool(np.all(slope >= 0) and np.all(slope[inside] > 0))


def _fit_fixed(
    x: FloatArray, y: FloatArray, kiss: float, constrain: bool, a: FloatArray | None = None
) -> tuple[FloatArray, float]:
    """Least squares at a given kiss point; ``a`` the design there when already built."""
    if a is None:
        a = _cubic_design(x, kiss)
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
    # a few thousand positions have the distinct ones the fit needs; all of them are
    # sorted (a copy of 4.5 M on a day of slipping samples) only when these do not
    distinct = np.unique(x[:4096]).size
    if distinct < n_params:
        distinct = np.unique(x).size
    if distinct < n_params:
        raise FitError(
            f"{distinct} distinct calibration positions cannot determine the {what}; "
            f"need at least {n_params + 1} points"
        )
    if x.size <= n_params:
        raise FitError(
            f"{x.size} calibration points cannot determine the {what} with an uncertainty; "
            f"need at least {n_params + 1} points"
        )
    slope = _slope(x, y)
    if not slope > 0:
        raise FitError(
            f"clutch_torque does not rise with clutch_position (linear slope {slope:.3g} N*m/mm)"
        )


def _slope(x: FloatArray, y: FloatArray) -> float:
    """The least-squares line's slope, from the centred sums a stretch at a time
    (``np.polyfit(x, y, 1)``'s Vandermonde matrix and its square were two (n, 2)
    temporaries; the slope is only tested for its sign)."""
    mx, my = float(x.mean()), float(y.mean())
    sxx = sxy = 0.0
    for i in range(0, x.size, 1 << 16):
        xc = x[i : i + (1 << 16)] - mx
        sxx += float(xc @ xc)
        sxy += float(xc @ (y[i : i + (1 << 16)] - my))
    return sxy / sxx if sxx > 0 else math.nan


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
        jac = _cubic_design(x, kiss)  # the fit's design, and the covariance's Jacobian
        coef, rss = _fit_fixed(x, y, kiss, constrain=False, a=jac)
        if not _is_rising(coef, float(x.min()) - kiss, float(x.max()) - kiss):
            coef, rss = _fit_fixed(x, y, kiss, constrain=True, a=jac)
            warnings.append(
                "the least-squares curve does not rise over the calibrated range; "
                "refitted with coefficients >= 0"
            )
    else:
        kiss, coef, rss, ci, w = _fit_free(x, y)
        warnings.extend(w)
        d = np.clip(x - kiss, 0.0, None)
        slope = coef[0] + d * (2 * coef[1] + d * 3 * coef[2])
        jac = np.column_stack([_cubic_design(x, kiss), -slope * (d > 0)])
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


# --- recordings with a clutch_torque channel, several recordings ----------------------------

TORQUE_POINTS = ("slipping", "half-engagement")
# Slipping samples below this measured torque are dropped: the cubic's kiss point is fitted, and
# a sample at or below the kiss point (torque 0 plus noise) does not belong to the cubic branch.
SLIP_MIN_TORQUE_NM = 5.0
# Samples this close to lock-up are dropped: the clutch stops slipping, and the transmitted
# torque falls below the capacity T_c(x).
SLIP_LOCK_MARGIN_S = 0.05


@dataclass(frozen=True)
class TorqueSamples:
    """One start-up's clutch_torque samples that may lie on the curve T_c(x) (mode
    ``"slipping"``: those at which the clutch slipped; ``"half-engagement"``: its one point
    at half engagement), before the torque and position thresholds of
    :func:`select_torque_points`.  ``index`` is the start-up's."""

    index: int
    position_mm: FloatArray
    torque_nm: FloatArray


def slip_end_s(st: Startup) -> float:
    """Where a start-up's slipping samples end: ``SLIP_LOCK_MARGIN_S`` before lock-up, or
    its end."""
    return st.t_end_s if st.t_lockup_s is None else st.t_lockup_s - SLIP_LOCK_MARGIN_S


def slipping(
    t: FloatArray,
    torque_nm: FloatArray,
    position: Stream,
    input_speed: Stream,
    motor_speed: Stream,
) -> tuple[FloatArray, NDArray[np.bool_]]:
    """At clutch_torque samples at ``t``: the clutch position (mm) and whether the clutch
    slips there (the input shaft slower than the motor by more than the lock-up tolerance
    of :mod:`amtlog.segment`), with position and torque finite.

    The streams may be stretches of the whole ones that hold the sample at or before
    ``t[0]`` and, for the interpolated position and motor speed, one after ``t[-1]``.
    """
    x = np.interp(t, position.t, position.v)
    w_in = _held(input_speed, t)
    w_m = np.interp(t, motor_speed.t, motor_speed.v)
    tol = np.maximum(LOCK_TOL_RPM, LOCK_TOL_REL * np.abs(w_m))
    return x, (w_m - w_in > tol) & np.isfinite(x) & np.isfinite(torque_nm)


def torque_samples(
    rec: Recording, startups: Sequence[Startup], mode: str = "slipping"
) -> list[TorqueSamples]:
    """Each start-up's :class:`TorqueSamples` (those with none are left out)."""
    if mode not in TORQUE_POINTS:
        raise ValueError(f"mode must be one of {TORQUE_POINTS}, got {mode!r}")
    if not rec.has(units.CLUTCH_TORQUE):
        raise MissingChannel(f"{rec.path}: no {units.CLUTCH_TORQUE} channel")
    tq = rec.streams[units.CLUTCH_TORQUE]
    pos = rec.streams[units.CLUTCH_POSITION]
    out: list[TorqueSamples] = []
    for st in startups:
        if st.t_half_engagement_s is None:
            continue
        if mode == "half-engagement":
            out.append(half_engagement_sample(st.index, st.t_half_engagement_s, tq, pos))
            continue
        m = (tq.t >= st.t_start_s) & (tq.t <= slip_end_s(st))
        t = tq.t[m]
        if t.size == 0:
            continue
        y = tq.v[m]
        x, keep = slipping(
            t, y, pos, rec.streams[units.INPUT_SPEED], rec.streams[units.MOTOR_SPEED]
        )
        if np.any(keep):
            out.append(TorqueSamples(st.index, x[keep], y[keep]))
    return out


def half_engagement_sample(
    index: int, t_half_s: float, torque: Stream, position: Stream
) -> TorqueSamples:
    """Start-up ``index``'s point at its half-engagement event ``t_half_s`` (the streams
    hold the samples around it)."""
    t = [t_half_s]
    return TorqueSamples(
        index, np.interp(t, position.t, position.v), np.interp(t, torque.t, torque.v)
    )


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
    return select_torque_points(
        torque_samples(rec, startups, mode), mode, above_mm=above_mm, min_torque_nm=min_torque_nm
    )


def select_torque_points(
    samples: Sequence[TorqueSamples],
    mode: str,
    *,
    above_mm: float | None = None,
    min_torque_nm: float | None = SLIP_MIN_TORQUE_NM,
) -> tuple[FloatArray, FloatArray, tuple[int, ...]]:
    """:func:`clutch_torque_points` from the start-ups' :class:`TorqueSamples` (of the whole
    recording, or of the recording read in blocks: :mod:`amtlog.clutch.blocks`)."""
    if mode not in TORQUE_POINTS:
        raise ValueError(f"mode must be one of {TORQUE_POINTS}, got {mode!r}")
    # which samples of each start-up are kept, then the kept ones copied once into the
    # result (a day's slipping samples are 4.5 M: no list of kept pieces beside it)
    kept: list[tuple[TorqueSamples, NDArray[np.bool_] | None]] = []
    n = 0
    for s in samples:
        x, y = s.position_mm, s.torque_nm
        if mode == "half-engagement":
            kept.append((s, None))
            n += x.size
            continue
        keep = np.ones(x.size, dtype=bool)
        if min_torque_nm is not None:
            keep &= y > min_torque_nm
        if above_mm is not None:
            keep &= x > above_mm
        k = int(np.count_nonzero(keep))
        if k:
            kept.append((s, keep))
            n += k
    if not kept:
        return np.empty(0), np.empty(0), ()
    xs = np.empty(n, dtype=np.float64)
    ys = np.empty(n, dtype=np.float64)
    i = 0
    for s, mask in kept:
        x, y = (
            (s.position_mm, s.torque_nm)
            if mask is None
            else (s.position_mm[mask], s.torque_nm[mask])
        )
        xs[i : i + x.size] = x
        ys[i : i + y.size] = y
        i += x.size
    return xs, ys, tuple(s.index for s, _ in kept)


def fit_clutch_torque(
    rec: Recording,
    starts: Sequence[Startup],
    mode: str,
    new: ClutchCurve,
    kiss_point_mm: float | None,
) -> tuple[ClutchFit, FloatArray, FloatArray, tuple[int, ...]]:
    """The curve through a recording's clutch_torque points; the kiss point fixed when given
    (:func:`fit_torque_samples`)."""
    return fit_torque_samples(torque_samples(rec, starts, mode), mode, new, kiss_point_mm)


def fit_torque_samples(
    samples: Sequence[TorqueSamples],
    mode: str,
    new: ClutchCurve,
    kiss_point_mm: float | None,
    *,
    consume: bool = False,
) -> tuple[ClutchFit, FloatArray, FloatArray, tuple[int, ...]]:
    """The curve through the start-ups' clutch_torque points; the kiss point fixed when given.

    Slipping samples are chosen by position, not by measured torque: a torque threshold keeps
    the samples whose noise happens to be high near it, which pulls the fitted kiss point
    early.  Without a known kiss point a first fit on samples above ``SLIP_MIN_TORQUE_NM``
    says where the curve reaches it; the fit then uses every sample beyond that position.

    With ``consume``, ``samples`` is a list that is emptied once the last points are taken
    from it, so that the start-ups' arrays (held by it alone) are freed before the fit.
    """

    def points(last: bool = True, **kw: Any) -> tuple[FloatArray, FloatArray, tuple[int, ...]]:
        x, y, used = select_torque_points(samples, mode, **kw)
        if consume and last:
            assert isinstance(samples, list)
            samples.clear()
            give_back()  # the start-ups' arrays were small: freed, they stay in the heap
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
    x, y, _ = points(last=False)
    first = fit_points(x, y)
    del x, y
    x, y, used = points(above_mm=first.curve().position_mm(SLIP_MIN_TORQUE_NM), min_torque_nm=None)
    return fit_points(x, y), x, y, used


def _held(s: Stream, t: FloatArray) -> FloatArray:
    """A held (tone-wheel) stream's value at ``t``: the last sample at or before it."""
    i = np.searchsorted(s.t, t, side="right") - 1
    return np.where(i >= 0, s.v[np.clip(i, 0, None)], 0.0)
