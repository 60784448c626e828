"""The renderers: a :class:`~amtlog.report.model.Report` -> text in each of :data:`FORMATS`."""

from __future__ import annotations

from typing import TYPE_CHECKING

from amtlog.report.model import FORMATS, Report
from amtlog.report.render.csv import render_csv
from amtlog.report.render.html import render_html
from amtlog.report.render.json import render_json
from amtlog.report.render.junit import render_junit
from amtlog.report.render.markdown import render_markdown

if TYPE_CHECKING:
    from amtlog.report.plots import Figures

__all__ = ["FORMATS", "render"]


def render(rep: Report, fmt: str, figs: Figures | None = None) -> str:
    """The report as text in ``fmt`` (one of :data:`FORMATS`); ``figs`` for the HTML page."""
    if fmt == "markdown":
        return render_markdown(rep)
    if fmt == "html":
        return render_html(rep, figs)
    if fmt == "csv":
        return render_csv(rep)
    if fmt == "junit":
        return render_junit(rep)
    if fmt == "json":
        return render_json(rep)
    raise ValueError(f"format must be one of {FORMATS}, got {fmt!r}")
