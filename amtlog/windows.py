"""Start-up windows from a recording read block by block: bounded memory for any length.

Blocks of native streams (:class:`~amtlog.recording.StreamBlock`, from
:func:`amtlog.io.ingest.iter_blocks`) are aligned and segmented one at a time, with a carry: the
stretch of the previous block that a start-up not yet over (or the context before the next
gear-in) still needs.  A start-up is handed on, with its own window of the recording, as soon
as the data reach past its end; it belongs to the block in which its gear-in lies.  The
windows, and so the estimates, are the ones the whole recording in memory gives: every block
is aligned on the whole recording's grid, and a window never reaches the last
``BLOCK_EDGE_S`` of a block, where a linearly interpolated channel would still lack its next
sample (tests/test_windows.py checks the equality).
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from amtlog import align
from amtlog.config import Bed
from amtlog.recording import Recording, Stream, StreamBlock
from amtlog.results import STATUS_NO_BREAKAWAY
from amtlog.segment import MOTION_LEAD_S, Startup, find_startups

WINDOW_BEFORE_S = 1.0  # context kept before gear-in (speeds at rest, clutch open)
WINDOW_AFTER_S = 0.05  # and after the start-up's end
BLOCK_EDGE_S = 0.5  # a window must end this far before the block's end to be complete


@dataclass(frozen=True)
class StartupWindow:
    """One start-up and the part of the recording it is estimated from."""

    startup: Startup
    recording: Recording


def window_of(rec: Recording, st: Startup) -> Recording:
    """The start-up's own stretch of ``rec`` (from :attr:`Startup.t_from_s`): the cost of a
    start-up must not grow with the length of the recording, nor with a wait in gear."""
    return rec.window(st.t_from_s - WINDOW_BEFORE_S, st.t_end_s + WINDOW_AFTER_S)


def _needed_from(st: Startup, t_to: float) -> float:
    """The earliest instant a start-up not over at ``t_to`` (a block's end) may still need:
    its data's beginning, or, while it has not turned yet, MOTION_LEAD_S before the end of
    what was seen at rest (it turns or ends later than that, so its data begin later)."""
    if st.t_half_engagement_s is not None or st.status != STATUS_NO_BREAKAWAY:
        return st.t_from_s
    return max(st.t_start_s, t_to - BLOCK_EDGE_S - WINDOW_AFTER_S - MOTION_LEAD_S)


def _tail(streams: dict[str, Stream], t_from: float) -> dict[str, Stream]:
    """The samples at or after ``t_from``, and the one before it (the value held there, and
    the left end of an interpolation), copied so the block they came from can be freed."""
    out = {}
    times: dict[tuple[int, int], NDArray[np.float64]] = {}
    for name, s in streams.items():
        i = max(int(np.searchsorted(s.t, t_from, side="left")) - 1, 0)
        if (id(s.t), i) not in times:
            times[(id(s.t), i)] = s.t[i:].copy()
        out[name] = Stream(times[(id(s.t), i)], s.v[i:].copy())
    return out


def _join(a: dict[str, Stream], b: dict[str, Stream]) -> dict[str, Stream]:
    if not a:
        return b
    # streams that share one time array (a CSV's) keep sharing it: align checks it once
    times: dict[tuple[int, int], NDArray[np.float64]] = {}
    out = {}
    for k, s in b.items():
        key = (id(a[k].t), id(s.t))
        if key not in times:
            times[key] = np.concatenate([a[k].t, s.t])
        out[k] = Stream(times[key], np.concatenate([a[k].v, s.v]))
    return out


def _with_periods(streams: dict[str, Stream]) -> dict[str, Stream]:
    """The streams with their sampling periods worked out, once per time array they share
    (each is a median over the block: a CSV's five channels need it once)."""
    periods: dict[int, float] = {}
    out = {}
    for k, s in streams.items():
        if id(s.t) not in periods:
            periods[id(s.t)] = s.period_s
        out[k] = Stream(s.t, s.v, periods[id(s.t)])
    return out


def startup_windows(
    blocks: Iterable[StreamBlock],
    bed: Bed,
    path: str,
    warnings: list[str] | None = None,
) -> Iterator[StartupWindow]:
    """Every start-up of the recording whose blocks these are, in time order and numbered as
    :func:`amtlog.segment.find_startups` numbers them on the whole recording.

    The blocks' warnings are appended to ``warnings`` as they come.
    """
    carry: dict[str, Stream] = {}
    t_carry = 0.0  # the carry's first grid time
    pending: float | None = None  # gear-in of the start-up the previous block left unfinished
    index = 0
    for block in blocks:
        if warnings is not None:
            warnings.extend(block.warnings)
        streams = _with_periods(_join(carry, block.streams))
        t_to = None if block.final else block.t_to_s
        frame = align.align(streams, bed.dt_s, t_carry, t_to)
        rec = Recording(path, "block", bed.dt_s, frame, streams, ())
        t_first = float(frame["time"][0]) if frame.height else t_carry
        # the unfinished start-up's run is in gear from the carry's first row when the carry
        # begins after its gear-in (a long wait at rest, or gear-in at the recording's start)
        began = pending if carry and pending is not None and pending <= t_first else None
        pending = None
        # by default keep the context the next block's first gear-in may need
        keep_from = block.t_to_s - BLOCK_EDGE_S - WINDOW_BEFORE_S
        for st in find_startups(rec, bed, began):
            if carry and st.t_start_s <= t_first and st.t_start_s != began:
                # in gear from the carry's first row: the rest of a run handed on already
                continue
            # over once the data reach past its window (a run still in gear is over once
            # POST_LOCKUP_S after lock-up lies in the block: its end is not the block's end)
            if not (block.final or st.t_end_s + WINDOW_AFTER_S <= block.t_to_s - BLOCK_EDGE_S):
                pending = st.t_start_s
                keep_from = min(keep_from, _needed_from(st, block.t_to_s) - WINDOW_BEFORE_S)
                break  # the later ones end later still
            yield StartupWindow(replace(st, index=index), window_of(rec, st))
            index += 1
        if block.final:
            return
        # carry from a grid point: the next block's frame lies on the whole recording's grid
        t_carry = max(align.first_index(keep_from, bed.dt_s), 0) * bed.dt_s
        carry = _tail(streams, t_carry)


def blocks_of(streams: dict[str, Stream], block_s: float) -> Iterator[StreamBlock]:
    """Split in-memory streams into blocks of ``block_s`` seconds (tests; a recording that is
    already in memory)."""
    ends = [float(s.t[-1]) for s in streams.values() if s.t.size]
    t_end = max(ends) if ends else 0.0
    t0 = 0.0
    while True:
        t1 = t0 + block_s
        final = t1 > t_end
        part = {}
        for name, s in streams.items():
            i0 = int(np.searchsorted(s.t, t0, side="left"))
            i1 = s.t.size if final else int(np.searchsorted(s.t, t1, side="left"))
            part[name] = Stream(s.t[i0:i1], s.v[i0:i1])
        yield StreamBlock(part, t0, t1, final)
        if final:
            return
        t0 = t1
