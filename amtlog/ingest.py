"""Ingest: a CSV or MCAP recording -> one canonical :class:`~amtlog.recording.Recording`.

Formats, mappings and what damaged input does are in docs/recordings.md.  The stage never
prints: everything a user should know about the input goes to ``Recording.warnings``.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import polars as pl
from numpy.typing import NDArray

from amtlog import align, units
from amtlog.config import Bed
from amtlog.errors import BadInput, InputNotFound, MissingChannel
from amtlog.mcap_read import MAGIC, FieldRequest, FieldSamples, read_fields
from amtlog.recording import ChannelInfo, Recording, Stream

# channels published only when they change: long intervals between samples are not gaps
EVENT_CHANNELS: tuple[str, ...] = (units.GEAR,)


@dataclass(frozen=True)
class _Raw:
    """A channel as read, before alignment: native samples in canonical units."""

    name: str
    source: str
    unit: str
    stream: Stream


def load_recording(path: str | Path, bed: Bed | None = None) -> Recording:
    """Read a CSV or MCAP recording into the canonical, aligned recording.

    Parameters
    ----------
    path
        A ``.mcap`` or ``.csv`` file (anything else is sniffed by its first bytes).
    bed
        Test-bed configuration: ``bed.channels`` maps columns / topics / fields and units,
        ``bed.dt_s`` is the grid step.  ``None`` means ``Bed()`` (canonical names, 10 ms).

    Returns
    -------
    Recording
        ``frame`` on the grid ``k * bed.dt_s`` (s); ``streams`` with every channel's native
        samples (time in s from the first mapped sample, canonical units).

    Raises
    ------
    InputNotFound
        ``path`` does not exist.
    BadInput
        Not a readable CSV / MCAP, empty, or no usable rows.
    MissingChannel
        A channel of :data:`amtlog.units.REQUIRED` is absent.
    """
    bed = Bed() if bed is None else bed
    p = Path(path)
    if not p.exists():
        raise InputNotFound(f"{p}: no such file")
    if p.is_dir():
        raise BadInput(f"{p}: is a directory, not a recording")
    counts: dict[str, int] = {}
    try:
        fmt = _format_of(p)
        if fmt == "mcap":
            raws, counts, warnings = _read_mcap(p, bed)
        else:
            raws, warnings = _read_csv(p, bed)
    except OSError as exc:
        raise BadInput(f"{p}: cannot read: {exc.strerror or exc}") from None
    streams = {r.name: r.stream for r in raws}
    infos = []
    stats: dict[tuple[int, bool], align.GapStats] = {}  # CSV channels share one time array
    for r in raws:
        key = (id(r.stream.t), r.name in EVENT_CHANNELS)
        if key not in stats:
            stats[key] = align.gap_stats(r.stream.t, event=key[1])
        g = stats[key]
        infos.append(
            ChannelInfo(r.name, r.source, r.unit, g.samples, g.rate_hz, g.gaps, g.longest_gap_s)
        )
    return Recording(
        path=str(p),
        format=fmt,
        dt_s=bed.dt_s,
        frame=align.align(streams, bed.dt_s),
        streams=streams,
        channels=tuple(infos),
        message_counts=counts,
        warnings=tuple(warnings),
    )


def _format_of(p: Path) -> str:
    suffix = p.suffix.lower()
    if suffix == ".mcap":
        return "mcap"
    if suffix == ".csv":
        return "csv"
    with p.open("rb") as f:
        return "mcap" if f.read(len(MAGIC)) == MAGIC else "csv"


def _unit_of(name: str, bed: Bed, p: Path) -> tuple[str, float]:
    cm = bed.channels.get(name)
    unit = cm.unit if cm is not None and cm.unit else units.CHANNEL_BY_NAME[name].unit
    try:
        return unit, units.to_canonical_factor(name, unit)
    except ValueError as exc:  # a bed from parse_bed was already checked; a hand-made one not
        raise BadInput(f"{p}: channel {name}: {exc}") from None


def _missing(p: Path, name: str, where: str) -> MissingChannel:
    return MissingChannel(f"{p}: required channel {name} not found ({where})")


# --- MCAP ------------------------------------------------------------------------------------


def _read_mcap(p: Path, bed: Bed) -> tuple[list[_Raw], dict[str, int], list[str]]:
    wanted: dict[str, FieldRequest] = {}
    for ch in units.CHANNELS:
        cm = bed.channels.get(ch.name)
        topic = cm.topic if cm is not None else None
        fld = cm.field if cm is not None and cm.field else ch.name
        wanted[ch.name] = FieldRequest(fld, topic)
    data = read_fields(p, list(wanted.values()))
    warnings = list(data.warnings)
    counts = dict(data.summary.message_counts) if data.summary else {}
    if not counts or sum(counts.values()) != sum(data.message_counts.values()):
        counts = dict(data.message_counts)
    topics = sorted({c.topic for c in data.channels.values()})

    chosen: dict[str, FieldSamples] = {}
    for ch in units.CHANNELS:
        req = wanted[ch.name]
        cands = [
            s
            for s in data.samples
            if s.path == req.path and (req.topic is None or s.topic == req.topic)
        ]
        if not cands:
            if ch.required:
                if req.topic is not None and req.topic not in topics:
                    where = f"topic {req.topic} is not in the file; topics: {', '.join(topics)}"
                else:
                    on = f"topic {req.topic}" if req.topic else "any topic"
                    where = f"no numeric field {req.path!r} on {on}"
                raise _missing(p, ch.name, where)
            continue
        cands.sort(key=lambda s: (-s.values.size, s.topic))
        best = cands[0]
        if len(cands) > 1:
            others = ", ".join(f"{s.topic} ({s.values.size})" for s in cands[1:])
            warnings.append(
                f"{p}: channel {ch.name}: field {req.path!r} is on several topics; used"
                f" {best.topic} ({best.values.size} samples), ignored {others}"
                f" (choose with [channels.{ch.name}] topic = ...)"
            )
        if best.out_of_order:
            warnings.append(
                f"{p}: channel {ch.name}: {best.out_of_order} messages on {best.topic} were out of"
                " log_time order; sorted them by log_time"
            )
        chosen[ch.name] = best

    t0 = min((int(s.log_time_ns[0]) for s in chosen.values()), default=0)
    raws = []
    for name, s in chosen.items():
        unit, factor = _unit_of(name, bed, p)
        t = (s.log_time_ns - t0).astype(np.float64) / 1e9
        v = s.values * factor if factor != 1.0 else s.values
        raws.append(_Raw(name, f"{s.topic}/{s.path}", unit, Stream(t, v)))
    return raws, counts, warnings


# --- CSV -------------------------------------------------------------------------------------


def _header(p: Path) -> list[str]:
    try:
        with p.open("r", encoding="utf-8", newline="") as f:
            for row in csv.reader(f):
                if any(c.strip() for c in row):
                    return [c.strip() for c in row]
                break
    except UnicodeDecodeError:
        raise BadInput(f"{p}: not a CSV file (not UTF-8 text)") from None
    except csv.Error as exc:
        raise BadInput(f"{p}: not a readable CSV file ({exc})") from None
    raise BadInput(f"{p}: empty CSV (no header row)")


def _read_csv(p: Path, bed: Bed) -> tuple[list[_Raw], list[str]]:
    header = _header(p)
    warnings: list[str] = []
    if units.TIME not in header:
        raise MissingChannel(f"{p}: no {units.TIME!r} column (columns: {', '.join(header)})")
    columns: dict[str, str] = {}  # canonical -> column
    for ch in units.CHANNELS:
        cm = bed.channels.get(ch.name)
        col = cm.column if cm is not None and cm.column else ch.name
        if col in header:
            columns[ch.name] = col
        elif ch.required:
            raise _missing(p, ch.name, f"no column {col!r}; columns: {', '.join(header)}")
    use = list(dict.fromkeys([units.TIME, *columns.values()]))
    try:
        df = pl.read_csv(
            p,
            columns=use,
            schema_overrides={c: pl.Float64 for c in use},
            ignore_errors=True,
            truncate_ragged_lines=True,
        )
    except (pl.exceptions.PolarsError, OSError) as exc:
        raise BadInput(f"{p}: not a readable CSV file ({str(exc).splitlines()[0]})") from None
    # header with the mapped columns renamed to canonical names; a column read twice stays one
    df = df.select([pl.col(units.TIME)] + [pl.col(c).alias(n) for n, c in columns.items()])
    if df.height == 0:
        raise BadInput(f"{p}: no data rows")

    if df[units.TIME].is_null().all():
        raise BadInput(f"{p}: no usable data rows (no row has a number in the time column)")
    for name in list(columns):
        if df[name].is_null().all():
            if units.CHANNEL_BY_NAME[name].required:
                raise _missing(p, name, f"column {columns[name]!r} holds no numbers")
            warnings.append(f"{p}: column {columns[name]!r} ({name}) holds no numbers; ignored it")
            del columns[name]
            df = df.drop(name)

    arrays = {c: df[c].to_numpy().astype(np.float64, copy=False) for c in df.columns}
    good = np.ones(df.height, dtype=bool)
    for a in arrays.values():
        good &= np.isfinite(a)
    lines = np.arange(df.height) + 2  # file line of each row: the header is line 1
    if not good.all():
        bad = int(np.count_nonzero(~good))
        first = int(lines[~good][0])
        warnings.append(
            f"{p}: dropped {bad} rows with garbage, empty or NaN values, the first at line {first}"
        )
        arrays = {c: a[good] for c, a in arrays.items()}
        lines = lines[good]
    t = arrays[units.TIME]
    if t.size == 0:
        raise BadInput(f"{p}: no usable data rows (every row has garbage or NaN values)")
    keep = _forward(t)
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
    raws = []
    for name, col in columns.items():
        unit, factor = _unit_of(name, bed, p)
        v = arrays[name] * factor if factor != 1.0 else arrays[name]
        raws.append(_Raw(name, col, unit, Stream(t, v)))
    return raws, warnings


def _forward(t: NDArray[np.float64]) -> NDArray[np.bool_]:
    """Rows whose time is later than every earlier row's: time runs forward through them."""
    keep = np.ones(t.size, dtype=bool)
    if t.size > 1:
        keep[1:] = t[1:] > np.maximum.accumulate(t)[:-1]
    return keep
