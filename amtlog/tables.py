"""Human tables (rich) of results; units in every column heading; never a cut number.

A table is a list of :class:`Column`, each with a priority.  On a terminal narrower than the
whole table, the columns of lowest priority go first (an interval folds under its value
instead of going); the caption names what is not shown and how to see it (``--wide``,
``--json``).  A cell is never shortened: a value is shown whole or its column is not shown.
Piped output is plain aligned text with every column.  Adding a column is one line in a
column list (the headings are explained in docs/glossary.md; a test checks that).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Generic, TypeVar

from rich.cells import cell_len
from rich.console import Group, RenderableType
from rich.table import Table
from rich.text import Text

from amtlog.estimate import RecordingEstimate, StartupEstimate
from amtlog.fmt import NONE, UNITLESS, interval, interval_digits, model_cell, num

T = TypeVar("T")

RICH_MAX_ROWS = 300  # rich renders ~8 ms a row: beyond this, plain text (a day is 6720 rows)


@dataclass(frozen=True)
class Column(Generic[T]):
    """One column: its heading (unit in parentheses), how a row's cell reads, and its
    priority: 0 is always shown, higher numbers are left out first on a narrow terminal.
    ``fold`` names the column under whose value this one's cell goes (a second line) rather
    than leaving the table."""

    heading: str
    cell: Callable[[T], str]
    priority: int = 0
    justify: str = "right"
    fold: str | None = None


@dataclass(frozen=True)
class Fitted:
    """What :func:`fit` chose: the columns shown, those folded under another, those left out."""

    shown: tuple[str, ...]
    folded: tuple[str, ...]
    dropped: tuple[str, ...]
    width: int  # of the rendered table, in terminal cells


def _heading_lines(heading: str, cells_width: int) -> list[str]:
    # a heading wider than its cells breaks before the unit: "inertia 95%" / "(kg·m²)"
    if cell_len(heading) > cells_width and " (" in heading:
        name, unit = heading.rsplit(" (", 1)
        return [name, "(" + unit]
    return [heading]


def _under(folded: str, parent: str) -> str:
    # under "load (N·m)", "load 95% (N·m)" reads "95% (N·m)"
    name = parent.split(" (", 1)[0] + " "
    return folded[len(name) :] if folded.startswith(name) else folded


def _cell_lines(row: dict[str, str], c: Column[Any], inner: Sequence[Column[Any]]) -> list[str]:
    return [row[c.heading]] + [row[f.heading] for f in inner if f.fold == c.heading]


def _layout(
    cols: Sequence[Column[Any]], rows: Sequence[dict[str, str]], folded: set[str]
) -> dict[str, tuple[list[str], int]]:
    """Each shown column's heading lines and width (its widest cell or heading line); a
    column with others folded under it has their headings under its own."""
    inner = [c for c in cols if c.heading in folded]
    out: dict[str, tuple[list[str], int]] = {}
    for c in cols:
        if c.heading in folded:
            continue
        cw = max((cell_len(x) for r in rows for x in _cell_lines(r, c, inner)), default=0)
        under = [_under(f.heading, c.heading) for f in inner if f.fold == c.heading]
        heads = [c.heading, *under] if under else _heading_lines(c.heading, cw)
        out[c.heading] = (heads, max(cw, *(cell_len(h) for h in heads)))
    return out


def table_width(widths: Sequence[int]) -> int:
    """A rich table's width with the default box and padding: a border and a space each side."""
    return sum(widths) + 3 * len(widths) + 1


def fit(cols: Sequence[Column[Any]], rows: Sequence[dict[str, str]], width: int | None) -> Fitted:
    """The columns to show in ``width`` terminal cells (``None``: all of them)."""
    present = list(cols)
    folded: set[str] = set()
    dropped: list[str] = []
    order = sorted((c for c in cols if c.priority > 0), key=lambda c: -c.priority)
    while True:
        lay = _layout(present, rows, folded)
        total = table_width([w for _, w in lay.values()])
        if width is None or total <= width or not order:
            folds = tuple(c.heading for c in present if c.heading in folded)
            return Fitted(tuple(lay), folds, tuple(dropped), total)
        victim = order.pop(0)
        if victim.fold is not None and any(c.heading == victim.fold for c in present):
            folded.add(victim.heading)
        else:
            present.remove(victim)
            dropped.append(victim.heading)
            folded.discard(victim.heading)


def cells(cols: Sequence[Column[T]], items: Sequence[T]) -> list[dict[str, str]]:
    """The text of every column for every item (heading -> cell)."""
    return [{c.heading: c.cell(it) for c in cols} for it in items]


def not_shown(f: Fitted, wide_hint: str = "--wide or --json") -> str | None:
    """The caption that names the columns a narrow table leaves out, and how to see them."""
    if not f.dropped:
        return None
    return "not shown: " + ", ".join(f.dropped) + f" (to see them: {wide_hint})"


def rich_tables(
    groups: Sequence[tuple[str, Sequence[T]]],
    cols: Sequence[Column[T]],
    width: int | None,
    wide_hint: str = "--wide or --json",
    empty: str | None = None,
) -> tuple[list[Table], Fitted]:
    """One rich table per ``(title, items)`` group, all with the same columns, fitted to
    ``width`` cells (``None``: every column), and what was fitted (its ``width`` is the
    console width the tables need).  The last table's caption names what is not shown."""
    by = {c.heading: c for c in cols}
    grouped = [(title, cells(cols, items)) for title, items in groups]
    f = fit(cols, [r for _, rows in grouped for r in rows], width)
    present = [by[h] for h in cols_in_order(cols, f)]
    lay = _layout(present, [r for _, rows in grouped for r in rows], set(f.folded))
    inner = [by[h] for h in f.folded]
    caption = not_shown(f, wide_hint)
    out = []
    for k, (title, rows) in enumerate(grouped):
        t = Table(title=title or None, caption_justify="left")
        for h in f.shown:
            heads, w = lay[h]
            # no_wrap and the widest cell as the least width: rich never shortens a value
            t.add_column(
                "\n".join(heads),
                justify=by[h].justify,  # type: ignore[arg-type]
                no_wrap=True,
                min_width=w,
            )
        for r in rows:
            t.add_row(*("\n".join(_cell_lines(r, by[h], inner)) for h in f.shown))
        t.caption = empty if not rows and empty else caption if k == len(grouped) - 1 else None
        out.append(t)
    return out, f


def cols_in_order(cols: Sequence[Column[Any]], f: Fitted) -> list[str]:
    """The headings shown or folded, in the columns' order."""
    keep = set(f.shown) | set(f.folded)
    return [c.heading for c in cols if c.heading in keep]


def records_text(
    groups: Sequence[tuple[str, Sequence[T]]],
    cols: Sequence[Column[T]],
    key: str,
    width: int,
) -> str:
    """Each row as a block of ``heading  value`` lines (a value that does not fit beside
    its heading goes under it): for a terminal too narrow for even the table's essential
    columns; every value still whole."""
    hw = max(cell_len(c.heading) for c in cols)
    out: list[str] = []
    for title, items in groups:
        out.append(title)
        for r in cells(cols, items):
            out.append(f"{key} {r[key]}")
            for c in cols:
                if c.heading == key:
                    continue
                v = r[c.heading]
                if 2 + hw + 2 + cell_len(v) <= width:
                    out.append(f"  {c.heading}{' ' * (hw - cell_len(c.heading))}  {v}")
                else:
                    out += [f"  {c.heading}", f"    {v}"]
    return "\n".join(out) + "\n"


def plain_text(title: str, cols: Sequence[Column[T]], items: Sequence[T], empty: str) -> str:
    """Every column as plain aligned text, one line per row (pipes, files, many rows)."""
    rows = cells(cols, items)
    heads = [c.heading for c in cols]
    widths = [max([cell_len(h)] + [cell_len(r[h]) for r in rows]) for h in heads]

    def line(texts: list[str]) -> str:
        return "  ".join(
            t + " " * (w - cell_len(t)) if c.justify == "left" else " " * (w - cell_len(t)) + t
            for t, w, c in zip(texts, widths, cols, strict=True)
        ).rstrip()

    out = [title] if title else []
    out += [line(heads), "  ".join("-" * w for w in widths)]
    out.extend(line([r[h] for h in heads]) for r in rows)
    if not rows:
        out.append(empty)
    return "\n".join(out) + "\n"


# -- start-ups (`amtlog estimate`) ---------------------------------------------------------


Row = tuple[str, StartupEstimate]  # (recording path, start-up)

STARTUP_COLUMNS: tuple[Column[Row], ...] = (
    Column("recording", lambda r: Path(r[0]).name, 1, "left"),
    Column("#", lambda r: str(r[1].index)),
    Column("gear (–)", lambda r: str(r[1].gear)),
    Column("half-eng (s)", lambda r: num(r[1].t_half_engagement_s, 2), 4),
    Column("lock-up (s)", lambda r: num(r[1].t_lockup_s, 2), 2),
    Column("load (N·m)", lambda r: num(r[1].load_torque_nm, 1)),
    Column("load 95% (N·m)", lambda r: interval(r[1].load_torque_ci95_nm, 1), 3, fold="load (N·m)"),
    Column("paper eq. 2 (N·m)", lambda r: num(r[1].load_torque_half_engagement_nm, 1), 6),
    Column("inertia (kg·m²)", lambda r: num(r[1].inertia_kgm2, 2)),
    Column(
        "inertia 95% (kg·m²)",
        lambda r: interval(r[1].inertia_ci95_kgm2, 2),
        3,
        fold="inertia (kg·m²)",
    ),
    Column("paper RLS (kg·m²)", lambda r: num(r[1].inertia_paper_rls_kgm2, 2), 6),
    Column("obs", lambda r: str(r[1].observations), 5),
    Column("belt acc (m/s²)", lambda r: num(r[1].max_belt_accel_m_s2, 3), 2),
    Column("model", lambda r: model_cell(r[1]), 1, "left"),
    Column("status", lambda r: r[1].status, 0, "left"),
)
COLUMNS = STARTUP_COLUMNS  # the name the tests and older callers use
NO_STARTUP = "no start-up found"


def _rows(results: Sequence[RecordingEstimate]) -> list[Row]:
    return [(r.path, s) for r in results for s in r.startups]


def startup_rows(results: list[RecordingEstimate]) -> list[list[str]]:
    """One row of cells per start-up, in the order of :data:`STARTUP_COLUMNS`."""
    return [[c.cell(row) for c in STARTUP_COLUMNS] for row in _rows(results)]


def startups_table(
    results: list[RecordingEstimate], width: int | None = None
) -> tuple[RenderableType, int]:
    """The start-ups as rich tables in ``width`` cells (``None``: every column), and the
    width they need: one table per recording, titled with its name (so no recording
    column).  Narrower than the essential columns, one block of lines per start-up."""
    cols = [c for c in STARTUP_COLUMNS if c.heading != "recording"]
    groups = [(f"Start-ups in {Path(r.path).name}", _rows([r])) for r in results if r.startups]
    tables, f = rich_tables(groups or [("Start-ups", [])], cols, width, empty=NO_STARTUP)
    if width is not None and f.width > width and groups:
        text = Text(records_text(groups, cols, "#", width), end="", no_wrap=True)
        return text, width
    return (tables[0] if len(tables) == 1 else Group(*tables)), f.width


def startups_text(results: list[RecordingEstimate]) -> str:
    """The same table as plain aligned text, every column (pipes; thousands of rows)."""
    return plain_text("Start-ups", STARTUP_COLUMNS, _rows(results), NO_STARTUP)


# -- the clutch (`amtlog fit-clutch`) ------------------------------------------------------


def _g(v: Any) -> str:
    return NONE if v is None else f"{v:.4g}" if isinstance(v, float) else str(v)


WEAR_COLUMNS: tuple[Column[dict[str, Any]], ...] = (
    Column("recording", lambda w: Path(w["path"]).name, 1, "left"),
    Column("source", lambda w: w["source"], 2, "left"),
    Column("t (s)", lambda w: num(w["t_s"], 1)),
    Column("start-ups before", lambda w: str(w["startups_before"])),
    Column("kiss (mm)", lambda w: num(w["kiss_point_mm"], 3)),
    Column("kiss 95% (mm)", lambda w: interval(w["kiss_point_ci95_mm"], 3), 3, fold="kiss (mm)"),
    Column("wear (mm)", lambda w: num(w["wear_offset_mm"], 3)),
)

QUANTITY_COLUMNS: tuple[Column[tuple[str, str]], ...] = (
    Column("quantity", lambda q: q[0], 0, "left"),
    Column("value", lambda q: q[1]),
)


def quantity_rows(doc: dict[str, Any], points_label: str) -> list[tuple[str, str]]:
    """The fit-clutch summary: (quantity with unit, value) rows."""
    ci = doc["kiss_point_ci95_mm"]
    kiss = doc["kiss_point_mm"]
    # the kiss point shows as many decimals as its interval needs to show two ends
    kd = 3 if ci is None else interval_digits(ci[0], ci[1], 3)
    rows = [
        ("mu'*K1, mu'*K2, mu'*K3 (N·m/mm^k)", ", ".join(_g(c) for c in doc["coefficients"])),
        ("kiss point (mm)", num(kiss, kd)),
        ("kiss point 95% (mm)", interval(ci, 3)),
        ("wear offset (mm)", num(doc["wear_offset_mm"], kd)),
        ("RMS residual (N·m)", _g(doc["rmse_nm"])),
        (points_label, _g(doc["points"])),
    ]
    if "k_coefficients" in doc:
        rows.append(
            ("K1, K2, K3 (coefficients / mu')", ", ".join(_g(c) for c in doc["k_coefficients"]))
        )
    return rows


# -- recordings (`amtlog info`) ------------------------------------------------------------


def _unit(c: dict[str, Any]) -> str:
    # a dimensionless channel (gear) reads "–", not "1" (the JSON keeps "1")
    shown, canon = (UNITLESS if u == "1" else u for u in (c["unit"], c["canonical_unit"]))
    return shown if shown == canon else f"{shown} -> {canon}"


CHANNEL_COLUMNS: tuple[Column[dict[str, Any]], ...] = (
    Column("channel", lambda c: c["name"], 0, "left"),
    Column("source", lambda c: c["source"], 3, "left"),
    Column("unit", _unit, 0, "left"),
    Column("samples", lambda c: str(c["samples"])),
    Column("rate (Hz)", lambda c: num(c["rate_hz"], 1)),
    Column("gaps", lambda c: str(c["gaps"]), 1),
    Column("longest gap (s)", lambda c: num(c["longest_gap_s"], 3) if c["gaps"] else NONE, 2),
)

FOUND_COLUMNS: tuple[Column[dict[str, Any]], ...] = (
    Column("#", lambda s: str(s["index"])),
    Column("gear (–)", lambda s: str(s["gear"])),
    Column("start (s)", lambda s: num(s["t_start_s"], 3)),
    Column("lock-up (s)", lambda s: num(s["t_lockup_s"], 3)),
    Column("status", lambda s: str(s["status"]), 0, "left"),
)
