"""A Stribeck load: friction that falls gradually from its breakaway value (docs/method.md).

The load is T_L(w) = T0 + dT exp(-(w/w_s)^2): the static value T0 + dT holds the output at rest
and sets the breakaway; the excess fades as the output gathers speed, w_s the output speed at
which it has fallen to 1/e.  The momentum balance J dw/dt = D - T_L(w) integrates to

    w = a F - b (t - t_ref) - e G + c,        a = 1/J, b = T0/J, e = dT/J,

with G the integral of g(t) = exp(-(w(t)/w_s)^2), w the measured speed (0 before the first
reading, so g = 1 at rest).  The breakaway constraint becomes D(t0) = T0 + dT = (b + e)/a and
c = b (t0 - t_ref) - a F(t0) + e G(t0).  For a given w_s the fit is linear, as the viscous one
is; w_s is profiled over a grid, as the clutch lag is.

The model holds the constant load (dT = 0, or w_s large) and tends to the free "static
friction" fit as w_s falls to 0.  A small excess (5 % of the load) leaves the constant fit's
residuals white while it moves J and T_L by 3-7 % (benchmarks/mismatch.py), so no residual
test starts the search for it.  A score test (:func:`score`, cheap: one whitening) does, on
every start-up whose constant fit passes the residual tests; where it is large, the profile
(:func:`profile`) is fitted and the likelihood ratio decides (docs/method.md, "Stribeck").
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from amtlog.estimate import kernels
from amtlog.estimate import loadmodel as lm
from amtlog.numerics import t975
from amtlog.rls import whiten_random_walk, wls

FloatArray = NDArray[np.float64]

# the speeds w_s profiled (rad/s at the output), a factor sqrt(2) apart; the score test takes
# every other one (a factor 2 apart)
SPEEDS_RAD_S = tuple(0.25 * 2 ** (k / 2) for k in range(11))  # 0.25 .. 8
SCORE_SPEEDS_RAD_S = SPEEDS_RAD_S[::2]

# the score statistic above which the profile is fitted: chi-square(1) at p 0.014 for one w_s;
# over the grid, clean start-ups exceed it in about 1 in 8 (benchmarks/mismatch.py, seed 11)
SCORE_LIMIT = 6.0
# the likelihood ratio (in units of the constant fit's residual variance) above which the
# Stribeck load is chosen: its two parameters (dT, w_s) cost 2 ln n = 11-14 in BIC at n 250-1000
# readings; 16 keeps clean start-ups from choosing it (none of 320 at seed 11)
CHOOSE_LR = 16.0
# above this (and below CHOOSE_LR) the data cannot tell the two apart: the intervals take in
# the Stribeck fit's numbers, and the start-up says so
AMBIGUOUS_LR = 4.0


@dataclass(frozen=True)
class Profile:
    """The breakaway-constrained Stribeck fits over :data:`SPEEDS_RAD_S` (None where a w_s has
    no fit), and the best of them."""

    fits: tuple[lm.ModelFit | None, ...]
    best: lm.ModelFit
    edges: tuple[lm.ModelFit, ...] = ()  # the fits at the ends of w_s's 95 % interval

    def bounds(self, tq: float = 1.96) -> dict[str, tuple[float, float]]:
        """The 95 % intervals ("inertia", "load", "excess") over w_s: the union of the
        intervals of the fits whose w_s is inside its 95 % profile interval (SSR within
        chi2(1, 0.95) times the best fit's residual variance) and of the fits at its ends,
        each ``tq`` times its fit's standard deviation (the larger of the scaled and the
        Newey-West one, as :mod:`amtlog.estimate.joint` takes for the chosen fit).  The
        profile likelihood's interval, approximately, where w_s and J trade off: the best
        fit's interval alone covered 81-87 % on clean start-ups."""
        s2 = self.best.s2(1)
        inside = [f for f in self.fits if f is not None and f.ssr <= self.best.ssr + 3.841 * s2]
        inside.extend(self.edges)
        out = {w: (math.inf, -math.inf) for w in ("inertia", "load", "excess")}
        for f in inside:
            # a fit with no inertia or a load that drives the belt is no load at all: the
            # interval does not take it in (an excess of +2.4e4 N*m at an end of w_s's interval
            # took J's to [-7047, +13950] %, an outside trial)
            if not (f.inertia_kgm2 > 0 and f.load_torque_nm >= 0):
                continue
            # as the chosen fit's own: the larger of the scaled and the Newey-West variance
            try:
                hac = kernels.KERNEL.hac_cov(f.design, f.residuals)
            except (ValueError, np.linalg.LinAlgError):
                hac = np.zeros_like(f.cov)
            v = {"inertia": f.inertia_kgm2, "load": f.load_torque_nm, "excess": excess_nm(f)}
            for what, g in f.gradients().items():
                if what not in out:
                    continue
                var = max(float(g @ f.cov @ g) * f.s2(1), float(g @ hac @ g), 0.0)
                half = tq * math.sqrt(var)
                lo, hi = out[what]
                out[what] = (min(lo, v[what] - half), max(hi, v[what] + half))
        return out


class Columns:
    """The Stribeck regressor of one :class:`loadmodel.Problem` at any w_s (from the measured
    speed on the fine grid, :attr:`loadmodel.Problem.speed_fine`)."""

    def __init__(self, pb: lm.Problem) -> None:
        self.pb = pb

    def columns(self, speeds: tuple[float, ...]) -> tuple[FloatArray, FloatArray]:
        """For each w_s: -G averaged over each reading's window (k, n), and G on the fine grid
        (k, grid): one exponential and two running sums for all of them."""
        pb = self.pb
        g = np.exp(-((pb.speed_fine[None, :] / np.asarray(speeds)[:, None]) ** 2))
        big_g = lm.cumtrapz(g)
        gg = lm.cumtrapz(big_g)
        return -np.stack([pb.window_mean(row) for row in gg]), big_g

    def column(self, speed_rad_s: float) -> tuple[FloatArray, FloatArray]:
        """(-G averaged over each reading's window, G on the fine grid) at one w_s."""
        mean, big_g = self.columns((speed_rad_s,))
        return mean[0], big_g[0]


def _whiten(
    pb: lm.Problem, x: FloatArray, th: FloatArray, speed_rad_s: float, walk0: float
) -> tuple[FloatArray, FloatArray]:
    """``x`` and the readings whitened for the noise at ``th`` = (a, b, c, e), as
    :meth:`loadmodel.Problem.whiten` does for the other loads."""
    g_obs = np.exp(-((pb.speed_obs / speed_rad_s) ** 2))
    acc = th[0] * pb.drive_obs - th[1] - th[3] * g_obs
    q, wk = lm.noise_variances(acc, pb.latency, th[0], pb.s_obs, walk0)
    z = whiten_random_walk(np.column_stack([x, pb.y]), q, wk)
    return z[:, :-1], z[:, -1]


def fit_at(pb: lm.Problem, cols: Columns, speed_rad_s: float) -> lm.ModelFit | None:
    """The breakaway-constrained Stribeck fit at one w_s (None where there is none), through
    the kernel (:data:`kernels.KERNEL`: in C where it was built; :func:`fit_at_numpy` the
    reference)."""
    return kernels.KERNEL.stribeck_fit(pb, cols, speed_rad_s)


def fit_many(pb: lm.Problem, cols: Columns, speeds: tuple[float, ...]) -> list[lm.ModelFit | None]:
    """:func:`fit_at` at each w_s of ``speeds``, through the kernel (in numpy all at once:
    :func:`amtlog.estimate.stribeck_stack.fits_many_numpy`)."""
    return kernels.KERNEL.stribeck_fits([(pb, cols, w) for w in speeds])


def fit_at_numpy(pb: lm.Problem, cols: Columns, speed_rad_s: float) -> lm.ModelFit | None:
    """The breakaway-constrained Stribeck fit at one w_s (None where there is none): the free
    fit's weights refined twice, then as :meth:`loadmodel.Problem.constrained_from` with the
    breakaway at the static load (b + e)/a."""
    col, big_g = cols.column(speed_rad_s)
    x = np.column_stack([pb.design(False), col])
    n = pb.y.size
    try:
        th, _, _ = wls(x, pb.y, np.full(n, 1e-6))
        for _ in range(2):
            xw, yw = _whiten(pb, x, th, speed_rad_s, 0.0)
            th, _, _ = wls(xw, yw, np.ones(n))
    except np.linalg.LinAlgError:
        return None
    if not th[0] > 0:
        return None
    lam = float((th[1] + th[3]) / th[0])
    got = None
    for _ in range(3):
        tz = lm.crossing(pb.tf, pb.drive, lam, pb.moving)
        if not math.isfinite(tz):
            return got
        xw, yw = _whiten(pb, x, th, speed_rad_s, float(np.interp(tz, pb.tf, pb.walk)))
        gram, cross = xw.T @ xw, xw.T @ yw
        for _ in range(30):
            tz = lm.crossing(pb.tf, pb.drive, lam, pb.moving)
            if not math.isfinite(tz):
                return got
            fz = float(np.interp(tz, pb.tf, pb.big_f))
            gz = float(np.interp(tz, pb.tf, big_g))
            # free (a, b, c, e) = M (a, b, e); the column holds -G, so c gains +e G(t0)
            m = np.array([[1, 0, 0], [0, 1, 0], [-fz, tz - pb.t_ref, gz], [0, 0, 1]], float)
            try:
                cov = np.asarray(np.linalg.inv(m.T @ gram @ m), dtype=np.float64)
            except np.linalg.LinAlgError:
                return got
            thc = cov @ (m.T @ cross)
            if not thc[0] > 0:
                return got
            new_lam = float((thc[1] + thc[2]) / thc[0])
            done = abs(new_lam - lam) < 1e-7 * abs(lam)
            lam = new_lam
            if done:
                break
        xwc = xw @ m
        e = yw - xwc @ thc
        th = m @ thc
        tb = lm.crossing(pb.tf, pb.drive, lam, pb.moving)
        if not math.isfinite(tb):
            tb = float(pb.tf[0])
        xb = float(np.interp(tb, pb.tf, pb.xf))
        got = lm.ModelFit(
            False, True, pb.lag_s, th, cov, float(e @ e), e, xwc, tb, xb,
            stribeck_speed_rad_s=speed_rad_s,
        )  # fmt: skip
    return got


def profile(pb: lm.Problem) -> Profile | None:
    """The Stribeck fits over :data:`SPEEDS_RAD_S` with an excess dT > 0, the best refined by a
    parabola in log w_s through its neighbours; None where no w_s has such a fit."""
    cols = Columns(pb)
    # an excess dT <= 0 (a load that rises from rest) is no friction: such a w_s has no fit
    fits = [_friction(f) for f in fit_many(pb, cols, SPEEDS_RAD_S)]
    ssr = np.array([math.inf if f is None else f.ssr for f in fits])
    if not np.isfinite(ssr).any():
        return None
    k = int(np.argmin(ssr))
    best = fits[k]
    assert best is not None
    edges: list[lm.ModelFit] = []
    top = lm.vertex(ssr, k)
    if top is not None:
        u, den = top
        # SSR(u) = S* + den/2 (u - u*)^2 in grid steps u of log w_s: the minimum, and the
        # ends of w_s's 95 % interval, where it has risen by chi2(1, 0.95) s2 (the grid
        # alone, a factor 1.4 apart, would miss a sharp profile's width)
        step = math.log(SPEEDS_RAD_S[1] / SPEEDS_RAD_S[0])
        refined = _friction(fit_at(pb, cols, SPEEDS_RAD_S[k] * math.exp(u * step)))
        if refined is not None and refined.ssr < best.ssr:
            best = refined
            fits.append(refined)
        half = math.sqrt(2.0 * 3.841 * best.s2(1) / den)
        ends = tuple(
            min(max(SPEEDS_RAD_S[k] * math.exp(end * step), SPEEDS_RAD_S[0]), SPEEDS_RAD_S[-1])
            for end in (u - half, u + half)
        )
        edges = [f for f in map(_friction, fit_many(pb, cols, ends)) if f is not None]
    return Profile(tuple(fits), best, tuple(edges))


# the clutch lag profiled with the Stribeck load: a coarse scan over loadmodel's lags, this far
# apart, then the best lag's neighbours at loadmodel.LAG_STEP_S
LAG_SCAN_STEP_S = 0.02


def lagged_candidate(
    make: Callable[[float], lm.Problem], at_zero: lm.Candidate
) -> lm.Candidate | None:
    """The Stribeck load with the clutch lag profiled too (docs/method.md, "Stribeck friction
    and a clock offset"), from ``at_zero``, its fit without a lag; None where no lag gives an
    excess dT > 0.

    A late clutch clock places the breakaway late as a static excess does, and a Stribeck fit
    without the lag took a 20 ms offset for an excess (J 3-17 % off with intervals of +-2-5 %,
    an outside trial).  Both are fitted together: the lags of :data:`loadmodel.LAG_LIMIT_S` a
    :data:`LAG_SCAN_STEP_S` apart at every w_s of :data:`SPEEDS_RAD_S`, then
    the best lag's neighbours :data:`loadmodel.LAG_STEP_S` away, a parabola through the best
    three, and the whole w_s profile at that lag.  The lag's 95 % interval is where the least
    SSR over w_s rises by chi2(1, 0.95) times the residual variance."""
    w0 = at_zero.fit.stribeck_speed_rad_s or SPEEDS_RAD_S[len(SPEEDS_RAD_S) // 2]
    k0 = int(np.argmin([abs(math.log(w / w0)) for w in SPEEDS_RAD_S]))
    points: dict[float, tuple[float, float]] = {0.0: (at_zero.fit.ssr, w0)}  # lag: (SSR, w_s)

    def scan(lags: list[float], speeds: tuple[float, ...]) -> None:
        todo: list[float] = []
        for lag in (round(lag, 9) for lag in lags):
            if lag not in points and lag not in todo and abs(lag) <= lm.LAG_LIMIT_S + 1e-9:
                todo.append(lag)
        got = _least_ssrs([make(lag) for lag in todo], speeds, w0)
        points.update(zip(todo, got, strict=True))

    coarse = np.arange(-lm.LAG_LIMIT_S, lm.LAG_LIMIT_S + 1e-9, LAG_SCAN_STEP_S)
    # every w_s at every coarse lag: the profile over (lag, w_s) can have two valleys, and three
    # w_s around the lag-free fit's missed the deeper one (a +20 ms offset fitted at 42 ms
    # [35, 55], J 11.9 % off, unflagged, where w_s 2 rad/s at 20 ms fitted better by 8.6 in
    # chi-square: benchmarks/mismatch.py, seed 23)
    scan([float(lag) for lag in coarse], SPEEDS_RAD_S)
    lag_k = min(points, key=lambda lag: points[lag][0])
    w_k = points[lag_k][1]
    kw = SPEEDS_RAD_S.index(w_k) if w_k in SPEEDS_RAD_S else k0
    fine = tuple(SPEEDS_RAD_S[k] for k in (kw - 1, kw, kw + 1) if 0 <= k < len(SPEEDS_RAD_S))
    scan([lag_k - lm.LAG_STEP_S, lag_k + lm.LAG_STEP_S], fine)
    lags = np.array(sorted(points))
    ssr = np.array([points[lag][0] for lag in lags])
    if not np.isfinite(ssr).any():
        return None
    k = int(np.argmin(ssr))
    lag = float(lags[k])
    if 0 < k < lags.size - 1:
        h1, h2 = lags[k] - lags[k - 1], lags[k + 1] - lags[k]
        top = lm.vertex(ssr, k, h1) if abs(h1 - h2) < 1e-9 else None
        if top is not None:
            lag = float(lags[k] + top[0])
    prof = profile(make(lag))
    if prof is None or (lag != lags[k] and prof.best.ssr > ssr[k]):
        lag = float(lags[k])
        prof = profile(make(lag))
    if prof is None:
        return None
    b = prof.best
    s2 = b.s2(2)
    # each point stands for half the way to its neighbours
    edges = np.concatenate([[lags[0] - lm.LAG_STEP_S], 0.5 * (lags[1:] + lags[:-1])])
    ends = np.concatenate([0.5 * (lags[1:] + lags[:-1]), [lags[-1] + lm.LAG_STEP_S]])
    inside = ssr <= b.ssr + lm.CHI2_1_95 * s2
    if not inside.any():
        inside = ssr <= ssr.min()
    ci = (min(float(edges[inside].min()), lag), max(float(ends[inside].max()), lag))
    tq = t975(max(b.residuals.size - b.p - 2, 1))
    # the intervals over the lags inside the lag's interval too: J trades off against the
    # lag and w_s together (the best lag's alone missed J by 1-4 % where the excess fades
    # by 1 rad/s, an outside trial's +20 and +50 ms)
    bounds = prof.bounds(tq)
    for other in lags[inside]:
        if abs(float(other) - lag) < 0.5 * lm.LAG_STEP_S:
            continue
        p2 = profile(make(float(other)))
        if p2 is not None:
            more = p2.bounds(tq)
            bounds = {k: lm.hull(v, more[k]) for k, v in bounds.items()}
    return lm.Candidate("stribeck, clutch lag", b, 2, ci, bounds=bounds)


def _least_ssrs(
    pbs: list[lm.Problem], speeds: tuple[float, ...], w0: float
) -> list[tuple[float, float]]:
    """For each problem: the least SSR of its Stribeck fits with an excess at ``speeds``
    (adjacent w_s of :data:`SPEEDS_RAD_S`), refined between them as :func:`profile` does, and
    the grid's w_s nearest it; (inf, ``w0``) where none has an excess.  Every fit through the
    kernel at once (in numpy one stack)."""
    pairs = [(pb, Columns(pb)) for pb in pbs]
    n = len(speeds)
    fits = kernels.KERNEL.stribeck_fits([(pb, cols, w) for pb, cols in pairs for w in speeds])
    out: list[tuple[float, float]] = []
    refine: list[tuple[int, float]] = []  # (problem, w_s between the grid's)
    for i in range(len(pairs)):
        mine = [_friction(f) for f in fits[i * n : (i + 1) * n]]
        ssr = np.array([math.inf if f is None else f.ssr for f in mine])
        if not np.isfinite(ssr).any():
            out.append((math.inf, w0))
            continue
        k = int(np.argmin(ssr))
        out.append((float(ssr[k]), speeds[k]))
        # the minimum between the grid's w_s: lags whose best w_s falls on the grid were
        # favoured otherwise (a -30 ms offset fitted at -56 ms, w_s 1.0 on the grid, over
        # -30 ms at 0.90)
        top = lm.vertex(ssr, k)
        if top is not None:
            refine.append((i, speeds[k] * (speeds[k + 1] / speeds[k]) ** top[0]))
    more = kernels.KERNEL.stribeck_fits([(*pairs[i], w) for i, w in refine]) if refine else []
    for (i, _), f in zip(refine, more, strict=True):
        f = _friction(f)
        if f is not None and f.ssr < out[i][0]:
            out[i] = (f.ssr, out[i][1])
    return out


def _friction(fit: lm.ModelFit | None) -> lm.ModelFit | None:
    return fit if fit is not None and excess_nm(fit) > 0 else None


def excess_nm(fit: lm.ModelFit) -> float:
    """dT = e/a, the static load's excess over the running load (N*m), of a Stribeck fit."""
    return float(fit.theta[3] / fit.theta[0])


def score(pb: lm.Problem, const: lm.ModelFit) -> float:
    """The largest one-sided score (Rao) statistic for an excess dT > 0 over
    :data:`SCORE_SPEEDS_RAD_S`, at the breakaway-constrained constant fit ``const``, through
    the kernel (:data:`kernels.KERNEL`: in C where it was built; :func:`score_numpy` the
    reference)."""
    return kernels.KERNEL.stribeck_score(pb, const)


def score_numpy(pb: lm.Problem, const: lm.ModelFit) -> float:
    """The largest one-sided score (Rao) statistic for an excess dT > 0 over
    :data:`SCORE_SPEEDS_RAD_S`, at the breakaway-constrained constant fit ``const``.

    At dT = 0 the breakaway instant does not move with e to first order (the drive torque
    equals the load there), so the constrained model's derivative in e is the column
    -(G - G(t0)); each w_s's statistic is chi-square(1) where the constant load holds.  One
    whitening for every w_s's column at once.
    """
    th, tz = const.theta, const.t_breakaway_s
    zs, big_gs = Columns(pb).columns(SCORE_SPEEDS_RAD_S)
    gzs = [float(np.interp(tz, pb.tf, row)) for row in big_gs]
    x3 = pb.design(False)
    walk0 = float(np.interp(tz, pb.tf, pb.walk))
    zw, yw = _whiten(pb, np.column_stack([x3, zs.T]), _with_e(th, 0.0), 1.0, walk0)
    m = pb.constraint_map(tz, False)
    q, _ = np.linalg.qr(zw[:, :3] @ m)
    r = yw - q @ (q.T @ yw)
    s2 = max(1.0, float(r @ r) / max(yw.size - 2, 1))
    best = 0.0
    for k, gz in enumerate(gzs):
        z = zw[:, 3 + k] + gz * zw[:, 2]
        z = z - q @ (q.T @ z)
        zz, zr = float(z @ z), float(z @ r)
        if zz > 0 and zr > 0:  # the direction of an excess dT > 0
            best = max(best, zr * zr / zz / s2)
    return best


def _with_e(th: FloatArray, e: float) -> FloatArray:
    out = np.array(th, dtype=np.float64)
    out[3] = e
    return out


def candidate(pb: lm.Problem) -> lm.Candidate | None:
    """The Stribeck load as a :class:`loadmodel.Candidate` (w_s its profiled parameter), None
    where no w_s gives an excess dT > 0."""
    prof = profile(pb)
    if prof is None:
        return None
    b = prof.best
    tq = t975(max(b.residuals.size - b.p - 1, 1))
    return lm.Candidate("stribeck", b, 1, bounds=prof.bounds(tq))
