"""The Stribeck fits of one problem at many w_s at once, in numpy: what the Stribeck profile
fits where the C kernel was not built (:meth:`amtlog.estimate.kernels.Kernel.stribeck_fits`).

Each w_s's fit is :func:`amtlog.estimate.stribeck.fit_at_numpy`'s, step by step: the free
fit's weights refined twice, then three rounds of the breakaway-constrained fit, each round's
breakaway instant iterated to its fixed point.  What the w_s share is done once: the
regressors (one exponential and two running sums for all, :class:`stribeck.Columns`), and
every least-squares step and whitening is one array operation over all of them
(:func:`amtlog.rls.whiten_random_walk_many`: beyond a few rows in blocks, the same numbers to
rounding).  The fixed points, a few 3 x 3 solves each, stay one w_s at a time.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from amtlog.estimate import loadmodel as lm
from amtlog.estimate.stribeck import Columns
from amtlog.rls import whiten_random_walk_many

FloatArray = NDArray[np.float64]


def fits_numpy(
    pb: lm.Problem, cols: Columns, speeds: tuple[float, ...]
) -> list[lm.ModelFit | None]:
    """``[stribeck.fit_at_numpy(pb, cols, w) for w in speeds]``, to rounding."""
    return fits_many_numpy([(pb, cols, w) for w in speeds])


def fits_many_numpy(todo: list[tuple[lm.Problem, Columns, float]]) -> list[lm.ModelFit | None]:
    """``stribeck.fit_at_numpy(pb, cols, w)`` of each (problem, its columns, w_s), to
    rounding: the problems those of one start-up's readings (its clutch lags, say)."""
    k = len(todo)
    out: list[lm.ModelFit | None] = [None] * k
    if k == 0:
        return out
    n = todo[0][0].y.size
    if any(pb.y.size != n for pb, _, _ in todo):
        return [fits_many_numpy([t])[0] for t in todo]
    _lay_lags([pb for pb, _, _ in todo])
    # each problem's regressors for all of its w_s at once
    at: dict[int, list[int]] = {}
    for i, (pb, _, _) in enumerate(todo):
        at.setdefault(id(pb), []).append(i)
    z = np.empty((k, n, 5))
    big_gs: list[FloatArray] = [np.empty(0)] * k
    for rows in at.values():
        pb, cols, _ = todo[rows[0]]
        means, gs = cols.columns(tuple(todo[i][2] for i in rows))  # (m, n) and (m, grid)
        z[rows, :, :3] = pb.design(False)
        z[rows, :, 3] = means
        z[rows, :, 4] = pb.y
        for j, i in enumerate(rows):
            big_gs[i] = gs[j]
    pbs = [pb for pb, _, _ in todo]
    ws = np.array([w for _, _, w in todo])
    speed_obs = pbs[0].speed_obs
    g_obs = np.exp(-((speed_obs[None, :] / ws[:, None]) ** 2))
    drive_obs = np.stack([pb.drive_obs for pb in pbs])
    s_obs = np.stack([pb.s_obs for pb in pbs])
    latency = pbs[0].latency

    def whiten(rows: list[int], th: FloatArray, walk0: FloatArray) -> FloatArray:
        acc = th[:, 0:1] * drive_obs[rows] - th[:, 1:2] - th[:, 3:4] * g_obs[rows]
        q, wk = lm.noise_variances(acc, latency, th[:, 0:1], s_obs[rows], walk0[:, None])
        return whiten_random_walk_many(z[rows], q, wk)

    # the free fit: unweighted, then its weights refined twice (wls of rls, row by row)
    live = list(range(k))
    th, _, _, ok = lm._wls_many(z, 1.0 / 1e-6)
    for _ in range(2):
        live, th = [i for i, good in zip(live, ok, strict=True) if good], th[ok]
        if not live:
            return out
        th, _, _, ok = lm._wls_many(whiten(live, th, np.zeros(len(live))), 1.0)
    live, th = [i for i, good in zip(live, ok, strict=True) if good], th[ok]
    keep = th[:, 0] > 0
    live, th = [i for i, good in zip(live, keep, strict=True) if good], th[keep]
    lam = {i: float((t[1] + t[3]) / t[0]) for i, t in zip(live, th, strict=True)}
    full = {i: t for i, t in zip(live, th, strict=True)}
    for _ in range(3):
        starts = [(i, pbs[i]._crossing(lam[i])) for i in live]
        starts = [(i, tz) for i, tz in starts if math.isfinite(tz)]
        live = [i for i, _ in starts]
        if not live:
            break
        walk0 = np.array([float(np.interp(tz, pbs[i].tf, pbs[i].walk)) for i, tz in starts])
        zw = whiten(live, np.array([full[i] for i in live]), walk0)
        went_on = []
        for row, i in enumerate(live):
            got = _constrained_round(pbs[i], zw[row], big_gs[i], lam[i], todo[i][2])
            if got is None:
                continue  # fit_at_numpy returns the round before
            out[i], lam[i], full[i] = got
            went_on.append(i)
        live = went_on
    return out


def _lay_lags(pbs: list[lm.Problem]) -> None:
    """The clutch sides of problems of one start-up not laid yet, all lags at once (as
    loadmodel's stacks lay them)."""
    todo: dict[int, lm.Problem] = {}
    for pb in pbs:
        if pb._lagged is None:
            todo.setdefault(id(pb), pb)
    fresh = list(todo.values())
    if len(fresh) > 1 and all(pb.slip is fresh[0].slip for pb in fresh):
        sides = lm._lagged_sides(fresh[0].slip, fresh[0].side, [pb.lag_s for pb in fresh])
        for pb, lagged in zip(fresh, sides, strict=True):
            pb._lagged = lagged


def _constrained_round(
    pb: lm.Problem, zw: FloatArray, big_g: FloatArray, lam: float, speed_rad_s: float
) -> tuple[lm.ModelFit, float, FloatArray] | None:
    """One round of :func:`stribeck.fit_at_numpy`'s constrained fit on its whitened [X | y]
    ``zw``: the breakaway instant iterated from the load at rest ``lam`` to its fixed point,
    on plain floats (numpy's calls cost more than the arithmetic).  (the fit, the last load at
    rest, the free form's theta), or None where it fails."""
    xw, yw = zw[:, :-1], zw[:, -1]
    gram = (xw.T @ xw).tolist()
    cross = (xw.T @ yw).tolist()
    thc: list[float] = []
    cov: list[list[float]] = []
    row2 = (0.0, 0.0, 0.0)
    for _ in range(lm.CONSTRAINT_ITERATIONS):
        tz = pb._crossing(lam)
        if not math.isfinite(tz):
            return None
        # free (a, b, c, e) = M (a, b, e): M the identity on a, b and e, the intercept's row
        # (-F(t0), t0 - t_ref, G(t0)); the column holds -G, so c gains +e G(t0)
        fz = float(np.interp(tz, pb.tf, pb.big_f))
        gz = float(np.interp(tz, pb.tf, big_g))
        row2 = (-fz, tz - pb.t_ref, gz)
        gm = [[gram[i][_FREE[j]] + gram[i][2] * row2[j] for j in range(3)] for i in range(4)]
        a = [[gm[_FREE[i]][j] + row2[i] * gm[2][j] for j in range(3)] for i in range(3)]
        c = [cross[_FREE[i]] + row2[i] * cross[2] for i in range(3)]
        inv = lm._invert(a)
        if inv is None:
            return None
        cov = inv
        thc = [r[0] * c[0] + r[1] * c[1] + r[2] * c[2] for r in cov]
        if not thc[0] > 0:
            return None
        new_lam = (thc[1] + thc[2]) / thc[0]
        done = abs(new_lam - lam) < 1e-7 * abs(lam)
        lam = new_lam
        if done:
            break
    m = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], list(row2), [0.0, 0.0, 1.0]], dtype=np.float64)
    thv = np.array(thc)
    xwc = xw @ m
    e = yw - xwc @ thv
    th = m @ thv
    tb = pb._crossing(lam)
    if not math.isfinite(tb):
        tb = float(pb.tf[0])
    xb = float(np.interp(tb, pb.tf, pb.xf))
    fit = lm.ModelFit(
        False, True, pb.lag_s, th, np.array(cov), float(e @ e), e, xwc, tb, xb,
        stribeck_speed_rad_s=speed_rad_s,
    )  # fmt: skip
    return fit, lam, th


_FREE = (0, 1, 3)  # the free form's parameter that each constrained one is: a, b, e
