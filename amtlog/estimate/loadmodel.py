"""The joint fit with extended load models: a viscous term and a clutch-clock lag (docs/method.md).

The constant-load fit (:mod:`amtlog.estimate.kernels`, in C where it was built) models each
tone-wheel reading as the mean over its tooth period of

    w(t) = a F(t) - b (t - t_ref) + c,        a = 1/J,  b = T_L/J,

F the integral of the drive torque eta*i*T_c(x(t)).  This module fits (in C where it was built,
through :mod:`amtlog.estimate.kernels`; its numpy reference is here) the same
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
from amtlog.rls import whiten_random_walk_many

FloatArray = NDArray[np.float64]

FINE_DT_S = 0.001
READING_FLOOR_RAD_S = 1e-3
LAG_LIMIT_S = 0.12  # the clutch lags profiled: +-120 ms
LAG_STEP_S = 0.01
CONSTRAINED_ROUNDS = 3  # rounds of weights of a constrained fit (Problem.constrained_from)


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

    def s2(self, extra: int = 0) -> float:
        """The residual variance per degree of freedom (``extra`` parameters profiled outside
        the linear fit counted too), at least 1: the noise model's own scale is the floor."""
        return max(1.0, self.ssr / max(self.residuals.size - self.p - extra, 1))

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


class _ReadingsSide:
    """What a :class:`Problem` holds that does not depend on the clutch lag: the fine grid, the
    readings' instants and the lag-free regressors, and the output's angle (the viscous
    column)."""

    def __init__(self, slip: Slip) -> None:
        r = slip.readings
        self.readings, self.t_ref, self.t_start = r, slip.t_ref, slip.t_start
        t_edge, window = r.t_edge_s, r.window_s
        w0 = t_edge - window
        t0 = float(min(w0.min(), slip.t_ref)) - 0.5
        t1 = float(t_edge.max()) + FINE_DT_S
        self.tf: FloatArray = np.arange(t0, t1 + FINE_DT_S, FINE_DT_S)
        self.t_edge, self.w0, self.window = t_edge, w0, window
        self.t_mid: FloatArray = t_edge - 0.5 * window
        self.t_col: FloatArray = -(self.t_mid - slip.t_ref)
        self.moving: NDArray[np.bool_] = self.tf >= slip.t_start
        self.i_moving = int(np.searchsorted(self.tf, slip.t_start, side="left"))
        self.speed = r.speed_rad_s
        self._speed_fine: FloatArray | None = None
        self._angle: FloatArray | None = None

    def serves(self, slip: Slip) -> bool:
        return (
            slip.readings is self.readings
            and slip.t_ref == self.t_ref
            and slip.t_start == self.t_start
        )

    def window_mean(self, big_g: FloatArray) -> FloatArray:
        """The mean over each reading's tooth period of the derivative of ``big_g`` (the
        grid's running double integral of a quantity)."""
        return (np.interp(self.t_edge, self.tf, big_g) - np.interp(self.w0, self.tf, big_g)) / (
            self.window
        )

    @property
    def speed_fine(self) -> FloatArray:
        """The measured output speed on the fine grid (rad/s; 0 before the first reading): the
        viscous and the Stribeck regressors integrate it."""
        if self._speed_fine is None:
            self._speed_fine = np.interp(self.tf, self.t_mid, self.speed, left=0.0)
        return self._speed_fine

    @property
    def angle(self) -> FloatArray:
        """-Theta, the output's angle from the measured speed (rad; 0 before the first
        reading), each reading's tooth-period mean: the viscous term's regressor."""
        if self._angle is None:
            self._angle = -self.window_mean(cumtrapz(cumtrapz(self.speed_fine)))
        return self._angle


# the last start-up's readings side: every lag of a profile, and every candidate, shares it
# (joint.py builds the Problems of one start-up from one Slip).  One entry, replaced whole, so
# that threads that estimate at once at worst miss it.
_SIDE: list[_ReadingsSide] = []


def _readings_side(slip: Slip) -> _ReadingsSide:
    side = _SIDE[0] if _SIDE else None
    if side is None or not side.serves(slip):
        side = _ReadingsSide(slip)
        _SIDE[:] = [side]
    return side


class _Lagged:
    """The clutch-position side of a :class:`Problem`: what depends on the lag
    (:func:`_lagged_sides`)."""

    def __init__(
        self, xf: FloatArray, drive: FloatArray, big_f: FloatArray, walk: FloatArray,
        x3: FloatArray, drive_obs: FloatArray, s_obs: FloatArray, peak: FloatArray,
    ) -> None:  # fmt: skip
        self.xf, self.drive, self.big_f, self.walk = xf, drive, big_f, walk
        self.x3, self.drive_obs, self.s_obs = x3, drive_obs, s_obs
        # the running peak of the drive from gear-in on (-inf before): Problem._crossing
        self.peak = peak
        self.x4: FloatArray | None = None


def _lagged_sides(slip: Slip, side: _ReadingsSide, lags: list[float]) -> list[_Lagged]:
    """The clutch-position sides of ``slip`` at ``lags``, each step one array operation over
    all lags (the numbers of each the ones it gets alone)."""
    xs, clutch, gain, tf = slip.xs, slip.clutch, slip.gain, side.tf
    xf = np.stack([np.interp(tf, xs.t - lag, xs.v) for lag in lags])
    drive = gain * clutch.torque_nm(xf)
    big_f = cumtrapz(drive)
    interp = _Interp(side, tf) if len(lags) > 1 else None
    f_mean = _interp_rows(interp, side.t_edge, tf, cumtrapz(big_f), side.w0, side.window)
    x3 = np.empty((len(lags), side.t_edge.size, 3))
    x3[:, :, 0], x3[:, :, 1], x3[:, :, 2] = f_mean, side.t_col, 1.0
    drive_obs = _interp_rows(interp, side.t_mid, tf, drive)
    slope = gain * clutch.slope_nm_per_mm(xf) * (drive > 0)
    walk = cumtrapz((slope * slip.sigma_x) ** 2 * xs.period_s)
    s_obs = _interp_rows(interp, side.t_mid, tf, walk)
    peak = np.fmax.accumulate(np.where(side.moving, drive, -np.inf), axis=1)
    return [
        _Lagged(xf[i], drive[i], big_f[i], walk[i], x3[i], drive_obs[i], s_obs[i], peak[i])
        for i in range(len(lags))
    ]


class _Interp:
    """numpy.interp at the readings' instants (edges, window starts, middles) on the fine
    grid, its brackets found once for every lag's values."""

    def __init__(self, side: _ReadingsSide, tf: FloatArray) -> None:
        self.at = {id(x): _Brackets(x, tf) for x in (side.t_edge, side.w0, side.t_mid)}


class _Brackets:
    """What numpy.interp(x, xp, fp) does for a given x and xp, whatever fp: each x's interval
    xp[j] <= x < xp[j + 1], and where it takes an end value or an exact hit."""

    def __init__(self, x: FloatArray, xp: FloatArray) -> None:
        j = np.searchsorted(xp, x, side="right") - 1
        self.x, self.left, self.right = x, j < 0, j >= xp.size - 1
        self.j = np.clip(j, 0, xp.size - 2)
        self.x0, self.x1 = xp[self.j], xp[self.j + 1]
        self.exact = x == self.x0

    def __call__(self, fp: FloatArray) -> FloatArray:
        """numpy.interp(x, xp, row) of each row of ``fp`` (L, xp.size), bit for bit."""
        f0, f1 = fp[:, self.j], fp[:, self.j + 1]
        slope = (f1 - f0) / (self.x1 - self.x0)
        out = slope * (self.x - self.x0) + f0
        bad = np.isnan(out)
        if bad.any():  # numpy's second try, from the interval's other end
            again = slope * (self.x - self.x1) + f1
            again = np.where(np.isnan(again) & (f0 == f1), f0, again)
            out = np.where(bad, again, out)
        out = np.where(self.exact, f0, out)
        out[:, self.left] = fp[:, :1]
        out[:, self.right] = fp[:, -1:]
        return out


def _interp_rows(
    interp: _Interp | None,
    x: FloatArray,
    tf: FloatArray,
    fp: FloatArray,
    x_start: FloatArray | None = None,
    window: FloatArray | None = None,
) -> FloatArray:
    """numpy.interp(x, tf, row) of each row of ``fp``; with ``x_start`` and ``window``, the
    mean over each reading's window of the derivative of ``fp``'s rows,
    (fp(x) - fp(x_start)) / window."""

    def at(xx: FloatArray) -> FloatArray:
        if interp is None:
            return np.stack([np.interp(xx, tf, row) for row in fp])
        return interp.at[id(xx)](fp)

    if x_start is None or window is None:
        return at(x)
    return (at(x) - at(x_start)) / window


class Problem:
    """One start-up's data on the fine grid, for one clutch lag.

    Its fits (:meth:`fit`) go through the kernel (:data:`amtlog.estimate.kernels.KERNEL`): in
    C, where it was built, the grid is laid there and none of the arrays below is computed.
    The numpy fit (:meth:`fit_numpy`, the reference) lays them on first use; their readings'
    side, which the lag does not change, is shared by the Problems of one start-up.
    """

    def __init__(self, slip: Slip, lag_s: float = 0.0) -> None:
        self.slip = slip
        self.lag_s = lag_s
        self.t_ref = slip.t_ref
        self.y = self.speed_obs = slip.readings.speed_rad_s
        self.latency = slip.readings.latency_s
        self._side: _ReadingsSide | None = None
        self._lagged: _Lagged | None = None

    @property
    def side(self) -> _ReadingsSide:
        if self._side is None:
            self._side = _readings_side(self.slip)
        return self._side

    @property
    def lagged(self) -> _Lagged:
        if self._lagged is None:
            (self._lagged,) = _lagged_sides(self.slip, self.side, [self.lag_s])
        return self._lagged

    # the grid's arrays, laid on first use
    @property
    def tf(self) -> FloatArray:
        return self.side.tf

    @property
    def moving(self) -> NDArray[np.bool_]:
        return self.side.moving

    @property
    def xf(self) -> FloatArray:
        return self.lagged.xf

    @property
    def drive(self) -> FloatArray:
        return self.lagged.drive

    @property
    def big_f(self) -> FloatArray:
        return self.lagged.big_f

    @property
    def walk(self) -> FloatArray:
        return self.lagged.walk

    @property
    def drive_obs(self) -> FloatArray:
        return self.lagged.drive_obs

    @property
    def s_obs(self) -> FloatArray:
        return self.lagged.s_obs

    # the readings' instants: tooth edge, window start, window, middle
    @property
    def t_edge(self) -> FloatArray:
        return self.side.t_edge

    @property
    def w0(self) -> FloatArray:
        return self.side.w0

    @property
    def window(self) -> FloatArray:
        return self.side.window

    @property
    def t_mid(self) -> FloatArray:
        return self.side.t_mid

    @property
    def speed_fine(self) -> FloatArray:
        """The measured output speed on the fine grid (shared by the start-up's Problems)."""
        return self.side.speed_fine

    def window_mean(self, cum: FloatArray) -> FloatArray:
        """The mean over each reading's tooth period of the quantity whose running integral on
        the fine grid is ``cum``."""
        return self.side.window_mean(cum)

    def constraint_map(self, tz: float, viscous: bool) -> FloatArray:
        """M with free = M constrained: c = -F(t0) a + (t0 - t_ref) b (the angle is 0 at t0)."""
        fz = float(np.interp(tz, self.tf, self.big_f))
        return _constraint_matrix(-fz, tz - self.t_ref, viscous)

    def design(self, viscous: bool) -> FloatArray:
        """The free form's regressors (F, -(t - t_ref), 1[, -Theta]), one row per reading."""
        lagged = self.lagged
        if not viscous:
            return lagged.x3
        if lagged.x4 is None:
            lagged.x4 = np.column_stack([lagged.x3, self.side.angle])
        return lagged.x4

    def whiten(
        self, theta: FloatArray, walk0: float, viscous: bool
    ) -> tuple[FloatArray, FloatArray]:
        """The regressors and readings whitened for the noise at ``theta``: the readings'
        latency times the acceleration, and the random walk of the integrated position noise
        from ``walk0`` on."""
        z = _Stack([self], viscous).whiten([0], np.array([theta]), np.array([walk0]))[0]
        return z[:, :-1], z[:, -1]

    def fit(self, viscous: bool, constrained: bool, refine: int = 2) -> ModelFit | None:
        """The free or the breakaway-constrained fit; None where there is none.  The free
        fit's weights are refined ``refine`` times from unweighted least squares.  In C where
        it was built (:meth:`amtlog.estimate.kernels.Kernel.model_fits`), else
        :meth:`fit_numpy`."""
        return fit_many([self], viscous, constrained, refine)[0]

    def fit_numpy(self, viscous: bool, constrained: bool, refine: int = 2) -> ModelFit | None:
        """:meth:`fit` in numpy: the reference of the C fit (:func:`fit_numpy_many`)."""
        return fit_numpy_many([self], viscous, constrained, refine)[0]

    def constrained_from(
        self, th: FloatArray, viscous: bool, rounds: int = CONSTRAINED_ROUNDS
    ) -> ModelFit | None:
        """The breakaway-constrained fit started from the free one's ``theta``: ``rounds``
        times the weights at the estimate, then the breakaway instant iterated to its fixed
        point.  The last round that succeeded is returned (None when none did).  In numpy."""
        return _constrained_many(_Stack([self], viscous), [0], np.array([th]), rounds)[0]

    def _crossing(self, level: float) -> float:
        """``crossing(self.tf, self.drive, level, self.moving)``: the first grid time, from
        gear-in on, where the drive torque reaches ``level``; found by bisection of the drive's
        running peak, which reaches it at the same index."""
        tf, drive, i_from = self.side.tf, self.drive, self.side.i_moving
        i = max(int(np.searchsorted(self.lagged.peak, level, side="left")), i_from)
        if i >= tf.size:
            return float("nan")
        if i == 0 or i == i_from or drive[i] == drive[i - 1]:
            return float(tf[i])
        return float(
            tf[i - 1] + (level - drive[i - 1]) / (drive[i] - drive[i - 1]) * (tf[i] - tf[i - 1])
        )

    def _breakaway_fixed_point(
        self, gram: list[list[float]], cross: list[float], lam: float, viscous: bool
    ) -> tuple[list[float], list[list[float]], float, float, float] | None:
        """One round of :meth:`constrained_from` on its whitened normal equations: the
        breakaway instant t0 iterated from the load ``lam`` to its fixed point, each step the
        constrained least squares under free = M constrained (:func:`_constraint_matrix`).
        (theta, cov, f0, dt0, lam) of the last step, or None where one fails (no crossing,
        singular, a <= 0).  Plain floats: numpy's calls cost more than the arithmetic."""
        pc = 3 if viscous else 2
        p = len(gram)
        thc: list[float] = []
        cov: list[list[float]] = []
        f0 = dt0 = float("nan")
        for _ in range(CONSTRAINT_ITERATIONS):
            tz = self._crossing(lam)
            if not math.isfinite(tz):
                return None
            f0 = -float(np.interp(tz, self.tf, self.big_f))
            dt0 = tz - self.t_ref
            row2 = (f0, dt0, 0.0)
            # A = M^T gram M and c = M^T cross, M the identity on (a, b[, d]) and the
            # intercept's row (f0, dt0[, 0])
            gm = [
                [gram[i][_FREE_OF[j]] + gram[i][2] * row2[j] for j in range(pc)] for i in range(p)
            ]
            a = [[gm[_FREE_OF[i]][j] + row2[i] * gm[2][j] for j in range(pc)] for i in range(pc)]
            c = [cross[_FREE_OF[i]] + row2[i] * cross[2] for i in range(pc)]
            inv = _invert(a)
            if inv is None:
                return None
            cov = inv
            thc = []
            for row in cov:
                t = row[0] * c[0]
                for j in range(1, pc):
                    t += row[j] * c[j]
                thc.append(t)
            if not thc[0] > 0:
                return None
            new_lam = thc[1] / thc[0]
            done = abs(new_lam - lam) < 1e-7 * abs(lam)
            lam = new_lam
            if done:
                break
        return thc, cov, f0, dt0, lam

    def _breakaway(self, th: FloatArray) -> tuple[float, float]:
        t_b = self._crossing(float(th[1] / th[0]))
        if not math.isfinite(t_b):
            t_b = float(self.tf[0])
        return t_b, float(np.interp(t_b, self.tf, self.xf))


CONSTRAINT_ITERATIONS = 30  # the breakaway instant's fixed-point iterations, at most
_FREE_OF = (0, 1, 3)  # the free form's parameter that each constrained one is: a, b, d


def _constraint_matrix(f0: float, dt0: float, viscous: bool) -> FloatArray:
    """M with free = M constrained: c = f0 a + dt0 b, f0 = -F(t0), dt0 = t0 - t_ref (the angle
    is 0 at t0)."""
    m = np.array([[1.0, 0.0], [0.0, 1.0], [f0, dt0]])
    if viscous:
        m = np.column_stack([m, np.zeros(3)])
        m = np.vstack([m, [0.0, 0.0, 1.0]])
    return m


def _invert(a: list[list[float]]) -> list[list[float]] | None:
    """The inverse of a 2 x 2 or a symmetric 3 x 3 matrix (the constrained normal equations)
    by its adjugate; None where its determinant is 0 (singular)."""
    if len(a) == 2:
        (a00, a01), (a10, a11) = a
        det = a00 * a11 - a01 * a10
        if det == 0.0:
            return None
        return [[a11 / det, -a01 / det], [-a10 / det, a00 / det]]
    (a00, a01, a02), (_, a11, a12), (_, _, a22) = a
    c00 = a11 * a22 - a12 * a12
    c01 = a02 * a12 - a01 * a22
    c02 = a01 * a12 - a02 * a11
    det = a00 * c00 + a01 * c01 + a02 * c02
    if det == 0.0:
        return None
    c11 = a00 * a22 - a02 * a02
    c12 = a01 * a02 - a00 * a12
    c22 = a00 * a11 - a01 * a01
    return [
        [c00 / det, c01 / det, c02 / det],
        [c01 / det, c11 / det, c12 / det],
        [c02 / det, c12 / det, c22 / det],
    ]


def fit_many(
    problems: list[Problem], viscous: bool, constrained: bool, refine: int = 2
) -> list[ModelFit | None]:
    """:meth:`Problem.fit` of each problem (the lags of a profile), through the kernel: in C
    one problem at a time, in numpy all at once (:func:`fit_numpy_many`)."""
    from amtlog.estimate import kernels  # here: kernels imports this module

    return kernels.KERNEL.model_fits(problems, viscous, constrained, refine)


class _Stack:
    """Problems of one start-up's readings fitted together in numpy, each step one array
    operation over all of them (the 25 lags of a profile): each problem's numbers are the
    ones it gets alone."""

    def __init__(self, problems: list[Problem], viscous: bool) -> None:
        self.problems, self.viscous = problems, viscous
        # the lags of one start-up: their clutch sides laid at once
        todo = [pb for pb in problems if pb._lagged is None]
        if len(todo) > 1 and all(pb.slip is todo[0].slip for pb in todo):
            sides = _lagged_sides(todo[0].slip, todo[0].side, [pb.lag_s for pb in todo])
            for pb, lagged in zip(todo, sides, strict=True):
                pb._lagged = lagged
        self.z = np.stack([np.column_stack([pb.design(viscous), pb.y]) for pb in problems])
        self.drive_obs = np.stack([pb.drive_obs for pb in problems])
        self.s_obs = np.stack([pb.s_obs for pb in problems])
        self.speed = np.stack([pb.speed_obs for pb in problems])
        self.latency = np.stack([pb.latency for pb in problems])

    def whiten(self, rows: list[int], theta: FloatArray, walk0: FloatArray) -> FloatArray:
        """The problems ``rows``' [X | y] (k, n, p + 1) whitened for the noise at their
        ``theta`` (k, 4): the readings' latency times the acceleration, and the random walk of
        the integrated position noise from ``walk0`` (k,) on."""
        a, b = theta[:, 0:1], theta[:, 1:2]
        acc = a * self.drive_obs[rows] - b
        if self.viscous:
            acc = acc - theta[:, 3:4] * self.speed[rows]
        q, wk = noise_variances(acc, self.latency[rows], a, self.s_obs[rows], walk0[:, None])
        return whiten_random_walk_many(self.z[rows], q, wk)


def noise_variances(
    acc: FloatArray,
    latency: FloatArray,
    a: FloatArray | float,
    s_obs: FloatArray,
    walk0: FloatArray | float,
) -> tuple[FloatArray, FloatArray]:
    """The noise model of every numpy fit (docs/method.md, (J3)-(J4)): each reading's own
    variance, its latency times the model's acceleration ``acc`` (uniform) plus the floor, and
    the random walk the integrated position noise has reached since ``walk0`` (``a`` = 1/J)."""
    q = (acc * latency) ** 2 / 12.0 + READING_FLOOR_RAD_S**2
    wk = a**2 * np.maximum(s_obs - walk0, 0.0)
    return q, wk


def _wls_many(
    z: FloatArray, w: float
) -> tuple[FloatArray, FloatArray, FloatArray, NDArray[np.bool_]]:
    """:func:`amtlog.rls.wls` of each problem's [X | y] (k, n, p + 1) with all weights ``w``:
    theta (k, p), cov (k, p, p), the weighted SSR (k,), and which were not singular."""
    x, y = z[:, :, :-1], z[:, :, -1]
    xw = x * w
    gram = xw.transpose(0, 2, 1) @ x
    ok = np.ones(z.shape[0], dtype=bool)
    try:
        cov = np.linalg.inv(gram)
    except np.linalg.LinAlgError:
        cov = np.full_like(gram, np.nan)
        for i in range(gram.shape[0]):
            try:
                cov[i] = np.linalg.inv(gram[i])
            except np.linalg.LinAlgError:
                ok[i] = False
    theta: FloatArray = (cov @ (xw.transpose(0, 2, 1) @ y[:, :, None]))[:, :, 0]
    r = y - (x @ theta[:, :, None])[:, :, 0]
    ssr: FloatArray = np.sum(w * r * r, axis=1)
    return theta, np.asarray(cov, dtype=np.float64), ssr, ok


def fit_numpy_many(
    problems: list[Problem], viscous: bool, constrained: bool, refine: int = 2
) -> list[ModelFit | None]:
    """:meth:`Problem.fit_numpy` of each problem: those with as many readings as the first
    in one :class:`_Stack` (every step of their fits at once), the others alone."""
    n = problems[0].y.size if problems else 0
    if any(pb.y.size != n for pb in problems):
        return [fit_numpy_many([pb], viscous, constrained, refine)[0] for pb in problems]
    out: list[ModelFit | None] = [None] * len(problems)
    if not problems:
        return out
    st = _Stack(problems, viscous)
    live = list(range(len(problems)))
    zw = st.z
    th, cov, ssr, ok = _wls_many(st.z, 1.0 / 1e-6)
    full = _full_many(th)
    for _ in range(refine):
        # a singular fit ends that problem's (numpy's LinAlgError: no fit)
        live, full = [i for i, good in zip(live, ok, strict=True) if good], full[ok]
        if not live:
            return out
        zw = st.whiten(live, full, np.zeros(len(live)))
        th, cov, ssr, ok = _wls_many(zw, 1.0)
        full = _full_many(th)
    keep = ok & (full[:, 0] > 0)
    idx = [k for k, good in enumerate(keep) if good]
    if not constrained:
        for k in idx:
            pb, xw, yw = problems[live[k]], zw[k, :, :-1], zw[k, :, -1]
            e = yw - xw @ th[k]
            tb, xb = pb._breakaway(full[k])
            out[live[k]] = ModelFit(
                viscous, False, pb.lag_s, full[k], cov[k], float(ssr[k]), e, xw, tb, xb
            )  # fmt: skip
        return out
    got = _constrained_many(st, [live[k] for k in idx], full[idx], CONSTRAINED_ROUNDS)
    for k, fit in zip(idx, got, strict=True):
        out[live[k]] = fit
    return out


def _constrained_many(
    st: _Stack, rows: list[int], th: FloatArray, rounds: int
) -> list[ModelFit | None]:
    """:meth:`Problem.constrained_from` of the stack's problems ``rows``, started from the
    free fits' ``th`` (k, 4): the rounds' whitenings at once, each problem's fixed point on
    its own (:meth:`Problem._breakaway_fixed_point`)."""
    pbs = [st.problems[i] for i in rows]
    th = np.array(th, dtype=np.float64)
    lam = [float(t[1] / t[0]) for t in th]
    # the last round that succeeded: its whitened [X | y], theta, cov, f0 and dt0
    last: list[tuple[FloatArray, list[float], list[list[float]], float, float] | None]
    last = [None] * len(rows)
    live = list(range(len(rows)))
    for _ in range(rounds):
        # a round starts where the breakaway is crossed at the load so far
        starts = [(j, pbs[j]._crossing(lam[j])) for j in live]
        starts = [(j, t) for j, t in starts if math.isfinite(t)]
        live = [j for j, _ in starts]
        if not live:
            break
        walk0 = np.array([float(np.interp(t, pbs[j].tf, pbs[j].walk)) for j, t in starts])
        zw = st.whiten([rows[j] for j in live], th[live], walk0)
        xw = zw[:, :, :-1]
        gram = xw.transpose(0, 2, 1) @ xw
        cross = (xw.transpose(0, 2, 1) @ zw[:, :, -1:])[:, :, 0]
        went_on = []
        for k, j in enumerate(live):
            got = pbs[j]._breakaway_fixed_point(
                gram[k].tolist(), cross[k].tolist(), lam[j], st.viscous
            )
            if got is None:
                continue  # numpy's constrained_from returns the round before
            thc, cv, f0, dt0, lam[j] = got
            last[j] = (zw[k], thc, cv, f0, dt0)
            th[j] = _full(_constraint_matrix(f0, dt0, st.viscous) @ np.array(thc))
            went_on.append(j)
        live = went_on
    out: list[ModelFit | None] = []
    for j, pb in enumerate(pbs):
        r = last[j]
        if r is None:
            out.append(None)
            continue
        z, thc, cv, f0, dt0 = r
        m = _constraint_matrix(f0, dt0, st.viscous)
        xwc = z[:, :-1] @ m
        e = z[:, -1] - xwc @ np.array(thc)
        tb, xb = pb._breakaway(th[j])
        out.append(
            ModelFit(st.viscous, True, pb.lag_s, th[j], np.array(cv), float(e @ e), e, xwc, tb, xb)
        )
    return out


def _full_many(th: FloatArray) -> FloatArray:
    """Each row of ``th`` as (a, b, c[, d]), a length-4 row (d = 0 for the constant load)."""
    out = np.zeros((th.shape[0], 4))
    out[:, : th.shape[1]] = th
    return out


def _full(th: FloatArray) -> FloatArray:
    """(a, b, c[, d]) as a length-4 vector (d = 0 for the constant load)."""
    out = np.zeros(4)
    out[: th.size] = th
    return out


def cumtrapz(y: FloatArray) -> FloatArray:
    """Running trapezoid integral of ``y`` sampled on the fine grid, along its last axis (0 at
    the first sample)."""
    out = np.zeros(np.shape(y))
    np.cumsum(0.5 * (y[..., 1:] + y[..., :-1]) * FINE_DT_S, axis=-1, out=out[..., 1:])
    return out


def vertex(y: FloatArray, k: int, h: float = 1.0) -> tuple[float, float] | None:
    """The minimum of the parabola through ``y[k-1], y[k], y[k+1]`` (``h`` apart): its offset
    from ``y[k]``'s abscissa and the second difference; None at an end of ``y``, next to a
    value that is not finite, or where the three are not convex.  The profiles' refinement (the
    clutch lag, the Stribeck w_s, the two together)."""
    if not (0 < k < y.size - 1 and np.isfinite(y[k - 1]) and np.isfinite(y[k + 1])):
        return None
    den = y[k - 1] - 2 * y[k] + y[k + 1]
    if not den > 0:
        return None
    return float(0.5 * h * (y[k - 1] - y[k + 1]) / den), float(den)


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
    fits = fit_many([make(float(lag)) for lag in lags], viscous, True)
    ssr = np.array([np.inf if f is None else f.ssr for f in fits])
    if not np.isfinite(ssr).any():
        return None
    k = int(np.argmin(ssr))
    best = fits[k]
    assert best is not None
    top = vertex(ssr, k, LAG_STEP_S)
    if top is not None:
        lag = float(lags[k] + top[0])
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


def hull(a: tuple[float, float], b: tuple[float, float]) -> tuple[float, float]:
    """The smallest interval holding both intervals."""
    return (min(a[0], b[0]), max(a[1], b[1]))


def bic(fit: ModelFit, s2: float, extra: int = 0) -> float:
    """Schwarz's criterion with the noise scale ``s2`` common to all candidates (the lag, when
    profiled, is ``extra`` parameter)."""
    n = fit.residuals.size
    return fit.ssr / s2 + (fit.p + extra) * math.log(n)


def by_constraint_test(free: ModelFit | None, cons: ModelFit | None) -> ModelFit | None:
    """The constrained fit unless the likelihood-ratio test rejects its breakaway constraint."""
    if cons is None or free is None:
        return cons or free
    s2 = free.s2()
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
    "stribeck, clutch lag": frozenset({"e", "w_s", "tau"}),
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
    s2 = min(c.fit.s2(c.extra) for c in cands)
    ranked = sorted(cands, key=lambda c: bic(c.fit, s2, c.extra))
    return ranked[0], ranked[1:]


def bic_gap(best: Candidate, other: Candidate) -> float:
    """BIC of ``other`` minus that of ``best``, with ``best``'s residual variance for both."""
    s2 = best.fit.s2(best.extra)
    return bic(other.fit, s2, other.extra) - bic(best.fit, s2, best.extra)
