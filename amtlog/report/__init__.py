"""Reports over `amtlog estimate` results: start-up rows, soft-start checks, summary, renderers.

The stage is pure: :func:`load_results` reads result files into :class:`ResultSet` values,
:func:`build_report` turns them into a :class:`Report` (rows with their checks, a summary per
gear), and ``render_*`` turn a report into markdown, JUnit XML, CSV, JSON or HTML text.
:func:`run` does all three for the CLI.  docs/report.md describes the checks and formats.

The modules: :mod:`~amtlog.report.model` (rows, checks' outcomes, summaries, the report),
:mod:`~amtlog.report.checks` (the checks, :func:`build_report`), :mod:`~amtlog.report.crossgear`
(the cross-gear check), :mod:`~amtlog.report.render` (one module per format: markdown, html,
junit, csv, json) and :mod:`~amtlog.report.plots` (the figures); results are read through
:mod:`amtlog.results`.  The public names are re-exported here.

Only the standard library is imported here at module level, so ``amtlog report --help`` stays
fast; polars (for observations.parquet) and matplotlib (for the HTML figures) load on use.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from amtlog.errors import BadInput
from amtlog.report.checks import build_report, check_row
from amtlog.report.model import (
    CHECK_BELT,
    CHECK_INERTIA,
    CHECK_LOAD,
    CHECK_QUALITY,
    CHECK_START_TIME,
    CHECK_TITLES,
    CHECKS,
    FAIL,
    FORMATS,
    MIN_TREND_POINTS,
    NOT_CHECKED,
    PASS,
    Z95,
    Check,
    Fused,
    GearSummary,
    Report,
    SourceInfo,
    StartupRow,
    fuse,
    gear_summaries,
    slope,
)
from amtlog.report.render import render
from amtlog.report.render.common import (
    GEAR_HEADER,
    LIMITS_HEADER,
    STARTUP_HEADER,
    cross_gear_lines,
    display_names,
    headline,
)
from amtlog.report.render.csv import CSV_COLUMNS, render_csv
from amtlog.report.render.html import render_html
from amtlog.report.render.json import render_json, report_document
from amtlog.report.render.junit import render_junit
from amtlog.report.render.markdown import render_markdown
from amtlog.results import REPORT_FORMAT, Limits, ResultSet, load_result, load_results

if TYPE_CHECKING:
    from amtlog.progress import Progress

__all__ = [
    "CHECKS",
    "CHECK_BELT",
    "CHECK_INERTIA",
    "CHECK_LOAD",
    "CHECK_QUALITY",
    "CHECK_START_TIME",
    "CHECK_TITLES",
    "CSV_COLUMNS",
    "FAIL",
    "FORMATS",
    "GEAR_HEADER",
    "LIMITS_HEADER",
    "MIN_TREND_POINTS",
    "NOT_CHECKED",
    "PASS",
    "REPORT_FORMAT",
    "STARTUP_HEADER",
    "Z95",
    "Check",
    "Fused",
    "GearSummary",
    "Limits",
    "Report",
    "ResultSet",
    "SourceInfo",
    "StartupRow",
    "build_report",
    "check_row",
    "cross_gear_lines",
    "display_names",
    "fuse",
    "gear_summaries",
    "headline",
    "load_result",
    "load_results",
    "render",
    "render_csv",
    "render_html",
    "render_json",
    "render_junit",
    "render_markdown",
    "report_document",
    "run",
    "slope",
]


def run(
    inputs: Sequence[str | Path], fmt: str = "markdown", flags: Limits = Limits(),
    plot_format: str = "png", plots_dir: str | Path | None = None, jobs: int = 1,
    progress: Progress | None = None, figures: str = "flagged",
) -> tuple[Report, str]:  # fmt: skip
    """Load, check and render (and write the figures into ``plots_dir``: the summary ones
    and those of the start-ups ``figures`` selects, see :func:`~amtlog.report.plots.selected`;
    they are drawn ``jobs`` at a time, ``progress.step`` as each is done).  An HTML page
    with ``figures="all"`` shows each start-up as light SVG panels
    (:mod:`~amtlog.report.panels`), not matplotlib images.  With no readable
    input, raises the error (the only one's, or a BadInput naming them all)."""
    good, bad = load_results(inputs)
    if not good:
        if len(bad) == 1:
            raise bad[0][1]
        raise BadInput(
            f"none of the {len(bad)} results could be read: " + "; ".join(e.message for _, e in bad)
        )
    rep = build_report(good, flags, bad)
    figs = None
    if fmt == "html" or plots_dir is not None:
        from amtlog.report.plots import FIGURES_ALL, draw_figures, write_plots

        # every start-up in the page: light SVG panels (a page of hundreds stays small and
        # quick); matplotlib's images only where files are asked for, or a few flagged ones
        light = fmt == "html" and figures == FIGURES_ALL
        images = plots_dir is not None or not light
        figs = draw_figures(rep, plot_format, jobs, progress, figures, images, light)
        if plots_dir is not None:
            write_plots(figs, plots_dir)
    return rep, render(rep, fmt, figs)
