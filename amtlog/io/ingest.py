"""Ingest: a CSV or MCAP recording -> one canonical :class:`~amtlog.recording.Recording`.

Formats, mappings and what damaged input does are in docs/recordings.md.  The stage never
prints: everything a user should know about the input goes to ``Recording.warnings``.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import polars as pl
from numpy.typing import NDArray

from amtlog import align, units
from amtlog.config import Bed
from amtlog.errors import BadInput, InputNotFound, MissingChannel
from amtlog.recording import ChannelInfo, Recording, Stream, StreamBlock

if TYPE_CHECKING:
    # imported where an MCAP file is read: a CSV run need not pay for the MCAP reader
    from amtlog.io.mcap_read import FieldRequest, FieldSamples, McapScan
    from amtlog.io.tabular import CsvLayout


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
    try:
        fmt, raws, counts, warnings = _read_any(p, bed)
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
    """The format by content (:mod:`amtlog.io.detect`); text not named .csv that is one of
    amtlog's other files (JSON results, a TOML bed) is refused as such."""
    from amtlog.io.detect import format_of

    fmt = format_of(p)
    if fmt == "csv" and p.suffix.lower() != ".csv":
        with p.open("rb") as f:
            not_a_recording(p, f.read(4096))
    return fmt


def _read_any(p: Path, bed: Bed) -> tuple[str, list[_Raw], dict[str, int], list[str]]:
    """The format (by content) and its channels as read, before alignment."""
    fmt = _format_of(p)
    if fmt == "mcap":
        raws, counts, warnings = _read_mcap(p, bed)
        return fmt, raws, counts, warnings
    if fmt == "csv":
        plan = _csv_plan(p, bed)
        if plan is None:
            return fmt, *_with_counts(_read_csv(p, bed))
        return fmt, *_with_counts(_read_csv_layout(p, bed, *plan))
    if fmt == "parquet":
        return fmt, *_with_counts(_read_parquet(p, bed))
    return fmt, *_with_counts(_read_mdf(p, bed))


def _with_counts(rw: tuple[list[_Raw], list[str]]) -> tuple[list[_Raw], dict[str, int], list[str]]:
    return rw[0], {}, rw[1]


def not_a_recording(p: Path, head: bytes) -> None:
    """Raise a :class:`BadInput` that says what ``p`` is, when it is one of amtlog's other
    files (a bed or clutch TOML, a result JSON or folder) rather than a recording."""
    import tomllib

    text = head.decode("utf-8", "replace").lstrip()
    if p.suffix.lower() == ".json" or text.startswith("{"):
        raise BadInput(
            f"{p}: a JSON file, not a recording (.mcap or .csv)",
            f"results of `amtlog estimate` are read by `amtlog report {p}`",
        )
    toml_like = p.suffix.lower() == ".toml"
    if not toml_like:
        try:
            toml_like = bool(tomllib.loads(head.decode("utf-8")))
        except (tomllib.TOMLDecodeError, UnicodeDecodeError):
            toml_like = False  # a partial head may not parse: the suffix decides then
    if toml_like:
        raise BadInput(
            f"{p}: a TOML file (a bed or clutch file?), not a recording (.mcap or .csv)",
            f"give a bed file as --bed {p} and the recordings as arguments, e.g.\n"
            f"amtlog estimate run.mcap --bed {p}",
        )


def _unit_of(name: str, bed: Bed, p: Path, in_file: str | None = None) -> tuple[str, float]:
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


def _missing(p: Path, name: str, where: str) -> MissingChannel:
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


def _mcap_mapping() -> list[str]:
    return ['topic = "TOPIC"', 'field = "FIELD"']


def _missing_where(
    name: str, req: FieldRequest, topics: Sequence[str], unread: dict[str, str] | None = None
) -> str:
    """Why a required MCAP channel's (topic, field) holds no number ("" when it was
    looked for under its own name on any topic); ``unread`` names the topics whose messages
    could not be read at all (topic -> why), the likely reason."""
    unread = unread or {}
    if req.topic is not None and req.topic in unread:
        return (
            f"topic {req.topic} cannot be read: {unread[req.topic]}"
            f" (amtlog reads MCAP messages in {', '.join(_read_encodings())})"
        )
    if req.topic is None and req.path == name:
        return ""
    if req.topic is not None and req.topic not in topics:
        return f"topic {req.topic} is not in the file"
    on = f"topic {req.topic}" if req.topic else "any topic"
    return f"no numeric field {req.path!r} on {on}"


def _topics_where(topics: Sequence[str], unread: dict[str, str]) -> str:
    """The topics of a file, and those whose messages could not be read, and why."""
    where = f"topics: {', '.join(topics)}" if topics else "the file has no topic"
    if unread:
        where += "; not read: " + "; ".join(f"{t}: {w}" for t, w in sorted(unread.items()))
    return where


def _read_encodings() -> tuple[str, ...]:
    from amtlog.io.mcap_decode import READ_ENCODINGS

    return READ_ENCODINGS


# --- MCAP ------------------------------------------------------------------------------------


def _mcap_requests(bed: Bed) -> dict[str, FieldRequest]:
    from amtlog.io.mcap_read import FieldRequest

    wanted: dict[str, FieldRequest] = {}
    for ch in units.CHANNELS:
        cm = bed.channels.get(ch.name)
        topic = cm.topic if cm is not None else None
        fld = cm.field if cm is not None and cm.field else ch.name
        wanted[ch.name] = FieldRequest(fld, topic)
    return wanted


def recording_origin_ns(path: str | Path, bed: Bed | None = None) -> int:
    """The instant (ns, the file's clock) that is t = 0 s of the recording as read: an MCAP
    file's earliest log_time of a mapped channel; 0 for the other formats (their time is
    counted from the first row or sample).  Reads no values of a JSON MCAP (a scan)."""
    bed = Bed() if bed is None else bed
    p = Path(path)
    if _format_of(p) != "mcap":
        return 0
    if _decoded_channels(p):
        return _read_mcap_origin(p, bed)[3]
    blocks = _McapBlocks(p, bed, 600.0)
    topics = {t for t, _ in blocks.chosen.values()}
    cids = {c for c, ch in blocks.scan.channels.items() if ch.topic in topics}
    firsts = [t for pc in blocks.scan.pieces for c, t in pc.first_ns.items() if c in cids]
    return min(firsts, default=0)


def _read_mcap(p: Path, bed: Bed) -> tuple[list[_Raw], dict[str, int], list[str]]:
    raws, counts, warnings, _t0 = _read_mcap_origin(p, bed)
    return raws, counts, warnings


def _read_mcap_origin(p: Path, bed: Bed) -> tuple[list[_Raw], dict[str, int], list[str], int]:
    from amtlog.io.mcap_decode import read_fields_with

    wanted = _mcap_requests(bed)
    data, reader = read_fields_with(p, list(wanted.values()))
    unread = reader.unreadable_topics()
    warnings = list(data.warnings)
    counts = dict(data.summary.message_counts) if data.summary else {}
    if not counts or sum(counts.values()) != sum(data.message_counts.values()):
        counts = dict(data.message_counts)
    topics = sorted({c.topic for c in data.channels.values()})

    chosen: dict[str, FieldSamples] = {}
    missing: list[tuple[str, str]] = []
    for ch in units.CHANNELS:
        req = wanted[ch.name]
        cands = [
            s
            for s in data.samples
            if s.path == req.path and (req.topic is None or s.topic == req.topic)
        ]
        if not cands:
            if ch.required:
                missing.append((ch.name, _missing_where(ch.name, req, topics, unread)))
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
    if missing and reader.unavailable:  # not "not found": a package is missing
        lost = sorted(t for t, why in unread.items() if why.startswith("message encoding"))
        raise BadInput(
            f"{p}: topic{'s' if len(lost) > 1 else ''} {', '.join(lost)} cannot be read:"
            f" {reader.unavailable}",
            "they are dependencies of amtlog: reinstalling it (pip install amtlog) brings them",
        )
    if missing:
        raise missing_channels(p, missing, _topics_where(topics, unread), _mcap_mapping())

    t0 = min((int(s.log_time_ns[0]) for s in chosen.values()), default=0)
    raws = []
    for name, s in chosen.items():
        unit, factor = _unit_of(name, bed, p)
        t = (s.log_time_ns - t0).astype(np.float64) / 1e9
        v = s.values * factor if factor != 1.0 else s.values
        t, v, notes = _sane_samples(p, name, s.topic, t, s.log_time_ns, v, bed)
        warnings.extend(notes)
        raws.append(_Raw(name, f"{s.topic}/{s.path}", unit, Stream(t, v)))
    return raws, counts, warnings, t0


def _sane_samples(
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
    late, bad = _insane(name, t, v, bed)

    def when(m: NDArray[np.bool_]) -> str:
        return f"log_time {int(lt[m][0])} ns" if lt is not None else f"t = {float(t[m][0]):.6g} s"

    if late.any():
        at = f"{when(late)} on {topic}"
        notes.append(_late_note(p, int(np.count_nonzero(late)), at, bed, name))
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


def _insane(
    name: str, t: NDArray[np.float64], v: NDArray[np.float64], bed: Bed
) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
    """Samples beyond the longest recording (``t`` in s from its first sample), and the others
    whose value is not finite or, for gear, not an integer's."""
    late = t > align.max_span_s(bed.dt_s)
    bad = ~np.isfinite(v)
    if name == units.GEAR:
        bad |= np.abs(v) > align.MAX_GEAR
    return late, bad & ~late


# --- CSV -------------------------------------------------------------------------------------


def _listed(header: Sequence[str], limit: int = 200) -> str:
    """The header's columns for a message: one line, and short (a binary file's header is
    anything)."""
    text = ", ".join(header)
    text = text.encode("unicode_escape").decode("ascii")  # no newline, no control byte
    return text if len(text) <= limit else text[:limit] + f"... ({len(header)} columns)"


def _header(p: Path) -> list[str]:
    from amtlog.io.tabular import refuse_bare_cr

    with p.open("rb") as f:
        refuse_bare_cr(p, f.read(1 << 16))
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


def _csv_columns(p: Path, bed: Bed) -> tuple[dict[str, str], list[str]]:
    """The header's column for each canonical channel (in canonical order), and the columns
    to read (time first); a missing time or required column is an error listing the header."""
    columns = _table_columns(p, bed, _header(p), units.TIME)
    return columns, list(dict.fromkeys([units.TIME, *columns.values()]))


def _table_columns(
    p: Path, bed: Bed, header: Sequence[str], time_col: str | None
) -> dict[str, str]:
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


def _read_csv(p: Path, bed: Bed) -> tuple[list[_Raw], list[str]]:
    warnings: list[str] = []
    columns, use = _csv_columns(p, bed)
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
    return _table_raws(p, bed, df, columns, {}, 2, warnings)


def _table_raws(
    p: Path,
    bed: Bed,
    df: pl.DataFrame,
    columns: dict[str, str],
    file_units: dict[str, str],
    first_line: int,
    warnings: list[str],
    time_factor: float = 1.0,
) -> tuple[list[_Raw], list[str]]:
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
                raise _missing(p, name, f"column {columns[name]!r} holds no numbers")
            warnings.append(f"{p}: column {columns[name]!r} ({name}) holds no numbers; ignored it")
            del columns[name]
            df = df.drop(name)

    arrays = {c: df[c].to_numpy().astype(np.float64, copy=False) for c in df.columns}
    good = _usable_rows(arrays)
    lines = np.arange(df.height) + first_line  # file line of each row
    if not good.all():
        bad = int(np.count_nonzero(~good))
        first = int(lines[~good][0])
        cells = _bad_cells(arrays, good, {units.TIME: units.TIME, **columns})
        warnings.append(
            f"{p}: dropped {bad} rows with garbage, empty or NaN values"
            f" ({_per_column(cells)}), the first at line {first}"
        )
        arrays = {c: a[good] for c, a in arrays.items()}
        lines = lines[good]
    t = arrays[units.TIME]
    if t.size == 0:
        raise BadInput(f"{p}: no usable data rows (every row has garbage or NaN values)")
    late = (t - t[0]) * time_factor > align.max_span_s(bed.dt_s)
    if late.any():
        warnings.append(_late_note(p, int(np.count_nonzero(late)), int(lines[late][0]), bed))
        arrays = {c: a[~late] for c, a in arrays.items()}
        lines = lines[~late]
        t = arrays[units.TIME]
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
    if time_factor != 1.0:
        t = t * time_factor
    raws = []
    for name, col in columns.items():
        unit, factor = _unit_of(name, bed, p, file_units.get(col))
        v = arrays[name] * factor if factor != 1.0 else arrays[name]
        raws.append(_Raw(name, col, unit, Stream(t, v)))
    return raws, warnings


# --- CSV as other tools write it, Parquet, MDF4 (amtlog.io.tabular) ---------------------------


def _csv_plan(p: Path, bed: Bed) -> tuple[CsvLayout, float, str | None] | None:
    """None for a plain CSV (comma, '.', a header with ``time`` in s): the streaming reader's;
    else the layout, the factor of its time column to s and a warning if it was guessed."""
    from amtlog.io.tabular import csv_layout, time_factor

    layout = csv_layout(p, bed)
    factor, _unit, note = 1.0, "s", None
    if layout.time_column is not None:
        factor, _unit, note = time_factor(
            p, layout.time_column, np.asarray(layout.first_times), layout.time_unit, bed
        )
    if layout.plain and factor == 1.0 and note is None:
        return None
    return layout, factor, note


def _read_csv_layout(
    p: Path, bed: Bed, layout: CsvLayout, factor: float, note: str | None
) -> tuple[list[_Raw], list[str]]:
    from amtlog.io.tabular import read_csv_table

    columns = _table_columns(p, bed, layout.header, layout.time_column)
    df = read_csv_table(p, bed, layout)
    assert layout.time_column is not None
    df = df.select(
        [pl.col(layout.time_column).alias(units.TIME)]
        + [pl.col(c).alias(n) for n, c in columns.items()]
    )
    warnings = [note] if note else []
    first = 3 if layout.units_row else 2
    return _table_raws(p, bed, df, columns, layout.units, first, warnings, factor)


def _read_parquet(p: Path, bed: Bed) -> tuple[list[_Raw], list[str]]:
    from amtlog.io.tabular import TIME_NAMES, read_parquet_table, sole_temporal, time_factor

    table = read_parquet_table(p)
    df = table.frame
    tmap = bed.channels.get(units.TIME)
    time_col = (
        tmap.column
        if tmap is not None and tmap.column
        else next((n for n in TIME_NAMES if n in table.columns), None)
        or sole_temporal(table.temporal)
    )
    warnings = _not_numeric(p, bed, table.other, time_col)
    columns = _table_columns(p, bed, df.columns, time_col)  # text ones: said above
    assert time_col is not None
    if time_col in table.temporal:  # a Datetime or Duration carries its unit: now seconds
        unit: str | None = "s"
        if tmap is not None and tmap.unit and tmap.unit != "s":
            warnings.append(
                f"{p}: time column {time_col!r} is {table.temporal[time_col]}, which carries"
                f" its own unit; [channels.time] unit = {tmap.unit!r} does not apply to it"
            )
    else:
        unit = tmap.unit if tmap is not None and tmap.unit else None
    t = df[time_col].to_numpy()
    factor, _u, note = time_factor(p, time_col, t[:50], unit, bed)
    df = df.select(
        [pl.col(time_col).alias(units.TIME)] + [pl.col(c).alias(n) for n, c in columns.items()]
    )
    warnings += [note] if note else []
    return _table_raws(p, bed, df, columns, {}, 1, warnings, factor)


def _not_numeric(p: Path, bed: Bed, other: dict[str, str], time_col: str | None) -> list[str]:
    """A mapped column that is there but holds no numbers (text, lists): said so, with its
    type, rather than "not found": for the time or a required channel an error (exit 6),
    for an optional one a warning (the channel is then absent, as for a CSV)."""
    wanted = {units.TIME: time_col} if time_col is not None else {}
    for ch in units.CHANNELS:
        cm = bed.channels.get(ch.name)
        wanted[ch.name] = cm.column if cm is not None and cm.column else ch.name
    warnings = []
    for name, col in wanted.items():
        if col not in other:
            continue
        if name != units.TIME and not units.CHANNEL_BY_NAME[name].required:
            warnings.append(
                f"{p}: column {col!r} ({name}) is not numeric ({other[col]}); ignored it"
            )
        else:
            what = "the time" if name == units.TIME else f"channel {name}"
            kinds = "numbers, or a Datetime or Duration" if name == units.TIME else "numbers"
            raise MissingChannel(
                f"{p}: column {col!r} ({what}) is there but is not numeric ({other[col]});"
                f" amtlog reads it from {kinds}",
                "write the column as numbers (for the gear: integers), or map another"
                f' with [channels.{name}] column = "..." (docs/recordings.md)',
            )
    return warnings


def _read_mdf(p: Path, bed: Bed) -> tuple[list[_Raw], list[str]]:
    """MDF channels by name, each on its own group's time base (as MCAP topics are)."""
    from amtlog.io.tabular import read_mdf

    table = read_mdf(p)
    names = [c.name for c in table.columns.values()]
    chosen = {}
    missing: list[tuple[str, str]] = []
    for ch in units.CHANNELS:
        cm = bed.channels.get(ch.name)
        col = cm.column if cm is not None and cm.column else ch.name
        if col in table.columns:
            chosen[ch.name] = table.columns[col]
        elif ch.required:
            if col in table.unreadable:
                why = f"MDF channel {col!r} cannot be read: {table.unreadable[col]}"
            else:
                why = "" if col == ch.name else f"no MDF channel {col!r}"
            missing.append((ch.name, why))
    if missing:
        where = f"MDF channels: {', '.join(names)}"
        if table.unreadable:
            where += "; not read: " + "; ".join(f"{n!r}: {w}" for n, w in table.unreadable.items())
        raise missing_channels(p, missing, where, ['column = "CHANNEL NAME"'])
    warnings = list(table.warnings)
    finite = {n: np.isfinite(c.t) & np.isfinite(c.values) for n, c in chosen.items()}
    t0 = min((float(c.t[finite[n]][0]) for n, c in chosen.items() if finite[n].any()), default=0.0)
    raws = []
    for name, c in chosen.items():
        t, v, notes = _sane_samples(
            p,
            name,
            f"MDF group {c.group}",
            c.t[finite[name]] - t0,
            None,
            c.values[finite[name]],
            bed,
        )
        warnings.extend(notes)
        fwd = _forward(t)
        if not fwd.all():
            warnings.append(
                f"{p}: MDF channel {c.name!r}: {int(np.count_nonzero(~fwd))} samples not later"
                " than an earlier one; dropped them"
            )
            t, v = t[fwd], v[fwd]
        unit, factor = _unit_of(name, bed, p, c.unit)
        raws.append(
            _Raw(name, f"{c.group}/{c.name}", unit, Stream(t, v * factor if factor != 1.0 else v))
        )
    return raws, warnings


def _whole_blocks(raws: list[_Raw], warnings: list[str], block_s: float) -> Iterator[StreamBlock]:
    """Blocks cut from channels read whole (formats without a streaming reader), on the
    block edges of the streaming readers."""
    streams = {r.name: r.stream for r in raws}
    order = [n for n in units.CHANNEL_BY_NAME if n in streams]
    pos = dict.fromkeys(order, 0)
    t_from = 0.0
    first = True
    while True:
        nxt = [float(streams[n].t[pos[n]]) for n in order if pos[n] < streams[n].t.size]
        t_to = _grid_above(max(min(nxt), t_from) if nxt else t_from, block_s)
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


def _usable_rows(arrays: dict[str, NDArray[np.float64]]) -> NDArray[np.bool_]:
    """Rows whose every value is a finite number, and whose gear (if any) is an integer's."""
    good = np.ones(next(iter(arrays.values())).size, dtype=bool)
    for a in arrays.values():
        good &= np.isfinite(a)
    if units.GEAR in arrays:
        good &= np.abs(arrays[units.GEAR]) <= align.MAX_GEAR
    return good


def _bad_cells(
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


def _per_column(cells: dict[str, int]) -> str:
    """``column 'a': 2, 'b': 1`` (most first): which channels held the bad values."""
    items = sorted(cells.items(), key=lambda kv: (-kv[1], kv[0]))
    return "column " + ", ".join(f"{c!r}: {n}" for c, n in items)


def _late_note(p: Path, n: int, where: int | str, bed: Bed, channel: str | None = None) -> str:
    """The warning for samples dropped because they lie beyond the longest recording."""
    at = f"line {where}" if isinstance(where, int) else where
    what = "rows" if isinstance(where, int) else "samples"
    on = f" channel {channel}:" if channel else ""
    return (
        f"{p}:{on} dropped {n} {what} more than {align.max_span_s(bed.dt_s):.6g} s after the"
        f" recording's first (the first at {at}): a recording spans at most"
        f" {align.MAX_GRID_STEPS} steps of [sampling] dt_s"
    )


def _forward(t: NDArray[np.float64]) -> NDArray[np.bool_]:
    """Rows whose time is later than every earlier row's: time runs forward through them."""
    keep = np.ones(t.size, dtype=bool)
    if t.size > 1:
        keep[1:] = t[1:] > np.maximum.accumulate(t)[:-1]
    return keep


# --- reading in blocks -----------------------------------------------------------------------


def iter_blocks(
    path: str | Path, bed: Bed | None = None, block_s: float = 600.0
) -> Iterator[StreamBlock]:
    """Read a recording in consecutive time blocks, in memory that does not grow with its length.

    The blocks concatenated channel by channel are exactly ``load_recording(path, bed).streams``
    (same channels, samples, time origin); their warnings together are its warnings.

    Parameters
    ----------
    path, bed
        As :func:`load_recording`.
    block_s
        Length of a block (s of recording).  Block edges are at multiples of ``block_s``; a
        stretch without any sample is one block.

    Yields
    ------
    StreamBlock
        Every channel of the recording in every block (possibly without samples).

    Raises
    ------
    InputNotFound, BadInput, MissingChannel
        As :func:`load_recording`.  Raised when called, before any block, except what only
        the whole file shows (a CSV whose rows are all bad, a required CSV column holding no
        number): raised before the first block, since no block can be complete before then.
    """
    if not (block_s > 0 and math.isfinite(block_s)):
        raise ValueError(f"block_s must be a positive number of seconds, not {block_s!r}")
    bed = Bed() if bed is None else bed
    streamed = described_blocks(path, bed, block_s)
    if streamed is not None:
        return streamed.blocks
    p = Path(path)
    try:
        # no streaming reader for this format (yet): read whole, hand out in blocks
        _fmt, raws, _counts, warnings = _read_any(p, bed)
        return _whole_blocks(raws, warnings, block_s)
    except OSError as exc:
        raise BadInput(f"{p}: cannot read: {exc.strerror or exc}") from None


@dataclass(frozen=True)
class DescribedBlocks:
    """:func:`iter_blocks`' blocks with what they do not carry, for ``amtlog info``."""

    format: str
    sources: dict[str, tuple[str, str]]  # channel -> (where in the file, its unit there)
    message_counts: dict[str, int]  # by topic (MCAP; empty for CSV)
    blocks: Iterator[StreamBlock]


def described_blocks(
    path: str | Path, bed: Bed | None = None, block_s: float = 600.0
) -> DescribedBlocks | None:
    """As :func:`iter_blocks`, with each channel's source and unit as
    :func:`load_recording`'s ``channels`` give them, for the files read in bounded memory
    (JSON MCAP, plain CSV); None for the others, which are read whole."""
    bed = Bed() if bed is None else bed
    p = Path(path)
    if not p.exists():
        raise InputNotFound(f"{p}: no such file")
    if p.is_dir():
        raise BadInput(f"{p}: is a directory, not a recording")
    try:
        fmt = _format_of(p)
        if fmt == "mcap" and not _decoded_channels(p):
            mb = _McapBlocks(p, bed, block_s)
            src = {n: (f"{t}/{pa}", _unit_of(n, bed, p)[0]) for n, (t, pa) in mb.chosen.items()}
            return DescribedBlocks(fmt, src, dict(mb.scan.message_counts), _guard(p, mb.blocks()))
        if fmt == "csv" and _csv_plan(p, bed) is None:
            plan = _CsvPlan.of(p, bed)
            src = {n: (c, _unit_of(n, bed, p)[0]) for n, c in plan.columns.items()}
            return DescribedBlocks(fmt, src, {}, _guard(p, _csv_blocks(p, bed, block_s, plan)))
    except OSError as exc:
        raise BadInput(f"{p}: cannot read: {exc.strerror or exc}") from None
    return None


def _decoded_channels(p: Path) -> bool:
    """Whether an MCAP file has protobuf or CDR channels (or no summary to tell): those are
    read whole by :mod:`amtlog.io.mcap_decode`, not by the streaming JSON reader."""
    from amtlog.io.mcap_decode import DECODED_ENCODINGS
    from amtlog.io.mcap_read import read_summary

    summary = read_summary(p)
    if summary is None:
        return False
    return any(c.message_encoding in DECODED_ENCODINGS for c in summary.channels.values())


def _guard(p: Path, blocks: Iterator[StreamBlock]) -> Iterator[StreamBlock]:
    try:
        yield from blocks
    except OSError as exc:
        raise BadInput(f"{p}: cannot read: {exc.strerror or exc}") from None


def _grid_above(t: float, block_s: float) -> float:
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


class _Order:
    """Counts, as read_fields does over the file's order, samples whose log_time is earlier
    than one before them, while the pieces arrive in another order."""

    def __init__(self, never: set[int]) -> None:
        self.next = 0
        self.max: int | None = None
        self.back = 0
        self.never = never  # piece numbers that hold no sample of this field
        self.pending: dict[int, tuple[int | None, NDArray[np.int64], int]] = {}

    def add(self, number: int, lt: NDArray[np.int64]) -> None:
        if lt.size:
            pm = np.maximum.accumulate(lt)
            rec = np.ones(lt.size, dtype=bool)
            rec[1:] = lt[1:] >= pm[:-1]
            self._pend(number, int(pm[-1]), lt[rec], int(np.count_nonzero(~rec)))
        else:
            self._pend(number, None, lt, 0)

    def add_many(
        self, numbers: list[int], lt: NDArray[np.int64], pieces: NDArray[np.int64]
    ) -> None:
        """:meth:`add` for each of ``numbers``, its samples those of ``lt`` whose ``pieces``
        is that number (in their order): a few array operations for all the pieces at once,
        since a file of small chunks has thousands of them."""
        order = np.argsort(pieces, kind="stable")
        lt_s, pc_s = lt[order], pieces[order]
        cut = np.flatnonzero(pc_s[1:] != pc_s[:-1]) + 1
        starts = np.concatenate(([0], cut)).astype(np.int64) if lt.size else cut
        ends = np.concatenate((cut, [lt.size])).astype(np.int64) if lt.size else cut
        down = np.zeros(lt.size, dtype=bool)
        down[1:] = lt_s[1:] < lt_s[:-1]
        down[starts] = False  # a piece's first sample follows no sample of its piece
        unordered = set(pc_s[down].tolist())
        spans = {
            g: (a, b)
            for g, a, b in zip(pc_s[starts].tolist(), starts.tolist(), ends.tolist(), strict=True)
        }
        empty = lt[:0]
        for number in numbers:
            a, b = spans.get(number, (0, 0))
            if a == b:
                self._pend(number, None, empty, 0)
            elif number in unordered:
                self.add(number, lt_s[a:b])
            else:  # in order: every sample is a record, the last is the largest
                self._pend(number, int(lt_s[b - 1]), lt_s[a:b], 0)

    def _pend(self, number: int, mx: int | None, records: NDArray[np.int64], inner: int) -> None:
        self.pending[number] = (mx, records, inner)
        while True:
            if self.next in self.pending:
                mx, records, inner = self.pending.pop(self.next)
                self.back += inner
                if self.max is not None and records.size and records[0] < self.max:
                    self.back += int(np.searchsorted(records, self.max, side="left"))
                if mx is not None:
                    self.max = mx if self.max is None else max(self.max, mx)
            elif self.next not in self.never:
                break
            self.next += 1


@dataclass
class _Buffered:
    """Samples read and not yet handed out: log_time (ns), value, piece number."""

    lt: list[NDArray[np.int64]] = field(default_factory=list)
    v: list[NDArray[np.float64]] = field(default_factory=list)
    piece: list[NDArray[np.int64]] = field(default_factory=list)

    def first(self) -> int | None:
        m = [int(a.min()) for a in self.lt if a.size]
        return min(m) if m else None

    def sorted(self) -> tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.int64]]:
        """In load_recording's order: by log_time, ties in the file's order."""
        if not self.lt:
            e = np.empty(0, dtype=np.int64)
            return e, np.empty(0, dtype=np.float64), e
        lt, v, pc = np.concatenate(self.lt), np.concatenate(self.v), np.concatenate(self.piece)
        if len(self.lt) > 1 or lt.size > 1:
            order = np.lexsort((pc, lt))  # stable: within a piece, the message order
            lt, v, pc = lt[order], v[order], pc[order]
        self.lt, self.v, self.piece = [lt], [v], [pc]
        return lt, v, pc


_AHEAD = 256  # pieces the MCAP reader may decompress ahead of the one it reads


class _McapBlocks:
    """An MCAP file in blocks: a scan (no values) decides channels, then the pieces are read
    in the order of their earliest log_time, and a block is handed out once no unread piece
    can hold a sample in it."""

    def __init__(self, p: Path, bed: Bed, block_s: float) -> None:
        from amtlog.io.mcap_read import index_scan, scan

        self.p, self.bed, self.block_s = p, bed, block_s
        self.wanted = _mcap_requests(bed)
        requests = list(self.wanted.values())
        self.scan: McapScan = index_scan(p, requests) or scan(p, requests)
        self.warnings = list(self.scan.warnings)
        self.chosen = self._choose()  # channel name -> (topic, path)
        self.factor = {n: _unit_of(n, bed, p)[1] for n in self.chosen}
        # per channel: kind ("late", "bad") -> (count, (log_time, value) of the first)
        self.insane: dict[str, dict[str, tuple[int, tuple[int, float]]]] = {}

    def _choose(self) -> dict[str, tuple[str, str]]:
        from amtlog.io.mcap_read import FieldRequest, count_samples

        sc, p = self.scan, self.p
        topics = sorted({c.topic for c in sc.channels.values()})
        cands: dict[str, list[tuple[str, str]]] = {}
        for ch in units.CHANNELS:
            req = self.wanted[ch.name]
            cands[ch.name] = sorted(
                k for k in sc.present if k[1] == req.path and req.topic in (None, k[0])
            )
        several = {k for c in cands.values() if len(c) > 1 for k in c}
        counts: dict[tuple[str, str], int] = {}
        if several:  # a full read of those topics: only when a choice depends on it
            counts = count_samples(p, [FieldRequest(pa, t) for t, pa in sorted(several)])
        chosen: dict[str, tuple[str, str]] = {}
        missing: list[tuple[str, str]] = []
        for ch in units.CHANNELS:
            req = self.wanted[ch.name]
            c = cands[ch.name]
            if not c:
                if ch.required:
                    missing.append((ch.name, _missing_where(ch.name, req, topics, self._unread())))
                continue
            if len(c) > 1:
                c = sorted(c, key=lambda k: (-counts.get(k, 0), k[0]))
                best = c[0]
                others = ", ".join(f"{t} ({counts.get((t, pa), 0)})" for t, pa in c[1:])
                self.warnings.append(
                    f"{p}: channel {ch.name}: field {req.path!r} is on several topics; used"
                    f" {best[0]} ({counts.get(best, 0)} samples), ignored {others}"
                    f" (choose with [channels.{ch.name}] topic = ...)"
                )
            chosen[ch.name] = c[0]
        if missing:
            where = _topics_where(topics, self._unread())
            raise missing_channels(p, missing, where, _mcap_mapping())
        return chosen

    def _unread(self) -> dict[str, str]:
        from amtlog.io.mcap_decode import READ_ENCODINGS

        return {
            ch.topic: f"message encoding {ch.message_encoding!r} is not one amtlog reads"
            for ch in self.scan.channels.values()
            if ch.message_encoding not in READ_ENCODINGS
        }

    def blocks(self) -> Iterator[StreamBlock]:  # noqa: C901 (the block loop with its carry and damage handling)
        from amtlog.io.mcap_read import PieceReader

        sc, block_s = self.scan, self.block_s
        chosen_topics = {t for t, _ in self.chosen.values()}
        chosen_cids = {c for c, ch in sc.channels.items() if ch.topic in chosen_topics}
        to_read = [pc for pc in sc.pieces if pc.first_ns]
        keyed = []
        for pc in to_read:
            firsts = [t for c, t in pc.first_ns.items() if c in chosen_cids]
            keyed.append((min(firsts) if firsts else None, pc))
        # pieces without a chosen channel are read last (for their count of bad JSON only)
        keyed.sort(key=lambda kp: (kp[0] is None, kp[0] or 0, kp[1].number))
        unread = {pc.number for pc in sc.pieces} - {pc.number for pc in to_read}
        by_key: dict[tuple[str, str], list[str]] = {}
        for name, k in self.chosen.items():
            by_key.setdefault(k, []).append(name)
        orders = {k: _Order(unread) for k in by_key}
        buf = {name: _Buffered() for name in self.chosen}
        reader = PieceReader(self.p, list(self.wanted.values()), sc, set(by_key))
        self.t0: int | None = None
        self.t_from = 0.0
        self.first_out = True
        read_since: list[int] = []

        def absorb() -> None:
            new: dict[tuple[str, str], list[tuple[NDArray[np.int64], NDArray[np.int64]]]] = {}
            for (cid, path), parts in reader.sync().items():
                key = (sc.channels[cid].topic, path)
                if key not in by_key:
                    continue
                for lt, v, pcs in parts:
                    new.setdefault(key, []).append((lt, pcs))
                    for name in by_key[key]:
                        b = buf[name]
                        b.lt.append(lt)
                        b.v.append(v)
                        b.piece.append(pcs)
            for key, order in orders.items():
                got = new.get(key, [])
                lts = np.concatenate([a for a, _ in got]) if got else np.empty(0, np.int64)
                pcs = np.concatenate([b for _, b in got]) if got else np.empty(0, np.int64)
                order.add_many(read_since, lts, pcs)
            read_since.clear()

        try:
            for i, (_key, piece) in enumerate(keyed):
                reader.read(piece, ahead=[pc for _k, pc in keyed[i + 1 : i + 1 + _AHEAD]])
                read_since.append(piece.number)
                bound = keyed[i + 1][0] if i + 1 < len(keyed) else None
                if bound is None:  # nothing unread can hold a sample: the rest is one go
                    continue
                if self.t0 is None or self._secs(bound) >= self.t_from + block_s:
                    absorb()
                    if self.t0 is None:
                        firsts = [f for b in buf.values() if (f := b.first()) is not None]
                        if firsts and min(firsts) <= bound:
                            self.t0 = min(firsts)
                    if self.t0 is not None:
                        yield from self._emit(buf, bound, [])
            absorb()
            if self.t0 is None:
                self.t0 = min((f for b in buf.values() if (f := b.first()) is not None), default=0)
            final = [*reader.damage_warnings, *reader.unreadable_warnings]
            for name, key in self.chosen.items():
                if orders[key].back:
                    final.append(
                        f"{self.p}: channel {name}: {orders[key].back} messages on {key[0]} were"
                        " out of log_time order; sorted them by log_time"
                    )
            yield from self._emit(buf, None, final)
        finally:
            reader.close()

    def _secs(self, ns: int) -> float:
        assert self.t0 is not None
        # Python integers: a chunk index's start time may be anything up to 2^64 - 1 ns
        return (int(ns) - int(self.t0)) / 1e9

    def _drop_insane(
        self, name: str, t: NDArray[np.float64], lt: NDArray[np.int64], v: NDArray[np.float64]
    ) -> NDArray[np.bool_] | None:
        """Samples to drop as load_recording does (:func:`_sane_samples`), counted."""
        late, bad = _insane(name, t, v, self.bed)
        if not (late.any() or bad.any()):
            return None
        notes = self.insane.setdefault(name, {})
        for kind, m in (("late", late), ("bad", bad)):
            if m.any():
                idx = np.flatnonzero(m)
                i = int(idx[np.argmin(lt[idx])])
                first = (int(lt[i]), float(v[i]))
                n = int(np.count_nonzero(m))
                if kind in notes:
                    n0, first0 = notes[kind]
                    n, first = n + n0, min(first0, first, key=lambda f: f[0])
                notes[kind] = (n, first)
        return late | bad

    def _insane_notes(self) -> list[str]:
        out = []
        for name, notes in self.insane.items():
            topic = self.chosen[name][0]
            if "late" in notes:
                n, (lt, _v) = notes["late"]
                where = f"log_time {lt} ns on {topic}"
                out.append(_late_note(self.p, n, where, self.bed, name))
            if "bad" in notes:
                n, (lt, v) = notes["bad"]
                out.append(
                    f"{self.p}: channel {name}: dropped {n} samples on {topic} whose value is"
                    f" not a finite number or, for gear, not an integer's (the first {v!r} at"
                    f" log_time {lt} ns)"
                )
        return out

    def _emit(
        self, buf: dict[str, _Buffered], bound: int | None, final_warnings: list[str]
    ) -> Iterator[StreamBlock]:
        """Hand out the blocks that no unread piece can add to (all of them: ``bound`` None)."""
        t0 = self.t0 if self.t0 is not None else 0
        bound_s = math.inf if bound is None else self._secs(bound)
        data = {}
        for name, b in buf.items():
            lt, v, pc = b.sorted()
            t = (lt - t0).astype(np.float64) / 1e9
            drop = self._drop_insane(name, t, lt, v)
            if drop is not None:
                t, lt, v, pc = t[~drop], lt[~drop], v[~drop], pc[~drop]
                b.lt, b.v, b.piece = [lt], [v], [pc]
            data[name] = (t, lt, v, pc)
        if bound is None:
            final_warnings = final_warnings + self._insane_notes()
        while True:
            nxt = [d[0][0] for d in data.values() if d[0].size]
            if not nxt:
                if bound is not None:
                    return
                t_to = _grid_above(self.t_from, self.block_s)
            else:
                t_to = _grid_above(max(min(nxt), self.t_from), self.block_s)
            if t_to > bound_s:
                return
            streams, rest = {}, False
            for name, (t, lt, v, pc) in data.items():
                i = int(np.searchsorted(t, t_to, side="left"))
                f = self.factor[name]
                streams[name] = Stream(t[:i], v[:i] * f if f != 1.0 else v[:i])
                data[name] = (t[i:], lt[i:], v[i:], pc[i:])
                rest = rest or i < t.size
            last = bound is None and not rest
            warnings: list[str] = []
            if self.first_out:
                warnings, self.warnings, self.first_out = self.warnings, [], False
            if last:
                warnings = warnings + final_warnings
            yield StreamBlock(
                streams={n: streams[n] for n in units.CHANNEL_BY_NAME if n in streams},
                t_from_s=self.t_from,
                t_to_s=t_to,
                final=last,
                warnings=tuple(warnings),
            )
            self.t_from = t_to
            for name, b in buf.items():
                _t, lt, v, pc = data[name]
                b.lt, b.v, b.piece = [lt], [v], [pc]
            if last:
                return


_CSV_BATCH_BYTES = 4 * 1024 * 1024


@dataclass(frozen=True)
class _CsvPlan:
    """What the header (and, for optional columns, a streaming pass) says before any row."""

    columns: dict[str, str]  # canonical -> column, in canonical order
    use: list[str]
    warnings: tuple[str, ...]

    @staticmethod
    def of(p: Path, bed: Bed) -> _CsvPlan:
        columns, use = _csv_columns(p, bed)
        # an optional column holding no number is no channel at all: only the whole file says
        optional = [n for n in columns if not units.CHANNEL_BY_NAME[n].required]
        warnings: list[str] = []
        if optional:
            try:
                any_number = (
                    _scan_csv(p, use)
                    .select([pl.col(columns[n]).is_not_null().any().alias(n) for n in optional])
                    .collect(engine="streaming")
                )
            except (pl.exceptions.PolarsError, OSError) as exc:
                first = str(exc).splitlines()[0]
                raise BadInput(f"{p}: not a readable CSV file ({first})") from None
            for n in optional:
                if not any_number[n][0]:
                    col = columns[n]
                    warnings.append(f"{p}: column {col!r} ({n}) holds no numbers; ignored it")
                    del columns[n]
        return _CsvPlan(columns, use, tuple(warnings))


def _scan_csv(p: Path, use: list[str]) -> pl.LazyFrame:
    return pl.scan_csv(
        p,
        schema_overrides={c: pl.Float64 for c in use},
        ignore_errors=True,
        truncate_ragged_lines=True,
    ).select(use)


def _csv_batches(p: Path, use: list[str], select: list[pl.Expr]) -> Iterator[pl.DataFrame]:
    """The file's rows in batches of about _CSV_BATCH_BYTES, parsed as load_recording parses
    the whole file: each batch is the header line plus whole lines.

    polars' own streaming reader (collect_batches) runs ahead of its consumer and held
    memory growing with the file; a quoted field may hold a newline, so a file with quotes
    falls back to it.
    """
    with p.open("rb") as f:
        header = f.readline()
        rest = b""
        done = 0  # rows handed out
        while True:
            data = f.read(_CSV_BATCH_BYTES)
            if b'"' in data or b'"' in header:
                for df in _scan_csv(p, use).select(select).collect_batches(chunk_size=50_000):
                    skip = min(done, df.height)
                    done -= skip
                    if skip < df.height:
                        yield df.slice(skip)
                return
            buf = rest + data
            cut = buf.rfind(b"\n") + 1 if data else len(buf)
            rest = buf[cut:]
            if cut:
                df = pl.read_csv(
                    header + buf[:cut],
                    columns=use,
                    schema_overrides={c: pl.Float64 for c in use},
                    ignore_errors=True,
                    truncate_ragged_lines=True,
                ).select(select)
                done += df.height
                yield df
            if not data:
                return


def _csv_blocks(p: Path, bed: Bed, block_s: float, plan: _CsvPlan) -> Iterator[StreamBlock]:  # noqa: C901 (the CSV block reader: a branch per kind of damaged row)
    names = list(plan.columns)
    factors = {n: _unit_of(n, bed, p)[1] for n in names}
    select = [pl.col(units.TIME)] + [pl.col(c).alias(n) for n, c in plan.columns.items()]
    rows = 0
    any_number: dict[str, bool] = {c: False for c in [units.TIME, *names]}
    bad, first_bad = 0, 0
    cells: dict[str, int] = {}  # per file column: its values in the rows dropped as bad
    file_column = {units.TIME: units.TIME, **plan.columns}
    back, back_note = 0, ""
    run_max = -math.inf
    first_t: float | None = None  # the first usable row's time: the span is counted from it
    span_s = align.max_span_s(bed.dt_s)
    n_late, first_late = 0, 0
    t0: float | None = None
    buf_t: list[NDArray[np.float64]] = []
    buf_v: dict[str, list[NDArray[np.float64]]] = {n: [] for n in names}
    t_from = 0.0
    pending = list(plan.warnings)

    def emit(last_t: float, final: bool, final_warnings: list[str]) -> Iterator[StreamBlock]:
        nonlocal t_from, buf_t, pending
        t = np.concatenate(buf_t) if buf_t else np.empty(0)
        vs = {n: np.concatenate(buf_v[n]) if buf_v[n] else np.empty(0) for n in names}
        while True:
            start = max(float(t[0]), t_from) if t.size else t_from
            if not t.size and not final:
                break
            t_to = _grid_above(start, block_s)
            if not final and t_to > last_t:
                break
            i = int(np.searchsorted(t, t_to, side="left"))
            last = final and i == t.size
            streams = {}
            for n in names:
                v = vs[n][:i]
                streams[n] = Stream(t[:i], v * factors[n] if factors[n] != 1.0 else v)
            w, pending = pending, []
            if last:
                w = w + final_warnings
            yield StreamBlock(streams, t_from, t_to, last, tuple(w))
            t_from = t_to
            t, vs = t[i:], {n: a[i:] for n, a in vs.items()}
            if last:
                break
        buf_t = [t]
        for n in names:
            buf_v[n] = [vs[n]]

    try:
        for df in _csv_batches(p, plan.use, select):
            if df.height == 0:
                continue
            arrays = {c: df[c].to_numpy().astype(np.float64, copy=False) for c in df.columns}
            for c in arrays:
                any_number[c] = any_number[c] or bool(df[c].null_count() < df.height)
            good = _usable_rows(arrays)
            lines = np.arange(rows, rows + df.height) + 2  # the header is line 1
            rows += df.height
            if not good.all():
                if not bad:
                    first_bad = int(lines[~good][0])
                bad += int(np.count_nonzero(~good))
                for col, k in _bad_cells(arrays, good, file_column).items():
                    cells[col] = cells.get(col, 0) + k
                arrays = {c: a[good] for c, a in arrays.items()}
                lines = lines[good]
            t = arrays[units.TIME]
            if t.size == 0:
                continue
            late = t - (float(t[0]) if first_t is None else first_t) > span_s
            if first_t is None:
                first_t = float(t[0])
            if late.any():
                if not n_late:
                    first_late = int(lines[late][0])
                n_late += int(np.count_nonzero(late))
                arrays = {c: a[~late] for c, a in arrays.items()}
                lines = lines[~late]
                t = arrays[units.TIME]
            pm = np.maximum.accumulate(t)
            before = np.maximum(np.concatenate(([run_max], pm[:-1])), run_max)
            keep = t > before
            if not keep.all():
                if not back:
                    i = int(np.nonzero(~keep)[0][0])
                    back_note = (
                        f"{p}: time runs backwards at line {int(lines[i])} (t = {t[i]:.6g} s after"
                        f" {float(before[i]):.6g} s)"
                    )
                back += int(np.count_nonzero(~keep))
                arrays = {c: a[keep] for c, a in arrays.items()}
                t = arrays[units.TIME]
            run_max = max(run_max, float(pm[-1]))
            if t.size == 0:
                continue
            if t0 is None:
                t0 = float(t[0])
            rel = t - t0
            buf_t.append(rel)
            for n in names:
                buf_v[n].append(arrays[n])
            yield from emit(float(rel[-1]), False, [])
    except pl.exceptions.PolarsError as exc:
        raise BadInput(f"{p}: not a readable CSV file ({str(exc).splitlines()[0]})") from None
    if t0 is None:
        if rows == 0:
            raise BadInput(f"{p}: no data rows")
        if not any_number[units.TIME]:
            raise BadInput(f"{p}: no usable data rows (no row has a number in the time column)")
        for n in names:
            if not any_number[n]:
                raise _missing(p, n, f"column {plan.columns[n]!r} holds no numbers")
        raise BadInput(f"{p}: no usable data rows (every row has garbage or NaN values)")
    final: list[str] = []
    if bad:
        final.append(
            f"{p}: dropped {bad} rows with garbage, empty or NaN values"
            f" ({_per_column(cells)}), the first at line {first_bad}"
        )
    if n_late:
        final.append(_late_note(p, n_late, first_late, bed))
    if back:
        final.append(
            f"{back_note}: dropped {back} rows whose time was not later than an earlier row's"
        )
    yield from emit(math.inf, True, final)
