"""Recordings as tables: CSV as other tools write it, Parquet (polars) and MDF4 (asammdf).

CSV layout (:func:`csv_layout`) is read from the first 64 KiB: the separator (``,`` ``;``
tab ``|``) and a decimal comma are detected (or set in the bed's ``[csv]`` table), a UTF-8
byte-order mark and CRLF line ends are skipped, units are taken from ``name [unit]``
headers or from a units row under the header.  The time column is ``time`` (or
``timestamps``, as asammdf exports it) unless ``[channels.time] column`` names another; its
unit is ``[channels.time] unit``, else the header's, else seconds -- and a column whose
steps are clearly not seconds (a 10 ms grid read as 10 s steps, epoch nanoseconds) is read
in the unit its steps fit, with a warning naming it.

Every reader here returns a :class:`Table`: columns as named in the file with their own
time (s, on the file's time origin) and the unit the file states.
"""

from __future__ import annotations

import gc
import math
import re
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl
from numpy.typing import NDArray

from amtlog import units
from amtlog.config import Bed
from amtlog.errors import BadInput

TIME_NAMES = ("time", "timestamps")  # asammdf's CSV export names it "timestamps"
_SNIFF = 64 * 1024
_SEPARATORS = (",", ";", "\t", "|")
_UNIT_IN_NAME = re.compile(r"^(.*?)\s*[\[(]([^\])]*)[\])]\s*$")


@dataclass(frozen=True)
class Column:
    """One column of a recording table: its samples, times (s) and stated unit."""

    name: str  # as in the file (a header's "[unit]" taken off)
    t: NDArray[np.float64]  # s, the file's own origin
    values: NDArray[np.float64]
    unit: str | None  # as the file states it
    group: str = ""  # an MDF channel group's comment / source


@dataclass(frozen=True)
class Table:
    """A recording read as a table (CSV, Parquet or MDF4): its columns and warnings."""

    format: str
    columns: dict[str, Column]
    shared_time: bool  # one time column for all (CSV, Parquet)
    warnings: list[str] = field(default_factory=list)
    rows: int = 0
    unreadable: dict[str, str] = field(default_factory=dict)  # MDF channel -> why not read


@dataclass(frozen=True)
class CsvLayout:
    """How a CSV file is written: separator, decimal comma, BOM, header and units."""

    separator: str
    decimal_comma: bool
    bom: bool
    header: list[str]  # the names, units taken off
    raw_header: list[str]
    units: dict[str, str]  # column -> unit the file states
    units_row: bool
    time_column: str | None
    time_unit: str | None  # None: seconds unless the steps say otherwise
    first_times: tuple[float, ...] = ()  # the time column of the first rows, as written

    @property
    def plain(self) -> bool:
        """Read by the streaming reader as it was before issue 12 (comma, '.', header)."""
        return (
            self.separator == ","
            and not self.decimal_comma
            and not self.bom
            and not self.units_row
            and self.header == self.raw_header
            and self.time_column == units.TIME
            and self.time_unit in (None, "s")
        )


def _split(line: str, sep: str) -> list[str]:
    import csv

    return [c.strip() for c in next(csv.reader([line], delimiter=sep))] if line else []


def _is_number(s: str, comma: bool) -> bool:
    s = s.strip()
    if comma:
        s = s.replace(",", ".")
    try:
        float(s)
        return True
    except ValueError:
        return False


def refuse_bare_cr(p: Path, head: bytes) -> None:
    """A CSV whose lines end in a bare CR (old Mac style) is refused in one short line: read
    by LF, the whole file would be one header line (and end up in a message)."""
    if b"\r" in head and b"\n" not in head and head.count(b"\r") > 1:
        raise BadInput(f"{p}: lines end in a bare CR (old Mac style); convert them to LF or CRLF")


def csv_layout(p: Path, bed: Bed) -> CsvLayout:  # noqa: C901 (a branch per CSV dialect detail it sniffs)
    """The layout of CSV file ``p``, sniffed from its first bytes; BadInput when it cannot be
    told."""
    with p.open("rb") as f:
        head = f.read(_SNIFF)
    refuse_bare_cr(p, head)
    bom = head.startswith(b"\xef\xbb\xbf")
    try:
        text = head.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        if exc.start < len(head) - 4:
            raise BadInput(f"{p}: not a CSV file (not UTF-8 text)") from None
        text = head[: exc.start].decode("utf-8-sig")
    lines = [ln.rstrip("\r") for ln in text.split("\n")]
    if len(head) == _SNIFF:
        lines = lines[:-1]  # the last may be cut
    lines = [ln for ln in lines if ln.strip()]
    if not lines:
        raise BadInput(f"{p}: empty CSV (no header row)")
    cfg = bed.csv
    sep = cfg.separator if cfg is not None and cfg.separator else _separator(lines)
    rows = [_split(ln, sep) for ln in lines[:50]]
    raw_header = rows[0]
    body = rows[1:]
    if cfg is not None and cfg.decimal is not None:
        comma = cfg.decimal == ","
    else:
        comma = sep != "," and any(
            re.fullmatch(r"-?\d+,\d+([eE][-+]?\d+)?", c) for r in body[:20] for c in r
        )
    units_row = False
    file_units: dict[str, str] = {}
    header = []
    for c in raw_header:
        m = _UNIT_IN_NAME.match(c)
        if m and m.group(1):
            header.append(m.group(1).strip())
            if m.group(2).strip():
                file_units[m.group(1).strip()] = m.group(2).strip()
        else:
            header.append(c)
    if len(body) >= 2 and len(body[0]) == len(header):
        first, second = body[0], body[1]
        words = sum(1 for c in first if c and not _is_number(c, comma))
        # a units row: mostly words ("1" for a count is a unit too) over a row of numbers
        if words * 2 >= len(first) and all(_is_number(c, comma) for c in second if c):
            units_row = True
            for name, u in zip(header, first, strict=True):
                if u.strip() and name not in file_units:
                    file_units[name] = u.strip().strip("[]()")
    tmap = bed.channels.get(units.TIME)
    time_col: str | None
    if tmap is not None and tmap.column:
        time_col = tmap.column
    else:
        time_col = next((n for n in TIME_NAMES if n in header), None)
        if time_col is None:
            low = {h.lower(): h for h in header}
            time_col = next((low[n] for n in TIME_NAMES if n in low), None)
    time_unit = tmap.unit if tmap is not None and tmap.unit else None
    if time_unit is None and time_col is not None and time_col in file_units:
        time_unit = file_units[time_col]
        if time_unit not in units.TIME_UNITS:
            raise BadInput(
                f"{p}: time column {time_col!r} has unit {time_unit!r}; amtlog reads time in"
                f" {', '.join(units.TIME_UNITS)} (set [channels.time] unit)"
            )
    first_times: list[float] = []
    if time_col is not None and time_col in header:
        k = header.index(time_col)
        for r in body[1 if units_row else 0 :]:
            if k < len(r) and _is_number(r[k], comma):
                first_times.append(float(r[k].replace(",", ".") if comma else r[k]))
    return CsvLayout(
        sep,
        comma,
        bom,
        header,
        raw_header,
        file_units,
        units_row,
        time_col,
        time_unit,
        tuple(first_times),
    )


def _separator(lines: list[str]) -> str:
    """The separator that splits the first lines into the most fields, the same number
    on each line."""
    best, score = ",", -1
    for sep in _SEPARATORS:
        counts = [len(_split(ln, sep)) for ln in lines[:20]]
        if counts[0] < 2:
            continue
        same = sum(1 for c in counts if c == counts[0])
        s = counts[0] * same
        if s > score:
            best, score = sep, s
    return best


def exact_time(s: pl.Series) -> pl.Series:
    """A time column as float64; integers too large for float64 to hold exactly (epoch
    nanoseconds) counted from the first, in integers, first."""
    ints = s.cast(pl.Int64, strict=False)
    nonnull = ints.drop_nulls()
    floats = s.cast(pl.Float64, strict=False)
    exact = nonnull.len() and nonnull.len() == floats.drop_nulls().len()
    if exact and int(nonnull.abs().max()) > 2**53:  # type: ignore[arg-type]
        return (ints - int(nonnull[0])).cast(pl.Float64)
    return floats


def read_csv_table(p: Path, bed: Bed, layout: CsvLayout) -> pl.DataFrame:
    """The whole CSV as float64 columns named by ``layout.header``."""
    try:
        df = pl.read_csv(
            p,
            separator=layout.separator,
            has_header=True,
            new_columns=layout.header,
            skip_rows_after_header=1 if layout.units_row else 0,
            infer_schema=False,
            truncate_ragged_lines=True,
            encoding="utf8",
        )
    except (pl.exceptions.PolarsError, OSError) as exc:
        raise BadInput(f"{p}: not a readable CSV file ({str(exc).splitlines()[0]})") from None
    if df.columns and df.columns[0].startswith("\ufeff"):
        df = df.rename({df.columns[0]: df.columns[0].lstrip("\ufeff")})
    out = []
    for c in df.columns:
        s = df[c].str.strip_chars()
        if layout.decimal_comma:
            s = s.str.replace_all(".", "", literal=True).str.replace(",", ".", literal=True)
        if c == layout.time_column:
            out.append(exact_time(s).alias(c))
        else:
            out.append(s.cast(pl.Float64, strict=False).alias(c))
    return pl.DataFrame(out)


@dataclass(frozen=True)
class ParquetTable:
    """A Parquet file's columns as float64 (:func:`read_parquet_table`)."""

    frame: pl.DataFrame  # the numeric, boolean and temporal columns
    temporal: dict[str, str]  # column -> its type (Datetime, Duration ...), now s from the first
    other: dict[str, str]  # column -> its type, for the columns not read (text, lists ...)

    @property
    def columns(self) -> list[str]:
        """Every column of the file, read or not, in the file's order."""
        return [*self.frame.columns, *(c for c in self.other if c not in self.frame.columns)]


# seconds per unit of a temporal type's physical integer
_TEMPORAL_S = {"ns": 1e-9, "us": 1e-6, "ms": 1e-3}


def temporal_seconds(s: pl.Series) -> pl.Series:
    """A Datetime, Duration, Date or Time column as float64 seconds from its first value,
    by its own unit (Datetime[ns] / [us] / [ms], Date in days): exact, the integers are
    subtracted before they become floats (as the CSV reader does for epoch times)."""
    dt = s.dtype
    if isinstance(dt, pl.Datetime | pl.Duration):
        factor = _TEMPORAL_S[dt.time_unit or "us"]
    elif dt == pl.Date:
        factor = 86400.0
    else:  # Time: nanoseconds since midnight
        factor = 1e-9
    ints = s.to_physical().cast(pl.Int64)
    first = ints.drop_nulls()
    if first.len() == 0:
        return ints.cast(pl.Float64)
    return (ints - int(first[0])).cast(pl.Float64) * factor


def sole_temporal(schema: dict[str, Any]) -> str | None:
    """The one Datetime or Duration column of a table, if it has exactly one: its time."""
    found = [c for c, dt in schema.items() if str(dt).startswith(("Datetime", "Duration"))]
    return found[0] if len(found) == 1 else None


def read_parquet_table(p: Path) -> ParquetTable:
    """Numeric and boolean columns of a Parquet file as float64 (integers above 2^53, epoch
    ns, counted from the first exactly), temporal columns (Datetime, Duration, Date, Time)
    as seconds from their first value in their own unit, and the types of the columns not
    read.  Parquet has no standard place for units of numbers: the bed's ``unit`` keys say
    them."""
    try:
        df = pl.read_parquet(p)
    except (pl.exceptions.PolarsError, OSError) as exc:
        raise BadInput(f"{p}: not a readable Parquet file ({str(exc).splitlines()[0]})") from None
    cols = []
    temporal: dict[str, str] = {}
    other: dict[str, str] = {}
    for c, dt in df.schema.items():
        s = df[c]
        if dt.is_temporal():
            cols.append(temporal_seconds(s).alias(c))
            temporal[c] = str(dt)
        elif dt.is_integer():
            cols.append(exact_time(s).alias(c))  # exact for epoch ns too
        elif dt.is_numeric() or dt == pl.Boolean:
            cols.append(s.cast(pl.Float64).alias(c))
        else:
            other[c] = str(dt)
    return ParquetTable(pl.DataFrame(cols), temporal, other)


def time_factor(
    p: Path, column: str, t: NDArray[np.float64], unit: str | None, bed: Bed
) -> tuple[float, str, str | None]:
    """Factor to seconds, the unit used, and a warning when the unit was guessed from the
    steps (``unit`` None: the file and the bed say nothing)."""
    if unit is not None:
        return units.TIME_UNITS[unit], unit, None
    finite = t[np.isfinite(t)][:10_000]
    steps = np.diff(finite)
    steps = steps[steps > 0]
    if steps.size == 0:
        return 1.0, "s", None
    step = float(np.median(steps))
    if step < 100 * bed.dt_s:
        return 1.0, "s", None
    best = min(units.TIME_UNITS.items(), key=lambda kv: abs(math.log10(step * kv[1] / bed.dt_s)))
    if best[0] == "s":
        return 1.0, "s", None
    note = (
        f"{p}: time column {column!r} steps by {step:.6g} (median), which as seconds is"
        f" {step / bed.dt_s:.3g} x the bed's grid of {bed.dt_s:g} s: read it as {best[0]}"
        f' (say so with [channels.time] unit = "{best[0]}")'
    )
    return best[1], best[0], note


# --- MDF4 ---------------------------------------------------------------------------------


def read_mdf(p: Path, wanted: dict[str, str] | None = None) -> Table:
    """Every numeric channel of an MDF file (``wanted``: only those names -> canonical),
    each on its own group's time base (s)."""
    mdf = open_mdf(p)
    cols: dict[str, Column] = {}
    warnings: list[str] = []
    unreadable: dict[str, str] = {}
    try:
        seen: dict[str, int] = {}
        for gi, grp in enumerate(mdf.groups):
            comment = ""
            try:
                comment = str(getattr(grp.channel_group, "comment", "") or "")
            except Exception:
                comment = ""
            for ci, ch in enumerate(grp.channels):
                name = ch.name
                if ci == getattr(grp, "master_index", -1) or getattr(ch, "channel_type", 0) == 2:
                    continue
                if wanted is not None and name not in wanted:
                    continue
                try:
                    sig = mdf.get(group=gi, index=ci, raw=False)
                except Exception as exc:  # a damaged channel block: the others are read
                    why = (str(exc).splitlines() or [type(exc).__name__])[0]
                    unreadable.setdefault(name, why)
                    warnings.append(
                        f"{p}: MDF channel {name!r} (group {gi}) cannot be read ({why}); skipped it"
                    )
                    continue
                v = np.asarray(sig.samples)
                if v.dtype.kind not in "biuf":
                    continue
                seen[name] = seen.get(name, 0) + 1
                key = name if seen[name] == 1 else f"{name}#{seen[name]}"
                if seen[name] == 2:
                    warnings.append(f"{p}: channel {name!r} is in several groups; used the first")
                cols[key] = Column(
                    name,
                    np.asarray(sig.timestamps, dtype=np.float64),
                    v.astype(np.float64),
                    str(sig.unit) if sig.unit else None,
                    comment or f"group {gi}",
                )
    finally:
        mdf.close()
    return Table("mdf", cols, False, warnings, unreadable=unreadable)


def open_mdf(p: Path) -> Any:
    """asammdf's ``MDF`` of file ``p``; BadInput, in one line, when it cannot be read.

    asammdf's object half-built from a damaged file fails again in its finalizer
    (``'MDF4' object has no attribute '_file'``), which Python prints as an "Exception
    ignored ... Traceback" after amtlog's error line: the object is collected here, with
    that finalizer's failure (only asammdf's) kept quiet."""
    MDF = _asammdf()
    previous = sys.unraisablehook

    def quiet(u: Any) -> None:
        if not str(getattr(u.object, "__module__", "") or "").startswith("asammdf"):
            previous(u)

    sys.unraisablehook = quiet
    try:
        try:
            return MDF(str(p))
        except Exception as exc:  # asammdf raises many kinds for a damaged file
            why = (str(exc).splitlines() or [type(exc).__name__])[0]
        gc.collect()  # the half-built object, freed with the exception's frames
        raise BadInput(f"{p}: not a readable MDF file ({why})")
    finally:
        sys.unraisablehook = previous


def _asammdf() -> Any:
    import logging

    try:
        from asammdf import MDF
    except ImportError:
        raise BadInput(
            "reading MDF4 needs the asammdf package: pip install 'amtlog[mdf]'"
        ) from None
    # asammdf logs what it finds wrong in a file on its own handler ("asammdf - ERROR - ...",
    # with a stray "NoneType: None"); amtlog says it once, in its own error or warning line
    logging.getLogger("asammdf").setLevel(logging.CRITICAL + 1)
    return MDF
