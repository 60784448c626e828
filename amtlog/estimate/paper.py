"""The seed paper's recipe, faithfully: eq. (2) for the load torque at the half-engagement
point, the momentum observations (3)-(5) and the RLS (6)-(9) of the inertia.

Pure numpy; :func:`paper_numpy` is the reference of the C version (amtlog/_jointfit.c), and
:mod:`amtlog.estimate.kernels` chooses which one runs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import polars as pl
from numpy.typing import NDArray

from amtlog.config import ClutchCurve
from amtlog.rls import wls_history

PAPER_N_INIT = 4  # the paper starts its RLS from the first four observations


@dataclass(frozen=True)
class PaperResult:
    """The paper's recipe on one start-up: the load torque at half engagement, eq. (2), the
    inertia by weighted recursive least squares over the momentum observations, eqs. (3)-(9),
    and the observations it used."""

    load_torque_nm: float
    inertia_kgm2: float | None
    observations: int
    history: pl.DataFrame | None  # one row per momentum observation (Figs. 6-8 / 10-12)


@dataclass(frozen=True)
class PaperInputs:
    """One start-up on the aligned grid, as the recipe takes it: time ``t`` (s), output speed
    ``n_out`` (rpm) and clutch position ``x`` (mm), from grid row ``h`` (half engagement) to
    ``end`` (lock-up); ``load_nm`` replaces eq. (2) in (3) when given."""

    t: NDArray[np.float64]
    n_out: NDArray[np.float64]
    x: NDArray[np.float64]
    h: int
    end: int
    clutch: ClutchCurve
    eta: float
    ratio: float
    dt_s: float
    load_nm: float | None = None


def paper_load_torque(clutch_torque_half_nm: float, efficiency: float, ratio: float) -> float:
    """Eq. (2): T_load = T_c(x_hc) * eta_g * i_g (N*m at the transmission output)."""
    return clutch_torque_half_nm * efficiency * ratio


def paper_observations(
    t_grid: NDArray[np.float64],
    clutch_torque_grid_nm: NDArray[np.float64],
    output_speed_grid_rpm: NDArray[np.float64],
    update_idx: NDArray[np.int64],
    load_nm: float,
    efficiency: float,
    ratio: float,
    dt_s: float,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Eqs. (3)-(4): momentum M_m (N*m*s) and regressor pi*dn_m/30 (rad/s) per speed update.

    ``update_idx`` are grid indices of the output-speed updates, the first being the zero time
    (the half-engagement point).  Observation m spans updates m-1 (k) to m (l).
    """
    tc = clutch_torque_grid_nm
    k, lidx = update_idx[:-1], update_idx[1:]
    # (T_ck + T_cl)/2 + sum_{x=k+1}^{l-1} T_cx : the trapezoid over the grid
    trap = 0.5 * (tc[k] + tc[lidx]) + _window_sums(tc, k, lidx)
    m = (trap * efficiency * ratio - load_nm * (lidx - k)) * dt_s
    h = math.pi * (output_speed_grid_rpm[lidx] - output_speed_grid_rpm[k]) / 30.0
    return m, h


def _window_sums(
    tc: NDArray[np.float64], k: NDArray[np.int64], lidx: NDArray[np.int64]
) -> NDArray[np.float64]:
    """sum_{x=k+1}^{l-1} tc[x] for each observation, each summed over its own rows (as the C
    fit sums them).  Differences of one cumulative sum from row 0 lost the digits that sum had
    grown by: up to 1.9 % of the inertia on extreme inputs, so ``--out`` changed the numbers."""
    out = np.zeros(k.size, dtype=np.float64)
    if k.size == 0:
        return out
    # the windows [k+1, l) follow each other, the update row l between them: one reduceat
    # over the bounds k0+1, l0, l0+1, l1, ... sums every window (even entries) at once
    bounds = np.empty(2 * k.size, dtype=np.int64)
    bounds[0::2] = k + 1
    bounds[1::2] = lidx
    if bounds[-1] >= tc.size or np.any(np.diff(bounds) < 0):
        for i in range(k.size):  # windows that do not follow each other: one by one
            out[i] = float(np.sum(tc[k[i] + 1 : lidx[i]]))
        return out
    sums = np.add.reduceat(tc, bounds)[0::2]
    return np.where(lidx - k > 1, sums, 0.0)  # reduceat gives tc[k+1] for an empty window


def paper_inertia(
    momentum: NDArray[np.float64], dspeed: NDArray[np.float64], detail: bool = True
) -> tuple[float | None, pl.DataFrame | None]:
    """Eqs. (5)-(9): RLS of M = H J with unit weights, started from the first four.

    The history (estimate after each observation) only with ``detail``; the final estimate is
    the batch least squares of all observations, which the recursion ends at.
    """
    n = momentum.size
    if n < PAPER_N_INIT:
        return None, None
    if not detail:
        # summed in order, as the C fit and the history's cumulative sums do (np.dot's
        # blocked sums differ from them in the last digits, more where terms cancel)
        hm = float(np.cumsum(dspeed * momentum)[-1])
        return hm / float(np.cumsum(dspeed * dspeed)[-1]), None
    # unit weights: the recursion (9) is the cumulative batch estimate (tests/test_paper.py)
    hist = wls_history(dspeed[:, None], momentum, PAPER_N_INIT)
    j = hist.theta[:, 0]
    prev = np.concatenate([[np.nan], j[:-1]])
    with np.errstate(invalid="ignore", divide="ignore"):  # nan where there is no estimate
        accuracy = np.abs(j - prev) / np.abs(prev)  # the paper's "estimation accuracy"
    df = pl.DataFrame(
        {
            "observation": np.arange(1, n + 1),
            "momentum_nms": momentum,
            "delta_speed_rad_s": dspeed,
            "inertia_rls_kgm2": j,
            "estimation_accuracy": accuracy,
        }
    )
    return float(j[-1]), df


def _observations(
    d: PaperInputs,
) -> tuple[float, NDArray[np.float64], NDArray[np.float64], NDArray[np.int64]]:
    """Eq. (2)'s load, and the observations (3)-(4), with the grid rows of the output-speed
    updates they end at."""
    tc = d.clutch.torque_nm(d.x)
    load = paper_load_torque(float(tc[d.h]), d.eta, d.ratio)
    upd = np.nonzero(np.diff(d.n_out[d.h : d.end]) != 0)[0] + 1 + d.h
    idx = np.concatenate([[d.h], upd]).astype(np.int64)
    m_load = load if d.load_nm is None else d.load_nm
    m, hh = paper_observations(d.t, tc, d.n_out, idx, m_load, d.eta, d.ratio, d.dt_s)
    return load, m, hh, idx


def paper_numpy(d: PaperInputs) -> PaperResult:
    """The recipe's numbers (the reference of the C version)."""
    load, m, hh, _ = _observations(d)
    j, _ = paper_inertia(m, hh, detail=False)
    return PaperResult(load, j, int(m.size), None)


def paper_history(d: PaperInputs) -> pl.DataFrame | None:
    """The RLS history of :func:`paper_numpy`: the estimate after each observation (the
    paper's Figs. 6-8 and 10-12), with the time of the speed update it ends at."""
    _, m, hh, idx = _observations(d)
    _, hist = paper_inertia(m, hh, detail=True)
    return None if hist is None else hist.hstack([pl.Series("t_s", d.t[idx[1:]])])
