"""The HTML report: one self-contained page, the paper's figures embedded."""

from __future__ import annotations

import html
from collections.abc import Iterable, Mapping, Sequence
from typing import TYPE_CHECKING

from amtlog import __version__
from amtlog.results import (
    REPORT_FORMAT,
)

if TYPE_CHECKING:
    from amtlog.report.plots import Figures
from amtlog.report.model import CHECK_TITLES, CHECKS, FAIL, NOT_CHECKED, PASS, Report
from amtlog.report.render.common import (
    GEAR_HEADER,
    LIMITS_HEADER,
    STARTUP_HEADER,
    _all_warnings,
    _gear_cells,
    _limit_cells,
    _startup_cells,
    cross_gear_lines,
    display_names,
    headline,
)

# --- HTML -------------------------------------------------------------------------------------

_CSS = """
body{font-family:system-ui,sans-serif;margin:1.5em;color:#222}
table{border-collapse:collapse;margin:.5em 0 1.5em;font-size:.85em}
th,td{border:1px solid #ccc;padding:.2em .5em;text-align:right}
th{background:#f3f3f3}td:first-child,th:first-child{text-align:left}
.pass{color:#1a7f37}.fail{color:#cf222e;font-weight:bold}.nc{color:#888}
.headline{font-size:1.1em;padding:.4em .6em;border-radius:4px}
.headline.pass{background:#dafbe1}.headline.fail{background:#ffebe9}
figure{margin:0 0 2em}img{max-width:100%}
"""


_CLASS = {PASS: "pass", FAIL: "fail", NOT_CHECKED: "nc"}


def _html_table(header: Sequence[str], rows: Iterable[Sequence[str]]) -> list[str]:
    """Cells are escaped here, except those given as ``("<raw>", html)`` tuples."""
    out = ["<table>", "<tr>" + "".join(f"<th>{html.escape(h)}</th>" for h in header) + "</tr>"]
    for row in rows:
        out.append("<tr>" + "".join(f"<td>{c}</td>" for c in row) + "</tr>")
    out.append("</table>")
    return out


def _esc_all(cells: Sequence[str]) -> list[str]:
    return [html.escape(c) for c in cells]


def _outcome_cell(outcome: str, title: str = "") -> str:
    t = f' title="{html.escape(title)}"' if title else ""
    label = "FAIL" if outcome == FAIL else outcome
    return f'<span class="{_CLASS[outcome]}"{t}>{html.escape(label)}</span>'


def render_html(rep: Report, figs: Figures | None = None) -> str:
    """One self-contained HTML file: the summary figures over all start-ups, the tables and,
    per selected start-up (the failed and flagged ones unless ``figs`` says otherwise), the
    paper's figures drawn from observations.parquet (``figs``, drawn here as PNG when not
    given), embedded as base64 data URIs."""
    if figs is None:
        from amtlog.report.plots import draw_figures

        figs = draw_figures(rep)
    names = display_names(rep.rows)
    cls = "pass" if rep.outcome == PASS else "fail"
    out = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8"><title>amtlog report</title>',
        f"<style>{_CSS}</style></head><body>",
        "<h1>amtlog report</h1>",
        f'<p class="headline {cls}">{html.escape(headline(rep))}</p>',
    ]
    if rep.unreadable:
        out.append("<h2>Unreadable results</h2><ul>")
        out += [f"<li>{html.escape(m)}</li>" for _, m in rep.unreadable]
        out.append("</ul>")
    if rep.estimate_failures:
        out.append("<h2>Recordings the estimate could not read</h2><ul>")
        out += [f"<li>{html.escape(m)}</li>" for _, m in rep.estimate_failures]
        out.append("</ul>")
    out += _html_summary(figs)
    out.append("<h2>Start-ups</h2>")
    out += _html_table(STARTUP_HEADER, (_esc_all(_startup_cells(r, names)) for r in rep.rows))
    out.append("<h2>Checks</h2>")
    out += _html_table(
        ["recording", "#", "gear (–)", *(CHECK_TITLES[c] for c in CHECKS), "result"],
        (
            _esc_all([names[r.recording], str(r.index), str(r.gear)])
            + [_outcome_cell(r.check(c).outcome, r.check(c).detail) for c in CHECKS]
            + [_outcome_cell(r.outcome)]
            for r in rep.rows
        ),
    )
    if rep.failed_rows:
        out.append("<h3>Failed checks</h3><ul>")
        for r in rep.failed_rows:
            for c in r.failed:
                out.append(
                    f"<li>{html.escape(names[r.recording])} #{r.index} (gear {r.gear}): "
                    f"{html.escape(c.detail)}</li>"
                )
        out.append("</ul>")
    out.append("<h2>Summary per gear</h2>")
    out += _html_table(GEAR_HEADER, (_esc_all(_gear_cells(g)) for g in rep.gears))
    cg = cross_gear_lines(rep)
    if cg:
        out.append("<h2>Cross-gear consistency</h2><ul>")
        out += [f"<li>{html.escape(x)}</li>" for x in cg]
        out.append("</ul>")
    out.append("<h2>Limits</h2>")
    out += _html_table(LIMITS_HEADER, (_esc_all(_limit_cells(s)) for s in rep.sources))
    ws = _all_warnings(rep)
    if ws:
        out.append("<h2>Warnings</h2><ul>")
        out += [f"<li>{html.escape(w)}</li>" for w in ws]
        out.append("</ul>")
    out.append("<h2>Figures per start-up</h2>")
    out.append(f"<p>{html.escape(_selection_line(rep, figs))}</p>")
    out += _html_figures(rep, names, figs)
    out.append(f"<p><small>amtlog {html.escape(__version__)}, {REPORT_FORMAT}</small></p>")
    out.append("</body></html>")
    return "\n".join(out) + "\n"


def _img(figs: Figures, data: bytes, alt: str) -> str:
    import base64

    mime = "image/svg+xml" if figs.fmt == "svg" else "image/png"
    b64 = base64.b64encode(data).decode("ascii")
    return f'<img alt="{html.escape(alt)}" src="data:{mime};base64,{b64}">'


def _html_summary(figs: Figures) -> list[str]:
    """The figures over all start-ups, first on the page."""
    if not figs.summary:
        return []
    out = ["<h2>All start-ups at a glance</h2>"]
    for s in figs.summary:
        out.append(
            f"<figure>{_img(figs, s.data, s.stem)}"
            f"<figcaption>{html.escape(s.caption)}</figcaption></figure>"
        )
    return out


def _selection_line(rep: Report, figs: Figures) -> str:
    """Which start-ups have a figure below, and how to get the others."""
    from amtlog.report.plots import FIGURES_ALL, FIGURES_NONE, flagged, selected

    n = len(rep.rows)
    if figs.which == FIGURES_ALL and figs.panels:
        return (
            f"Every start-up ({n}) has its figure (--figures all), drawn as vector panels "
            "from at most four points of each curve per 1/100 inch (the first, lowest, "
            "highest and last: no peak is lost), so that the page stays small."
        )
    if figs.which == FIGURES_ALL:
        return f"Every start-up ({n}) has its figure (--figures all)."
    if figs.which == FIGURES_NONE:
        return f"No figure per start-up (--figures none); --figures all draws all {n}."
    k, m = len(selected(rep.rows, figs.which)), len(flagged(rep.rows))
    if k == m:
        return (
            f"Figures for the {m} of {n} start-ups that failed a check or carry a warning "
            "of the estimate; --figures all draws every one."
        )
    return (
        f"Figures for {k} of the {m} start-ups (of {n}) that failed a check or carry a "
        "warning of the estimate, taken in turn from each kind of flag, the most severe "
        "first; the figures at the top show them all, and --figures all draws every one."
    )


def _html_figures(rep: Report, names: Mapping[str, str], figs: Figures) -> list[str]:
    from amtlog.report.plots import figure_stems

    # a panel's id is its figure's file name without the suffix: report.html#run-startup007
    ids = dict(zip(figs.panels, figure_stems(figs.panels), strict=True))
    out: list[str] = []
    for src in rep.sources:
        if src.source in figs.notes:
            out.append(f"<p>{html.escape(figs.notes[src.source])}.</p>")
        for r in (r for r in rep.rows if r.source == src.source):
            key = (src.source, r.recording, r.index)
            panel, data = figs.panels.get(key), figs.images.get(key)
            if panel is None and data is None:
                continue
            title = f"{names[r.recording]} start-up {r.index} (gear {r.gear})"
            drawn = _img(figs, data or b"", title) if panel is None else panel
            at = f' id="{html.escape(ids[key])}"' if key in ids else ""
            out.append(
                f"<figure{at}>{drawn}"
                f"<figcaption>{html.escape(title)}: (a) observed speeds, cf. Figs. 5/9; "
                "(b) momentum observations, Figs. 6/10; (c) RLS convergence of the inertia, "
                "Figs. 7/11; (d) estimation accuracy, Figs. 8/12.</figcaption></figure>"
            )
    return out
