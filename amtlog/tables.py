"""Human tables (rich) of estimation results; units in every column heading."""

from __future__ import annotations

from pathlib import Path

from rich.table import Table

from amtlog.estimate import RecordingEstimate


def _f(v: float | None, fmt: str = ".1f") -> str:
    return "-" if v is None else format(v, fmt)


def _ci(v: tuple[float, float] | None, fmt: str = ".1f") -> str:
    return "-" if v is None else f"{v[0]:{fmt}}–{v[1]:{fmt}}"


COLUMNS = (
    ("recording", "left"),
    ("#", "right"),
    ("gear", "right"),
    ("half-eng (s)", "right"),
    ("lock-up (s)", "right"),
    ("load (N·m)", "right"),
    ("load 95% (N·m)", "right"),
    ("paper eq.2 (N·m)", "right"),
    ("inertia (kg·m²)", "right"),
    ("inertia 95% (kg·m²)", "right"),
    ("paper RLS (kg·m²)", "right"),
    ("obs", "right"),
    ("belt acc (m/s²)", "right"),
    ("status", "left"),
)
RICH_MAX_ROWS = 300  # rich renders ~8 ms a row: beyond this, plain text (a day is 6720 rows)


def startup_rows(results: list[RecordingEstimate]) -> list[list[str]]:
    """One row of cells per start-up, in the order of :data:`COLUMNS`."""
    return [
        [
            Path(r.path).name,
            str(s.index),
            str(s.gear),
            _f(s.t_half_engagement_s, ".2f"),
            _f(s.t_lockup_s, ".2f"),
            _f(s.load_torque_nm),
            _ci(s.load_torque_ci95_nm),
            _f(s.load_torque_half_engagement_nm),
            _f(s.inertia_kgm2, ".2f"),
            _ci(s.inertia_ci95_kgm2, ".2f"),
            _f(s.inertia_paper_rls_kgm2, ".2f"),
            str(s.observations),
            _f(s.max_belt_accel_m_s2, ".3f"),
            s.status,
        ]
        for r in results
        for s in r.startups
    ]


def startups_table(results: list[RecordingEstimate]) -> Table:
    t = Table(title="Start-ups", show_lines=False)
    for name, justify in COLUMNS:
        t.add_column(name, justify=justify)  # type: ignore[arg-type]
    for row in startup_rows(results):
        t.add_row(*row)
    if not any(r.startups for r in results):
        t.caption = "no start-up found"
    return t


def startups_text(results: list[RecordingEstimate]) -> str:
    """The same table as plain aligned text (fast for thousands of rows)."""
    rows = startup_rows(results)
    heads = [name for name, _ in COLUMNS]
    widths = [max([len(h)] + [len(r[k]) for r in rows]) for k, h in enumerate(heads)]

    def line(cells: list[str]) -> str:
        return "  ".join(
            c.ljust(w) if just == "left" else c.rjust(w)
            for c, w, (_, just) in zip(cells, widths, COLUMNS, strict=True)
        ).rstrip()

    out = ["Start-ups", line(heads), "  ".join("-" * w for w in widths)]
    out.extend(line(r) for r in rows)
    if not rows:
        out.append("no start-up found")
    return "\n".join(out) + "\n"
