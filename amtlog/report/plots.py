"""The paper's figures for one start-up, drawn from `amtlog estimate`'s observations.parquet.

One figure per start-up, four panels, each the analogue of a pair of the seed paper's figures:

(a) observed speeds vs time, the joint rows' ``speed_rad_s`` (Figs. 5 and 9);
(b) momentum observations, the paper rows' ``momentum_nms`` (Figs. 6 and 10);
(c) RLS convergence of the inertia with the joint estimator's 95% interval, and the paper's
    RLS (Figs. 7 and 11);
(d) estimation accuracy |J_m - J_(m-1)| / |J_(m-1)| of both methods (Figs. 8 and 12).

matplotlib (Agg backend) and polars are imported inside the functions so that importing this
module, and ``amtlog --help``, stay fast.
"""

from __future__ import annotations

import io
import math
import re
from collections.abc import Collection, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from amtlog.errors import BadInput
from amtlog.report.model import CHECK_QUALITY
from amtlog.results import STATUS_OK

if TYPE_CHECKING:
    import polars as pl

    from amtlog.progress import Progress
    from amtlog.report.model import Report, SourceInfo, StartupRow
    from amtlog.report.summary_plots import SummaryFigure

PLOT_FORMATS = ("png", "svg")
TRACES_PARQUET = "traces.parquet"
JOINT = "joint"
PAPER = "paper"


def read_observations(
    path: str | Path,
    required: tuple[str, ...] = ("recording", "startup", "method"),
    wanted: Collection[tuple[str, int]] | None = None,
    columns: Collection[str] | None = None,
) -> pl.DataFrame:
    """observations.parquet (or traces.parquet) as written by ``amtlog estimate --out``, or
    only the rows of the ``wanted`` (recording, start-up) pairs (and perhaps a few more: pick
    each with :func:`startup_observations`), and of the columns only ``columns`` (those of
    them it has, and the ``required`` ones); BadInput if unreadable."""
    import polars as pl

    try:
        if wanted is None and columns is None:
            df = pl.read_parquet(path)
        else:
            # only the start-ups to draw: a night's observations are far larger than a few
            # start-ups' (the report's memory stays bounded by what it draws)
            lazy = pl.scan_parquet(path)
            names = lazy.collect_schema().names()
            if wanted is not None and not set(required) - set(names):
                recs = sorted({rec for rec, _ in wanted})
                idx = sorted({k for _, k in wanted})
                lazy = lazy.filter(pl.col("recording").is_in(recs) & pl.col("startup").is_in(idx))
            if columns is not None:
                lazy = lazy.select([n for n in names if n in set(columns) | set(required)])
            df = lazy.collect()
    except Exception as exc:  # polars raises several types for a damaged file
        raise BadInput(f"{path}: cannot read observations: {exc}") from None
    missing = set(required) - set(df.columns)
    if missing:
        raise BadInput(f"{path}: not amtlog observations (no {', '.join(sorted(missing))})")
    return df


def startup_observations(obs: pl.DataFrame, recording: str, index: int) -> pl.DataFrame:
    """The rows of one start-up of one recording."""
    import polars as pl

    return obs.filter((pl.col("recording") == recording) & (pl.col("startup") == index))


def _col(df: pl.DataFrame, name: str) -> list[float]:
    if name not in df.columns:
        return []
    return [math.nan if v is None else float(v) for v in df[name].to_list()]


def _method(df: pl.DataFrame, method: str) -> pl.DataFrame:
    import polars as pl

    return df.filter(pl.col("method") == method)


def _finite(xs: Sequence[float]) -> list[float]:
    return [x for x in xs if math.isfinite(x)]


def _no_data(ax: Any, what: str) -> None:
    ax.text(0.5, 0.5, f"no {what}", ha="center", va="center", transform=ax.transAxes)


DPI = 110  # on screen and in print: 1100 x 770 pixels
FONT_PT = 10  # text; ticks and legends 9 pt
RC: Any = {  # matplotlib rcParams (Any: its stubs type the keys as literals)
    "font.size": FONT_PT,
    "axes.titlesize": FONT_PT,
    "axes.labelsize": FONT_PT,
    "xtick.labelsize": 9,
    "ytick.labelsize": 9,
    "legend.fontsize": 9,
    "figure.titlesize": 12,
    "svg.fonttype": "none",  # SVG text stays text: selectable, searchable, smaller
}
# the events of a start-up marked in panel (a): (key, label, line style)
EVENTS = (
    ("t_half_engagement_s", "half engagement", ":"),
    ("t_breakaway_s", "breakaway", "--"),
    ("t_lockup_s", "lock-up", "-."),
)
PAPER_NOTE = (
    "The paper's RLS sits far below J: eq. (2) overstates the load, and the noisy Δn\n"
    "shrinks the slope (docs/method.md, \u201cWhy the recipe is biased\u201d)."
)


def _mark_events(ax: Any, events: dict[str, float | None]) -> list[Any]:
    """A vertical line at each event of the start-up; returns them (for a legend)."""
    out = []
    for key, label, style in EVENTS:
        t = events.get(key)
        if t is not None and math.isfinite(t):
            out.append(ax.axvline(t, color="0.3", lw=1.0, ls=style, label=label))
    return out


def _full_ylim(ax: Any, series: Sequence[Sequence[float]]) -> None:
    """A y range that holds every point of the curves (the band may be cut, not a curve)."""
    vals = [v for s in series for v in _finite(s)]
    if len(vals) >= 2:
        lo, hi = min(vals), max(vals)
        pad = 0.06 * (hi - lo) or 0.05 * abs(hi) or 1.0
        ax.set_ylim(lo - pad, hi + pad)


def startup_figure(
    df: pl.DataFrame,
    title: str,
    fmt: str = "png",
    trace: pl.DataFrame | None = None,
    events: dict[str, float | None] | None = None,
) -> bytes:
    """The four panels for one start-up's observations ``df``, as PNG or SVG bytes.

    With ``trace`` (rows of traces.parquet) panel (a) is the paper's Figs. 5/9: motor, input and
    output speed against time, and the clutch position under them; without it, the joint
    estimator's speed readings.  ``events`` (``t_half_engagement_s``, ``t_breakaway_s``,
    ``t_lockup_s``) are marked there.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import FuncFormatter, LogLocator, NullLocator

    if fmt not in PLOT_FORMATS:
        raise ValueError(f"plot format must be one of {PLOT_FORMATS}, got {fmt!r}")
    ev = events or {}
    joint, paper = _method(df, JOINT), _method(df, PAPER)
    with plt.rc_context(RC):
        # a fixed layout: constrained_layout draws every figure twice
        fig = plt.figure(figsize=(10, 7))
        grid = fig.add_gridspec(2, 2, left=0.08, right=0.93, bottom=0.14, top=0.9, wspace=0.42,
                                hspace=0.45)  # fmt: skip
        cell = grid[0, 0].subgridspec(2, 1, height_ratios=(3, 1), hspace=0.08)
        ax_a = fig.add_subplot(cell[0])
        ax_x = fig.add_subplot(cell[1], sharex=ax_a)
        ax_b, ax_c, ax_d = (fig.add_subplot(grid[i, j]) for i, j in ((0, 1), (1, 0), (1, 1)))
        try:
            _draw(fig, ax_a, ax_x, ax_b, ax_c, ax_d, title, joint, paper, trace, ev)
            # minor log ticks are most of the drawing time and add nothing at this size
            if ax_d.get_yscale() == "log":
                ax_d.yaxis.set_minor_locator(NullLocator())
                ax_d.yaxis.set_major_locator(LogLocator(numticks=6))
                # plain tick labels: the default's mathtext is parsed anew for every figure
                ax_d.yaxis.set_major_formatter(FuncFormatter(lambda v, _pos: f"{v:.0e}"))
            for a in (ax_a, ax_x, ax_b, ax_c, ax_d):
                a.grid(True, alpha=0.3)
                # at a fixed height: placing a title clear of the ticks is a fifth of the drawing
                a.set_title(a.get_title(), y=1.0)
            buf = io.BytesIO()
            fig.savefig(buf, format=fmt, dpi=DPI)
        finally:
            plt.close(fig)
    return buf.getvalue()


def _draw(  # noqa: C901 (the four panels of one figure, each with optional series)
    fig: Any, ax: Any, ax_x: Any, ax_b: Any, ax_c: Any, ax_d: Any, title: str,
    joint: pl.DataFrame, paper: pl.DataFrame, trace: pl.DataFrame | None,
    ev: dict[str, float | None],
) -> None:  # fmt: skip
    fig.suptitle(title)
    t, w = _col(joint, "t_s"), _col(joint, "speed_rad_s")
    ax.tick_params(labelbottom=False)
    if trace is not None and trace.height:
        tt = _col(trace, "t_s")
        lines = []
        for name, label in (("motor_speed_rpm", "motor nₘ"), ("input_speed_rpm", "input nᵢ")):
            if name in trace.columns:
                lines += ax.plot(tt, _col(trace, name), lw=1.2, label=label)
        ax.set(title="(a) transmission speeds (Figs. 5/9)", ylabel="speed n (rpm)")
        if "output_speed_rpm" in trace.columns:
            ax2 = ax.twinx()
            lines += ax2.plot(tt, _col(trace, "output_speed_rpm"), lw=1.2, color="tab:green",
                              label="output nₒ")  # fmt: skip
            ax2.set_ylabel("output nₒ (rpm)")
        lines += _mark_events(ax, ev)
        ax.legend(lines, [ln.get_label() for ln in lines], loc="center left")
        if "clutch_position_mm" in trace.columns:
            ax_x.plot(tt, _col(trace, "clutch_position_mm"), lw=1.2, color="tab:purple")
        else:
            _no_data(ax_x, "clutch position")
    elif t and w:
        sources = joint["source"].to_list() if "source" in joint.columns else ["?"] * len(t)
        for src in sorted(set(sources)):
            idx = [i for i, s in enumerate(sources) if s == src]
            ax.plot([t[i] for i in idx], [w[i] for i in idx], ".", ms=3, label=f"{src} shaft")
        _mark_events(ax, ev)
        ax.legend(loc="center left")
        ax.set(title="(a) observed speeds (Figs. 5/9)", ylabel="output-shaft speed ω (rad/s)")
        _no_data(ax_x, "clutch position (no traces.parquet)")
    else:
        _no_data(ax, "speed data")
        _no_data(ax_x, "clutch position")
    _mark_events(ax_x, ev)
    ax_x.set(xlabel="time t (s)", ylabel="clutch x (mm)")

    m = _col(paper, "momentum_nms")
    if m:
        ax_b.plot(_col(paper, "observation"), m, ".", ms=3)
    else:
        _no_data(ax_b, "momentum observations")
    ax_b.set(title="(b) momentum observations (Figs. 6/10)", xlabel="observation m",
             ylabel="momentum Mₘ (N·m·s)")  # fmt: skip

    jn, jj = _col(joint, "observation"), _col(joint, "inertia_rls_kgm2")
    pn, pj = _col(paper, "observation"), _col(paper, "inertia_rls_kgm2")
    if jj:
        ax_c.fill_between(jn, _col(joint, "inertia_lo_kgm2"), _col(joint, "inertia_hi_kgm2"),
                          alpha=0.3, label="joint 95% interval")  # fmt: skip
        ax_c.plot(jn, jj, "-", label="joint RLS")
    if pj:
        ax_c.plot(pn, pj, "-", label="paper RLS, eqs. (6)–(9)")
    if jj or pj:
        _full_ylim(ax_c, [jj, pj])
        ax_c.legend(loc="center right")
    else:
        _no_data(ax_c, "RLS history")
    if jj and pj:
        ax_c.text(0.0, -0.2, PAPER_NOTE, transform=ax_c.transAxes, fontsize=9, va="top",
                  color="0.2")  # fmt: skip
    ax_c.set(title="(c) RLS convergence of the inertia (Figs. 7/11)", xlabel="observation m",
             ylabel="inertia J (kg·m²)")  # fmt: skip

    drawn = False
    for name, part in ((JOINT, joint), (PAPER, paper)):
        n, acc = _col(part, "observation"), _col(part, "estimation_accuracy")
        pts = [(a, b) for a, b in zip(n, acc, strict=True) if math.isfinite(b) and b > 0]
        if pts:
            ax_d.semilogy([p[0] for p in pts], [p[1] for p in pts], "-", label=name)
            drawn = True
    if drawn:
        ax_d.legend(loc="upper right")
    else:
        _no_data(ax_d, "estimation accuracy")
    # dimensionless: no unit to show
    ax_d.set(title="(d) estimation accuracy (Figs. 8/12)", xlabel="observation m",
             ylabel="|Jₘ − Jₘ₋₁| / |Jₘ₋₁|")  # fmt: skip


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", text).strip("_") or "recording"


# which start-ups get their own figure (``amtlog report --figures``)
FIGURES_FLAGGED = "flagged"
FIGURES_ALL = "all"
FIGURES_NONE = "none"
FIGURE_CHOICES = (FIGURES_FLAGGED, FIGURES_ALL, FIGURES_NONE)


# at most this many figures per start-up under --figures flagged: a night where a limit is
# crossed by most start-ups must still give a page a browser opens and a report that takes
# less time than the estimate (docs/report.md); the summary figures show every start-up
MAX_FLAGGED_FIGURES = 12


def flag_rank(r: StartupRow) -> int | None:
    """How severe a start-up's flag is, 0 the most (status not ok, model mismatch, a failed
    estimate-quality check, another failed check, a warning of the estimate only), or None
    when it is not flagged."""
    if r.status != STATUS_OK:
        return 0
    if r.model_mismatch:
        return 1
    if r.failed:
        return 2 if any(c.name == CHECK_QUALITY for c in r.failed) else 3
    return 4 if r.warnings else None


def flagged(rows: Sequence[StartupRow]) -> list[StartupRow]:
    """Every start-up that failed a check or whose estimate carries a warning."""
    return [r for r in rows if flag_rank(r) is not None]


def selected(rows: Sequence[StartupRow], which: str) -> list[StartupRow]:
    """The rows that get a figure of their own under ``--figures which``, in report order.

    ``flagged``: at most :data:`MAX_FLAGGED_FIGURES` of :func:`flagged`, taken in turn from
    each kind of flag, the most severe kind first (:func:`flag_rank`), each kind in report
    order: every kind of trouble is shown by examples, however many start-ups share one."""
    if which not in FIGURE_CHOICES:
        raise ValueError(f"figures must be one of {FIGURE_CHOICES}, got {which!r}")
    if which == FIGURES_ALL:
        return list(rows)
    if which == FIGURES_NONE:
        return []
    kinds: dict[int, list[int]] = {}
    for i, r in enumerate(rows):
        rank = flag_rank(r)
        if rank is not None:
            kinds.setdefault(rank, []).append(i)
    queues = [kinds[k] for k in sorted(kinds)]
    chosen: list[int] = []
    while len(chosen) < MAX_FLAGGED_FIGURES and any(queues):
        for q in queues:
            if q and len(chosen) < MAX_FLAGGED_FIGURES:
                chosen.append(q.pop(0))
    return [rows[i] for i in sorted(chosen)]


@dataclass(frozen=True)
class Figures:
    """The summary figures and the figure of each selected start-up that has observations,
    drawn once for HTML and files."""

    fmt: str
    images: dict[tuple[str, str, int], bytes]  # (source, recording, start-up) -> image bytes
    notes: dict[str, str]  # source -> why it has no figures
    summary: tuple[SummaryFigure, ...] = ()
    which: str = FIGURES_ALL  # the --figures selection the images were drawn for
    # (source, recording, start-up) -> the light panels' <svg> (amtlog.report.panels)
    panels: dict[tuple[str, str, int], str] = field(default_factory=dict)


# below this many figures the workers' start (matplotlib's import) costs more than it saves
PARALLEL_MIN_FIGURES = 8

# observations, title, fmt, trace, events
_Job = tuple["pl.DataFrame", str, str, "pl.DataFrame | None", dict[str, float | None]]


def _draw_all(jobs: list[_Job]) -> list[bytes]:
    """In a worker: the figures of consecutive start-ups."""
    return [startup_figure(df, title, fmt, tr, ev) for df, title, fmt, tr, ev in jobs]


def draw_figures(
    rep: Report, fmt: str = "png", jobs: int = 1, progress: Progress | None = None,
    which: str = FIGURES_FLAGGED, images: bool = True, panels: bool = False,
) -> Figures:  # fmt: skip
    """Draw the summary figures over all start-ups and the figure of each start-up that
    ``which`` selects (:func:`selected`): with ``images``, by matplotlib, ``jobs`` worker
    processes at a time (a figure takes about half a second: a night's start-ups are
    minutes); with ``panels``, as light inline SVG (:mod:`amtlog.report.panels`: a few
    milliseconds each, here).  A result without (readable) observations gets a note.
    ``progress.step`` is called as each figure is done."""
    from amtlog.report.summary_plots import summary_figures

    images_by_key: dict[tuple[str, str, int], bytes] = {}
    notes: dict[str, str] = {}
    keys: list[tuple[str, str, int]] = []
    todo: list[_Job] = []
    chosen = selected(rep.rows, which) if images or panels else []
    svgs: dict[tuple[str, str, int], str] = {}
    if panels and progress is not None:
        progress.total(sum(1 for r in chosen if _source(rep, r.source).observations_path))
    for src in rep.sources:
        rows = [r for r in chosen if r.source == src.source]
        if src.observations_path is None:
            notes[src.source] = (
                f"{src.source}: no observations.parquet beside the results, so no figures "
                "per start-up (give the `amtlog estimate --out` folder for them)"
            )
            continue
        if not rows:
            continue
        if panels:
            from amtlog.report.panels import draw_panels

            got, note = draw_panels(src.source, src.observations_path, rows, progress)
            svgs.update(got)
            if note:
                notes[src.source] = note
            if not images:
                continue
        obs, traces, note = read_source(src.source, src.observations_path,
                                         {(r.recording, r.index) for r in rows})  # fmt: skip
        if note:
            notes[src.source] = note
        if obs is None:
            continue
        for r in rows:
            df = startup_observations(obs, r.recording, r.index)
            tr = None if traces is None else startup_observations(traces, r.recording, r.index)
            keys.append((src.source, r.recording, r.index))
            todo.append((df, figure_title(r), fmt, tr, figure_events(r)))
    if progress is not None and not panels:
        progress.total(len(todo))
    summary = summary_figures(rep, fmt)
    for key, data in zip(keys, _drawn(todo, jobs, None if panels else progress), strict=True):
        images_by_key[key] = data
    return Figures(fmt, images_by_key, notes, summary, which, svgs)


def figure_title(r: StartupRow) -> str:
    """A start-up's figure's title."""
    return f"{Path(r.recording).name} start-up {r.index} (gear {r.gear})"


def figure_events(r: StartupRow) -> dict[str, float | None]:
    """The start-up's events that panel (a) marks."""
    return {k: getattr(r, k) for k, _, _ in EVENTS}


def _source(rep: Report, source: str) -> SourceInfo:
    return next(s for s in rep.sources if s.source == source)


def read_source(
    source: str, path: str | Path, wanted: Collection[tuple[str, int]],
    columns: Collection[str] | None = None,
) -> tuple[pl.DataFrame | None, pl.DataFrame | None, str | None]:  # fmt: skip
    """The observations and traces (None: no traces.parquet) of the ``wanted`` start-ups of
    one source, and a note when either is unreadable (no observations: no figures)."""
    try:
        obs = read_observations(path, wanted=wanted, columns=columns)
    except BadInput as exc:
        return None, None, f"{exc.message}; no figures"
    trace_path = Path(path).with_name(TRACES_PARQUET)
    if not trace_path.exists():
        return obs, None, None
    try:
        traces = read_observations(
            trace_path, required=("recording", "startup", "t_s"), wanted=wanted
        )
    except BadInput as exc:
        return obs, None, f"{exc.message}; speed panels show the readings only"
    return obs, traces, None


def _drawn(todo: list[_Job], jobs: int, progress: Progress | None) -> list[bytes]:
    """The figures of ``todo`` in order, here or in ``jobs`` worker processes."""
    out: list[bytes] = []
    if jobs <= 1 or len(todo) < PARALLEL_MIN_FIGURES:
        for job in todo:
            out.extend(_draw_all([job]))
            if progress is not None:
                progress.step(job[1])
        return out
    from amtlog.workers import in_order, spawn_pool

    # a few parts per worker: the figures come back in order, and progress moves on
    size = max(1, math.ceil(len(todo) / (16 * jobs)))
    parts = [todo[i : i + size] for i in range(0, len(todo), size)]
    with spawn_pool(min(jobs, len(parts))) as pool:
        for part, got in zip(parts, in_order(pool, _draw_all, parts), strict=True):
            out.extend(got)
            if progress is not None:
                for job in part:
                    progress.step(job[1])
    return out


def figure_stems(keys: Collection[tuple[str, str, int]]) -> list[str]:
    """Each figure's name without its suffix, ``<recording>-startup<k>`` with ``k``
    zero-padded to one width (at least 3 digits), so the names sort in start-up order."""
    width = max([3, *(len(str(index)) for _, _, index in keys)])
    names: list[str] = []
    used: set[str] = set()
    for _, recording, index in keys:
        stem = f"{_slug(Path(recording).stem)}-startup{index:0{width}d}"
        name, k = stem, 1
        while name in used:
            k += 1
            name = f"{stem}-{k}"
        used.add(name)
        names.append(name)
    return names


def figure_names(figs: Figures) -> list[str]:
    """Each figure's file name, :func:`figure_stems` and ``.<fmt>``, so the files list in
    start-up order."""
    return [f"{stem}.{figs.fmt}" for stem in figure_stems(figs.images)]


def write_plots(figs: Figures, out_dir: str | Path) -> list[Path]:
    """The summary figures (``summary-1-per-gear.<fmt>``, ``summary-2-checks.<fmt>``) and
    each start-up's figure (named by :func:`figure_names`) into ``out_dir``, all of them or,
    on an error or Ctrl-C, none; returns the files."""
    from amtlog.io.together import write_together

    files = {f"{s.stem}.{figs.fmt}": s.data for s in figs.summary}
    files.update(zip(figure_names(figs), figs.images.values(), strict=True))
    return write_together(out_dir, files)
