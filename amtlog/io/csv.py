"""CSV recordings: a plain CSV read whole or streamed in blocks, other tools' CSV read whole.

A plain CSV (comma, '.', a header with ``time`` in s) is read by polars, whole
(:func:`read_plain`) or in batches of whole lines for :func:`blocks`; a CSV as other tools
write it (separators, decimal commas, units rows, other time units: :mod:`amtlog.io.tabular`)
is read whole (:func:`read_layout`).  :func:`read` chooses.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import polars as pl
from numpy.typing import NDArray

from amtlog import align, units
from amtlog.config import Bed
from amtlog.errors import BadInput
from amtlog.io.raw import (
    RawChannel,
    bad_cells,
    grid_above,
    late_note,
    missing_channel,
    per_column,
    table_columns,
    table_raws,
    unit_of,
    usable_rows,
)
from amtlog.recording import Stream, StreamBlock

if TYPE_CHECKING:
    from amtlog.io.tabular import CsvLayout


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
    columns = table_columns(p, bed, _header(p), units.TIME)
    return columns, list(dict.fromkeys([units.TIME, *columns.values()]))


def read_plain(p: Path, bed: Bed) -> tuple[list[RawChannel], list[str]]:
    """A plain CSV read whole by polars: its channels and warnings."""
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
    return table_raws(p, bed, df, columns, {}, 2, warnings)


def layout_plan(p: Path, bed: Bed) -> tuple[CsvLayout, float, str | None] | None:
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


def read_layout(
    p: Path, bed: Bed, layout: CsvLayout, factor: float, note: str | None
) -> tuple[list[RawChannel], list[str]]:
    """A CSV as other tools write it (``layout``, its time column's ``factor`` to s and a
    ``note`` if that was guessed) read whole: its channels and warnings."""
    from amtlog.io.tabular import read_csv_table

    columns = table_columns(p, bed, layout.header, layout.time_column)
    df = read_csv_table(p, bed, layout)
    assert layout.time_column is not None
    df = df.select(
        [pl.col(layout.time_column).alias(units.TIME)]
        + [pl.col(c).alias(n) for n, c in columns.items()]
    )
    warnings = [note] if note else []
    first = 3 if layout.units_row else 2
    return table_raws(p, bed, df, columns, layout.units, first, warnings, factor)


_CSV_BATCH_BYTES = 4 * 1024 * 1024


@dataclass(frozen=True)
class CsvPlan:
    """What the header (and, for optional columns, a streaming pass) says before any row."""

    columns: dict[str, str]  # canonical -> column, in canonical order
    use: list[str]
    warnings: tuple[str, ...]

    @staticmethod
    def of(p: Path, bed: Bed) -> CsvPlan:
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
        return CsvPlan(columns, use, tuple(warnings))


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


def blocks(p: Path, bed: Bed, block_s: float, plan: CsvPlan) -> Iterator[StreamBlock]:  # noqa: C901 (the CSV block reader: a branch per kind of damaged row)
    """A plain CSV in blocks of ``block_s`` (:func:`amtlog.io.ingest.iter_blocks`), read in
    batches of whole lines: the same channels, samples and warnings as :func:`read_plain`."""
    names = list(plan.columns)
    factors = {n: unit_of(n, bed, p)[1] for n in names}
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
            t_to = grid_above(start, block_s)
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
            good = usable_rows(arrays)
            lines = np.arange(rows, rows + df.height) + 2  # the header is line 1
            rows += df.height
            if not good.all():
                if not bad:
                    first_bad = int(lines[~good][0])
                bad += int(np.count_nonzero(~good))
                for col, k in bad_cells(arrays, good, file_column).items():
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
                raise missing_channel(p, n, f"column {plan.columns[n]!r} holds no numbers")
        raise BadInput(f"{p}: no usable data rows (every row has garbage or NaN values)")
    final: list[str] = []
    if bad:
        final.append(
            f"{p}: dropped {bad} rows with garbage, empty or NaN values"
            f" ({per_column(cells)}), the first at line {first_bad}"
        )
    if n_late:
        final.append(late_note(p, n_late, first_late, bed))
    if back:
        final.append(
            f"{back_note}: dropped {back} rows whose time was not later than an earlier row's"
        )
    yield from emit(math.inf, True, final)


def read(p: Path, bed: Bed) -> tuple[list[RawChannel], list[str]]:
    """A CSV recording's channels, read whole, and its warnings: a plain CSV by polars, one
    as other tools write it by its layout (:func:`layout_plan`)."""
    plan = layout_plan(p, bed)
    if plan is None:
        return read_plain(p, bed)
    return read_layout(p, bed, *plan)
