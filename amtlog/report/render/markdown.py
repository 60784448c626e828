"""The markdown report (the default, for a terminal or a CI summary)."""

from __future__ import annotations

from typing import TYPE_CHECKING

from amtlog import __version__
from amtlog.results import (
    REPORT_FORMAT,
)

if TYPE_CHECKING:
    pass
from amtlog.report.model import CHECK_TITLES, CHECKS, MIN_TREND_POINTS, Report
from amtlog.report.render.common import (
    _SYMBOL,
    GEAR_HEADER,
    LIMITS_HEADER,
    STARTUP_HEADER,
    _all_warnings,
    _gear_cells,
    _limit_cells,
    _md,
    _md_table,
    _startup_cells,
    cross_gear_lines,
    display_names,
    headline,
)

# --- markdown ---------------------------------------------------------------------------------


def render_markdown(rep: Report) -> str:
    """GitHub-flavoured markdown, fit for a CI job summary."""
    names = display_names(rep.rows)
    out = ["# amtlog report", "", f"**{headline(rep)}**", ""]
    out += _markdown_problems(rep)
    out += ["## Start-ups", ""]
    out += _md_table(STARTUP_HEADER, (_startup_cells(r, names) for r in rep.rows))
    out += ["", "## Checks", ""]
    out += _md_table(
        ["recording", "#", "gear (–)", *(CHECK_TITLES[c] for c in CHECKS), "result"],
        (
            [names[r.recording], str(r.index), str(r.gear)]
            + [_SYMBOL[r.check(c).outcome] for c in CHECKS]
            + [_SYMBOL[r.outcome]]
            for r in rep.rows
        ),
    )
    out += ["", "pass: the check holds; **FAIL**: it does not; –: not checked (no limit).", ""]
    if rep.failed_rows:
        out += ["### Failed checks", ""]
        for r in rep.failed_rows:
            for c in r.failed:
                out.append(
                    f"- {_md(names[r.recording])} #{r.index} (gear {r.gear}): {_md(c.detail)}"
                )
        out.append("")
    out += ["## Summary per gear", ""]
    out += _md_table(GEAR_HEADER, (_gear_cells(g) for g in rep.gears))
    out += _markdown_cross_gear(rep)
    out += [
        "",
        "Fused: inverse-variance weighted mean (σ = 95% half-width / 1.96); χ²/dof near 1 "
        "means the start-ups agree within their intervals. Trends: least-squares slope over "
        f"start-up order, from {MIN_TREND_POINTS} start-ups.",
        "",
        "## Limits",
        "",
    ]
    out += _md_table(LIMITS_HEADER, (_limit_cells(s) for s in rep.sources))
    ws = _all_warnings(rep)
    if ws:
        out += ["", "## Warnings", ""] + [f"- {_md(w)}" for w in ws]
    out += ["", f"_amtlog {__version__}, {REPORT_FORMAT}_", ""]
    return "\n".join(out)


def _markdown_cross_gear(rep: Report) -> list[str]:
    lines = cross_gear_lines(rep)
    if not lines:
        return []
    return [
        "",
        "## Cross-gear consistency",
        "",
        *(f"- {_md(x)}" for x in lines),
        "",
        "J_eq(g) = J_out + J_in·i_g²: the fused inertias of two gears must differ by "
        "J_in·(i_a² − i_b²) (docs/method.md).",
    ]


def _markdown_problems(rep: Report) -> list[str]:
    out: list[str] = []
    if rep.unreadable:
        out += ["## Unreadable results", ""]
        out += [f"- {_md(msg)}" for _, msg in rep.unreadable] + [""]
    if rep.estimate_failures:
        out += ["## Recordings the estimate could not read", ""]
        out += [f"- {_md(msg)}" for _, msg in rep.estimate_failures] + [""]
    return out
