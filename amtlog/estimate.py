"""Load torque and equivalent inertia for every start-up (docs/method.md has the equations).

Two estimators:

* ``paper``: the seed paper, faithfully.  Eq. (2) at the first output-speed signal for the load
  torque; momentum observations (3)-(5) between consecutive output-speed updates on the 10 ms
  grid; weighted RLS (6)-(9) started from batch least squares on the first four observations.
* ``joint`` (default): load torque and inertia together from the momentum balance over the
  slipping phase.  Each tone-wheel reading (output shaft, and input shaft divided by the gear
  ratio) is modelled as what it is, the mean speed over its last tooth period, and regressed on
  the integrated clutch torque; the late half-engagement signal and the noisy differenced
  speeds of the paper's recipe never enter.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field, replace
from typing import Any, cast

import numpy as np
import polars as pl
from numpy.typing import NDArray

from amtlog import diagnostics, units
from amtlog import loadmodel as lm
from amtlog.config import LOAD_MODELS, Bed, ClutchCurve
from amtlog.numerics import t975, t975_array
from amtlog.outliers import glitches
from amtlog.recording import Recording, Stream, column
from amtlog.results import (
    STATUS_IMPLAUSIBLE,
    STATUS_OK,
    STATUS_TOO_FEW,
    STATUS_UNKNOWN_GEAR,
    StartupRecord,
    recording_json,
)
from amtlog.rls import (
    whiten_random_walk,
    wls,
    wls_history,
)
from amtlog.segment import Startup, find_startups
from amtlog.windows import StartupWindow, window_of

METHODS = ("joint", "paper")
PAPER_N_INIT = 4  # the paper starts its RLS from the first four observations
JOINT_N_INIT = 6
MIN_OBSERVATIONS = 6
FINE_DT_S = lm.FINE_DT_S  # one fine grid for the C, numpy and extended fits
LOCK_MARGIN_S = 0.02  # drop readings this close to lock-up: slip is ending
READING_FLOOR_RAD_S = lm.READING_FLOOR_RAD_S  # resolution floor of a tone-wheel reading
BREAKAWAY_LR_LIMIT = lm.BREAKAWAY_LR_LIMIT  # chi-square(1) at p = 0.001
# physically sane bounds of a result (docs/method.md, "Plausibility")
INERTIA_RANGE_KGM2 = (1e-3, 1e6)
MAX_SHAFT_SPEED_RPM = 20000.0


def _load_c() -> Any:
    """amtlog/_jointfit.c, built by setup.py; None where it was not built, or with
    AMTLOG_PURE_PYTHON=1 (the benchmark's and tests' way to run the numpy versions)."""
    if os.environ.get("AMTLOG_PURE_PYTHON"):
        return None
    try:
        from amtlog import _jointfit
    except ImportError:
        return None
    return _jointfit


_jointfit = _load_c()


@dataclass(frozen=True)
class PaperResult:
    load_torque_nm: float
    inertia_kgm2: float | None
    observations: int
    history: pl.DataFrame | None  # one row per momentum observation (Figs. 6-8 / 10-12)


@dataclass(frozen=True)
class JointResult:
    load_torque_nm: float
    load_torque_ci95_nm: tuple[float, float]
    inertia_kgm2: float
    inertia_ci95_kgm2: tuple[float, float]
    t_breakaway_s: float
    clutch_position_breakaway_mm: float
    observations: int
    history: pl.DataFrame | None  # None unless asked for (detail=True)
    constrained: bool = True
    warnings: tuple[str, ...] = ()
    load_model: str = "constant"
    viscous_nms_rad: float | None = None
    viscous_ci95_nms_rad: tuple[float, float] | None = None
    clutch_lag_s: float | None = None
    clutch_lag_ci95_s: tuple[float, float] | None = None
    residuals: diagnostics.ResidualDiagnostics | None = None
    model_mismatch: bool = False
    rejected_samples: int = 0


@dataclass(frozen=True)
class StartupEstimate:
    index: int
    gear: int
    status: str
    method: str
    t_start_s: float
    t_half_engagement_s: float | None
    t_lockup_s: float | None
    t_breakaway_s: float | None = None
    clutch_position_half_mm: float | None = None
    clutch_torque_half_nm: float | None = None
    clutch_position_breakaway_mm: float | None = None
    load_torque_nm: float | None = None
    load_torque_ci95_nm: tuple[float, float] | None = None
    load_torque_half_engagement_nm: float | None = None
    inertia_kgm2: float | None = None
    inertia_ci95_kgm2: tuple[float, float] | None = None
    inertia_paper_rls_kgm2: float | None = None
    observations: int = 0
    observations_paper: int = 0
    start_time_s: float | None = None
    max_belt_accel_m_s2: float | None = None
    breakaway_constrained: bool | None = None  # joint: was the breakaway constraint used
    load_model: str | None = None  # joint: "constant" or "viscous"
    viscous_nms_rad: float | None = None  # joint, viscous load: T_L = T0 + c w, c
    viscous_ci95_nms_rad: tuple[float, float] | None = None
    clutch_lag_s: float | None = None  # joint: the clutch clock's lag, when it was estimated
    clutch_lag_ci95_s: tuple[float, float] | None = None
    model_mismatch: bool | None = None  # joint: the residuals show a departure from the model
    rejected_samples: int = 0  # joint: glitch samples left out of the fit
    # joint: the residual diagnostics of the chosen fit (docs/method.md)
    observations_effective: float | None = None
    residual_chi2_per_dof: float | None = None
    residual_lag1_autocorr: float | None = None
    residual_ljung_box_p: float | None = None
    residual_input_xcorr: float | None = None
    residual_input_xcorr_p: float | None = None
    residual_oscillation_hz: float | None = None
    residual_oscillation_p: float | None = None
    warnings: tuple[str, ...] = ()
    history: pl.DataFrame | None = field(default=None, repr=False, compare=False)
    trace: pl.DataFrame | None = field(default=None, repr=False, compare=False)

    def to_json(self) -> dict[str, Any]:
        """The documented JSON object (:class:`amtlog.results.StartupRecord`)."""
        return StartupRecord.of(self).to_json()


@dataclass(frozen=True)
class RecordingEstimate:
    path: str
    method: str
    startups: tuple[StartupEstimate, ...]
    warnings: tuple[str, ...]

    def to_json(self) -> dict[str, Any]:
        """The documented JSON object (:func:`amtlog.results.recording_json`)."""
        return recording_json(self)


# --- the paper's recipe -----------------------------------------------------------------------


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


def paper_estimate(
    rec: Recording,
    st: Startup,
    clutch: ClutchCurve,
    eta: float,
    ratio: float,
    load_nm: float | None = None,
    detail: bool = True,
) -> PaperResult:
    """The paper's recipe for one start-up; ``load_nm`` replaces eq. (2) in (3) when given
    (the accuracy benchmark uses it to separate the two sources of the recipe's bias)."""
    f = rec.frame
    t = f[units.TIME].to_numpy()
    n_out = column(f, units.OUTPUT_SPEED)
    x = f[units.CLUTCH_POSITION].to_numpy()
    assert st.t_half_engagement_s is not None
    h = int(np.searchsorted(t, st.t_half_engagement_s - 1e-9))
    end = len(t) if st.t_lockup_s is None else int(np.searchsorted(t, st.t_lockup_s + 1e-9))
    if not detail and _jointfit is not None:
        # the same in C (amtlog/_jointfit.c), but for the history
        c1, c2, c3 = clutch.coefficients
        load_c, j_c, m_c = _jointfit.paper(
            *_f64(t, n_out, x), h, end, c1, c2, c3, clutch.engage_mm, eta, ratio, rec.dt_s,
            float("nan") if load_nm is None else load_nm,
        )  # fmt: skip
        return PaperResult(load_c, None if m_c < PAPER_N_INIT else j_c, m_c, None)
    tc = clutch.torque_nm(x)
    load = paper_load_torque(float(tc[h]), eta, ratio)
    seg = n_out[h:end]
    upd = np.nonzero(np.diff(seg) != 0)[0] + 1 + h
    idx = np.concatenate([[h], upd]).astype(np.int64)
    m_load = load if load_nm is None else load_nm
    m, hh = paper_observations(t, tc, n_out, idx, m_load, eta, ratio, rec.dt_s)
    j, hist = paper_inertia(m, hh, detail)
    if hist is not None:
        hist = hist.hstack([pl.Series("t_s", t[idx[1:]])])
    return PaperResult(load, j, int(m.size), hist)


# --- amtlog's joint estimator -----------------------------------------------------------------


SOURCES = ("output", "input")  # the tone wheel a reading came from, by its code


@dataclass(frozen=True)
class Readings:
    """Tone-wheel readings as observations of the output-shaft speed, in time order.

    One (6, n) array, a column per reading, so that a start-up's readings are cut and put in
    order by one indexing instead of six; its rows are the properties below.
    """

    table: NDArray[np.float64]

    @property
    def t_sample_s(self) -> NDArray[np.float64]:
        return cast("NDArray[np.float64]", self.table[0])

    @property
    def t_edge_s(self) -> NDArray[np.float64]:
        """Estimated instant of the tooth edge that made the reading."""
        return cast("NDArray[np.float64]", self.table[1])

    @property
    def window_s(self) -> NDArray[np.float64]:
        """The tooth period the reading averages over."""
        return cast("NDArray[np.float64]", self.table[2])

    @property
    def speed_rad_s(self) -> NDArray[np.float64]:
        """Output-shaft speed (input readings divided by i_g)."""
        return cast("NDArray[np.float64]", self.table[3])

    @property
    def latency_s(self) -> NDArray[np.float64]:
        """Spread of the edge instant (uniform width)."""
        return cast("NDArray[np.float64]", self.table[4])

    @property
    def source(self) -> NDArray[np.str_]:
        """The wheel each reading came from: "output" or "input"."""
        return cast("NDArray[np.str_]", np.array(SOURCES)[self.table[5].astype(np.int64)])

    @property
    def t_mid_s(self) -> NDArray[np.float64]:
        """Middle of each reading's tooth period: the instant its mean speed stands for."""
        return self.t_edge_s - 0.5 * self.window_s

    def upto(self, t_hi: float) -> Readings:
        """The readings sampled at or before ``t_hi`` (time order kept)."""
        return Readings(self.table[:, self.t_sample_s <= t_hi])


def tone_wheel_readings(
    stream: Stream, teeth: int, scale: float, t_lo: float, t_hi: float, source: str
) -> NDArray[np.float64]:
    """Readings of a tone-wheel speed stream (rpm) that updated in (t_lo, t_hi], as the
    columns of a :class:`Readings` table (in sample order).

    A reading is the mean speed over the last tooth period tau = 2*pi/(teeth*w); its edge lies
    within the last sample period Delta before the sample, or within tau when tau < Delta
    (then an edge falls in every period).  The edge is put at the middle of that spread.
    """
    upd = stream.updates()
    period = stream.period_s
    sel = (upd.t > t_lo) & (upd.t <= t_hi) & (upd.v > 0)
    ts = upd.t[sel]
    w = units.rpm_to_rad_s(upd.v[sel])
    tau = 2.0 * math.pi / (teeth * w)
    spread = np.minimum(tau, period)
    out = np.empty((6, ts.size))
    out[0] = ts
    out[1] = ts - 0.5 * spread
    out[2] = tau
    out[3] = w / scale
    out[4] = spread
    out[5] = SOURCES.index(source)
    return out


def output_speed_readings(
    rec: Recording, bed: Bed, ratio: float, t_lo: float, t_hi: float
) -> Readings:
    """Both tone wheels' readings in (t_lo, t_hi] as output-shaft speeds, in time order: the
    output wheel's, and the input wheel's divided by the gear ratio (in gear they turn together).

    In C (amtlog/_jointfit.c) where it was built; :func:`output_speed_readings_py` is the
    reference."""
    if _jointfit is None:
        return output_speed_readings_py(rec, bed, ratio, t_lo, t_hi)
    out = rec.streams[units.OUTPUT_SPEED]
    inp = rec.streams.get(units.INPUT_SPEED)
    table = _jointfit.readings(
        *_f64(out.t, out.v), float(out.period_s), float(bed.output_teeth),
        *((None, None) if inp is None else _f64(inp.t, inp.v)),
        float("nan") if inp is None else float(inp.period_s), float(bed.input_teeth),
        float(ratio), units.RPM_PER_RAD_S, float(t_lo), float(t_hi),
    )  # fmt: skip
    return Readings(np.frombuffer(table, dtype=np.float64).reshape(6, -1))


def _f64(*arrays: NDArray[Any]) -> tuple[NDArray[np.float64], ...]:
    """Contiguous float64 arrays, as the C functions take them (no copy when they are)."""
    return tuple(np.ascontiguousarray(a, dtype=np.float64) for a in arrays)


def output_speed_readings_py(
    rec: Recording, bed: Bed, ratio: float, t_lo: float, t_hi: float
) -> Readings:
    """:func:`output_speed_readings` in numpy."""
    table = tone_wheel_readings(
        rec.streams[units.OUTPUT_SPEED], bed.output_teeth, 1.0, t_lo, t_hi, "output"
    )
    if units.INPUT_SPEED in rec.streams:
        inp = tone_wheel_readings(
            rec.streams[units.INPUT_SPEED], bed.input_teeth, ratio, t_lo, t_hi, "input"
        )
        table = np.concatenate([table, inp], axis=1)
    order = np.argsort(table[1] - 0.5 * table[2], kind="stable")
    return Readings(table[:, order])


def position_noise_mm(xs: Stream, t_lo: float, t_hi: float) -> float:
    """Noise (1 sigma, mm) of the clutch position samples in [t_lo, t_hi], quantisation included.

    From second differences, which cancel a ramp: var(d2 x) = 6 var(noise).  The actuator's fast
    strokes are outliers there; second differences beyond 6 RMS are dropped (twice), which
    noise alone essentially never reaches, so the estimate is not biased low.

    At least the quantisation's own q/sqrt(12), q the smallest step between samples: noise
    below half a quantum no longer dithers it, and a ramp then reads as steps whose second
    differences vanish although the positions are q/sqrt(12) off (the clean Monte Carlo's
    inertia intervals covered 87 % there, 95 % with the floor).
    """
    v = xs.between(t_lo, t_hi).v
    if v.size < 10:
        return 0.0
    d1 = v[1:] - v[:-1]
    steps = np.abs(d1[d1 != 0])
    floor2 = float(steps.min()) ** 2 / 12.0 if steps.size else 0.0
    d2 = (d1[1:] - d1[:-1]) ** 2  # np.diff(v, 2) ** 2
    for _ in range(2):
        rms2 = float(d2.sum()) / d2.size  # np.mean's sum, without its wrapper's cost
        if rms2 == 0.0:
            return math.sqrt(floor2)
        d2 = d2[d2 <= 36.0 * rms2]
    return math.sqrt(max(float(d2.sum()) / d2.size / 6.0, floor2))


_crossing = lm.crossing


@dataclass(frozen=True)
class CoreFit:
    """What the joint fit of one start-up gives (:func:`_joint_core_py`, or the C version in
    amtlog/_jointfit.c): speed = a*F - b*(t - t_half) + c, with or without the breakaway
    constraint (``p`` = 2 or 3 parameters)."""

    ok: bool  # the slope a is positive (else there is no inertia)
    a: float
    b: float
    cov_ab: NDArray[np.float64]  # (2, 2) of (a, b), unscaled: (X^T X)^-1 of the whitened fit
    ssr: float
    p: int
    lr: float  # likelihood ratio of the constraint; nan when there was no constrained fit
    t_breakaway_s: float
    clutch_position_breakaway_mm: float
    xw: NDArray[np.float64] | None  # the chosen fit's whitened regressors (n, p), with detail
    yw: NDArray[np.float64] | None


def _joint_core_py(
    r: Readings,
    xs: Stream,
    clutch: ClutchCurve,
    eta: float,
    ratio: float,
    t_ref: float,
    t_start: float,
    sigma_x: float,
    detail: bool,
) -> CoreFit:
    """The joint fit in numpy: the reference for amtlog/_jointfit.c, and what runs when the
    C module was not built.  ``t_ref`` is the half-engagement instant, ``t_start`` gear-in,
    ``sigma_x`` the clutch position noise (mm)."""
    n = r.speed_rad_s.size
    # drive torque at the output on a fine grid; its integral F and double integral G
    w0 = r.t_edge_s - r.window_s
    t0 = float(min(w0.min(), t_ref)) - 0.5
    t1 = float(r.t_edge_s.max()) + FINE_DT_S
    tf = np.arange(t0, t1 + FINE_DT_S, FINE_DT_S)
    xf = np.interp(tf, xs.t, xs.v)
    drive = eta * ratio * clutch.torque_nm(xf)
    big_f = lm.cumtrapz(drive)
    big_g = lm.cumtrapz(big_f)
    ge = np.interp(r.t_edge_s, tf, big_g)
    gs = np.interp(w0, tf, big_g)
    f_mean = (ge - gs) / r.window_s
    t_obs = r.t_mid_s
    # speed = a*F - b*t + c, a = 1/J, b = T_load/J (t from t_ref, for conditioning)
    x = np.column_stack([f_mean, -(t_obs - t_ref), np.ones(n)])
    y = r.speed_rad_s
    drive_obs = np.interp(t_obs, tf, drive)
    # noise of the integrated clutch torque: position noise integrates into a random walk
    slope = eta * ratio * clutch.slope_nm_per_mm(xf) * (drive > 0)
    walk_rate = (slope * sigma_x) ** 2 * xs.period_s  # (N*m*s)^2 per s
    walk = lm.cumtrapz(walk_rate)
    s_obs = np.interp(t_obs, tf, walk)

    ones = np.ones(n)

    def whiten(
        theta: NDArray[np.float64], walk0: float
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        # the weights depend on the estimate (acceleration; a scales the random walk)
        acc = theta[0] * drive_obs - theta[1]
        q = (acc * r.latency_s) ** 2 / 12.0 + READING_FLOOR_RAD_S**2
        wk = theta[0] ** 2 * np.maximum(s_obs - walk0, 0.0)
        w = whiten_random_walk(np.column_stack([x, y]), q, wk)
        return w[:, :3], w[:, 3]

    try:
        theta0, _, _ = wls(x, y, np.full(n, 1e-6))
        # one refinement of the weights is enough for the free fit: it serves as the starting
        # point and the reference of the likelihood-ratio test
        xw_u, yw_u = whiten(theta0, 0.0)
        th_u, cov_u, ssr_u = wls(xw_u, yw_u, ones)
    except np.linalg.LinAlgError:  # singular: a clutch that never moved; no fit
        nan = float("nan")
        return CoreFit(False, nan, nan, np.full((2, 2), nan), nan, 3, nan, nan, nan, None, None)
    # With the breakaway constraint: at t0 the drive torque equals the load (the load is static
    # until then) and the speed is zero, so c = b t0 - a F(t0): two parameters, not three.
    # The constrained regressors are linear in the free ones, [F - F(t0), -(t - t0)] =
    # [F, -t_mid, 1] M, so L^-1 of them is L^-1 [F, -t_mid, 1] M: no re-whitening per t0.
    moving = tf >= t_start

    def constrained(
        xw_b: NDArray[np.float64], yw_b: NDArray[np.float64], lam: float
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], float, NDArray[np.float64]] | None:
        # the iterations need only the 3x3 normal equations: (X M)^T (X M) = M^T (X^T X) M
        gram, cross = xw_b.T @ xw_b, xw_b.T @ yw_b
        for _ in range(30):
            tz = _crossing(tf, drive, lam, moving)
            if not math.isfinite(tz):
                return None
            m = np.array([[1.0, 0.0], [0.0, 1.0], [-float(np.interp(tz, tf, big_f)), tz - t_ref]])
            try:
                cov = np.linalg.inv(m.T @ gram @ m)
            except np.linalg.LinAlgError:
                return None  # no constrained fit: the free one stands
            th = cov @ (m.T @ cross)
            if not th[0] > 0:
                return None
            new_lam = float(th[1] / th[0])
            done = abs(new_lam - lam) < 1e-7 * abs(lam)
            lam = new_lam
            if done:
                break
        xwc = xw_b @ m
        res = yw_b - xwc @ th
        return th, cov, float(res @ res), xwc

    fit_c = None
    yw_c = yw_u
    if th_u[0] > 0:
        lam = float(th_u[1] / th_u[0])
        guess = th_u
        for _ in range(2):
            tz = _crossing(tf, drive, lam, moving)
            if not math.isfinite(tz):
                break
            xw_b, yw_b = whiten(guess, float(np.interp(tz, tf, walk)))
            got = constrained(xw_b, yw_b, lam)
            if got is None:
                break
            fit_c, yw_c = got, yw_b
            guess = got[0]
            lam = float(guess[1] / guess[0])
    s2_u = max(1.0, ssr_u / (n - 3))
    lr = float("nan")
    use_c = fit_c is not None
    if fit_c is not None:
        # likelihood-ratio test of the constraint: a breakaway torque above the running load
        # (static friction) shows up here, and then the three-parameter fit is used
        lr = (fit_c[2] - ssr_u) / s2_u
        use_c = not lr > BREAKAWAY_LR_LIMIT
    if fit_c is not None and use_c:
        theta, cov, ssr, xw, yw, p = fit_c[0], fit_c[1], fit_c[2], fit_c[3], yw_c, 2
    else:
        theta, cov, ssr, xw, yw, p = th_u, cov_u, ssr_u, xw_u, yw_u, 3
    a, b = float(theta[0]), float(theta[1])
    t_break = x_break = float("nan")
    if a > 0:
        # breakaway: where the drive torque first reaches the estimated load (dw/dt = 0)
        t_break = _crossing(tf, drive, b / a, moving)
        if not math.isfinite(t_break):
            t_break = float(tf[0])
        x_break = float(np.interp(t_break, tf, xf))
    return CoreFit(
        a > 0, a, b, cov[:2, :2], ssr, p, lr, t_break, x_break,
        xw if detail else None, yw if detail else None,
    )  # fmt: skip


def _joint_core_c(
    r: Readings,
    xs: Stream,
    clutch: ClutchCurve,
    eta: float,
    ratio: float,
    t_ref: float,
    t_start: float,
    sigma_x: float,
    detail: bool,
) -> CoreFit:
    """:func:`_joint_core_py` in C (amtlog/_jointfit.c)."""
    assert _jointfit is not None
    c1, c2, c3 = clutch.coefficients
    got = _jointfit.fit(
        *_f64(r.t_edge_s, r.window_s, r.speed_rad_s, r.latency_s, xs.t, xs.v),
        float(xs.period_s), float(c1), float(c2), float(c3), float(clutch.engage_mm),
        float(eta * ratio), float(t_ref), float(t_start), float(sigma_x), FINE_DT_S,
        BREAKAWAY_LR_LIMIT, detail,
    )  # fmt: skip
    ok, a, b, c00, c01, c11, ssr, p, lr, t_break, x_break, xw_b, yw_b = got
    n = r.speed_rad_s.size
    xw = None if xw_b is None else np.frombuffer(xw_b, dtype=np.float64).reshape(n, p)
    yw = None if yw_b is None else np.frombuffer(yw_b, dtype=np.float64)
    cov = np.array([[c00, c01], [c01, c11]])
    return CoreFit(ok, a, b, cov, ssr, p, lr, t_break, x_break, xw, yw)


# the C fit when it was built (pip builds it on install), else numpy's
joint_core = _joint_core_py if _jointfit is None else _joint_core_c


def _joint(
    rec: Recording,
    st: Startup,
    readings: Readings,
    clutch: ClutchCurve,
    eta: float,
    ratio: float,
    detail: bool = True,
    core: Any = None,
    load_model: str = "auto",
    bad_r: int = 0,
) -> JointResult | str:
    """The joint fit, or a status string saying why there is none.  ``readings`` are the
    start-up's (from gear-in on); those up to shortly before lock-up are used.  ``core``
    chooses the implementation of the constant-load fit (default :data:`joint_core`);
    ``load_model`` is one of :data:`amtlog.config.LOAD_MODELS` (docs/method.md); ``bad_r``
    the glitch readings already left out of ``readings``."""
    assert st.t_half_engagement_s is not None and st.t_lockup_s is not None
    r = readings.upto(st.t_lockup_s - LOCK_MARGIN_S)
    n = r.speed_rad_s.size
    if n < MIN_OBSERVATIONS:
        return STATUS_TOO_FEW
    xs, bad_x = _drop_glitch_positions(rec.streams[units.CLUTCH_POSITION])
    t_ref = st.t_half_engagement_s
    sigma_x = position_noise_mm(xs, t_ref - 1.0, st.t_lockup_s)
    gain = eta * ratio
    t_mid = r.t_mid_s
    drive_obs = gain * clutch.torque_nm(np.interp(t_mid, xs.t, xs.v))

    def make(lag: float) -> lm.Problem:
        return lm.Problem(
            r.t_edge_s, r.window_s, r.speed_rad_s, r.latency_s, xs, clutch, gain,
            t_ref, st.t_start_s, sigma_x, lag,
        )  # fmt: skip

    chosen: lm.Candidate | None = None
    others: list[lm.Candidate] = []
    diag: diagnostics.ResidualDiagnostics | None = None  # the chosen fit's, once computed
    if load_model == "viscous":
        pb = make(0.0)
        f = lm.by_constraint_test(pb.fit(True, False), pb.fit(True, True))
        if f is not None:
            chosen = lm.Candidate("viscous" if f.constrained else "viscous, static friction", f)
    else:
        fit: CoreFit = (core or joint_core)(
            r, xs, clutch, eta, ratio, t_ref, st.t_start_s, sigma_x, True
        )
        model = _as_model(fit) if fit.ok else None
        if model is not None:
            chosen = lm.Candidate("constant" if fit.p == 2 else "static friction", model)
        if chosen is not None:
            diag = _diagnose(chosen.fit.residuals, t_mid, drive_obs, chosen.fit.p)
        departs = chosen is None or not chosen.fit.constrained or _not_white(diag)
        if load_model == "auto" and departs:
            cands = lm.candidates(make)
            if cands:
                chosen, others = lm.choose(cands)
                diag = None
    if chosen is None or not chosen.fit.theta[0] > 0:
        return "fit_failed"
    if diag is None:
        diag = _diagnose(chosen.fit.residuals, t_mid, drive_obs, chosen.fit.p + chosen.extra)
    return _joint_result(st, r, chosen, others, diag, bad_r + bad_x, detail)


GLITCH_FLOOR_RAD_S = 0.2  # a reading this far from its neighbours' median at least
GLITCH_REL = 0.05  # ... plus this share of it
GLITCH_FLOOR_MM = 0.3  # a position sample this far from its neighbours' median at least
GLITCH_SHARE_LIMIT = 0.02  # more glitches than this share of the readings: a sensor fault
# the verdict's tests (docs/method.md, "Model mismatch"): each is set so that clean recordings
# raise it in well under 1 % of start-ups (benchmarks/mismatch.py), the noise model being only
# nearly right
P_WHITE = 1e-4  # Ljung-Box: residuals below this p-value are not white
P_INPUT = 1e-6  # residuals correlated with the drive torque's rate beyond this p-value
P_OSCILLATION = 1e-4  # a periodogram peak beyond this false-alarm probability
AMBIGUOUS_BIC = 10.0  # models closer than this in BIC cannot be told apart (Kass-Raftery)
LAG_CREDIBLE_S = 0.06  # a clutch lag beyond this is a symptom rather than a clock offset


MAX_TOOTH_PERIOD_S = 2.0  # a reading over a longer tooth period is no reading (TCUs time out)


def _drop_glitch_readings(r: Readings) -> tuple[Readings, int]:
    """The readings without glitch samples (each wheel judged on its own readings), nor
    readings of an absurd tooth period (a speed of 5e-324 rpm reads as 1e322 s: fuzzing)."""
    bad = ~(np.isfinite(r.window_s) & (r.window_s <= MAX_TOOTH_PERIOD_S))
    code = r.table[5]
    for c in np.unique(code):
        sel = np.nonzero((code == c) & ~bad)[0]
        bad[sel] = glitches(r.speed_rad_s[sel], GLITCH_FLOOR_RAD_S, GLITCH_REL)
    k = int(bad.sum())
    return (Readings(r.table[:, ~bad]), k) if k else (r, 0)


def _drop_glitch_positions(xs: Stream) -> tuple[Stream, int]:
    """The clutch position stream without glitch samples."""
    bad = glitches(xs.v, GLITCH_FLOOR_MM)
    k = int(bad.sum())
    return (Stream(xs.t[~bad], xs.v[~bad], xs.period_s), k) if k else (xs, 0)


OSCILLATION_BAND_HZ = (1.5, 15.0)  # first modes of belt drive lines are 2-8 Hz


def _diagnose(
    e: NDArray[np.float64], t: NDArray[np.float64], u: NDArray[np.float64], p: int
) -> diagnostics.ResidualDiagnostics:
    """The residual diagnostics of docs/method.md; the input is the drive torque's rate, so
    that a lead or lag shows (a residual trend correlates with the torque's level too)."""
    lo, hi = OSCILLATION_BAND_HZ
    return diagnostics.diagnose(e, t, np.gradient(u, t), p, f_min_hz=lo, f_max_hz=hi)


def _not_white(d: diagnostics.ResidualDiagnostics | None) -> bool:
    """Do the residuals show a departure from the model?  Then, with ``auto``, the other load
    models are tried (a refused breakaway constraint counts as one too)."""
    if d is None:
        return False
    # a negative lag-1 autocorrelation is the tone wheel's own: an edge placed late ends one
    # reading's window late and starts the next's late (docs/method.md); it is not a departure
    return bool(
        (d.ljung_box_p < P_WHITE and d.lag1_autocorr > 0)
        or d.input_xcorr_p < P_INPUT
        or d.oscillation_p < P_OSCILLATION
    )


def _sd(fit: lm.ModelFit, hac: NDArray[np.float64], grad: NDArray[np.float64]) -> float:
    """Standard deviation of a quantity with gradient ``grad``: the larger of the scaled
    least-squares one and the Newey-West one ``hac`` (residuals correlated in time widen it)."""
    s2 = max(1.0, fit.ssr / max(fit.residuals.size - fit.p, 1))
    var_ls = float(grad @ fit.cov @ grad) * s2
    return math.sqrt(max(var_ls, float(grad @ hac @ grad)))


def _joint_result(
    st: Startup,
    r: Readings,
    chosen: lm.Candidate,
    others: list[lm.Candidate],
    diag: diagnostics.ResidualDiagnostics,
    rejected: int,
    detail: bool,
) -> JointResult:
    """Estimates, intervals and the model-mismatch verdict of the chosen load model."""
    fit = chosen.fit
    n = fit.residuals.size
    dof = max(diag.effective_observations - fit.p - chosen.extra, 1.0)
    tq = t975(dof)
    grads = fit.gradients()
    j, load = fit.inertia_kgm2, fit.load_torque_nm
    hac = diagnostics.newey_west_cov(fit.design, fit.residuals).cov_hac
    sd_j = _sd(fit, hac, grads["inertia"])
    sd_l = _sd(fit, hac, grads["load"])
    lag_ci = chosen.lag_ci95_s
    if lag_ci is not None:  # the lag's own uncertainty, carried to J and T_L by its effect
        sd_j = math.hypot(sd_j, _lag_effect(chosen, others, "inertia"))
        sd_l = math.hypot(sd_l, _lag_effect(chosen, others, "load"))
    ci_j = (j - tq * sd_j, j + tq * sd_j)
    ci_l = (load - tq * sd_l, load + tq * sd_l)
    warnings: list[str] = []
    causes = _causes(chosen, diag)
    if rejected:
        warnings.append(
            f"start-up {st.index}: {rejected} glitch sample{'s' if rejected > 1 else ''} "
            "(a value far from its neighbours) left out of the fit"
        )
        if rejected > GLITCH_SHARE_LIMIT * n:
            causes.append(f"sensor faults: {rejected} glitch samples in {n} readings")
    # models that are no special case of the chosen one (nor it of them), that the data cannot
    # tell from it, and that give other numbers: the interval takes them in
    for o in others:
        if o.nested(chosen) or lm.bic_gap(chosen, o) >= AMBIGUOUS_BIC:
            continue
        oj, ol = o.fit.inertia_kgm2, o.fit.load_torque_nm
        if not (ci_j[0] <= oj <= ci_j[1] and ci_l[0] <= ol <= ci_l[1]):
            causes.append(
                f"a {o.name} load fits about as well and gives J {oj:.4g} kg*m^2, "
                f"T_L {ol:.4g} N*m (the interval takes it in)"
            )
            ci_j = (min(ci_j[0], oj), max(ci_j[1], oj))
            ci_l = (min(ci_l[0], ol), max(ci_l[1], ol))
    if causes:
        warnings.append(f"model mismatch: start-up {st.index}: " + "; ".join(causes))
    if lag_ci is not None:
        warnings.append(
            f"start-up {st.index}: the clutch-position clock lags the speeds by "
            f"{1e3 * fit.lag_s:.0f} ms [{1e3 * lag_ci[0]:.0f}, {1e3 * lag_ci[1]:.0f}]; "
            "estimated and corrected (clutch_lag_s)"
        )
    visc = visc_ci = None
    if fit.viscous:
        visc = fit.viscous_nms_rad
        sd_v = _sd(fit, hac, grads["viscous"])
        visc_ci = (visc - tq * sd_v, visc + tq * sd_v)
    hist = None
    if detail:
        hist = _joint_history(fit.design, fit.residuals + fit.design @ _fitted(fit), r)
    return JointResult(
        constrained=fit.constrained,
        warnings=tuple(warnings),
        load_torque_nm=load,
        load_torque_ci95_nm=ci_l,
        inertia_kgm2=j,
        inertia_ci95_kgm2=ci_j,
        t_breakaway_s=fit.t_breakaway_s,
        clutch_position_breakaway_mm=fit.clutch_position_breakaway_mm,
        observations=n,
        history=hist,
        load_model="viscous" if fit.viscous else "constant",
        viscous_nms_rad=visc,
        viscous_ci95_nms_rad=visc_ci,
        clutch_lag_s=fit.lag_s if lag_ci is not None else None,
        clutch_lag_ci95_s=lag_ci,
        residuals=diag,
        model_mismatch=bool(causes),
        rejected_samples=rejected,
    )


def _fitted(fit: lm.ModelFit) -> NDArray[np.float64]:
    """The fitted parameters in the order of the fit's design columns."""
    th = fit.theta
    if fit.constrained:
        return np.array([th[0], th[1], th[3]]) if fit.viscous else th[:2].copy()
    return th.copy() if fit.viscous else th[:3].copy()


def _lag_effect(chosen: lm.Candidate, others: list[lm.Candidate], what: str) -> float:
    """The standard deviation a lag uncertain within its interval adds to a quantity: half the
    quantity's change across the interval, over 1.96 (from the profile's fits at its ends)."""
    assert chosen.lag_ci95_s is not None
    lo, hi = chosen.lag_ci95_s
    f = chosen.fit
    span = hi - lo
    if not span > 0:
        return 0.0
    # the quantity's slope in the lag, from the same load model's fit without a lag
    base = {"clutch lag": "constant", "viscous, clutch lag": "viscous"}.get(chosen.name)
    ref = next((o.fit for o in others if o.name == base), None)
    if ref is None or f.lag_s == 0.0:
        return 0.0
    if what == "inertia":
        slope = (f.inertia_kgm2 - ref.inertia_kgm2) / f.lag_s
    else:
        slope = (f.load_torque_nm - ref.load_torque_nm) / f.lag_s
    return abs(slope) * 0.5 * span / 1.96


def _causes(chosen: lm.Candidate, d: diagnostics.ResidualDiagnostics) -> list[str]:
    """What the chosen model leaves unexplained, each with its likely cause (docs/method.md,
    "Model mismatch")."""
    out: list[str] = []
    fit = chosen.fit
    if d.oscillation_p < P_OSCILLATION and d.oscillation_hz is not None:
        out.append(
            f"the residuals oscillate at {d.oscillation_hz:.1f} Hz (a compliant belt or "
            "shaft: a two-mass drive line)"
        )
    if not fit.constrained:
        out.append(
            "the drive torque at breakaway is above the running load (static or Stribeck "
            "friction): J and T_L rest on the slip alone, where a load that falls with speed "
            "cannot be told from inertia"
        )
    if chosen.lag_ci95_s is not None and abs(fit.lag_s) > LAG_CREDIBLE_S:
        out.append(
            f"only a clutch clock lag of {1e3 * fit.lag_s:.0f} ms would fit the breakaway "
            "(static or Stribeck friction is as likely)"
        )
    if d.ljung_box_p < P_WHITE and d.lag1_autocorr > 0:
        out.append(
            f"the residuals are not white (Ljung-Box p {d.ljung_box_p:.1g}, lag-1 "
            f"autocorrelation {d.lag1_autocorr:.2f}): the load or drive line departs from "
            f"the {chosen.name} model"
        )
    if d.input_xcorr_p < P_INPUT and chosen.lag_ci95_s is None:
        out.append(
            "the residuals follow the drive torque (a clock offset between the "
            "clutch-position and speed topics, or a clutch curve that is off)"
        )
    return out


def _as_model(fit: CoreFit) -> lm.ModelFit | None:
    """The constant-load core fit as a :class:`amtlog.loadmodel.ModelFit`."""
    assert fit.xw is not None and fit.yw is not None
    th = np.zeros(4)
    th[0], th[1] = fit.a, fit.b
    e = fit.yw - fit.xw[:, :2] @ th[:2]
    if fit.p == 3:  # the intercept of the free fit: least squares given a and b is its own
        col = fit.xw[:, 2]
        th[2] = float(col @ e) / float(col @ col)
        e = e - th[2] * col
    try:
        cov = np.asarray(np.linalg.inv(fit.xw.T @ fit.xw), dtype=np.float64)
    except np.linalg.LinAlgError:  # absurd values make the C fit's design singular (fuzzing)
        return None
    return lm.ModelFit(
        False, fit.p == 2, 0.0, th, cov, float(e @ e), e, fit.xw,
        fit.t_breakaway_s, fit.clutch_position_breakaway_mm,
    )  # fmt: skip


def _joint_history(xw: NDArray[np.float64], yw: NDArray[np.float64], r: Readings) -> pl.DataFrame:
    """The recursive form: estimate and 95% interval after each observation.

    ``xw``, ``yw`` are the whitened observations (unit variance, independent); whitening by a
    lower-triangular factor keeps them causal, so RLS over them after m observations is the
    generalised least squares of the first m.
    """
    n, p = xw.shape
    h = wls_history(xw, yw, JOINT_N_INIT)
    a, b = h.theta[:, 0], h.theta[:, 1]
    dof = np.arange(1, n + 1) - float(p)
    with np.errstate(invalid="ignore", divide="ignore"):
        s2 = np.maximum(1.0, h.ssr / dof)
        tq = np.where(dof > 0, t975_array(np.maximum(dof, 1.0)), np.nan)
        sd_j = np.sqrt(h.cov[:, 0, 0] * s2) / a**2
        var_l = (
            (b / a**2) ** 2 * h.cov[:, 0, 0]
            - 2 * (b / a**2) / a * h.cov[:, 0, 1]
            + h.cov[:, 1, 1] / a**2
        ) * s2
        j = 1.0 / a
        load = b / a
        sd_l = np.sqrt(var_l)
        prev = np.concatenate([[np.nan], j[:-1]])
        accuracy = np.abs(j - prev) / np.abs(prev)
    return pl.DataFrame(
        {
            "observation": np.arange(1, n + 1),
            "t_s": r.t_sample_s,
            "source": pl.Series("source", r.source.tolist(), dtype=pl.Utf8),
            "speed_rad_s": r.speed_rad_s,
            "window_s": r.window_s,
            "inertia_rls_kgm2": j,
            "inertia_lo_kgm2": j - tq * sd_j,
            "inertia_hi_kgm2": j + tq * sd_j,
            "load_torque_rls_nm": load,
            "load_torque_lo_nm": load - tq * sd_l,
            "load_torque_hi_nm": load + tq * sd_l,
            "estimation_accuracy": accuracy,
        }
    )


def max_belt_accel(r: Readings, bed: Bed) -> float | None:
    """Peak belt acceleration (m/s^2) over the start-up, from its speed readings (0.2 s
    slope); ``r`` from gear-in to the start-up's end."""
    if bed.conveyor is None:
        return None
    if r.speed_rad_s.size < 3:
        return None
    tm = r.t_mid_s  # in time order
    # within the readings' own sample times: a reading of an absurdly low speed has an absurdly
    # long tooth period, and its middle lies far before the recording (fuzzing found 1e322 s)
    lo, hi = float(r.t_sample_s.min()) - 1.0, float(r.t_sample_s.max())
    g = np.arange(max(float(tm[0]), lo), min(float(tm[-1]), hi), 0.01)
    if g.size < 21:
        return None
    w = np.interp(g, tm, r.speed_rad_s)
    acc = (w[20:] - w[:-20]) / (g[20:] - g[:-20])
    return float(np.max(bed.conveyor.belt_speed_m_s(acc)))


# --- per recording ----------------------------------------------------------------------------


def estimate_startup(
    rec: Recording,
    st: Startup,
    bed: Bed,
    method: str = "joint",
    detail: bool = True,
) -> StartupEstimate:
    """One start-up's estimates; its recursive history as well with ``detail``.  The joint
    estimator's load model is the bed's (:attr:`Bed.load_model`, docs/method.md)."""
    clutch = bed.clutch
    base: dict[str, Any] = {
        "index": st.index,
        "gear": st.gear,
        "method": method,
        "t_start_s": st.t_start_s,
        "t_half_engagement_s": st.t_half_engagement_s,
        "t_lockup_s": st.t_lockup_s,
    }
    warnings = list(st.warnings)
    if st.gear not in bed.ratios or st.gear not in bed.efficiency:
        warnings.append(
            f"gear {st.gear}: the bed file has no ratio/efficiency for it; not estimated"
        )
        return StartupEstimate(status=STATUS_UNKNOWN_GEAR, warnings=tuple(warnings), **base)
    if st.status != STATUS_OK:
        return StartupEstimate(status=st.status, warnings=tuple(warnings), **base)
    assert st.t_half_engagement_s is not None and st.t_lockup_s is not None
    ratio, eta = bed.ratios[st.gear], bed.efficiency[st.gear]
    paper = paper_estimate(rec, st, clutch, eta, ratio, detail=detail)
    x_half = float(
        np.interp(
            st.t_half_engagement_s,
            rec.streams[units.CLUTCH_POSITION].t,
            rec.streams[units.CLUTCH_POSITION].v,
        )
    )
    readings, bad_r = _drop_glitch_readings(
        output_speed_readings(rec, bed, ratio, st.t_start_s, st.t_end_s)
    )
    common: dict[str, Any] = {
        **base,
        "clutch_position_half_mm": x_half,
        "clutch_torque_half_nm": float(clutch.torque_nm(x_half)),
        "load_torque_half_engagement_nm": paper.load_torque_nm,
        "inertia_paper_rls_kgm2": paper.inertia_kgm2,
        "observations_paper": paper.observations,
        "start_time_s": st.t_lockup_s - st.t_start_s,
        "max_belt_accel_m_s2": max_belt_accel(readings, bed),
    }
    if paper.inertia_kgm2 is None:
        warnings.append(f"start-up {st.index}: fewer than {PAPER_N_INIT} output-speed updates")
    paper_hist = None if paper.history is None else _tagged(paper.history, "method", "paper")
    if method == "paper":
        status = STATUS_OK if paper.inertia_kgm2 is not None else STATUS_TOO_FEW
        return StartupEstimate(
            status=status,
            load_torque_nm=paper.load_torque_nm,
            inertia_kgm2=paper.inertia_kgm2,
            observations=paper.observations,
            warnings=tuple(warnings),
            history=paper_hist,
            **common,
        )
    joint = _joint(
        rec, st, readings, clutch, eta, ratio, detail, load_model=bed.load_model, bad_r=bad_r
    )
    if isinstance(joint, str):
        warnings.append(f"start-up {st.index}: joint estimate not possible ({joint})")
        return StartupEstimate(status=joint, warnings=tuple(warnings), history=paper_hist, **common)
    warnings.extend(joint.warnings)
    hist = paper_hist
    if joint.history is not None:
        hist = _tagged(joint.history, "method", "joint")
        if paper_hist is not None:
            hist = pl.concat([hist, paper_hist], how="diagonal_relaxed")
    disagree = _wheels_disagree(readings, st)
    if disagree:
        warnings.append(f"model mismatch: start-up {st.index}: {disagree}")
        joint = replace(joint, model_mismatch=True)
    implausible = _implausible(joint, rec, st, bed, ratio, eta)
    if implausible:
        warnings.append(f"start-up {st.index}: implausible estimate: {implausible}")
    return StartupEstimate(
        status=STATUS_IMPLAUSIBLE if implausible else STATUS_OK,
        load_model=joint.load_model,
        viscous_nms_rad=joint.viscous_nms_rad,
        viscous_ci95_nms_rad=joint.viscous_ci95_nms_rad,
        clutch_lag_s=joint.clutch_lag_s,
        clutch_lag_ci95_s=joint.clutch_lag_ci95_s,
        model_mismatch=joint.model_mismatch,
        rejected_samples=joint.rejected_samples,
        **_residual_fields(joint.residuals),
        t_breakaway_s=joint.t_breakaway_s,
        clutch_position_breakaway_mm=joint.clutch_position_breakaway_mm,
        load_torque_nm=joint.load_torque_nm,
        load_torque_ci95_nm=joint.load_torque_ci95_nm,
        inertia_kgm2=joint.inertia_kgm2,
        inertia_ci95_kgm2=joint.inertia_ci95_kgm2,
        observations=joint.observations,
        breakaway_constrained=joint.constrained,
        warnings=tuple(warnings),
        history=hist,
        **common,
    )


WHEEL_AGREEMENT = 0.01  # locked in gear, the two tone wheels must agree within 1 %
LOCKED_AFTER_S = 0.3  # readings this long after lock-up on are of locked shafts


def _wheels_disagree(r: Readings, st: Startup) -> str:
    """After lock-up, in gear, the input wheel's readings divided by i_g must match the output
    wheel's: a wheel with the wrong tooth count or scale, or a wrong ratio, shows here ("" when
    they agree or there are too few readings to tell)."""
    assert st.t_lockup_s is not None
    t0, t1 = st.t_lockup_s + LOCKED_AFTER_S, st.t_end_s - 0.1
    sel = (r.t_sample_s >= t0) & (r.t_sample_s <= t1)
    code = r.table[5][sel]
    v = r.speed_rad_s[sel]
    out, inp = v[code == 0], v[code == 1]
    if out.size < 5 or inp.size < 5:
        return ""
    rel = float(np.median(inp) / np.median(out) - 1.0)
    if abs(rel) <= WHEEL_AGREEMENT:
        return ""
    return (
        f"locked in gear, the input tone wheel reads {100 * rel:+.1f} % against the output's "
        "(a tooth count, a sensor scale or the gear ratio is off); the fit mixes the two"
    )


def _residual_fields(d: diagnostics.ResidualDiagnostics | None) -> dict[str, Any]:
    """The flat result fields of the residual diagnostics."""
    if d is None:
        return {}
    return {
        "observations_effective": d.effective_observations,
        "residual_chi2_per_dof": d.chi2_per_dof,
        "residual_lag1_autocorr": d.lag1_autocorr,
        "residual_ljung_box_p": d.ljung_box_p,
        "residual_input_xcorr": d.input_xcorr,
        "residual_input_xcorr_p": d.input_xcorr_p,
        "residual_oscillation_hz": d.oscillation_hz,
        "residual_oscillation_p": d.oscillation_p,
    }


def _implausible(
    j: JointResult, rec: Recording, st: Startup, bed: Bed, ratio: float, eta: float
) -> str:
    """Why a joint result cannot be physically right ("" when it can): the checks of
    docs/method.md, "Plausibility"."""
    vals = (j.inertia_kgm2, j.load_torque_nm, *j.inertia_ci95_kgm2, *j.load_torque_ci95_nm)
    if not all(math.isfinite(v) for v in vals):
        return "not finite"
    lo, hi = INERTIA_RANGE_KGM2
    if not lo <= j.inertia_kgm2 <= hi:
        return f"inertia {j.inertia_kgm2:.4g} kg*m^2 outside [{lo:g}, {hi:g}]"
    if bed.input_inertia_kgm2 is not None and j.inertia_ci95_kgm2[1] < (
        bed.input_inertia_kgm2 * ratio**2
    ):
        return (
            f"inertia {j.inertia_kgm2:.4g} kg*m^2 below the transmission's own "
            f"(input_inertia_kgm2 * i^2 = {bed.input_inertia_kgm2 * ratio**2:.4g})"
        )
    assert st.t_lockup_s is not None
    xs = rec.streams[units.CLUTCH_POSITION].between(st.t_start_s, st.t_lockup_s)
    peak = eta * ratio * float(np.max(bed.clutch.torque_nm(xs.v), initial=0.0))
    if not -0.05 * peak <= j.load_torque_nm <= 1.05 * peak:
        return (
            f"load torque {j.load_torque_nm:.4g} N*m outside what the drive reached "
            f"(0 to {peak:.4g} N*m)"
        )
    for name in (units.OUTPUT_SPEED, units.INPUT_SPEED):
        s = rec.streams.get(name)
        if s is not None:
            top = float(np.max(np.abs(s.between(st.t_start_s, st.t_lockup_s).v), initial=0.0))
            if top > MAX_SHAFT_SPEED_RPM and j.rejected_samples == 0:
                return f"{name} reaches {top:.4g} rpm (above {MAX_SHAFT_SPEED_RPM:g})"
    if not (
        j.inertia_ci95_kgm2[0] <= j.inertia_kgm2 <= j.inertia_ci95_kgm2[1]
        and j.load_torque_ci95_nm[0] <= j.load_torque_nm <= j.load_torque_ci95_nm[1]
    ):
        return "the interval does not contain the estimate"
    return ""


TRACE_COLUMNS = {
    units.MOTOR_SPEED: "motor_speed_rpm",
    units.INPUT_SPEED: "input_speed_rpm",
    units.OUTPUT_SPEED: "output_speed_rpm",
    units.CLUTCH_POSITION: "clutch_position_mm",
    units.GEAR: "gear",
}


def startup_trace(rec: Recording, st: Startup) -> pl.DataFrame:
    """The aligned signals around a start-up (the data of the paper's Figs. 5 and 9): from
    0.5 s before gear-in to 2 s after lock-up (or to the end of the start-up), within the
    start-up's window (which begins 1 s before :attr:`Startup.t_from_s`)."""
    t = rec.frame[units.TIME].to_numpy()
    i0 = int(np.searchsorted(t, st.t_start_s - 0.5, side="left"))
    i1 = int(np.searchsorted(t, st.t_end_s, side="right"))
    f = rec.frame.slice(i0, max(i1 - i0, 0))
    # Series by Series: eager, no query per start-up
    cols = [f[units.TIME].alias("t_s")] + [
        f[k].alias(v) for k, v in TRACE_COLUMNS.items() if k in f.columns
    ]
    return pl.DataFrame(cols)


def _tagged(df: pl.DataFrame, name: str, value: str) -> pl.DataFrame:
    """``df`` with a constant string column (eager: ``with_columns`` runs a query)."""
    return df.hstack([pl.Series(name, [value] * df.height, dtype=pl.Utf8)])


def estimate_window(
    w: StartupWindow,
    bed: Bed,
    method: str = "joint",
    detail: bool = True,
) -> StartupEstimate:
    """One start-up from its own window of the recording (:mod:`amtlog.windows`)."""
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    if bed.load_model not in LOAD_MODELS:
        raise ValueError(f"load_model must be one of {LOAD_MODELS}, got {bed.load_model!r}")
    est = estimate_startup(w.recording, w.startup, bed, method, detail)
    return replace(est, trace=startup_trace(w.recording, w.startup)) if detail else est


LAG_AGREEMENT_Z = 3.0  # start-ups' clutch lags further apart than this (in sigmas) disagree


def _lags_agree(ests: list[StartupEstimate]) -> list[StartupEstimate]:
    """A clock offset between topics is the recording's, not a start-up's: every start-up of the
    recording must show it alike.  A start-up whose clutch lag stands alone (the others fit
    without one) or disagrees with the others' is flagged: the lag model then stood in for
    something else (static or Stribeck friction, a poorly excited start-up)."""
    ok = [e for e in ests if e.status == STATUS_OK and e.load_model is not None]
    lagged = [e for e in ok if e.clutch_lag_s is not None and e.clutch_lag_ci95_s is not None]
    if len(ok) < 2 or not lagged:
        return ests
    plain = [e for e in ok if e.clutch_lag_s is None and not e.model_mismatch]
    sd = {
        e.index: max((e.clutch_lag_ci95_s[1] - e.clutch_lag_ci95_s[0]) / 3.92, 1e-3)
        for e in lagged
        if e.clutch_lag_ci95_s is not None
    }
    w = {k: 1.0 / v**2 for k, v in sd.items()}
    lag_idx = set(sd)
    mean = sum(w[e.index] * (e.clutch_lag_s or 0.0) for e in lagged) / sum(w.values())
    out = []
    for e in ests:
        why = ""
        if e.index in lag_idx and len(plain) >= len(lagged):
            why = (
                f"only {len(lagged)} of {len(ok)} start-ups need a clutch lag; a clock offset "
                "between the topics would show in all of them"
            )
        elif e.index in lag_idx and len(lagged) > 1:
            z = ((e.clutch_lag_s or 0.0) - mean) / sd[e.index]
            if abs(z) > LAG_AGREEMENT_Z:
                why = (
                    f"its clutch lag {1e3 * (e.clutch_lag_s or 0.0):.0f} ms disagrees with the "
                    f"recording's ({1e3 * mean:.0f} ms, z = {z:+.1f})"
                )
        if why:
            e = replace(
                e,
                model_mismatch=True,
                warnings=(*e.warnings, f"model mismatch: start-up {e.index}: {why}"),
            )
        out.append(e)
    return out


def recording_estimate(
    path: str,
    method: str,
    starts: list[Startup],
    ests: list[StartupEstimate],
    warnings: list[str],
) -> RecordingEstimate:
    """The recording's result, with a warning when it has no (complete) start-up; start-ups
    whose clutch lags the recording contradicts are flagged (:func:`_lags_agree`)."""
    ests = _lags_agree(ests)
    out = list(warnings)
    if not starts:
        out.append(f"{path}: no start-up found (no gear was ever engaged)")
    elif all(s.status != STATUS_OK for s in starts):
        out.append(
            f"{path}: no complete start-up (statuses: {', '.join(s.status for s in starts)})"
        )
    return RecordingEstimate(path, method, tuple(ests), tuple(out))


def estimate_recording(
    rec: Recording,
    bed: Bed,
    method: str = "joint",
    detail: bool = True,
) -> RecordingEstimate:
    """Every start-up of ``rec`` (in memory): segmentation, then the chosen estimator (and the
    paper's), each start-up in its own window.

    ``detail`` adds what only the result files carry: each start-up's recursive history
    (observations.parquet) and its signal trace (traces.parquet).  The estimates themselves
    are the same without it.
    """
    starts = find_startups(rec, bed)
    ests = [
        estimate_window(StartupWindow(s, window_of(rec, s)), bed, method, detail) for s in starts
    ]
    return recording_estimate(rec.path, method, starts, ests, list(rec.warnings))
