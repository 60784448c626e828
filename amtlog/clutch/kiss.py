"""The kiss point from a neutral-gear test with the clutch closing slowly (the paper's Figure 3),
corrected for the tone wheel's lag and the shaft's drag: one test (:func:`find_kiss_point`) or
every test in a recording (:func:`find_kiss_tests`).
"""

from __future__ import annotations

import math
from collections.abc import Container, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from amtlog import units
from amtlog.clutch.curve import _lstsq
from amtlog.clutch.wear import WearTrend, fit_wear_trend
from amtlog.config import ClutchCurve
from amtlog.errors import FitError, MissingChannel
from amtlog.numerics import FloatArray, levenberg_marquardt, t975
from amtlog.recording import Recording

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


HALF_SPAN_S = 0.5  # the clutch's rate at a grid time: over this long either side
SPEED_AFTER_S = 0.5  # a test's input_speed readings reach this long past its end


def ramp_ok(
    grid: FloatArray,
    position: tuple[FloatArray, FloatArray],
    gear: tuple[FloatArray, FloatArray],
) -> NDArray[np.bool_]:
    """At each ``grid`` time: the gear is in neutral and the clutch closes slowly (its rate
    over ``HALF_SPAN_S`` either side within [MIN_RAMP_MM_S, MAX_RAMP_MM_S]).

    ``position`` and ``gear`` are (times, values) of the native streams: the whole streams,
    or a stretch of them holding the sample at or before each ``grid - HALF_SPAN_S`` and
    ``grid`` and the one after each ``grid + HALF_SPAN_S`` (read in blocks).
    """
    tp, xp = position
    tg, gv = gear
    half = HALF_SPAN_S
    rate = (np.interp(grid + half, tp, xp) - np.interp(grid - half, tp, xp)) / (2 * half)
    gi = np.searchsorted(tg, grid, side="right") - 1
    g = np.where(gi >= 0, gv[np.clip(gi, 0, None)], np.nan) if tg.size else np.full(grid.size, 0.0)
    return np.asarray((g == 0) & (rate >= MIN_RAMP_MM_S) & (rate <= MAX_RAMP_MM_S))


def is_kiss_test(t_first_s: float, t_last_s: float) -> bool:
    """A run of :func:`ramp_ok` grid times from ``t_first_s`` to ``t_last_s`` is long enough."""
    return t_last_s - t_first_s >= MIN_RAMP_S


def kiss_test_windows(
    position: tuple[FloatArray, FloatArray],
    gear: tuple[FloatArray, FloatArray],
    step_s: float = 0.05,
) -> list[tuple[float, float]]:
    """(start, end) times (s) where the gear is in neutral and the clutch closes slowly.

    ``position`` and ``gear`` are (times, values) of the native streams.
    """
    tp, _xp = position
    if tp.size < 2:
        return []
    grid = np.arange(float(tp[0]), float(tp[-1]), step_s)
    ok = ramp_ok(grid, position, gear)
    out: list[tuple[float, float]] = []
    i = 0
    while i < grid.size:
        if not ok[i]:
            i += 1
            continue
        j = i
        while j + 1 < grid.size and ok[j + 1]:
            j += 1
        if is_kiss_test(float(grid[i]), float(grid[j])):
            out.append((float(grid[i]), float(grid[j])))
        i = j + 1
    return out


@dataclass(frozen=True)
class KissWindow:
    """One kiss-point test's stretch, as :func:`kiss_test_windows` found it (s), and the
    native samples :func:`find_kiss_point` is given: clutch_position over the stretch,
    input_speed up to ``SPEED_AFTER_S`` past it."""

    t_from_s: float
    t_to_s: float
    position_t: FloatArray
    position_v: FloatArray
    speed_t: FloatArray
    speed_v: FloatArray


def kiss_window(
    position: tuple[FloatArray, FloatArray],
    speed: tuple[FloatArray, FloatArray],
    t_from_s: float,
    t_to_s: float,
) -> KissWindow:
    """The test's samples out of the streams (whole, or a stretch holding the window)."""
    tp, xp = position
    ts, vs = speed
    mp = (tp >= t_from_s) & (tp <= t_to_s)
    ms = (ts >= t_from_s) & (ts <= t_to_s + SPEED_AFTER_S)
    return KissWindow(t_from_s, t_to_s, tp[mp], xp[mp], ts[ms], vs[ms])


KISS_CHANNELS = (units.CLUTCH_POSITION, units.INPUT_SPEED, units.GEAR)


def require_kiss_channels(path: str, channels: Container[str]) -> None:
    """MissingChannel unless the recording has the channels a kiss-point test needs."""
    for name in KISS_CHANNELS:
        if name not in channels:
            raise MissingChannel(f"{path}: no {name} channel, needed for a kiss-point test")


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
    require_kiss_channels(rec.path, rec.streams)
    pos = (rec.streams[units.CLUTCH_POSITION].t, rec.streams[units.CLUTCH_POSITION].v)
    spd = (rec.streams[units.INPUT_SPEED].t, rec.streams[units.INPUT_SPEED].v)
    gear = rec.streams[units.GEAR]
    windows = [kiss_window(pos, spd, ta, tb) for ta, tb in kiss_test_windows(pos, (gear.t, gear.v))]
    return kiss_tests_in(
        rec.path,
        windows,
        curve,
        input_teeth,
        inertia_kgm2=inertia_kgm2,
        max_wear_offset_mm=max_wear_offset_mm,
        startup_times_s=startup_times_s,
    )


def kiss_tests_in(
    path: str,
    windows: Sequence[KissWindow],
    curve: ClutchCurve,
    input_teeth: int,
    *,
    inertia_kgm2: float | None = None,
    max_wear_offset_mm: float | None = None,
    startup_times_s: ArrayLike | None = None,
) -> KissTests:
    """:func:`find_kiss_tests` on the tests' windows of the recording ``path`` (found in the
    whole recording, or as it was read in blocks: :mod:`amtlog.clutch.blocks`)."""
    if not windows:
        raise FitError(
            f"{path}: no kiss-point test (gear 0 with the clutch closing at "
            f"{MIN_RAMP_MM_S}-{MAX_RAMP_MM_S} mm/s for {MIN_RAMP_S} s or more)"
        )
    warnings: list[str] = []
    tests: list[KissPoint] = []
    for w in windows:
        try:
            kp = find_kiss_point(
                w.position_t,
                w.position_v,
                w.speed_t,
                w.speed_v,
                input_teeth,
                curve=curve,
                inertia_kgm2=inertia_kgm2,
            )
        except FitError as exc:
            warnings.append(f"{path}: {exc.message}")
            continue
        except np.linalg.LinAlgError as exc:  # absurd samples (a 1e308 position) in the test
            warnings.append(
                f"{path}: the kiss-point fit of the test at {w.t_from_s:.2f} s failed ({exc})"
            )
            continue
        tests.append(kp)
        warnings.extend(kp.warnings)
    if not tests:
        raise FitError(f"{path}: no usable kiss-point test ({'; '.join(warnings)})")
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
    return KissTests(path, tuple(tests), before, trend, tuple(warnings))
