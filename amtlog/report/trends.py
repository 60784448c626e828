"""Trends across a fleet dataset (:mod:`amtlog.dataset`): per bed and gear, how the load torque
and the inertia move against calendar time, and whether a trend will cross a bed limit.

Each trend is the least-squares line through the start-ups that estimated (status ok), value
against time in days; its slope comes with a 95 % interval (Student t, n - 2 degrees of
freedom).  The check fails when the slope's interval excludes zero and the line, from the last
start-up on, crosses a limit of the bed within the horizon (``--horizon-days``); a level
already outside a limit is reported as crossed now.  The limits are the nominal ± tolerance of
the bed's [limits] (``inertia_nominal_kgm2``, ``load_nominal_nm``, ``tolerance_pct``), which
``amtlog report``'s flags override.

The wear offset (mm) that ``amtlog fit-clutch ... --dataset`` adds is trended the same way, per
bed (every kiss-point measurement, against the time it was measured), and checked against the
bed's ``max_wear_offset_mm`` (an upper limit only).  A bed whose load torque and wear offset
rise together is warned about (:func:`rising_together`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import polars as pl

from amtlog.results import Limits, effective_limits

DEFAULT_HORIZON_DAYS = 30.0
DAY_S = 86_400.0
QUANTITIES = (
    # (column, label, the limits' nominal)
    ("load_torque_nm", "load torque (N·m)", "load_nominal_nm"),
    ("inertia_kgm2", "inertia (kg·m²)", "inertia_nominal_kgm2"),
)
WEAR_LABEL = "wear offset (mm)"


@dataclass(frozen=True)
class Trend:
    """One quantity's trend against calendar time for one bed and gear, and when it crosses a
    limit."""

    bed: str
    gear: int | None  # None: a quantity of the bed, not of a gear (the wear offset)
    quantity: str  # the column
    label: str
    n: int
    nights: int
    first_date: str
    last_date: str
    level: float  # the line at the last start-up
    slope_per_day: float
    slope_ci95_per_day: tuple[float, float] | None
    limits: tuple[float | None, float | None]  # (low, high)
    days_to_limit: float | None  # from the last start-up, along the line; 0 if already past
    status: str  # "pass", "fail", "not checked" (no limit), "too few" (n < 3 or one instant)
    n_label: str = "start-ups"

    def to_json(self) -> dict[str, Any]:
        return {
            "bed": self.bed,
            "gear": self.gear,
            "quantity": self.quantity,
            "startups": self.n if self.n_label == "start-ups" else None,
            "points": self.n,
            "points_are": self.n_label,
            "nights": self.nights,
            "first_date": self.first_date,
            "last_date": self.last_date,
            "level": self.level,
            "slope_per_day": self.slope_per_day,
            "slope_ci95_per_day": None
            if self.slope_ci95_per_day is None
            else list(self.slope_ci95_per_day),
            "limit_low": self.limits[0],
            "limit_high": self.limits[1],
            "days_to_limit": self.days_to_limit,
            "status": self.status,
        }


def line_fit(x: list[float], y: list[float]) -> tuple[float, float, tuple[float, float] | None]:
    """(value at max(x), slope, the slope's 95 % interval) of the least-squares line; no
    interval below three points or with every x the same."""
    from amtlog.numerics import t_quantile

    n = len(x)
    mx, my = sum(x) / n, sum(y) / n
    sxx = sum((a - mx) ** 2 for a in x)
    if n < 2 or sxx <= 0.0:
        return my, 0.0, None
    b = sum((a - mx) * (c - my) for a, c in zip(x, y, strict=True)) / sxx
    a0 = my - b * mx
    level = a0 + b * max(x)
    if n < 3:
        return level, b, None
    rss = sum((c - a0 - b * a) ** 2 for a, c in zip(x, y, strict=True))
    se = math.sqrt(rss / (n - 2) / sxx)
    h = t_quantile(0.975, n - 2) * se
    return level, b, (b - h, b + h)


def _band(lim: Limits, nominal_key: str) -> tuple[float | None, float | None]:
    nominal = getattr(lim, nominal_key)
    if nominal is None or lim.tolerance_pct is None:
        return None, None
    tol = lim.tolerance_pct / 100.0
    return nominal * (1.0 - tol), nominal * (1.0 + tol)


def _days_to(level: float, slope: float, band: tuple[float | None, float | None]) -> float | None:
    lo, hi = band
    if (lo is not None and level < lo) or (hi is not None and level > hi):
        return 0.0
    if slope > 0 and hi is not None:
        return (hi - level) / slope
    if slope < 0 and lo is not None:
        return (lo - level) / slope
    return None


def _trend(
    bed: str,
    gear: int | None,
    col: str,
    label: str,
    rows: pl.DataFrame,
    time_col: str,
    band: tuple[float | None, float | None],
    horizon_days: float,
    n_label: str,
) -> Trend:
    x = [t / DAY_S for t in rows[time_col].to_list()]
    y = rows[col].to_list()
    level, slope, ci = line_fit(x, y)
    days = _days_to(level, slope, band)
    if ci is None:
        status = "too few"
    elif band == (None, None):
        status = "not checked"
    else:
        significant = ci[0] > 0 or ci[1] < 0
        crossing = days is not None and (days == 0.0 or (significant and days <= horizon_days))
        status = "fail" if crossing else "pass"
    dates = rows["date"].cast(pl.Utf8)
    return Trend(
        bed,
        gear,
        col,
        label,
        rows.height,
        dates.n_unique(),
        str(dates.min()),
        str(dates.max()),
        level,
        slope,
        ci,
        band,
        days,
        status,
        n_label,
    )


def trends(
    frame: pl.DataFrame,
    bed_docs: dict[str, dict[str, Any]],
    flags: Limits,
    horizon_days: float = DEFAULT_HORIZON_DAYS,
    clutch: pl.DataFrame | None = None,
) -> list[Trend]:
    """Every (bed, gear, quantity) trend of the dataset's rows ``frame``, then each bed's wear
    offset trend from fit-clutch's rows ``clutch`` (:func:`amtlog.dataset.scan_clutch`)."""
    out: list[Trend] = []
    ok = frame.filter(pl.col("status") == "ok")
    for (bed, gear), g in sorted(
        ok.partition_by(["bed", "gear"], as_dict=True).items(), key=lambda kv: kv[0]
    ):
        lim = effective_limits((bed_docs.get(str(bed)) or {}).get("limits") or {}, flags)
        for col, label, nominal_key in QUANTITIES:
            rows = g.filter(pl.col(col).is_not_null()).sort("startup_unix_s")
            if rows.height == 0:
                continue
            band = _band(lim, nominal_key)
            out.append(
                _trend(
                    str(bed), int(gear), col, label, rows, "startup_unix_s", band, horizon_days,
                    "start-ups",
                )
            )  # fmt: skip
    if clutch is None:
        return out
    worn = clutch.filter(pl.col("wear_offset_mm").is_not_null())
    for (bed,), g in sorted(worn.partition_by(["bed"], as_dict=True).items(), key=lambda kv: kv[0]):
        limit = ((bed_docs.get(str(bed)) or {}).get("limits") or {}).get("max_wear_offset_mm")
        high = float(limit) if isinstance(limit, int | float) and math.isfinite(limit) else None
        rows = g.sort("measured_unix_s")
        out.append(
            _trend(
                str(bed), None, "wear_offset_mm", WEAR_LABEL, rows, "measured_unix_s",
                (None, high), horizon_days, "kiss-point measurements",
            )
        )  # fmt: skip
    return out


def _rising(t: Trend) -> bool:
    """The slope's 95 % interval lies above zero."""
    return t.slope_ci95_per_day is not None and t.slope_ci95_per_day[0] > 0


def rising_together(rows: list[Trend]) -> list[str]:
    """A warning for each bed whose wear offset and load torque (in any gear) both rise (each
    slope's 95 % interval above zero): the estimator takes the clutch torque from the bed's
    clutch curve, so a clutch that wore past it makes the load look larger as it wears; the
    load is then probably biased, not growing.  The fix is to estimate with the clutch that
    fit-clutch fitted (``estimate --clutch``)."""
    out = []
    for w in rows:
        if w.quantity != "wear_offset_mm" or not _rising(w):
            continue
        gears = sorted(
            t.gear
            for t in rows
            if t.bed == w.bed and t.quantity == "load_torque_nm" and t.gear is not None
            and _rising(t)
        )  # fmt: skip
        if not gears:
            continue
        which = "gear" if len(gears) == 1 else "gears"
        out.append(
            f"bed {w.bed}: the load torque ({which} {', '.join(map(str, gears))}) rises with the"
            f" wear offset ({_fmt(w.slope_per_day, 3)} mm/day): the load is probably biased by a"
            " worn clutch estimated with the new clutch's curve; estimate again with the fitted"
            " clutch (amtlog fit-clutch RECORDING --bed BED.toml --out CLUTCH.toml, then amtlog"
            " estimate ... --clutch CLUTCH.toml)"
        )
    return out


def load_dataset(folder: Path) -> tuple[pl.DataFrame, pl.DataFrame, dict[str, dict[str, Any]]]:
    """The dataset's start-up rows needed for trends (read lazily: only these columns), its
    fit-clutch rows and its beds."""
    from amtlog.dataset import bed_docs, dataset_schema, partition_files, scan, scan_clutch

    cols = ["bed", "date", "gear", "status", "startup_unix_s", "content_sha256"]
    cols += [q[0] for q in QUANTITIES]
    if partition_files(folder):
        frame = scan(folder).select(cols).collect()
    else:  # only fit-clutch has added to it yet
        kinds = {**dataset_schema(), "bed": pl.Utf8(), "date": pl.Date()}
        frame = pl.DataFrame(schema={c: kinds[c] for c in cols})
    return frame, scan_clutch(folder), bed_docs(folder)


def _fmt(v: float | None, digits: int = 4) -> str:
    return "–" if v is None else f"{v:.{digits}g}"


def _limits_text(band: tuple[float | None, float | None]) -> str:
    lo, hi = band
    if lo is None:
        return "–" if hi is None else f"≤ {_fmt(hi)}"
    return f"≥ {_fmt(lo)}" if hi is None else f"{_fmt(lo)}–{_fmt(hi)}"


def _counts(frame: pl.DataFrame, clutch: pl.DataFrame) -> tuple[int, int, int]:
    """(recordings, nights, beds) of the start-ups and fit-clutch's rows together."""
    cols = ["content_sha256", "date", "bed"]
    both = pl.concat([frame.select(cols), clutch.select(cols).cast(frame.select(cols).schema)])
    return tuple(both[c].n_unique() for c in cols)  # type: ignore[return-value]


def markdown(
    folder: Path,
    frame: pl.DataFrame,
    rows: list[Trend],
    horizon_days: float,
    clutch: pl.DataFrame,
) -> str:
    """The trends report as markdown (``clutch``: fit-clutch's rows, maybe none)."""
    n_rec, nights, beds = _counts(frame, clutch)
    kiss = f", {clutch.height} kiss-point measurements" if clutch.height else ""
    lines = [
        f"# amtlog fleet report: {folder}",
        "",
        f"{frame.height} start-ups{kiss} of {n_rec} recordings, {nights} nights, {beds} beds.",
        "",
        f"## Trends (horizon {horizon_days:g} days)",
        "",
        "| bed | gear | quantity | points | nights | from | to | level | slope (/day) "
        "| slope 95% (/day) | limits | days to limit | check |",
        "| --- | ---: | --- | ---: | ---: | --- | --- | ---: | ---: | --- | --- | ---: | --- |",
    ]
    for t in rows:
        ci = (
            "–"
            if t.slope_ci95_per_day is None
            else (f"[{_fmt(t.slope_ci95_per_day[0], 3)}, {_fmt(t.slope_ci95_per_day[1], 3)}]")
        )
        lim = _limits_text(t.limits)
        days = "–" if t.days_to_limit is None else f"{t.days_to_limit:.1f}"
        gear = "–" if t.gear is None else str(t.gear)
        lines.append(
            f"| {t.bed} | {gear} | {t.label} | {t.n} | {t.nights} | {t.first_date} "
            f"| {t.last_date} | {_fmt(t.level)} | {_fmt(t.slope_per_day, 3)} | {ci} | {lim} "
            f"| {days} | {t.status} |"
        )
    failed = [t for t in rows if t.status == "fail"]
    lines += ["", f"**{len(failed)} of {len(rows)} trends cross a limit within the horizon.**", ""]
    for w in rising_together(rows):
        lines += [f"Warning: {w}", ""]
    return "\n".join(lines)


def fleet_report(folder: Path, fmt: str, flags: Limits, horizon_days: float) -> tuple[str, int]:
    """The dataset's report text (markdown or json) and its exit code (1: a trend fails)."""
    from amtlog.errors import BadInput, ExitCode
    from amtlog.io.fileio import json_text

    frame, clutch, beds = load_dataset(folder)
    if frame.height == 0 and clutch.height == 0:
        raise BadInput(f"{folder}: the dataset holds no start-up and no kiss-point measurement yet")
    rows = trends(frame, beds, flags, horizon_days, clutch)
    n_rec, nights, _ = _counts(frame, clutch)
    failed = any(t.status == "fail" for t in rows)
    code = int(ExitCode.CHECK_FAILED if failed else ExitCode.OK)
    if fmt == "json":
        doc = {
            "format": "amtlog-fleet-report/1",
            "dataset": str(folder),
            "startups": frame.height,
            "kiss_point_measurements": clutch.height,
            "recordings": n_rec,
            "nights": nights,
            "horizon_days": horizon_days,
            "trends": [t.to_json() for t in rows],
            "warnings": rising_together(rows),
            "passed": not failed,
        }
        return json_text(doc), code
    return markdown(folder, frame, rows, horizon_days, clutch), code
