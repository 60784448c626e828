"""Parquet recordings, read whole (polars, through :mod:`amtlog.io.tabular`) -> channels."""

from __future__ import annotations

from pathlib import Path

import polars as pl

from amtlog import units
from amtlog.config import Bed
from amtlog.errors import MissingChannel
from amtlog.io.raw import RawChannel, table_columns, table_raws


def read(p: Path, bed: Bed) -> tuple[list[RawChannel], list[str]]:
    """A Parquet recording read whole: its channels (on one time column) and warnings."""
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
    columns = table_columns(p, bed, df.columns, time_col)  # text ones: said above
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
    return table_raws(p, bed, df, columns, {}, 1, warnings, factor)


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
