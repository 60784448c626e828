"""Tone-wheel readings as observations of the output-shaft speed, and the glitch samples left
out of them (docs/method.md, "The joint estimator" and "Glitches").

Pure numpy: :mod:`amtlog.estimate.kernels` chooses between the numpy reading of the speed
streams here and the C one, and between the numpy glitch test (:func:`amtlog.outliers.glitches`)
and the C one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import cast

import numpy as np
from numpy.typing import NDArray

from amtlog import units
from amtlog.config import Bed
from amtlog.recording import Recording, Stream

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


def output_speed_readings_numpy(
    rec: Recording, bed: Bed, ratio: float, t_lo: float, t_hi: float
) -> Readings:
    """Both tone wheels' readings in (t_lo, t_hi] as output-shaft speeds, in time order: the
    output wheel's, and the input wheel's divided by the gear ratio (in gear they turn together).

    The reference of the C version (:mod:`amtlog.estimate.kernels`)."""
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
    differences vanish although the positions are q/sqrt(12) off.
    """
    v = xs.between(t_lo, t_hi).v
    est2, floor2 = _noise_parts(v)
    return math.sqrt(max(est2, floor2))


def undithered_noise_mm(xs: Stream, t_lo: float, t_hi: float) -> float | None:
    """Where the position noise is too small to dither the quantiser (its variance below
    twice q^2/12), the error is a pattern of the ramp's steps against the quantum that holds
    over many samples, and its integral grows faster than a white error's would: the noise
    level (1 sigma, mm) a white error would need to match it (:func:`long_run_var`), when that
    is above :func:`position_noise_mm`'s.  None where the quantiser is dithered or the long-run
    variance is no larger.

    The joint fit keeps :func:`position_noise_mm` for its weights and tests, and takes its
    intervals from this noise level too (the clean Monte Carlo's inertia intervals covered
    70 % of the start-ups with position noise below 0.3 q without it, docs/method.md).
    """
    return position_noise_levels(xs, t_lo, t_hi)[1]


def position_noise_levels(xs: Stream, t_lo: float, t_hi: float) -> tuple[float, float | None]:
    """(:func:`position_noise_mm`, :func:`undithered_noise_mm`) from one pass over the samples,
    as the joint fit needs both."""
    v = xs.between(t_lo, t_hi).v
    est2, floor2 = _noise_parts(v)
    sigma = math.sqrt(max(est2, floor2))
    if not est2 < UNDITHERED * floor2:
        return sigma, None
    lrv = long_run_var(v, LRV_HALF_WIDTH, LRV_LAGS)
    return sigma, (math.sqrt(lrv) if lrv > max(est2, floor2) else None)


def _noise_parts(v: NDArray[np.float64]) -> tuple[float, float]:
    """(variance from trimmed second differences, q^2/12) of positions ``v`` (mm^2)."""
    if v.size < 10:
        return 0.0, 0.0
    d1 = v[1:] - v[:-1]
    steps = np.abs(d1[d1 != 0])
    floor2 = float(steps.min()) ** 2 / 12.0 if steps.size else 0.0
    d2 = (d1[1:] - d1[:-1]) ** 2  # np.diff(v, 2) ** 2
    for _ in range(2):
        rms2 = float(d2.sum()) / d2.size  # np.mean's sum, without its wrapper's cost
        if rms2 == 0.0:
            return 0.0, floor2
        d2 = d2[d2 <= 36.0 * rms2]
    return float(d2.sum()) / d2.size / 6.0, floor2


UNDITHERED = 2.0  # noise variance below this many q^2/12: the quantiser is not dithered
LRV_HALF_WIDTH = 25  # samples each side of the moving average the error is taken from
LRV_LAGS = 10  # Bartlett window of the long-run variance (samples)


def long_run_var(v: NDArray[np.float64], w: int, lags: int) -> float:
    """Long-run variance (mm^2) of the error of positions ``v``: the residuals from a centred
    moving average of 2w+1 samples (exact on a ramp), outliers (the actuator's fast strokes)
    zeroed, then the Bartlett-weighted sum of their autocovariances up to ``lags``.

    The integral of a correlated error grows as if it were white with this variance.  For
    white noise it is the variance, less what the moving average takes (about a fifth); for
    a ramp quantised without dither (its error uniform over a quantum q) it is above q^2/12:

    >>> rng = np.random.default_rng(1)
    >>> ramp = np.linspace(0.0, 5.0, 2000)
    >>> round(long_run_var(ramp + rng.normal(0, 0.01, 2000), 25, 10) / 0.01**2, 1)
    0.8
    >>> q = 0.01
    >>> round(long_run_var(np.round(np.linspace(0, 3, 300) / q) * q, 25, 10) / (q**2 / 12), 1)
    1.4
    """
    n = v.size
    if n < 4 * w:
        return 0.0
    sm = np.convolve(v, np.full(2 * w + 1, 1.0 / (2 * w + 1)), mode="valid")
    r = v[w : n - w] - sm
    for _ in range(2):
        rms2 = float(r @ r) / r.size
        if rms2 == 0.0:
            return 0.0
        r = np.where(r * r <= 36.0 * rms2, r, 0.0)
    r = r - r.mean()
    m = r.size
    lrv = float(r @ r) / m
    for j in range(1, lags + 1):
        lrv += 2.0 * (1.0 - j / (lags + 1)) * float(r[j:] @ r[:-j]) / m
    return float(max(lrv, 0.0))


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


GLITCH_FLOOR_RAD_S = 0.2  # a reading this far from its neighbours' median at least


GLITCH_REL = 0.05  # ... plus this share of it


GLITCH_FLOOR_MM = 0.3  # a position sample this far from its neighbours' median at least
GLITCH_SHARE_LIMIT = 0.02  # more glitches than this share of the readings: a sensor fault


MAX_TOOTH_PERIOD_S = 2.0  # a reading over a longer tooth period is no reading (TCUs time out)


def _glitches(v: NDArray[np.float64], floor: float, rel_floor: float = 0.0) -> NDArray[np.bool_]:
    """:func:`amtlog.outliers.glitches` through the kernel (in C where it was built)."""
    from amtlog.estimate import kernels  # which imports this module

    return kernels.KERNEL.glitches(v, floor, rel_floor)


def drop_glitch_readings(r: Readings) -> tuple[Readings, int]:
    """The readings without glitch samples (each wheel judged on its own readings), nor
    readings of an absurd tooth period (a speed of 5e-324 rpm reads as 1e322 s: fuzzing)."""
    bad = ~(np.isfinite(r.window_s) & (r.window_s <= MAX_TOOTH_PERIOD_S))
    code = r.table[5]
    for c in np.unique(code):
        sel = np.nonzero((code == c) & ~bad)[0]
        bad[sel] = _glitches(r.speed_rad_s[sel], GLITCH_FLOOR_RAD_S, GLITCH_REL)
    k = int(bad.sum())
    return (Readings(r.table[:, ~bad]), k) if k else (r, 0)


def drop_glitch_positions(xs: Stream) -> tuple[Stream, int]:
    """The clutch position stream without glitch samples."""
    bad = _glitches(xs.v, GLITCH_FLOOR_MM)
    k = int(bad.sum())
    return (Stream(xs.t[~bad], xs.v[~bad], xs.period_s), k) if k else (xs, 0)
