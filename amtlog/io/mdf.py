"""MDF4 recordings, read whole (asammdf, through :mod:`amtlog.io.tabular`) -> channels."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from amtlog import units
from amtlog.config import Bed
from amtlog.io.raw import RawChannel, forward, missing_channels, sane_samples, unit_of
from amtlog.recording import Stream


def read(p: Path, bed: Bed) -> tuple[list[RawChannel], list[str]]:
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
        t, v, notes = sane_samples(
            p,
            name,
            f"MDF group {c.group}",
            c.t[finite[name]] - t0,
            None,
            c.values[finite[name]],
            bed,
        )
        warnings.extend(notes)
        fwd = forward(t)
        if not fwd.all():
            warnings.append(
                f"{p}: MDF channel {c.name!r}: {int(np.count_nonzero(~fwd))} samples not later"
                " than an earlier one; dropped them"
            )
            t, v = t[fwd], v[fwd]
        unit, factor = unit_of(name, bed, p, c.unit)
        raws.append(
            RawChannel(
                name, f"{c.group}/{c.name}", unit, Stream(t, v * factor if factor != 1.0 else v)
            )
        )
    return raws, warnings
