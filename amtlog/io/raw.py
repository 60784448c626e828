"""A channel as a reader found it, and the checks every reader applies before alignment.

Shared by the readers of each format (:mod:`amtlog.io.csv`, :mod:`amtlog.io.parquet`,
:mod:`amtlog.io.mdf`, :mod:`amtlog.io.mcap.recording`): the unit and its factor to the
canonical one, the missing-channel error with the bed lines that would map them, samples
dropped beyond the longest recording or with impossible values (each said in a warning),
a table's rows to channels, and the block edges of :func:`amtlog.io.ingest.iter_blocks`.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import polars as pl
from numpy.typing import NDArray

from amtlog import align, units
from amtlog.config import Bed
from amtlog.errors import BadInput, MissingChannel
from amtlog.recording import Stream, StreamBlock


@dataclass(frozen=True)
class RawChannel:
    """A channel as read, before alignment: native samples in canonical units."""

    name: str
    source: str
    unit: str
    stream: Stream


def unit_of(name: str, bed: Bed, p: Path, in_file: str | None = None) -> tuple[str, float]:
    """The unit of a channel as read and its factor to canonical: the bed's, else the one
    the file states, else the canonical unit."""
    cm = bed.channels.get(name)
    if cm is not None and cm.unit:
        unit = cm.unit
    elif in_file:
        unit = in_file
        if unit not in units.UNIT_FACTORS:
            raise BadInput(
                f"{p}: channel {name}: the file gives the unit {unit!r}, which amtlog does not"
                f" know; say what it is with [channels.{name}] unit ="
                f" (one of {', '.join(_units_for(name))})"
            )
    else:
        unit = units.CHANNEL_BY_NAME[name].unit
    try:
        return unit, units.to_canonical_factor(name, unit)
    except ValueError as exc:  # a bed from parse_bed was already checked; a hand-made one not
        where = "the file's unit" if not (cm is not None and cm.unit) else "the bed's unit"
        raise BadInput(f"{p}: channel {name}: {where}: {exc}") from None


def _units_for(name: str) -> list[str]:
    canon = units.CHANNEL_BY_NAME[name].unit
    return sorted(u for u, (c, _) in units.UNIT_FACTORS.items() if c == canon)


def missing_channel(p: Path, name: str, where: str) -> MissingChannel:
    """The error for one required channel that is absent (``where``: why)."""
    return MissingChannel(f"{p}: required channel {name} not found ({where})")


def missing_channels(
    p: Path, missing: Sequence[tuple[str, str]], where: str, mapping: Sequence[str]
) -> MissingChannel:
    """Every required channel that is absent, at once (``missing``: each name and why, the
    why empty when it is plain), with the bed-file lines that would map them (``mapping``:
    the keys to fill in for each)."""
    names = [n for n, _ in missing]
    why = [f"{n}: {w}" for n, w in missing if w]
    s = "" if len(names) == 1 else "s"
    msg = f"{p}: required channel{s} {', '.join(names)} not found ({'; '.join([*why, where])})"
    hint = ["if they are there under other names, add to the bed file (--bed FILE):"]
    for n in names:
        hint += [f"[channels.{n}]", *mapping]
    hint.append("(the keys: docs/bed-file.md; this error: docs/troubleshooting.md)")
    return MissingChannel(msg, "\n".join(hint))


def sane_samples(
    p: Path,
    name: str,
    topic: str,
    t: NDArray[np.float64],
    lt: NDArray[np.int64] | None,
    v: NDArray[np.float64],
    bed: Bed,
) -> tuple[NDArray[np.float64], NDArray[np.float64], list[str]]:
    """A channel's samples (MCAP: ``lt`` their log_times; MDF: None) without those beyond the
    longest recording (``t`` in s from the recording's first sample) and, for gear, without
    values no gear can have."""
    notes: list[str] = []
    late, bad = insane(name, t, v, bed)

    def when(m: NDArray[np.bool_]) -> str:
        return f"log_time {int(lt[m][0])} ns" if lt is not None else f"t = {float(t[m][0]):.6g} s"

    if late.any():
        at = f"{when(late)} on {topic}"
        notes.append(late_note(p, int(np.count_nonzero(late)), at, bed, name))
    if bad.any():
        notes.append(
            f"{p}: channel {name}: dropped {int(np.count_nonzero(bad))} samples on {topic}"
            f" whose value is not a finite number or, for gear, not an integer's"
            f" (the first {float(v[bad][0])!r} at {when(bad)})"
        )
    drop = late | bad
    if drop.any():
        return t[~drop], v[~drop], notes
    return t, v, notes


def insane(
    name: str, t: NDArray[np.float64], v: NDArray[np.float64], bed: Bed
) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
    """Samples beyond the longest recording (``t`` in s from its first sample), and the others
    whose value is not finite or, for gear, not an integer's."""
    late = t > align.max_span_s(bed.dt_s)
    bad = ~np.isfinite(v)
    if name == units.GEAR:
        bad |= np.abs(v) > align.MAX_GEAR
    return late, bad & ~late


def _listed(header: Sequence[str], limit: int = 200) -> str:
    """The header's columns for a message: one line, and short (a binary file's header is
    anything)."""
    text = ", ".join(header)
    text = text.encode("unicode_escape").decode("ascii")  # no newline, no control byte
    return text if len(text) <= limit else text[:limit] + f"... ({len(header)} columns)"


def table_columns(p: Path, bed: Bed, header: Sequence[str], time_col: str | None) -> dict[str, str]:
    """canonical -> column of a table (CSV, Parquet) whose column names are ``header``."""
    if time_col is None or time_col not in header:
        raise MissingChannel(
            f"{p}: no {time_col or units.TIME!r} column (columns: {_listed(header)})",
            "a recording's first row names its columns, one of them 'time' (s), or name the"
            ' time column in the bed file: [channels.time] column = "..." (unit = "ms" etc.);'
            " see docs/recordings.md",
        )
    columns: dict[str, str] = {}  # canonical -> column
    missing: list[tuple[str, str]] = []
    for ch in units.CHANNELS:
        cm = bed.channels.get(ch.name)
        col = cm.column if cm is not None and cm.column else ch.name
        if col in header:
            columns[ch.name] = col
        elif ch.required:
            missing.append((ch.name, "" if col == ch.name else f"no column {col!r}"))
    if missing:
        where = f"columns: {_listed(header)}"
        raise missing_channels(p, missing, where, ['column = "COLUMN"'])
    return columns


def table_raws(
    p: Path,
    bed: Bed,
    df: pl.DataFrame,
    columns: dict[str, str],
    file_units: dict[str, str],
    first_line: int,
    warnings: list[str],
    time_factor: float = 1.0,
) -> tuple[list[RawChannel], list[str]]:
    """Rows of a table (``time`` and the canonical columns, float64) -> channels on one
    shared time array: bad rows and rows going back in time dropped, with warnings;
    ``first_line`` is the file line of the first row (for those warnings)."""
    if df.height == 0:
        raise BadInput(f"{p}: no data rows")

    if df[units.TIME].is_null().all():
        raise BadInput(f"{p}: no usable data rows (no row has a number in the time column)")
    for name in list(columns):
        if df[name].is_null().all():
            if units.CHANNEL_BY_NAME[name].required:
                raise missing_channel(p, name, f"column {columns[name]!r} holds no numbers")
            warnings.append(f"{p}: column {columns[name]!r} ({name}) holds no numbers; ignored it")
            del columns[name]
            df = df.drop(name)

    arrays = {c: df[c].to_numpy().astype(np.float64, copy=False) for c in df.columns}
    good = usable_rows(arrays)
    lines = np.arange(df.height) + first_line  # file line of each row
    if not good.all():
        bad = int(np.count_nonzero(~good))
        first = int(lines[~good][0])
        cells = bad_cells(arrays, good, {units.TIME: units.TIME, **columns})
        warnings.append(
            f"{p}: dropped {bad} rows with garbage, empty or NaN values"
            f" ({per_column(cells)}), the first at line {first}"
        )
        arrays = {c: a[good] for c, a in arrays.items()}
        lines = lines[good]
    t = arrays[units.TIME]
    if t.size == 0:
        raise BadInput(f"{p}: no usable data rows (every row has garbage or NaN values)")
    late = (t - t[0]) * time_factor > align.max_span_s(bed.dt_s)
    if late.any():
        warnings.append(late_note(p, int(np.count_nonzero(late)), int(lines[late][0]), bed))
        arrays = {c: a[~late] for c, a in arrays.items()}
        lines = lines[~late]
        t = arrays[units.TIME]
    keep = forward(t)
    if not keep.all():
        i = int(np.nonzero(~keep)[0][0])
        prev = float(np.max(t[:i]))
        warnings.append(
            f"{p}: time runs backwards at line {int(lines[i])} (t = {t[i]:.6g} s after"
            f" {prev:.6g} s): dropped {int(np.count_nonzero(~keep))} rows whose time was not"
            " later than an earlier row's"
        )
        arrays = {c: a[keep] for c, a in arrays.items()}
        t = arrays[units.TIME]
    t = t - t[0]
    if time_factor != 1.0:
        t = t * time_factor
    raws = []
    for name, col in columns.items():
        unit, factor = unit_of(name, bed, p, file_units.get(col))
        v = arrays[name] * factor if factor != 1.0 else arrays[name]
        raws.append(RawChannel(name, col, unit, Stream(t, v)))
    return raws, warnings


def whole_blocks(
    raws: list[RawChannel], warnings: list[str], block_s: float
) -> Iterator[StreamBlock]:
    """Blocks cut from channels read whole (formats without a streaming reader), on the
    block edges of the streaming readers."""
    streams = {r.name: r.stream for r in raws}
    order = [n for n in units.CHANNEL_BY_NAME if n in streams]
    pos = dict.fromkeys(order, 0)
    t_from = 0.0
    first = True
    while True:
        nxt = [float(streams[n].t[pos[n]]) for n in order if pos[n] < streams[n].t.size]
        t_to = grid_above(max(min(nxt), t_from) if nxt else t_from, block_s)
        out = {}
        for n in order:
            s = streams[n]
            i = int(np.searchsorted(s.t, t_to, side="left"))
            out[n] = Stream(s.t[pos[n] : i], s.v[pos[n] : i])
            pos[n] = i
        last = all(pos[n] >= streams[n].t.size for n in order)
        yield StreamBlock(out, t_from, t_to, last, tuple(warnings) if first else ())
        first = False
        t_from = t_to
        if last:
            return


def usable_rows(arrays: dict[str, NDArray[np.float64]]) -> NDArray[np.bool_]:
    """Rows whose every value is a finite number, and whose gear (if any) is an integer's."""
    good = np.ones(next(iter(arrays.values())).size, dtype=bool)
    for a in arrays.values():
        good &= np.isfinite(a)
    if units.GEAR in arrays:
        good &= np.abs(arrays[units.GEAR]) <= align.MAX_GEAR
    return good


def bad_cells(
    arrays: dict[str, NDArray[np.float64]], good: NDArray[np.bool_], columns: dict[str, str]
) -> dict[str, int]:
    """Per file column (``columns``: name in ``arrays`` -> the file's), the values of the
    rows not ``good`` that are not finite numbers (or not a gear's integer)."""
    out: dict[str, int] = {}
    for name, a in arrays.items():
        v = a[~good]
        n = int(np.count_nonzero(~np.isfinite(v)))
        if name == units.GEAR:
            n += int(np.count_nonzero(np.abs(v[np.isfinite(v)]) > align.MAX_GEAR))
        if n:
            col = columns.get(name, name)
            out[col] = out.get(col, 0) + n
    return out


def per_column(cells: dict[str, int]) -> str:
    """``column 'a': 2, 'b': 1`` (most first): which channels held the bad values."""
    items = sorted(cells.items(), key=lambda kv: (-kv[1], kv[0]))
    return "column " + ", ".join(f"{c!r}: {n}" for c, n in items)


def late_note(p: Path, n: int, where: int | str, bed: Bed, channel: str | None = None) -> str:
    """The warning for samples dropped because they lie beyond the longest recording."""
    at = f"line {where}" if isinstance(where, int) else where
    what = "rows" if isinstance(where, int) else "samples"
    on = f" channel {channel}:" if channel else ""
    return (
        f"{p}:{on} dropped {n} {what} more than {align.max_span_s(bed.dt_s):.6g} s after the"
        f" recording's first (the first at {at}): a recording spans at most"
        f" {align.MAX_GRID_STEPS} steps of [sampling] dt_s"
    )


def forward(t: NDArray[np.float64]) -> NDArray[np.bool_]:
    """Rows whose time is later than every earlier row's: time runs forward through them."""
    keep = np.ones(t.size, dtype=bool)
    if t.size > 1:
        keep[1:] = t[1:] > np.maximum.accumulate(t)[:-1]
    return keep


def grid_above(t: float, block_s: float) -> float:
    """The first multiple of block_s above t (strictly).

    Times are bounded by the readers (align.max_span_s), where ``k * block_s`` is exact
    enough that each loop runs at most once or twice; the loops are bounded all the same,
    since beyond 2^53 * block_s ``k * block_s`` stops changing with ``k``.
    """
    k = math.floor(t / block_s) + 1
    for _ in range(4):
        if k * block_s > t:
            break
        k += 1
    else:
        return math.nextafter(t, math.inf)
    for _ in range(4):
        if not (k > 1 and (k - 1) * block_s > t):
            break
        k -= 1
    return k * block_s
