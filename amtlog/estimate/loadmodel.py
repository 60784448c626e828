"""The joint fit with extended load models: a viscous term and a clutch-clock lag (docs/method.md).

The constant-load fit (:mod:`amtlog.estimate.kernels`, in C where it was built) models each
tone-wheel reading as the mean over its tooth period of

    w(t) = a F(t) - b (t - t_ref) + c,        a = 1/J,  b = T_L/J,

F the integral of the drive torque eta*i*T_c(x(t)).  This module fits, in numpy, the same
momentum balance with

* a **viscous** load, T_L(w) = T0 + c_v w: J dw/dt = D - T0 - c_v w integrates to
  w = a F - b (t - t_ref) - d Theta + c with d = c_v/J and Theta the output shaft's angle
  (the integral of the measured speed, rad);
* a **clutch lag** tau: the clutch-position topic's clock runs tau behind the speed topics
  (a position stamped t was measured at t - tau), a nuisance parameter profiled over a grid.

Both keep the breakaway constraint: the output is at rest until the drive torque reaches the
load at rest, T0, so c = b (t0 - t_ref) - a F(t0) with D(t0) = T0.  The whitening is the
constant fit's (reading latency times acceleration, plus the random walk of the integrated
position noise), with the acceleration of the model being fitted.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from amtlog.config import ClutchCurve
from amtlog.estimate.readings import Readings
from amtlog.recording import Stream
from amtlog.rls import whiten_random_walk, wls

FloatArray = NDArray[np.float64]

FINE_DT_S = 0.001
READING_FLOOR_RAD_S = 1e-3
LAG_LIMIT_S = 0.12  # the clutch lags profiled: +-120 ms
LAG_STEP_S = 0.01


@dataclass(frozen=True)
class ModelFit:
    """One load model's fit of one start-up.

    ``theta`` holds (a, b, c) or (a, b, c, d) of the free form (c from the constraint when
    ``constrained``); ``cov`` is the unscaled covariance of the fitted parameters in the
    order (a, b[, d]) for a constrained fit and (a, b, c[, d]) for a free one.
    """

    viscous: bool
    constrained: bool
    lag_s: float
    theta: FloatArray
    cov: FloatArray
    ssr: float
    residuals: FloatArray  # whitened
    design: FloatArray  # whitened regressors of the fitted parameters (n, p)
    t_breakaway_s: float
    clutch_position_breakaway_mm: float
    # a Stribeck load's w_s (rad/s; amtlog.estimate.stribeck), theta[3] then its e = dT/J and
    # the fit constrained; 0 for the other loads
    stribeck_speed_rad_s: float = 0.0

    @property
    def p(self) -> int:
        """Parameters fitted (the lag, when profiled, counts separately)."""
        return int(self.design.shape[1])

    @property
    def inertia_kgm2(self) -> float:
        return 1.0 / float(self.theta[0])

    @property
    def load_torque_nm(self) -> float:
        """Load at rest (at breakaway), T0 = b/a."""
        return float(self.theta[1] / self.theta[0])

    @property
    def viscous_nms_rad(self) -> float:
        """c_v = d/a (N*m*s/rad); 0 for the constant load."""
        return float(self.theta[3] / self.theta[0]) if self.viscous else 0.0

    def gradients(self) -> dict[str, FloatArray]:
        """d(quantity)/d(fitted parameters), for the delta method."""
        a, b = float(self.theta[0]), float(self.theta[1])
        p = self.p
        gj = np.zeros(p)
        gj[0] = -1.0 / a**2
        gl = np.zeros(p)
        gl[0], gl[1] = -b / a**2, 1.0 / a
        out = {"inertia": gj, "load": gl}
        if self.stribeck_speed_rad_s:
            e = float(self.theta[3])
            ge = np.zeros(p)
            ge[0], ge[p - 1] = -e / a**2, 1.0 / a
            out["excess"] = ge
        if self.viscous:
            d = float(self.theta[3])
            gv = np.zeros(p)
            gv[0], gv[p - 1] = -d / a**2, 1.0 / a
            out["viscous"] = gv
        return out


def crossing(t: FloatArray, y: FloatArray, level: float, allowed: NDArray[np.bool_]) -> float:
    """First time where ``y`` reaches ``level`` within ``allowed`` (linear between samples)."""
    hit = np.nonzero((y >= level) & allowed)[0]
    if hit.size == 0:
        return float("nan")
    i = int(hit[0])
    if i == 0 or not allowed[i - 1] or y[i] == y[i - 1]:
        return float(t[i])
    return float(t[i - 1] + (level - y[i - 1]) / (y[i] - y[i - 1]) * (t[i] - t[i - 1]))


@dataclass(frozen=True)
class Slip:
    """What every fit of one start-up's slipping phase takes: its tone-wheel readings, the
    clutch position stream (mm) and curve, the gain eta*i from clutch to output, the
    half-engagement instant ``t_ref`` and gear-in ``t_start`` (s), and the position noise
    ``sigma_x`` (mm, 1 sigma)."""

    readings: Readings
    xs: Stream
    clutch: ClutchCurve
    gain: float
    t_ref: float
    t_start: float
    sigma_x: float


class Problem:
    """One start-up's data on the fine grid, for one clutch lag."""

    def __init__(self, slip: Slip, lag_s: float = 0.0) -> None:
        r, xs, clutch, gain = slip.readings, slip.xs, slip.clutch, slip.gain
        t_edge, window, speed, latency = r.t_edge_s, r.window_s, r.speed_rad_s, r.latency_s
        t_ref, t_start, sigma_x = slip.t_ref, slip.t_start, slip.sigma_x
        self.lag_s = lag_s
        self.t_ref = t_ref
        n = speed.size
        w0 = t_edge - window
        t0 = float(min(w0.min(), t_ref)) - 0.5
        t1 = float(t_edge.max()) + FINE_DT_S
        tf = np.arange(t0, t1 + FINE_DT_S, FINE_DT_S)
        xf = np.interp(tf, xs.t - lag_s, xs.v)
        drive = gain * clutch.torque_nm(xf)
        big_f = cumtrapz(drive)
        big_g = cumtrapz(big_f)
        f_mean = (np.interp(t_edge, tf, big_g) - np.interp(w0, tf, big_g)) / window
        t_mid = t_edge - 0.5 * window
        self.tf, self.xf, self.drive, self.big_f = tf, xf, drive, big_f
        self.t_edge, self.w0, self.window, self.t_mid = t_edge, w0, window, t_mid
        self._x3 = np.column_stack([f_mean, -(t_mid - t_ref), np.ones(n)])
        self._x4: FloatArray | None = None
        self.y = speed
        self.latency = latency
        self.drive_obs = np.interp(t_mid, tf, drive)
        self.speed_obs = speed
        slope = gain * clutch.slope_nm_per_mm(xf) * (drive > 0)
        walk_rate = (slope * sigma_x) ** 2 * xs.period_s
        self.walk = cumtrapz(walk_rate)
        self.s_obs = np.interp(t_mid, tf, self.walk)
        self.moving = tf >= t_start

    def design(self, viscous: bool) -> FloatArray:
        """The free form's regressors (F, -(t - t_ref), 1[, -Theta]), one row per reading."""
        if not viscous:
            return self._x3
        if self._x4 is None:
            # the output's angle from the measured speed (rad); 0 before the first reading
            wf = np.interp(self.tf, self.t_mid, self.y, left=0.0)
            self._x4 = np.column_stack([self._x3, -self.window_mean(cumtrapz(cumtrapz(wf)))])
        return self._x4

    def window_mean(self, cum: FloatArray) -> FloatArray:
        """The mean over each reading's tooth period of the quantity whose running integral on
        the fine grid is ``cum``."""
        return (np.interp(self.t_edge, self.tf, cum) - np.interp(self.w0, self.tf, cum)) / (
            self.window
        )

    def whiten(
        self, theta: FloatArray, walk0: float, viscous: bool
    ) -> tuple[FloatArray, FloatArray]:
        """The regressors and readings whitened for the noise at ``theta``: the readings'
        latency times the acceleration, and the random walk of the integrated position noise
        from ``walk0`` on."""
        acc = theta[0] * self.drive_obs - theta[1]
        if viscous:
            acc = acc - theta[3] * self.speed_obs
        q = (acc * self.latency) ** 2 / 12.0 + READING_FLOOR_RAD_S**2
        wk = theta[0] ** 2 * np.maximum(self.s_obs - walk0, 0.0)
        z = whiten_random_walk(np.column_stack([self.design(viscous), self.y]), q, wk)
        return z[:, :-1], z[:, -1]

    def fit(self, viscous: bool, constrained: bool, refine: int = 2) -> ModelFit | None:
        """The free or the breakaway-constrained fit; None where there is none.  The free
        fit's weights are refined ``refine`` times from unweighted least squares."""
        n = self.y.size
        try:
            th0, _, _ = wls(self.design(viscous), self.y, np.full(n, 1e-6))
            th = _full(th0)
            for _ in range(refine):
                xw, yw = self.whiten(th, 0.0, viscous)
                thf, covf, ssrf = wls(xw, yw, np.ones(n))
                th = _full(thf)
        except np.linalg.LinAlgError:
            return None
        if not th[0] > 0:
            return None
        if not constrained:
            e = yw - xw @ thf
            tb, xb = self._breakaway(th)
            return ModelFit(viscous, False, self.lag_s, th, covf, ssrf, e, xw, tb, xb)
        return self.constrained_from(th, viscous)

    def constrained_from(self, th: FloatArray, viscous: bool, rounds: int = 3) -> ModelFit | None:
        """The breakaway-constrained fit started from the free one's ``theta``: ``rounds``
        times the weights at the estimate, then the breakaway instant iterated to its fixed
        point.  The last round that succeeded is returned (None when none did)."""
        lam = float(th[1] / th[0])
        got = None
        for _ in range(rounds):
            tz = crossing(self.tf, self.drive, lam, self.moving)
            if not math.isfinite(tz):
                return got
            xw_b, yw_b = self.whiten(th, float(np.interp(tz, self.tf, self.walk)), viscous)
            gram, cross = xw_b.T @ xw_b, xw_b.T @ yw_b
            for _ in range(30):
                tz = crossing(self.tf, self.drive, lam, self.moving)
                if not math.isfinite(tz):
                    return got
                m = self.constraint_map(tz, viscous)
                try:
                    cov = np.asarray(np.linalg.inv(m.T @ gram @ m), dtype=np.float64)
                except np.linalg.LinAlgError:
                    return got
                thc = cov @ (m.T @ cross)
                if not thc[0] > 0:
                    return got
                new_lam = float(thc[1] / thc[0])
                done = abs(new_lam - lam) < 1e-7 * abs(lam)
                lam = new_lam
                if done:
                    break
            xwc = xw_b @ m
            e = yw_b - xwc @ thc
            th = _full(m @ thc)
            tb, xb = self._breakaway(th)
            got = ModelFit(viscous, True, self.lag_s, th, cov, float(e @ e), e, xwc, tb, xb)
        return got

    def constraint_map(self, tz: float, viscous: bool) -> FloatArray:
        """M with free = M constrained: c = -F(t0) a + (t0 - t_ref) b (the angle is 0 at t0)."""
        fz = float(np.interp(tz, self.tf, self.big_f))
        rows = [[1.0, 0.0], [0.0, 1.0], [-fz, tz - self.t_ref]]
        m = np.array(rows)
        if viscous:
            m = np.column_stack([m, np.zeros(3)])
            m = np.vstack([m, [0.0, 0.0, 1.0]])
        return m

    def _breakaway(self, th: FloatArray) -> tuple[float, float]:
        t_b = crossing(self.tf, self.drive, float(th[1] / th[0]), self.moving)
        if not math.isfinite(t_b):
            t_b = float(self.tf[0])
        return t_b, float(np.interp(t_b, self.tf, self.xf))


def _full(th: FloatArray) -> FloatArray:
    """(a, b, c[, d]) as a length-4 vector (d = 0 for the constant load)."""
    out = np.zeros(4)
    out[: th.size] = th
    return out


def cumtrapz(y: FloatArray) -> FloatArray:
    """Running trapezoid integral of ``y`` sampled on the fine grid (0 at the first sample)."""
    return np.concatenate([[0.0], np.cumsum(0.5 * (y[1:] + y[:-1]) * FINE_DT_S)])


@dataclass(frozen=True)
class LagProfile:
    """The constrained fit's SSR over clutch lags, and the best lag with its 95% interval."""

    lags_s: FloatArray
    ssr: FloatArray
    best: ModelFit
    lag_ci95_s: tuple[float, float]


def profile_lag(make: Callable[[float], Problem], viscous: bool, s2: float) -> LagProfile | None:
    """Profile the clutch lag: the constrained fit on a grid of lags, refined by a parabola
    through the best three; the interval where SSR rises by chi2(1, 0.95) * s2."""
    lags = np.arange(-LAG_LIMIT_S, LAG_LIMIT_S + 1e-9, LAG_STEP_S)
    fits: list[ModelFit | None] = [make(float(lag)).fit(viscous, True) for lag in lags]
    ssr = np.array([np.inf if f is None else f.ssr for f in fits])
    if not np.isfinite(ssr).any():
        return None
    k = int(np.argmin(ssr))
    best = fits[k]
    assert best is not None
    if 0 < k < lags.size - 1 and np.isfinite(ssr[k - 1]) and np.isfinite(ssr[k + 1]):
        den = ssr[k - 1] - 2 * ssr[k] + ssr[k + 1]
        if den > 0:
            lag = float(lags[k] + 0.5 * LAG_STEP_S * (ssr[k - 1] - ssr[k + 1]) / den)
            refined = make(lag).fit(viscous, True)
            if refined is not None and refined.ssr < best.ssr:
                best = refined
                lags = np.append(lags, lag)
                ssr = np.append(ssr, refined.ssr)
                order = np.argsort(lags)
                lags, ssr = lags[order], ssr[order]
    inside = lags[ssr <= best.ssr + 3.841 * max(s2, 1.0)]
    half = 0.5 * LAG_STEP_S
    ci = (float(inside.min()) - half, float(inside.max()) + half)
    return LagProfile(lags, ssr, best, ci)


# --- choosing a model, and its interval --------------------------------------------------------

CHI2_1_95 = 3.841
BREAKAWAY_LR_LIMIT = 10.83  # chi-square(1) at p = 0.001


def bic(fit: ModelFit, s2: float, extra: int = 0) -> float:
    """Schwarz's criterion with the noise scale ``s2`` common to all candidates (the lag, when
    profiled, is ``extra`` parameter)."""
    n = fit.residuals.size
    return fit.ssr / s2 + (fit.p + extra) * math.log(n)


def by_constraint_test(free: ModelFit | None, cons: ModelFit | None) -> ModelFit | None:
    """The constrained fit unless the likelihood-ratio test rejects its breakaway constraint."""
    if cons is None or free is None:
        return cons or free
    s2 = max(1.0, free.ssr / max(free.residuals.size - free.p, 1))
    return free if (cons.ssr - free.ssr) / s2 > BREAKAWAY_LR_LIMIT else cons


# the parameters of each candidate beyond a = 1/J and b = T0/J: c a free intercept (the load at
# breakaway above the running load), d the viscous term, tau the clutch lag
PARAMETERS: dict[str, frozenset[str]] = {
    "constant": frozenset(),
    "static friction": frozenset({"c"}),
    "viscous": frozenset({"d"}),
    "viscous, static friction": frozenset({"c", "d"}),
    "clutch lag": frozenset({"tau"}),
    "viscous, clutch lag": frozenset({"d", "tau"}),
    # e the excess at rest, w_s the speed it fades over (amtlog.estimate.stribeck)
    "stribeck": frozenset({"e", "w_s"}),
}


@dataclass(frozen=True)
class Candidate:
    """One load model fitted to a start-up, for the choice by BIC."""

    name: str  # a key of PARAMETERS
    fit: ModelFit
    extra: int = 0  # parameters profiled outside the linear fit (the lag, w_s)
    lag_ci95_s: tuple[float, float] | None = None
    # 95 % intervals ("inertia", "load", ...) that a parameter profiled, other than the lag,
    # leaves possible: the reported intervals take them in (a Stribeck load's w_s)
    bounds: dict[str, tuple[float, float]] | None = None

    def nested(self, other: Candidate) -> bool:
        """Is one of the two models a special case of the other?"""
        a, b = PARAMETERS[self.name], PARAMETERS[other.name]
        return a <= b or b <= a


def candidates(make: Callable[[float], Problem]) -> list[Candidate]:
    """Every load model amtlog knows, fitted to one start-up (``make(lag)`` builds the
    :class:`Problem`)."""
    pb = make(0.0)
    out: list[Candidate] = []
    fits = {
        "constant": pb.fit(False, True),
        "static friction": pb.fit(False, False),
        "viscous": pb.fit(True, True),
        "viscous, static friction": pb.fit(True, False),
    }
    for name, f in fits.items():
        if f is not None:
            out.append(Candidate(name, f))
    ref = min((c.fit.ssr / max(c.fit.residuals.size - c.fit.p, 1) for c in out), default=1.0)
    for viscous, name in ((False, "clutch lag"), (True, "viscous, clutch lag")):
        prof = profile_lag(make, viscous, max(1.0, ref))
        if prof is not None:
            out.append(Candidate(name, prof.best, 1, prof.lag_ci95_s))
    return out


def choose(cands: list[Candidate]) -> tuple[Candidate, list[Candidate]]:
    """The candidate of least BIC, and the others ordered by BIC."""
    s2 = max(1.0, min(c.fit.ssr / max(c.fit.residuals.size - c.fit.p - c.extra, 1) for c in cands))
    ranked = sorted(cands, key=lambda c: bic(c.fit, s2, c.extra))
    return ranked[0], ranked[1:]


def bic_gap(best: Candidate, other: Candidate) -> float:
    """BIC of ``other`` minus that of ``best``, with ``best``'s residual variance for both."""
    s2 = max(1.0, best.fit.ssr / max(best.fit.residuals.size - best.fit.p - best.extra, 1))
    return bic(other.fit, s2, other.extra) - bic(best.fit, s2, best.extra)
