"""What the renderers share: number and interval formatting, the tables' headers and cells,
the headline, the cross-gear lines and the warnings.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from amtlog.fmt import interval, model_cell, plural
from amtlog.results import (
    STATUS_OK,
)

if TYPE_CHECKING:
    pass
from amtlog.report.model import (
    FAIL,
    NOT_CHECKED,
    PASS,
    GearSummary,
    Report,
    SourceInfo,
    StartupRow,
    _g,
)

# --- formatting helpers -----------------------------------------------------------------------


def _n(n: int, noun: str) -> str:
    return plural(n, noun)


def _f(v: float | None, digits: int) -> str:
    return "–" if v is None else f"{v:.{digits}f}"


def _ci(ci: tuple[float, float] | None, digits: int) -> str:
    return interval(ci, digits)  # the ends rounded apart


def display_names(rows: Sequence[StartupRow]) -> dict[str, str]:
    """Recording path -> short name: the file name unless two recordings share it."""
    paths = sorted({r.recording for r in rows})
    names = [Path(p).name for p in paths]
    return {p: (n if names.count(n) == 1 else p) for p, n in zip(paths, names, strict=True)}


_SYMBOL = {PASS: "pass", FAIL: "**FAIL**", NOT_CHECKED: "–"}


def _md(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def _md_table(header: Sequence[str], rows: Iterable[Sequence[str]]) -> list[str]:
    lines = ["| " + " | ".join(_md(h) for h in header) + " |"]
    lines.append("|" + "|".join("---" for _ in header) + "|")
    lines += ["| " + " | ".join(_md(c) for c in row) + " |" for row in rows]
    return lines


STARTUP_HEADER = (
    "recording", "#", "t start (s)", "gear (–)", "load (N·m)", "load 95% (N·m)",
    "paper eq. 2 (N·m)", "inertia (kg·m²)", "inertia 95% (kg·m²)", "paper RLS (kg·m²)", "obs",
    "t lock-up (s)", "start time (s)", "belt acc (m/s²)", "model", "status",
)  # fmt: skip


def _startup_cells(r: StartupRow, names: Mapping[str, str]) -> list[str]:
    return [
        names[r.recording], str(r.index), _f(r.t_start_s, 2), str(r.gear),
        _f(r.load_torque_nm, 1), _ci(r.load_torque_ci95_nm, 1),
        _f(r.load_torque_half_engagement_nm, 1), _f(r.inertia_kgm2, 2),
        _ci(r.inertia_ci95_kgm2, 2), _f(r.inertia_paper_rls_kgm2, 2), str(r.observations),
        _f(r.t_lockup_s, 2), _f(r.start_time_s, 2), _f(r.max_belt_accel_m_s2, 3),
        model_cell(r), r.status,
    ]  # fmt: skip


LIMITS_HEADER = (
    "results", "max belt acc (m/s²)", "max start time (s)", "inertia nominal (kg·m²)",
    "load nominal (N·m)", "tolerance (%)", "max 95% width (%)", "min observations",
)  # fmt: skip


def _limit_cells(s: SourceInfo) -> list[str]:
    lim = s.limits

    def c(v: float | None) -> str:
        return "not checked" if v is None else _g(v)

    return [
        s.source, c(lim.max_belt_accel_m_s2), c(lim.max_start_time_s),
        c(lim.inertia_nominal_kgm2), c(lim.load_nominal_nm), c(lim.tolerance_pct),
        c(lim.max_ci_width_pct), c(lim.min_observations),
    ]  # fmt: skip


GEAR_HEADER = (
    "gear (–)", "start-ups", "estimated", "load mean (N·m)", "load std (N·m)",
    "inertia mean (kg·m²)", "inertia std (kg·m²)", "inertia fused (kg·m²)", "fused 95% (kg·m²)",
    "χ²/dof",
    "load trend (N·m/start-up)", "inertia trend (kg·m²/start-up)",
)  # fmt: skip


def _gear_cells(g: GearSummary) -> list[str]:
    f = g.inertia_fused
    return [
        str(g.gear), str(g.startups), str(g.estimated), _f(g.load_torque_mean_nm, 1),
        _f(g.load_torque_std_nm, 1), _f(g.inertia_mean_kgm2, 2), _f(g.inertia_std_kgm2, 2),
        _f(None if f is None else f.value, 2), _ci(None if f is None else f.ci95, 2),
        _f(None if f is None else f.chi2_per_dof, 2),
        _f(g.load_torque_trend_nm_per_startup, 2), _f(g.inertia_trend_kgm2_per_startup, 3),
    ]  # fmt: skip


def headline(rep: Report) -> str:
    """One line: the start-ups, recordings and results read; how many were estimated ok, failed
    a check or could not be read."""
    n = len(rep.rows)
    ok = sum(r.status == STATUS_OK for r in rep.rows)
    recs = sum(s.recordings for s in rep.sources)
    parts = [
        f"{_n(n, 'start-up')} in {_n(recs, 'recording')} from {_n(len(rep.sources), 'result')}",
        f"{ok} estimated ok",
        f"{len(rep.failed_rows)} with a failed check ({_n(rep.failed_checks, 'failed check')})",
    ]
    if rep.unreadable:
        parts.append(f"{_n(len(rep.unreadable), 'unreadable result')}")
    if rep.estimate_failures:
        n_bad = len(rep.estimate_failures)
        parts.append(f"{_n(n_bad, 'recording')} the estimate could not read")
    if not recs and not rep.estimate_failures:
        parts.append("nothing analysed: the results hold no recording")
    elif not n and not rep.estimate_failures:
        parts.append("nothing analysed: the recordings hold no start-up")
    return ("PASS" if rep.outcome == PASS else "FAIL") + ": " + ", ".join(parts)


def cross_gear_lines(rep: Report) -> list[str]:
    """The cross-gear consistency as plain lines (markdown and HTML put them in a list)."""
    lines: list[str] = []
    for c in rep.cross_gear:
        head = f"{c.source}: " if len(rep.cross_gear) > 1 else ""
        if c.note:
            lines.append(f"{head}not checked: {c.note}")
        for p in c.pairs:
            lines.append(f"{head}{'pass' if p.passed else 'FAIL'}: {p.detail()}")
        for fit in (c.free_fit, c.fixed_fit):
            if fit is None:
                continue
            j_in = (
                f"J_in {fit.input_kgm2:.4g} kg·m² (the bed's)"
                if fit.input_ci95_kgm2 is None
                else f"J_in {fit.input_kgm2:.4g} kg·m² {_ci(fit.input_ci95_kgm2, 3)}"
            )
            lines.append(
                f"{head}fit over {len(c.gears)} gears: J_out {fit.output_kgm2:.4g} kg·m² "
                f"{_ci(fit.output_ci95_kgm2, 2)}, {j_in}"
            )
    return lines


def _all_warnings(rep: Report) -> list[str]:
    ws = list(rep.warnings)
    for r in rep.rows:
        ws += [w for w in r.warnings if w not in ws]
    return ws
