"""Light panels for ``--figures all``: each start-up's four panels (those of
:func:`amtlog.report.plots.startup_figure`) as inline SVG, written here from decimated data,
without matplotlib.

A matplotlib PNG costs about a second and 0.2 MB a start-up: a night of 480 is minutes and a
page of 100 MB.  These cost milliseconds and about 10 kB.  Decimation keeps what the eye can
see: per column of the plot, one :data:`UNITS_PER_IN`-th of an inch wide, the first, lowest,
highest and last point of each curve (:func:`m4`, so no peak is lost between columns), then
only the points more than half a column off the line through the others
(:func:`simplify`: a peak is drawn within one column of where it is); dots are kept once per
column and row.  The SVG's user unit is 1/100 inch, its coordinates integers (100 dpi), and
it is shown at its size in inches (96 CSS px an inch), so text of :data:`MIN_FONT_PT` points
reads as that at 100 % zoom.

numpy is imported inside the functions, as matplotlib is in :mod:`amtlog.report.plots`.
"""

from __future__ import annotations

import html
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from amtlog.report.plots import EVENTS, JOINT, PAPER, PAPER_NOTE

if TYPE_CHECKING:
    import numpy as np
    import polars as pl

    from amtlog.progress import Progress
    from amtlog.report.model import StartupRow

UNITS_PER_IN = 100  # SVG user units per inch: integer coordinates are 100 dpi
CSS_PX_PER_IN = 96  # what a browser shows at 100 % zoom
WIDTH_IN, HEIGHT_IN = 10.0, 6.7
MIN_FONT_PT = 9  # ticks and legends; labels and titles 10 pt
TEXT_PT = 10
DP_ROUNDS = 8  # then a segment still off by more keeps every point
DP_TOLERANCE = 0.5  # units: a dropped point lies within half a column of the line drawn
COLORS = ("#1f77b4", "#ff7f0e", "#2ca02c", "#9467bd", "#d62728")  # matplotlib's first
EVENT_DASH = {":": "2 3", "--": "6 4", "-.": "6 3 2 3"}  # plots.EVENTS' line styles


def _fs(pt: float) -> str:
    """A font size in points as SVG user units."""
    return f"{pt * UNITS_PER_IN / 72:.1f}"


def m4(x: np.ndarray, y: np.ndarray, lo: float, hi: float, columns: int) -> list[np.ndarray]:
    """The points of the curve ``(x, y)`` (``x`` ascending) to draw in ``columns`` columns
    over ``[lo, hi]``: per column, its first, lowest, highest and last point, as indices in
    order, one array per run of finite values (a NaN breaks the curve, as in matplotlib).  A
    line through them covers the same columns and rows as the line through all points."""
    import numpy as np

    ok = np.isfinite(y) & np.isfinite(x)
    if not ok.any():
        return []
    idx = np.flatnonzero(ok)
    run = np.cumsum(~ok)[idx]  # which finite run each point is in
    col = np.clip(((x[idx] - lo) / ((hi - lo) or 1.0) * columns).astype(np.int64), 0, columns - 1)
    key = run * (columns + 1) + col  # ascending, as x is: each key's points are together
    starts = np.flatnonzero(np.r_[True, key[1:] != key[:-1]])
    ends = np.r_[starts[1:], key.size] - 1
    by_y = np.lexsort((y[idx], key))  # within each key, lowest y first
    keep = np.unique(np.concatenate([starts, ends, by_y[starts], by_y[ends]]))
    breaks = np.flatnonzero(np.diff(run[keep])) + 1
    return [idx[k] for k in np.split(keep, breaks)]


def simplify(
    px: np.ndarray, py: np.ndarray, tol: float = DP_TOLERANCE, rounds: int = DP_ROUNDS
) -> np.ndarray:
    """Douglas-Peucker: the indices of the points to keep so that no dropped point lies more
    than ``tol`` from the polyline through the kept ones (ends always kept).  Every segment
    is split at its farthest point at once, one round per level; after ``rounds`` rounds the
    segments still too far off keep all their points (a noisy curve keeps most anyway)."""
    import numpy as np

    n = px.size
    if n <= 2:
        return np.arange(n)
    keep = np.zeros(n, dtype=bool)
    keep[0] = keep[-1] = True
    at = np.arange(n)
    for done in range(rounds + 1):
        kept = np.flatnonzero(keep)
        seg = np.minimum(np.searchsorted(kept, at, side="right") - 1, kept.size - 2)
        a, b = kept[seg], kept[seg + 1]
        dx, dy = px[b] - px[a], py[b] - py[a]
        sx, sy = px - px[a], py - py[a]
        norm = np.hypot(dx, dy)
        d = np.where(norm > 0, np.abs(sx * dy - sy * dx) / np.where(norm > 0, norm, 1.0),
                     np.hypot(sx, sy))  # fmt: skip
        d[keep] = -1.0
        new = np.r_[True, seg[1:] != seg[:-1]]
        group = np.cumsum(new) - 1
        best = np.maximum.reduceat(d, np.flatnonzero(new))[group]
        hit = np.flatnonzero((d == best) & (best > tol))
        if not hit.size:
            break
        if done == rounds:
            keep[best > tol] = True
            break
        _, first = np.unique(group[hit], return_index=True)
        keep[hit[first]] = True
    return np.flatnonzero(keep)


def _path(pts: Sequence[tuple[int, int]], dot: bool = False) -> str:
    """SVG path data: a polyline in relative moves, or (``dot``) one zero-length stroke per
    point, which a round cap draws as a dot."""
    if not pts:
        return ""
    out = [f"M{pts[0][0]} {pts[0][1]}"]
    if dot:
        out.append("h0")
    else:
        out.append("l")
    px, py = pts[0]
    first = True
    for x, y in pts[1:]:
        dx, dy = x - px, y - py
        px, py = x, y
        if dot:
            out.append(f"m{dx}{'' if dy < 0 else ' '}{dy}h0")
            continue
        if dx == 0 and dy == 0:
            continue
        sep = "" if first or dx < 0 else " "
        out.append(f"{sep}{dx}{'' if dy < 0 else ' '}{dy}")
        first = False
    if not dot and first:  # a single point: a dot of the line's width
        out[-1] = "h0"
    return "".join(out)


def _nice_step(span: float, n: int) -> float:
    raw = span / max(n, 1)
    mag = 10.0 ** math.floor(math.log10(raw))
    for m in (1.0, 2.0, 2.5, 5.0, 10.0):
        if m * mag >= raw * 0.999:
            return m * mag
    return 10.0 * mag


def _label(v: float, step: float) -> str:
    """``v`` with as many decimals as ``step`` needs, a true minus sign, no "-0"."""
    decimals = next(d for d in range(10) if abs(round(step, d) - step) <= 1e-9 * step or d == 9)
    s = f"{v:.{decimals}f}"
    if float(s) == 0.0:
        s = s.lstrip("-")
    return s.replace("-", "\u2212")


def ticks(lo: float, hi: float, n: int = 5) -> list[tuple[float, str]]:
    """About ``n`` round values within ``[lo, hi]`` (steps 1, 2, 2.5, 5 times a power of
    ten) with their labels."""
    if not (math.isfinite(lo) and math.isfinite(hi)) or hi <= lo:
        return []
    step = _nice_step(hi - lo, n)
    k0, k1 = math.ceil(lo / step - 1e-9), math.floor(hi / step + 1e-9)
    return [(k * step, _label(k * step, step)) for k in range(k0, k1 + 1)]


def log_ticks(lo: float, hi: float) -> list[tuple[float, str]]:
    """Decades within ``[lo, hi]`` (in log10), every one up to 6, else fewer."""
    k0, k1 = math.ceil(lo - 1e-9), math.floor(hi + 1e-9)
    every = max(1, math.ceil((k1 - k0 + 1) / 6))
    return [(float(k), f"1e{k:+03d}".replace("-", "\u2212")) for k in range(k0, k1 + 1, every)]


def _span(values: Sequence[np.ndarray], pad: float = 0.0) -> tuple[float, float] | None:
    import numpy as np

    vals = [v[np.isfinite(v)] for v in values if v.size]
    vals = [v for v in vals if v.size]
    if not vals:
        return None
    lo = float(min(v.min() for v in vals))
    hi = float(max(v.max() for v in vals))
    extra = pad * (hi - lo) or 0.05 * abs(hi) or 1.0
    if hi == lo or pad:
        lo, hi = lo - extra, hi + extra
    return lo, hi


@dataclass(frozen=True)
class Box:
    """A plot area in user units (``top`` < ``bottom``) and the data range it shows."""

    left: float
    top: float
    right: float
    bottom: float
    x: tuple[float, float]
    y: tuple[float, float]

    @property
    def columns(self) -> int:
        return max(1, int(self.right - self.left))

    def px(self, x: np.ndarray) -> np.ndarray:
        lo, hi = self.x
        return self.left + (x - lo) / ((hi - lo) or 1.0) * (self.right - self.left)

    def py(self, y: np.ndarray) -> np.ndarray:
        lo, hi = self.y
        return self.bottom - (y - lo) / ((hi - lo) or 1.0) * (self.bottom - self.top)

    def x_at(self, x: float) -> float:
        """Where the value ``x`` is drawn (units from the left)."""
        lo, hi = self.x
        return self.left + (x - lo) / ((hi - lo) or 1.0) * (self.right - self.left)

    def y_at(self, y: float) -> float:
        """Where the value ``y`` is drawn (units from the top)."""
        lo, hi = self.y
        return self.bottom - (y - lo) / ((hi - lo) or 1.0) * (self.bottom - self.top)


class Svg:
    """The elements of one figure, in drawing order."""

    def __init__(self) -> None:
        self.parts: list[str] = []
        # text last, over everything, grouped by (size, anchor, colour): one <g> each
        self.texts: dict[tuple[float, str, str], list[str]] = {}

    def text(self, x: float, y: float, s: str, pt: float = MIN_FONT_PT, anchor: str = "middle",
             rotate: bool = False, fill: str = "") -> None:  # fmt: skip
        rot = f' transform="rotate(-90 {x:.0f} {y:.0f})"' if rotate else ""
        self.texts.setdefault((pt, anchor, fill), []).append(
            f'<text x="{x:.0f}" y="{y:.0f}"{rot}>{html.escape(s)}</text>'
        )

    def line(self, x: np.ndarray, y: np.ndarray, box: Box, color: str, width: float = 1.2,
             dash: str = "") -> None:  # fmt: skip
        """A curve, decimated (:func:`m4`, :func:`simplify`) and clipped to the box's y."""
        import numpy as np

        if x.size == 0:
            return
        order = np.argsort(x, kind="stable")
        x, y = x[order], y[order]
        d = []
        for run in m4(x, y, box.x[0], box.x[1], box.columns):
            px, py = box.px(x[run]), np.clip(box.py(y[run]), box.top, box.bottom)
            k = simplify(px, py)
            xs, ys = np.rint(px[k]).astype(int).tolist(), np.rint(py[k]).astype(int).tolist()
            d.append(_path(list(zip(xs, ys, strict=True))))
        if not d:
            return
        style = f' stroke-dasharray="{dash}"' if dash else ""
        self.parts.append(
            f'<path d="{"".join(d)}" fill="none" stroke="{color}" stroke-width="{width}"'
            f'{style} stroke-linejoin="round" stroke-linecap="round"/>'
        )

    def dots(self, x: np.ndarray, y: np.ndarray, box: Box, color: str, size: float = 3.0) -> None:
        """A dot per point, once per column and row."""
        import numpy as np

        ok = np.isfinite(x) & np.isfinite(y)
        if not ok.any():
            return
        px = np.rint(box.px(x[ok])).astype(np.int64)
        py = np.rint(np.clip(box.py(y[ok]), box.top, box.bottom)).astype(np.int64)
        cells = np.unique(np.stack([px, py], axis=1), axis=0)  # by x, then y
        pts = [(int(a), int(b)) for a, b in cells]
        self.parts.append(
            f'<path d="{_path(pts, dot=True)}" stroke="{color}" stroke-width="{size}" '
            'stroke-linecap="round"/>'
        )

    def band(self, x: np.ndarray, lo: np.ndarray, hi: np.ndarray, box: Box, color: str) -> None:
        """The area between ``lo`` and ``hi``: per column the lowest ``lo`` and the highest
        ``hi`` (so the band drawn holds every interval), cut to the box."""
        import numpy as np

        ok = np.isfinite(x) & np.isfinite(lo) & np.isfinite(hi)
        if not ok.any():
            return
        order = np.argsort(x[ok], kind="stable")
        x, lo, hi = x[ok][order], lo[ok][order], hi[ok][order]
        col = np.clip(box.px(x) - box.left, 0, box.columns - 1).astype(np.int64)
        starts = np.flatnonzero(np.r_[True, col[1:] != col[:-1]])
        cx = box.px(x[starts])
        top = np.clip(box.py(np.maximum.reduceat(hi, starts)), box.top, box.bottom)
        bot = np.clip(box.py(np.minimum.reduceat(lo, starts)), box.top, box.bottom)
        upper = simplify(cx, top)
        lower = simplify(cx, bot)[::-1]
        pts = [(round(cx[k]), round(top[k])) for k in upper]
        pts += [(round(cx[k]), round(bot[k])) for k in lower]
        self.parts.append(f'<path d="{_path(pts)}z" fill="{color}" fill-opacity="0.3"/>')

    def vline(self, x: float, box: Box, dash: str) -> None:
        lo, hi = box.x
        if math.isfinite(x) and lo <= x <= hi:
            px = round(box.x_at(x))
            self.parts.append(
                f'<path d="M{px} {box.top:.0f}V{box.bottom:.0f}" stroke="#4d4d4d" '
                f'stroke-dasharray="{dash}"/>'
            )

    def axes(self, box: Box, title: str = "", xlabel: str = "", ylabel: str = "",
             xticks: bool = True, yticks: bool = True, ylog: bool = False, right: str = "",
             yright: tuple[float, float] | None = None) -> None:  # fmt: skip
        """The frame, grid, ticks and labels of ``box`` (``ylog``: ``box.y`` is in log10);
        ``right`` labels a second y axis of range ``yright`` on the right."""
        left, t, r, b = box.left, box.top, box.right, box.bottom
        grid: list[str] = []
        for v, s in ticks(*box.x, n=6):
            px = box.x_at(v)
            grid.append(f"M{px:.0f} {t:.0f}V{b:.0f}")
            if xticks:
                self.text(px, b + 17, s)
        for v, s in (log_ticks(*box.y) if ylog else ticks(*box.y, n=5)) if yticks else []:
            py = box.y_at(v)
            grid.append(f"M{left:.0f} {py:.0f}H{r:.0f}")
            self.text(left - 5, py + 4, s, anchor="end")
        if yright is not None:
            twin = Box(left, t, r, b, box.x, yright)
            for v, s in ticks(*yright, n=5):
                self.text(r + 5, twin.y_at(v) + 4, s, anchor="start")
            self.text(r + 52, (t + b) / 2, right, TEXT_PT, rotate=True)
        self.parts.append(f'<path d="{"".join(grid)}" stroke="#000" stroke-opacity="0.12"/>')
        self.parts.append(
            f'<rect x="{left:.0f}" y="{t:.0f}" width="{r - left:.0f}" height="{b - t:.0f}" '
            'fill="none" stroke="#000" stroke-width="0.8"/>'
        )
        if title:
            self.text((left + r) / 2, t - 8, title, TEXT_PT)
        if xlabel:
            self.text((left + r) / 2, b + 38, xlabel, TEXT_PT)
        if ylabel:
            self.text(left - 55, (t + b) / 2, ylabel, TEXT_PT, rotate=True)

    def legend(self, box: Box, entries: Sequence[tuple[str, str, str]], where: str) -> None:
        """(label, colour, dash or "dot") entries in a corner of the box: ``where`` is
        "left" (centre left), "right" (centre right) or "top right"."""
        if not entries:
            return
        row = 17.0
        w = 34 + max(len(s) for s, _, _ in entries) * 6.6
        h = row * len(entries) + 6
        x = box.left + 6 if where == "left" else box.right - 6 - w
        y = box.top + 6 if where == "top right" else (box.top + box.bottom - h) / 2
        self.parts.append(
            f'<rect x="{x:.0f}" y="{y:.0f}" width="{w:.0f}" height="{h:.0f}" fill="#fff" '
            'fill-opacity="0.85" stroke="#ccc"/>'
        )
        for i, (label, color, dash) in enumerate(entries):
            cy = y + 3 + row * (i + 0.5)
            if dash == "dot":
                mark = f'<path d="M{x + 16:.0f} {cy:.0f}h0" stroke="{color}" stroke-width="5" stroke-linecap="round"/>'  # noqa: E501
            else:
                style = f' stroke-dasharray="{dash}"' if dash else ""
                mark = (f'<path d="M{x + 5:.0f} {cy:.0f}h22" stroke="{color}" '
                        f'stroke-width="1.5"{style}/>')  # fmt: skip
            self.parts.append(mark)
            self.text(x + 32, cy + 4, label, anchor="start")

    def no_data(self, box: Box, what: str) -> None:
        self.text((box.left + box.right) / 2, (box.top + box.bottom) / 2, f"no {what}")

    def svg(self, label: str) -> str:
        w, h = WIDTH_IN * UNITS_PER_IN, HEIGHT_IN * UNITS_PER_IN
        css_w, css_h = WIDTH_IN * CSS_PX_PER_IN, HEIGHT_IN * CSS_PX_PER_IN
        return (
            f'<svg xmlns="http://www.w3.org/2000/svg" viewBox="0 0 {w:.0f} {h:.0f}" '
            f'width="{css_w:.0f}" height="{css_h:.0f}" role="img" '
            f'aria-label="{html.escape(label)}" font-family="sans-serif" '
            f'font-size="{_fs(MIN_FONT_PT)}">'
            + "".join(self.parts)
            + "".join(
                f'<g font-size="{_fs(pt)}" text-anchor="{anchor}"'
                + (f' fill="{fill}"' if fill else "")
                + ">"
                + "".join(ts)
                + "</g>"
                for (pt, anchor, fill), ts in self.texts.items()
            )
            + "</svg>"
        )


def _col(df: pl.DataFrame | None, name: str) -> np.ndarray:
    import numpy as np

    if df is None or name not in df.columns or not df.height:
        return np.zeros(0)
    return df[name].cast(float).fill_null(float("nan")).to_numpy()


def _method(df: pl.DataFrame, method: str) -> pl.DataFrame:
    import polars as pl

    if "method" not in df.columns:
        return df.clear()
    return df.filter(pl.col("method") == method)


# the plot areas, in units (1/100 in) of a 10 x 6.7 in figure: left, top, right, bottom
_A = (85.0, 62.0, 440.0, 282.0)  # (a), over the clutch position
_X = (85.0, 290.0, 440.0, 355.0)
_B = (620.0, 62.0, 975.0, 355.0)
_C = (85.0, 440.0, 440.0, 590.0)
_D = (620.0, 440.0, 975.0, 590.0)
_EMPTY = ((0.0, 1.0), (0.0, 1.0))
OBSERVATION = "observation m (–)"  # a count: dimensionless


def startup_panel(
    df: pl.DataFrame,
    title: str,
    trace: pl.DataFrame | None = None,
    events: dict[str, float | None] | None = None,
) -> str:
    """The four panels of :func:`amtlog.report.plots.startup_figure` for one start-up's
    observations ``df`` (and its rows of traces.parquet, ``trace``) as one ``<svg>`` element."""
    ev = {k: v for k, v in (events or {}).items() if v is not None and math.isfinite(v)}
    joint, paper = _method(df, JOINT), _method(df, PAPER)
    g = Svg()
    g.text(WIDTH_IN * UNITS_PER_IN / 2, 24, title, 11)
    if trace is not None and trace.height:
        _speeds(g, trace, ev)
    else:
        _readings(g, joint, ev)
    _momentum(g, paper)
    _convergence(g, joint, paper)
    _accuracy(g, joint, paper)
    return g.svg(title)


def _marks(ev: dict[str, float]) -> list[tuple[str, str, str]]:
    """(event key, label, dash) of the events the start-up has."""
    return [(k, label, EVENT_DASH[style]) for k, label, style in EVENTS if k in ev]


def _speeds(g: Svg, trace: pl.DataFrame, ev: dict[str, float]) -> None:
    """(a) motor and input speed (left), output speed (right) against time, the clutch
    position under them, the events marked."""
    import numpy as np

    tt = _col(trace, "t_s")
    # a margin, so that an event at the first or last sample is not hidden by the frame
    xr = _span([tt, np.array(list(ev.values()), dtype=float)], 0.02) or (0.0, 1.0)
    series = [(_col(trace, n), lab, c) for n, lab, c in (
        ("motor_speed_rpm", "motor nₘ", COLORS[0]), ("input_speed_rpm", "input nᵢ", COLORS[1]),
    ) if n in trace.columns]  # fmt: skip
    out = _col(trace, "output_speed_rpm")
    a = Box(*_A, xr, _span([s for s, _, _ in series], 0.05) or (0.0, 1.0))
    yr2 = _span([out], 0.05)
    g.axes(a, "(a) transmission speeds (Figs. 5/9)", ylabel="speed n (rpm)", xticks=False,
           right="output nₒ (rpm)", yright=yr2)  # fmt: skip
    entries = []
    for s, lab, c in series:
        g.line(tt, s, a, c)
        entries.append((lab, c, ""))
    if yr2 is not None:
        g.line(tt, out, Box(*_A, xr, yr2), COLORS[2])
        entries.append(("output nₒ", COLORS[2], ""))
    for k, label, dash in _marks(ev):
        g.vline(ev[k], a, dash)
        entries.append((label, "#4d4d4d", dash))
    g.legend(a, entries, "left")
    x = _col(trace, "clutch_position_mm")
    xb = Box(*_X, xr, _span([x], 0.08) or (0.0, 1.0))
    has_x = bool(np.isfinite(x).any())
    g.axes(xb, xlabel="time t (s)", ylabel="clutch x (mm)", yticks=has_x)
    if has_x:
        g.line(tt, x, xb, COLORS[3])
    else:
        g.no_data(xb, "clutch position")
    for k, _, dash in _marks(ev):
        g.vline(ev[k], xb, dash)


def _readings(g: Svg, joint: pl.DataFrame, ev: dict[str, float]) -> None:
    """(a) without traces.parquet: the joint estimator's speed readings, per shaft."""
    import numpy as np

    t, w = _col(joint, "t_s"), _col(joint, "speed_rad_s")
    xr = _span([t, np.array(list(ev.values()), dtype=float)], 0.02)
    yr = _span([w], 0.05)
    if xr is None or yr is None:
        a = Box(*_A, *_EMPTY)
        g.axes(a, "(a) observed speeds (Figs. 5/9)", ylabel="speed n (rpm)", xticks=False)
        g.no_data(a, "speed data")
        xb = Box(*_X, *_EMPTY)
        g.axes(xb, xlabel="time t (s)", ylabel="clutch x (mm)", yticks=False)
        g.no_data(xb, "clutch position")
        return
    a = Box(*_A, xr, yr)
    # the legend names the shaft: the input shaft's readings are divided by the gear ratio
    g.axes(a, "(a) observed speeds (Figs. 5/9)", ylabel="speed ω (rad/s)", xticks=False)
    src = np.array(joint["source"].to_list() if "source" in joint.columns else ["?"] * t.size)
    entries = []
    for i, s in enumerate(sorted(set(src.tolist()))):
        color = COLORS[i % len(COLORS)]
        g.dots(t[src == s], w[src == s], a, color)
        entries.append((f"{s} shaft", color, "dot"))
    for k, label, dash in _marks(ev):
        g.vline(ev[k], a, dash)
        entries.append((label, "#4d4d4d", dash))
    g.legend(a, entries, "left")
    xb = Box(*_X, xr, (0.0, 1.0))
    g.axes(xb, xlabel="time t (s)", ylabel="clutch x (mm)", yticks=False)
    g.no_data(xb, "clutch position (no traces.parquet)")


def _momentum(g: Svg, paper: pl.DataFrame) -> None:
    """(b) the paper's momentum observations."""
    pn, m = _col(paper, "observation"), _col(paper, "momentum_nms")
    xr, yr = _span([pn], 0.02), _span([m], 0.05)
    b = Box(*_B, xr or _EMPTY[0], yr or _EMPTY[1])
    g.axes(b, "(b) momentum observations (Figs. 6/10)", xlabel=OBSERVATION,
           ylabel="momentum Mₘ (N·m·s)")  # fmt: skip
    if xr and yr:
        g.dots(pn, m, b, COLORS[0])
    else:
        g.no_data(b, "momentum observations")


def _convergence(g: Svg, joint: pl.DataFrame, paper: pl.DataFrame) -> None:
    """(c) RLS convergence of the inertia: every point of both curves shown, the band may be
    cut (as plots._full_ylim)."""
    import numpy as np

    jn, jj = _col(joint, "observation"), _col(joint, "inertia_rls_kgm2")
    pn, pj = _col(paper, "observation"), _col(paper, "inertia_rls_kgm2")
    has_j, has_p = bool(np.isfinite(jj).any()), bool(np.isfinite(pj).any())
    xr, yr = _span([jn, pn]), _span([jj, pj], 0.06)
    c = Box(*_C, xr or _EMPTY[0], yr or _EMPTY[1])
    g.axes(c, "(c) RLS convergence of the inertia (Figs. 7/11)", xlabel=OBSERVATION,
           ylabel="inertia J (kg·m²)")  # fmt: skip
    if not (xr and yr and (has_j or has_p)):
        g.no_data(c, "RLS history")
        return
    entries = []
    if has_j:
        g.band(jn, _col(joint, "inertia_lo_kgm2"), _col(joint, "inertia_hi_kgm2"), c, COLORS[0])
        g.line(jn, jj, c, COLORS[0])
        entries += [("joint 95% interval", COLORS[0] + "80", ""), ("joint RLS", COLORS[0], "")]
    if has_p:
        g.line(pn, pj, c, COLORS[1])
        entries.append(("paper RLS, eqs. (6)–(9)", COLORS[1], ""))
    g.legend(c, entries, "right")
    if has_j and has_p:
        for i, line in enumerate(PAPER_NOTE.splitlines()):
            g.text(_C[0] - 60, _C[3] + 62 + 16 * i, line, anchor="start", fill="#333")


def _accuracy(g: Svg, joint: pl.DataFrame, paper: pl.DataFrame) -> None:
    """(d) the estimation accuracy of both methods, on a log scale."""
    import numpy as np

    curves = []
    for name, part, color in ((JOINT, joint, COLORS[0]), (PAPER, paper, COLORS[1])):
        n, acc = _col(part, "observation"), _col(part, "estimation_accuracy")
        with np.errstate(divide="ignore", invalid="ignore"):
            logacc = np.where(acc > 0, np.log10(acc), np.nan)
        if np.isfinite(logacc).any():
            curves.append((name, n, logacc, color))
    xr, yr = _span([c[1] for c in curves]), _span([c[2] for c in curves], 0.04)
    d = Box(*_D, xr or _EMPTY[0], yr or _EMPTY[1])
    g.axes(d, "(d) estimation accuracy (Figs. 8/12)", xlabel=OBSERVATION,
           ylabel="|Jₘ − Jₘ₋₁| / |Jₘ₋₁| (–)", ylog=bool(curves))  # fmt: skip
    if not (curves and xr and yr):
        g.no_data(d, "estimation accuracy")
        return
    for _, n, logacc, color in curves:
        g.line(n, logacc, d, color)
    g.legend(d, [(name, color, "") for name, _, _, color in curves], "top right")


# the columns of observations.parquet the panels read
OBS_COLUMNS = (
    "observation", "t_s", "source", "speed_rad_s", "inertia_rls_kgm2", "inertia_lo_kgm2",
    "inertia_hi_kgm2", "estimation_accuracy", "momentum_nms",
)  # fmt: skip
BATCH = 64  # start-ups read at a time: the memory holds a batch's observations, not a night's


def draw_panels(
    source: str, path: str | Path, rows: Sequence[StartupRow], progress: Progress | None = None
) -> tuple[dict[tuple[str, str, int], str], str | None]:
    """The panel of each of ``rows`` (of one source, whose observations.parquet is ``path``),
    read :data:`BATCH` start-ups at a time, and a note when the observations or traces are
    unreadable; ``progress.step`` as each is drawn."""
    from amtlog.report.plots import figure_events, figure_title, read_source

    out: dict[tuple[str, str, int], str] = {}
    note = None
    for i in range(0, len(rows), BATCH):
        batch = rows[i : i + BATCH]
        wanted = {(r.recording, r.index) for r in batch}
        obs, traces, why = read_source(source, path, wanted, OBS_COLUMNS)
        note = note or why
        if obs is None:
            break
        by_startup = obs.partition_by("recording", "startup", as_dict=True)
        by_trace = {} if traces is None else traces.partition_by("recording", "startup",
                                                                 as_dict=True)  # fmt: skip
        for r in batch:
            key = (r.recording, r.index)
            df = by_startup.get(key, obs.clear())
            tr = None if traces is None else by_trace.get(key, traces.clear())
            title = figure_title(r)
            out[(source, r.recording, r.index)] = startup_panel(df, title, tr, figure_events(r))
            if progress is not None:
                progress.step(title)
    return out, note
