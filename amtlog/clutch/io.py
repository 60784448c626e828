"""Calibration-point files: telling one from a recording, and reading it (CSV, the columns of
:mod:`amtlog.units`).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from amtlog import units
from amtlog.errors import BadInput, InputNotFound, MissingChannel
from amtlog.io import MCAP_MAGIC
from amtlog.io.detect import refuse_non_regular
from amtlog.numerics import FloatArray

# Re-exported so callers can spell the point-file columns without reaching into units.
POSITION_COLUMN = units.CLUTCH_POSITION
TORQUE_COLUMN = units.CLUTCH_TORQUE


def is_points_file(path: str | Path) -> bool:
    """Whether ``path`` is a calibration-points CSV (no ``time`` column) and not a recording."""
    p = Path(path)
    refuse_non_regular(p)  # a FIFO would wait for a writer
    if not p.is_file():
        raise InputNotFound(f"{p}: no such file")
    try:
        with p.open("rb") as fh:
            head = fh.read(4096)
    except OSError as exc:
        raise BadInput(f"{p}: cannot read: {exc}") from None
    if head.startswith(MCAP_MAGIC[:5]):  # any MCAP version
        return False
    for raw in head.decode("utf-8", errors="replace").splitlines():
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        cols = [c.strip().strip('"') for c in line.split(",")]
        return units.TIME not in cols
    return False


# --- files ----------------------------------------------------------------------------------


def read_points(path: str | Path) -> tuple[FloatArray, FloatArray]:
    """Calibration points from a CSV with columns clutch_position (mm), clutch_torque (N*m)."""
    import polars as pl

    p = Path(path)
    refuse_non_regular(p)  # a FIFO would wait for a writer
    if not p.is_file():
        raise InputNotFound(f"{p}: no such file")
    try:
        df = pl.read_csv(p, comment_prefix="#", infer_schema_length=None)
    except (pl.exceptions.PolarsError, OSError, UnicodeDecodeError) as exc:
        raise BadInput(f"{p}: not a readable CSV: {str(exc).splitlines()[0]}") from None
    cols = []
    for name in (POSITION_COLUMN, TORQUE_COLUMN):
        if name not in df.columns:
            raise MissingChannel(f"{p}: no column {name!r} (columns: {', '.join(df.columns)})")
        try:
            col = df[name].cast(pl.Float64, strict=True).to_numpy()
        except pl.exceptions.PolarsError:
            raise BadInput(f"{p}: column {name!r} is not numeric") from None
        cols.append(np.asarray(col, dtype=np.float64))
    x, y = cols
    keep = np.isfinite(x) & np.isfinite(y)
    if not np.any(keep):
        raise BadInput(f"{p}: no rows with both {POSITION_COLUMN} and {TORQUE_COLUMN}")
    # beyond any clutch: the cubic's terms would overflow (1e308 mm cubed)
    absurd = keep & ((np.abs(x) > MAX_POINT_MM) | (np.abs(y) > MAX_POINT_NM))
    if np.any(absurd):
        i = int(np.argmax(absurd))
        raise BadInput(
            f"{p}: row {i + 1}: {POSITION_COLUMN} {x[i]:.6g} mm, {TORQUE_COLUMN} {y[i]:.6g} N*m is"
            f" beyond any clutch (at most {MAX_POINT_MM:g} mm and {MAX_POINT_NM:g} N*m)"
        )
    return x[keep], y[keep]


MAX_POINT_MM = 1e4  # a calibration point's position, mm
MAX_POINT_NM = 1e9  # and torque, N*m
