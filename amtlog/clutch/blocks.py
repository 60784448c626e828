"""What fit-clutch needs of a recording, read block by block: memory bounded for any length.

:func:`read_evidence` reads a recording with :func:`amtlog.io.ingest.iter_blocks`, as the
estimate does, and keeps only what :func:`amtlog.clutch.fit_recordings` uses of it
(:class:`ClutchEvidence`):

- its start-ups, from :func:`amtlog.windows.startup_windows` (those of the whole recording);
- each kiss-point test's clutch_position and input_speed samples
  (:class:`~amtlog.clutch.kiss.KissWindow`).  The tests are found on the grid of
  :func:`~amtlog.clutch.kiss.kiss_test_windows` (the whole recording's: the same floats), a
  stretch of grid times at a time: those whose samples either side are all read;
- each start-up's clutch_torque samples at which the clutch slipped, or its point at half
  engagement (:class:`~amtlog.clutch.curve.TorqueSamples`).  A clutch_torque sample is
  looked at once the samples around it are read; it is kept while it may belong to a
  start-up still to come (a gear is engaged around it and the clutch slips there).

Held in between: the streams' samples since the earliest instant still needed (about a
block), and the slipping samples inside gear runs.  The evidence is the one the whole
recording in memory gives (:func:`evidence_of`), sample for sample (tests/test_clutch_blocks.py).
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from amtlog import align, units
from amtlog.clutch.curve import (
    TorqueSamples,
    half_engagement_sample,
    slip_end_s,
    slipping,
    torque_samples,
)
from amtlog.clutch.kiss import (
    HALF_SPAN_S,
    KISS_CHANNELS,
    SPEED_AFTER_S,
    KissWindow,
    is_kiss_test,
    kiss_test_windows,
    kiss_window,
    ramp_ok,
)
from amtlog.config import Bed
from amtlog.numerics import FloatArray
from amtlog.recording import Recording, Stream, StreamBlock
from amtlog.segment import MAX_STARTUP_S, Startup, find_startups

BLOCK_S = 600.0  # as the estimate reads (amtlog.pipeline.BLOCK_S)
GRID_STEP_S = 0.05  # kiss_test_windows' grid step
_EPS_S = 1e-6  # far above the grid's rounding and the 1 ns time tolerance of amtlog.align


@dataclass(frozen=True)
class ClutchEvidence:
    """What one recording says about the clutch, before any fit.

    ``channels`` are the recording's channel names; ``kiss_windows`` its kiss-point tests'
    samples (empty without the channels a test needs); ``torque`` each start-up's
    clutch_torque samples for the ``torque_points`` mode they were taken for (None: not
    taken, or no clutch_torque channel); ``warnings`` those of reading the file.
    """

    path: str
    duration_s: float
    startups: tuple[Startup, ...]
    channels: frozenset[str]
    kiss_windows: tuple[KissWindow, ...]
    torque: tuple[TorqueSamples, ...] | None
    torque_points: str
    warnings: tuple[str, ...] = ()


def evidence_of(rec: Recording, bed: Bed, torque_points: str, use_torque: bool) -> ClutchEvidence:
    """The evidence of a recording already in memory."""
    starts = find_startups(rec, bed)
    windows: list[KissWindow] = []
    if all(rec.has(n) for n in KISS_CHANNELS):
        pos = rec.streams[units.CLUTCH_POSITION]
        spd = rec.streams[units.INPUT_SPEED]
        gear = rec.streams[units.GEAR]
        found = kiss_test_windows((pos.t, pos.v), (gear.t, gear.v))
        windows = [kiss_window((pos.t, pos.v), (spd.t, spd.v), a, b) for a, b in found]
    torque = None
    if use_torque and rec.has(units.CLUTCH_TORQUE):
        torque = tuple(torque_samples(rec, starts, torque_points))
    return ClutchEvidence(
        rec.path,
        rec.duration_s,
        tuple(starts),
        frozenset(rec.streams),
        tuple(windows),
        torque,
        torque_points,
        rec.warnings,
    )


def read_evidence(
    path: str | Path,
    bed: Bed,
    torque_points: str = "slipping",
    use_torque: bool = True,
    block_s: float | None = None,
) -> ClutchEvidence:
    """The evidence of the recording at ``path``, read ``block_s`` seconds at a time
    (default ``BLOCK_S``)."""
    from amtlog.io.ingest import iter_blocks

    blocks = iter_blocks(path, bed, BLOCK_S if block_s is None else block_s)
    return evidence_from_blocks(blocks, str(path), bed, torque_points, use_torque)


def evidence_from_blocks(
    blocks: Iterator[StreamBlock],
    name: str,
    bed: Bed,
    torque_points: str = "slipping",
    use_torque: bool = True,
) -> ClutchEvidence:
    """The evidence of the recording ``name`` whose blocks these are (closed at the end)."""
    from amtlog.pipeline import _close
    from amtlog.windows import startup_windows

    warnings: list[str] = []
    kiss = _KissFinder()
    torque: _SlipSamples | _HalfSamples | None = None
    channels: frozenset[str] | None = None
    t_end = 0.0  # the last sample of any channel (the aligned grid ends there)
    starts: list[Startup] = []

    def fed() -> Iterator[StreamBlock]:
        nonlocal torque, channels, t_end
        try:
            for b in blocks:
                if channels is None:
                    channels = frozenset(b.streams)
                    if use_torque and units.CLUTCH_TORQUE in b.streams:
                        half = torque_points == "half-engagement"
                        torque = _HalfSamples() if half else _SlipSamples()
                t_end = max([t_end, *(float(s.t[-1]) for s in b.streams.values() if s.t.size)])
                if all(n in b.streams for n in KISS_CHANNELS):
                    kiss.add(b)
                if torque is not None:
                    torque.add(b, bed.dt_s)
                yield b
        finally:
            _close(blocks)

    windows = startup_windows(fed(), bed, name, warnings)
    try:
        for w in windows:
            starts.append(w.startup)
            if torque is not None:
                torque.startup(w.startup)
    finally:
        _close(windows)
    n = align._grid_size(t_end, bed.dt_s)  # Recording.duration_s: the grid's last time
    return ClutchEvidence(
        name,
        float((n - 1) * bed.dt_s),
        tuple(starts),
        frozenset() if channels is None else channels,
        tuple(kiss.windows),
        None if torque is None else torque.finish(),
        torque_points,
        tuple(warnings),
    )


class _Tail:
    """One stream's samples from some instant on, growing block by block."""

    def __init__(self) -> None:
        self.t: FloatArray = np.empty(0)
        self.v: FloatArray = np.empty(0)

    def add(self, s: Stream) -> None:
        if s.t.size:
            self.t = np.concatenate([self.t, s.t]) if self.t.size else s.t
            self.v = np.concatenate([self.v, s.v]) if self.v.size else s.v

    def keep_from(self, t_s: float) -> None:
        """Drop the samples before the last one at or before ``t_s`` (that one stays: the
        value held at ``t_s``, the left end of an interpolation there)."""
        i = int(np.searchsorted(self.t, t_s, side="right")) - 1
        if i > 0:
            self.t, self.v = self.t[i:], self.v[i:]

    @property
    def stream(self) -> Stream:
        return Stream(self.t, self.v)


class _KissFinder:
    """kiss_test_windows and the windows' samples, a block at a time.

    The grid is kiss_test_windows': ``np.arange(t0, t_last, GRID_STEP_S)`` with ``t0`` /
    ``t_last`` the first / last clutch_position sample, whose i-th value numpy fills in as
    ``t0 + i * ((t0 + step) - t0)``.  A grid time is judged once the position sample after
    it + HALF_SPAN_S and every gear sample up to it are read; a run of judged times is a
    test once it ends, and its samples are taken once input_speed is read SPEED_AFTER_S past
    its end.
    """

    def __init__(self) -> None:
        self.pos, self.spd, self.gear = _Tail(), _Tail(), _Tail()
        self.t0: float | None = None
        self.delta = GRID_STEP_S
        self.n_pos = 0
        self.gear_seen = False
        self.next = 0  # the next grid index to judge
        self.last_g = math.nan  # the last grid time judged
        self.open_from: float | None = None  # the run of ok times that reaches last_g
        self.found: list[tuple[float, float]] = []  # tests whose samples are not all read
        self.windows: list[KissWindow] = []

    def _grid(self, i0: int, i1: int) -> FloatArray:
        assert self.t0 is not None
        g = self.t0 + np.arange(i0, i1, dtype=np.float64) * self.delta
        if i0 == 0 and i1 > 0:
            g[0] = self.t0
        if i0 <= 1 < i1:
            g[1 - i0] = self.t0 + GRID_STEP_S
        return g

    def add(self, b: StreamBlock) -> None:
        p = b.streams[units.CLUTCH_POSITION]
        self.pos.add(p)
        self.spd.add(b.streams[units.INPUT_SPEED])
        self.gear.add(b.streams[units.GEAR])
        self.n_pos += p.t.size
        self.gear_seen |= b.streams[units.GEAR].t.size > 0
        if self.t0 is None and self.pos.t.size:
            self.t0 = float(self.pos.t[0])
            self.delta = (self.t0 + GRID_STEP_S) - self.t0
        self._judge(b.t_to_s, b.final)
        self._take(b.t_to_s, b.final)
        if not b.final:
            self._trim()

    def _judge(self, t_to: float, final: bool) -> None:
        if self.t0 is None:
            return
        if final:
            if self.n_pos < 2:
                return  # kiss_test_windows: no grid
            hi = max(0, math.ceil((float(self.pos.t[-1]) - self.t0) / GRID_STEP_S))
        else:
            if not self.gear_seen:
                return  # before the first gear sample: nan, or 0 if there is none at all
            last = float(self.pos.t[-1])
            top = int((min(last - HALF_SPAN_S, t_to) - self.t0) / self.delta) + 2
            if top <= self.next:
                return
            g = self._grid(self.next, top)
            hi = self.next + int(np.count_nonzero((g + HALF_SPAN_S < last) & (g < t_to)))
        if hi <= self.next:
            return
        g = self._grid(self.next, hi)
        ok = ramp_ok(g, (self.pos.t, self.pos.v), (self.gear.t, self.gear.v))
        self._runs(g, ok)
        self.next = hi
        self.last_g = float(g[-1])
        if final and self.open_from is not None:
            self._close(self.open_from, self.last_g)
            self.open_from = None

    def _close(self, t_first: float, t_last: float) -> None:
        if is_kiss_test(t_first, t_last):
            self.found.append((t_first, t_last))

    def _runs(self, g: FloatArray, ok: NDArray[np.bool_]) -> None:
        """The runs of ok grid times, as kiss_test_windows' loop takes them."""
        k = 0
        if self.open_from is not None:
            off = np.flatnonzero(~ok)
            if off.size == 0:
                return  # the run goes on
            k = int(off[0])
            self._close(self.open_from, float(g[k - 1]) if k > 0 else self.last_g)
            self.open_from = None
        idx = k + np.flatnonzero(ok[k:])
        if not idx.size:
            return
        cut = np.flatnonzero(np.diff(idx) > 1)
        firsts = idx[np.concatenate([[0], cut + 1])]
        lasts = idx[np.concatenate([cut, [idx.size - 1]])]
        for a, z in zip(firsts.tolist(), lasts.tolist(), strict=True):
            if z == g.size - 1:
                self.open_from = float(g[a])
            else:
                self._close(float(g[a]), float(g[z]))

    def _take(self, t_to: float, final: bool) -> None:
        while self.found:
            ta, tb = self.found[0]
            if not (final or t_to > tb + SPEED_AFTER_S):
                return
            self.found.pop(0)
            pos, spd = (self.pos.t, self.pos.v), (self.spd.t, self.spd.v)
            self.windows.append(kiss_window(pos, spd, ta, tb))

    def _trim(self) -> None:
        if self.t0 is None or not self.gear_seen:
            return
        g_next = float(self._grid(self.next, self.next + 1)[0])
        wanted = [ta for ta, _ in self.found]
        if self.open_from is not None:
            wanted.append(self.open_from)
        first = min(wanted, default=math.inf)
        self.pos.keep_from(min(g_next - HALF_SPAN_S, first))
        self.spd.keep_from(min(g_next, first))  # a test still to come starts at g_next or later
        self.gear.keep_from(g_next)


class _PerStartup:
    """Samples taken for each start-up as it comes (:func:`startup`), in the order they come."""

    def __init__(self) -> None:
        self.pending: list[Startup] = []
        self.out: list[TorqueSamples] = []
        self.t_to = -math.inf  # the end of what was read
        self.final = False

    def startup(self, st: Startup) -> None:
        self.pending.append(st)
        self._resolve()

    def _resolve(self) -> None:
        raise NotImplementedError

    def finish(self) -> tuple[TorqueSamples, ...]:
        self.final = True
        self._resolve()
        assert not self.pending
        return tuple(self.out)


class _SlipSamples(_PerStartup):
    """Each start-up's slipping clutch_torque samples (mode ``"slipping"``).

    Each clutch_torque sample is looked at once, when the position and motor_speed samples
    after it and every input_speed and gear sample up to it are read: the position there and
    whether the clutch slips (:func:`~amtlog.clutch.curve.slipping`).  A slipping one is kept
    while a gear is engaged near it (a start-up is a run of an engaged gear on the grid: a
    sample of one has the gear engaged at the grid time at or before it), until the start-up
    it belongs to has come, or a later one.
    """

    def __init__(self) -> None:
        super().__init__()
        self.tq, self.pos, self.w_in, self.w_m, self.gear = (_Tail() for _ in range(5))
        self.t: list[FloatArray] = []  # the kept samples: times, positions, torques
        self.x: list[FloatArray] = []
        self.y: list[FloatArray] = []

    def add(self, b: StreamBlock, dt_s: float) -> None:
        s = b.streams
        self.tq.add(s[units.CLUTCH_TORQUE])
        self.pos.add(s[units.CLUTCH_POSITION])
        self.w_in.add(s[units.INPUT_SPEED])
        self.w_m.add(s[units.MOTOR_SPEED])
        self.gear.add(s[units.GEAR])
        self.t_to, self.final = b.t_to_s, b.final
        if b.final:
            k = self.tq.t.size
        else:
            last = [float(a.t[-1]) if a.t.size else -math.inf for a in (self.pos, self.w_m)]
            k = int(np.searchsorted(self.tq.t, min(b.t_to_s - 2 * _EPS_S, *last), side="left"))
        if k:
            t, y = self.tq.t[:k], self.tq.v[:k]
            x, keep = slipping(t, y, self.pos.stream, self.w_in.stream, self.w_m.stream)
            keep &= self._engaged(t, dt_s)
            if np.any(keep):
                self.t.append(t[keep])
                self.x.append(x[keep])
                self.y.append(y[keep])
            self.tq.t, self.tq.v = self.tq.t[k:], self.tq.v[k:]
        self._resolve()
        if not b.final:
            nxt = float(self.tq.t[0]) if self.tq.t.size else b.t_to_s
            for a in (self.pos, self.w_in, self.w_m):
                a.keep_from(nxt)
            self.gear.keep_from(nxt - dt_s - _EPS_S)

    def _engaged(self, t: FloatArray, dt_s: float) -> NDArray[np.bool_]:
        """False where no gear is engaged from ``t - dt_s`` to ``t`` (held values): no
        start-up holds the sample then."""
        tg, gv = self.gear.t, self.gear.v
        if not tg.size:
            return np.ones(t.size, dtype=bool)
        on = np.concatenate([[0], np.cumsum(gv != 0)])
        i0 = np.clip(np.searchsorted(tg, t - dt_s - _EPS_S, side="right") - 1, 0, None)
        i1 = np.clip(np.searchsorted(tg, t + _EPS_S, side="right") - 1, 0, None)
        return np.asarray(on[i1 + 1] - on[i0] > 0)

    def _resolve(self) -> None:
        while self.pending:
            st = self.pending[0]
            if st.t_half_engagement_s is not None:
                end = slip_end_s(st)
                # every clutch_torque sample up to its end looked at
                if self.tq.t.size:
                    if not float(self.tq.t[0]) > end:
                        return
                elif not (self.final or self.t_to > end):
                    return
                self._take(st, end)
            self.pending.pop(0)
            # the next start-up begins after this one's end
            self._drop_to(st.t_end_s)

    def _joined(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        if len(self.t) > 1:
            self.t = [np.concatenate(self.t)]
            self.x = [np.concatenate(self.x)]
            self.y = [np.concatenate(self.y)]
        if not self.t:
            return np.empty(0), np.empty(0), np.empty(0)
        return self.t[0], self.x[0], self.y[0]

    def _take(self, st: Startup, end: float) -> None:
        t, x, y = self._joined()
        m = (t >= st.t_start_s) & (t <= end)
        if np.any(m):
            self.out.append(TorqueSamples(st.index, x[m], y[m]))

    def _drop_to(self, t_s: float) -> None:
        t, x, y = self._joined()
        i = int(np.searchsorted(t, t_s, side="right"))
        if i:
            self.t, self.x, self.y = [t[i:]], [x[i:]], [y[i:]]


class _HalfSamples(_PerStartup):
    """Each start-up's point at half engagement (mode ``"half-engagement"``).

    A start-up still to come has its half engagement at most MAX_STARTUP_S before its end,
    and its end lies after the last block but BLOCK_EDGE_S (amtlog.windows): the position
    and clutch_torque samples from then on are held.
    """

    def __init__(self) -> None:
        super().__init__()
        self.tq, self.pos = _Tail(), _Tail()

    def add(self, b: StreamBlock, dt_s: float) -> None:
        if not math.isinf(self.t_to):  # the start-ups of the block before have all come
            halves = (s.t_half_engagement_s for s in self.pending)
            first = min((h for h in halves if h is not None), default=math.inf)
            keep = min(first, self.t_to - MAX_STARTUP_S - 2.0)
            self.tq.keep_from(keep)
            self.pos.keep_from(keep)
        self.tq.add(b.streams[units.CLUTCH_TORQUE])
        self.pos.add(b.streams[units.CLUTCH_POSITION])
        self.t_to, self.final = b.t_to_s, b.final
        self._resolve()

    def _resolve(self) -> None:
        while self.pending:
            st = self.pending[0]
            th = st.t_half_engagement_s
            if th is not None:
                # the interpolations at th have their samples after it
                after = all(a.t.size and a.t[-1] > th for a in (self.tq, self.pos))
                if not (self.final or after):
                    return
                tq, pos = self.tq.stream, self.pos.stream
                self.out.append(half_engagement_sample(st.index, th, tq, pos))
            self.pending.pop(0)
