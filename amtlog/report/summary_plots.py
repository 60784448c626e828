"""The figures over all start-ups that open the HTML report: what a reader of a night of
hundreds of start-ups looks at first, before any one start-up's four panels.

- **per gear**: inertia and load torque against start-up time, each with its 95% interval,
  one row of two panels per gear (their scales differ by the gear ratio squared);
- **checks**: peak belt acceleration against its limit, and the estimate-quality flags (a
  failed check, a status that is not ``ok``, a model mismatch, a warning of the estimate) of
  every start-up on the same time axis.

Start-ups that failed a check are drawn in red in every panel.  The time axis is the
start-up's ``t_start_s`` in its recording when the report holds one recording, else the
start-ups' order in the report (recordings marked by thin lines).  matplotlib is imported
inside the functions, as in :mod:`amtlog.report.plots`.
"""

from __future__ import annotations

import io
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from amtlog.report.model import CHECK_BELT, CHECK_QUALITY, FAIL, StartupRow
from amtlog.report.plots import DPI, PLOT_FORMATS, RC
from amtlog.results import STATUS_OK

if TYPE_CHECKING:
    from amtlog.report.model import Report

SUMMARY_PER_GEAR = "summary-1-per-gear"
SUMMARY_CHECKS = "summary-2-checks"
FIG_WIDTH_IN = 10.0
GEAR_ROW_IN = 2.4  # height of one gear's row of panels (inches)
MAX_GEAR_ROWS = 12  # beyond this the per-gear figure would be taller than a page of reading


@dataclass(frozen=True)
class SummaryFigure:
    """One summary figure: its file stem (sorts before the start-ups' figures' names), a
    caption for the HTML page, and the image bytes."""

    stem: str
    caption: str
    data: bytes


def _timeline(rows: Sequence[StartupRow]) -> tuple[list[float], str, list[float]]:
    """(x of each row, axis label, x of each boundary between recordings)."""
    if len({r.recording for r in rows}) <= 1 and all(r.t_start_s is not None for r in rows):
        ts = [float(r.t_start_s or 0.0) for r in rows]
        span = max(ts, default=0.0) - min(ts, default=0.0)
        scale, unit = (3600.0, "h") if span > 7200 else (60.0, "min") if span > 600 else (1.0, "s")
        return [t / scale for t in ts], f"start-up time in the recording t ({unit})", []
    bounds = [i - 0.5 for i in range(1, len(rows)) if rows[i].recording != rows[i - 1].recording]
    return [float(i) for i in range(len(rows))], "start-up, in report order (–)", bounds


def _save(fig: Any, fmt: str) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format=fmt, dpi=DPI)
    return buf.getvalue()


def _errorbars(
    ax: Any,
    xs: Sequence[float],
    rows: Sequence[StartupRow],
    value: Callable[[StartupRow], float | None],
    ci: Callable[[StartupRow], tuple[float, float] | None],
) -> int:
    """Values with their 95% intervals (red: a failed check); returns how many were drawn."""
    drawn = 0
    for failed, color, label in ((False, "tab:blue", "estimate, 95% interval"),
                                 (True, "tab:red", "failed a check")):  # fmt: skip
        x: list[float] = []
        y: list[float] = []
        lo: list[float] = []
        hi: list[float] = []
        for xi, r in zip(xs, rows, strict=True):
            v = value(r)
            if v is None or (r.outcome == FAIL) != failed:
                continue
            c = ci(r)
            x.append(xi)
            y.append(v)
            lo.append(v - c[0] if c else 0.0)
            hi.append(c[1] - v if c else 0.0)
        if x:
            ax.errorbar(x, y, yerr=[lo, hi], fmt="o", ms=2.5, lw=0.8, color=color, label=label)
            drawn += len(x)
    return drawn


def _per_gear(rows: Sequence[StartupRow], fmt: str, plt: Any) -> SummaryFigure:
    xs, xlabel, bounds = _timeline(rows)
    gears = sorted({r.gear for r in rows})
    shown = gears[:MAX_GEAR_ROWS]
    fig = plt.figure(figsize=(FIG_WIDTH_IN, 1.2 + GEAR_ROW_IN * len(shown)))
    try:
        grid = fig.add_gridspec(len(shown), 2, left=0.09, right=0.98, wspace=0.28,
                                bottom=0.8 / fig.get_figheight(),
                                top=1 - 0.9 / fig.get_figheight(), hspace=0.55)  # fmt: skip
        fig.suptitle(f"Estimates of {len(rows)} start-ups per gear, with their 95% intervals")
        top: list[Any] = []
        legend: dict[str, Any] = {}  # one legend for all panels, under the title
        for i, g in enumerate(shown):
            sel = [k for k, r in enumerate(rows) if r.gear == g]
            gx, grows = [xs[k] for k in sel], [rows[k] for k in sel]
            panels = (
                ("inertia J (kg·m²)", lambda r: r.inertia_kgm2, lambda r: r.inertia_ci95_kgm2),
                ("load torque T (N·m)", lambda r: r.load_torque_nm,
                 lambda r: r.load_torque_ci95_nm),
            )  # fmt: skip
            for j, (ylabel, value, ci) in enumerate(panels):
                # one time axis per column: the tick labels are drawn once, under the last row
                ax = fig.add_subplot(grid[i, j], sharex=top[j] if i else None)
                if not i:
                    top.append(ax)
                n = _errorbars(ax, gx, grows, value, ci)
                if not n:
                    ax.text(0.5, 0.5, "no estimate", ha="center", va="center",
                            transform=ax.transAxes)  # fmt: skip
                for b in bounds:
                    ax.axvline(b, color="0.7", lw=0.6)
                ax.set_title(f"gear {g}: {ylabel.split(' (')[0]} ({n} of {len(grows)})", y=1.0)
                ax.set_ylabel(ylabel)
                ax.grid(True, alpha=0.3)
                if i == len(shown) - 1:
                    ax.set_xlabel(xlabel)
                else:
                    ax.tick_params(labelbottom=False)
                for h, lab in zip(*ax.get_legend_handles_labels(), strict=True):
                    legend.setdefault(lab, h)
        if legend:
            under_title = (0.5, 1 - 0.3 / fig.get_figheight())
            fig.legend(list(legend.values()), list(legend), loc="upper center", ncols=2,
                       bbox_to_anchor=under_title, frameon=False)  # fmt: skip
        if len(gears) > len(shown):
            fig.text(0.5, 0.005, f"gears {', '.join(map(str, gears[len(shown):]))} not shown "
                     "(see the tables)", ha="center", va="bottom")  # fmt: skip
        data = _save(fig, fmt)
    finally:
        plt.close(fig)
    caption = (
        "Inertia and load torque of every start-up against its start time, per gear, with "
        "the 95% intervals; red: a start-up that failed a check."
    )
    return SummaryFigure(SUMMARY_PER_GEAR, caption, data)


# the estimate-quality flags, top to bottom: (label, test)
FLAGS: tuple[tuple[str, Callable[[StartupRow], bool]], ...] = (
    ("status not ok", lambda r: r.status != STATUS_OK),
    ("model mismatch", lambda r: bool(r.model_mismatch)),
    ("quality check failed", lambda r: r.check(CHECK_QUALITY).outcome == FAIL),
    ("any check failed", lambda r: r.outcome == FAIL),
    ("warning of the estimate", lambda r: bool(r.warnings)),
)


def _checks(rows: Sequence[StartupRow], fmt: str, plt: Any) -> SummaryFigure:
    xs, xlabel, bounds = _timeline(rows)
    fig = plt.figure(figsize=(FIG_WIDTH_IN, 6.5))
    try:
        grid = fig.add_gridspec(2, 1, height_ratios=(3, 2), left=0.2, right=0.98, bottom=0.1,
                                top=0.9, hspace=0.4)  # fmt: skip
        fig.suptitle(f"Soft-start and estimate-quality checks of {len(rows)} start-ups")
        ax = fig.add_subplot(grid[0])
        ax_f = fig.add_subplot(grid[1], sharex=ax)
        for failed, color, label in ((False, "tab:blue", "within the limit or not checked"),
                                     (True, "tab:red", "above the limit")):  # fmt: skip
            pts = [
                (x, r.max_belt_accel_m_s2)
                for x, r in zip(xs, rows, strict=True)
                if r.max_belt_accel_m_s2 is not None
                and (r.check(CHECK_BELT).outcome == FAIL) == failed
            ]
            if pts:
                ax.plot([p[0] for p in pts], [p[1] for p in pts], "o", ms=3, color=color,
                        label=label)  # fmt: skip
        limits = sorted({lim for r in rows if (lim := r.check(CHECK_BELT).limit) is not None})
        for lim in limits:
            ax.axhline(lim, color="tab:red", ls="--", lw=1.2, label=f"limit {lim:g} m/s²")
        if not any(r.max_belt_accel_m_s2 is not None for r in rows):
            ax.text(0.5, 0.5, "no belt acceleration (the bed has no [conveyor])", ha="center",
                    va="center", transform=ax.transAxes)  # fmt: skip
        else:
            ax.legend(loc="best")
        ax.set(title="peak belt acceleration against its limit", ylabel="peak belt acc. (m/s²)")
        ax.tick_params(labelbottom=False)
        labels = []
        for k, (label, test) in enumerate(FLAGS):
            hit = [x for x, r in zip(xs, rows, strict=True) if test(r)]
            y = len(FLAGS) - 1 - k
            if hit:
                ax_f.plot(hit, [y] * len(hit), "|", ms=12, mew=1.5, color="tab:red")
            labels.append((y, f"{label} ({len(hit)})"))
        ax_f.set_yticks([y for y, _ in labels], [t for _, t in labels])
        ax_f.set_ylim(-0.7, len(FLAGS) - 0.3)
        ax_f.set(title="estimate-quality flags (start-ups flagged)", xlabel=xlabel)
        for a in (ax, ax_f):
            for b in bounds:
                a.axvline(b, color="0.7", lw=0.6)
            a.grid(True, alpha=0.3)
        if xs:
            pad = 0.02 * ((max(xs) - min(xs)) or 1.0)
            ax.set_xlim(min(xs) - pad, max(xs) + pad)
        data = _save(fig, fmt)
    finally:
        plt.close(fig)
    caption = (
        "Peak belt acceleration of every start-up against its limit (dashed), and which "
        "start-ups carry an estimate-quality flag; the counts are in the labels."
    )
    return SummaryFigure(SUMMARY_CHECKS, caption, data)


def summary_figures(rep: Report, fmt: str = "png") -> tuple[SummaryFigure, ...]:
    """The summary figures of ``rep`` (none when it holds no start-up)."""
    if fmt not in PLOT_FORMATS:
        raise ValueError(f"plot format must be one of {PLOT_FORMATS}, got {fmt!r}")
    if not rep.rows:
        return ()
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    with plt.rc_context(RC):
        return (_per_gear(rep.rows, fmt, plt), _checks(rep.rows, fmt, plt))
