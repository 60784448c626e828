"""The light SVG panels of `--figures all`: decimation that keeps every peak, a size bounded by
the figure and not by the data, fonts of 9 pt or more, units in every axis label, one panel
per start-up in the page, in batches of the same bytes, no partial page on Ctrl-C."""

from __future__ import annotations

import itertools
import re
import xml.etree.ElementTree as ET
from collections.abc import Callable
from pathlib import Path

import numpy as np
import polars as pl
import pytest

from amtlog.cli import main
from amtlog.report import panels
from amtlog.report.panels import (
    _A,
    COLORS,
    DP_TOLERANCE,
    MIN_FONT_PT,
    UNITS_PER_IN,
    Box,
    Svg,
    m4,
    simplify,
    startup_panel,
)

# conftest's startup_data: start-up k's observations, traces and events
Startups = Callable[[int], tuple[pl.DataFrame, pl.DataFrame, dict[str, float | None]]]


@pytest.fixture(scope="module")
def results(new_clutch_results: Path) -> Path:
    return new_clutch_results


def _points(d: str) -> list[list[tuple[int, int]]]:
    """The absolute points of each subpath of path data made by ``panels._path``."""
    runs: list[list[tuple[int, int]]] = []
    for sub in re.findall(r"M[^M]*", d):
        head, _, rest = sub[1:].partition("l")
        x, y = (int(v) for v in re.findall(r"-?\d+", head)[:2])
        pts = [(x, y)]
        nums = [int(v) for v in re.findall(r"-?\d+", rest)]
        for dx, dy in zip(nums[::2], nums[1::2], strict=True):
            x, y = x + dx, y + dy
            pts.append((x, y))
        runs.append(pts)
    return runs


def _paths(svg: str, color: str) -> list[list[tuple[int, int]]]:
    return [p for d in re.findall(rf'<path d="([^"]*)" fill="none" stroke="{color}"', svg)
            for p in _points(d)]  # fmt: skip


def test_m4_keeps_a_one_sample_spike_and_the_lowest_point() -> None:
    rng = np.random.default_rng(5)
    x = np.linspace(0.0, 10.0, 100_001)
    y = rng.normal(0.0, 0.01, x.size)
    y[31_337], y[77_000] = 5.0, -3.0
    keep = np.concatenate(m4(x, y, 0.0, 10.0, 400))
    assert keep.size <= 4 * 400
    assert 31_337 in keep and 77_000 in keep
    assert y[keep].max() == y.max() and y[keep].min() == y.min()


def test_m4_breaks_the_curve_at_a_nan() -> None:
    x = np.arange(10.0)
    y = np.r_[np.ones(4), np.nan, np.ones(5)]
    runs = m4(x, y, 0.0, 9.0, 100)
    assert [r.tolist() for r in runs] == [[0, 1, 2, 3], [5, 6, 7, 8, 9]]


@pytest.mark.parametrize("seed", range(5))
def test_simplify_drops_only_points_within_the_tolerance(seed: int) -> None:
    rng = np.random.default_rng(seed)
    px = np.sort(rng.uniform(0, 400, 1500))
    py = np.cumsum(rng.normal(0, 0.4, px.size)) + 3 * np.sin(px / 30)
    keep = simplify(px, py)
    assert keep[0] == 0 and keep[-1] == px.size - 1 and keep.size < px.size
    worst = 0.0
    for a, b in itertools.pairwise(keep):
        dx, dy = px[b] - px[a], py[b] - py[a]
        sx, sy = px[a : b + 1] - px[a], py[a : b + 1] - py[a]
        worst = max(worst, float(np.max(np.abs(sx * dy - sy * dx)) / np.hypot(dx, dy)))
    assert worst <= DP_TOLERANCE


def test_a_line_reaches_its_peak_within_one_column() -> None:
    x = np.linspace(0.0, 1.0, 50_000)
    y = np.sin(6 * x) * 0.2
    y[12_345] = 3.0  # one sample, far above the rest
    box = Box(*_A, (0.0, 1.0), (-1.0, 3.5))
    g = Svg()
    g.line(x, y, box, COLORS[0])
    pts = _paths("".join(g.parts), COLORS[0])[0]
    top = min(p[1] for p in pts)
    assert abs(top - box.y_at(3.0)) <= 1.0
    lowest = max(p[1] for p in pts)
    assert abs(lowest - box.y_at(float(y.min()))) <= 1.0
    assert len("".join(g.parts)) < 8_000  # bounded by the columns, not the 50,000 samples


def test_the_panel_holds_the_start_ups_peak_speed(startup_data: Startups) -> None:
    obs, tr, ev = startup_data(0)
    svg = startup_panel(obs, "start-up 0", tr, ev)
    speeds = [tr[n].to_numpy() for n in ("motor_speed_rpm", "input_speed_rpm")]
    lo = min(float(np.nanmin(s)) for s in speeds)
    hi = max(float(np.nanmax(s)) for s in speeds)
    pad = 0.05 * (hi - lo)
    t = tr["t_s"].to_numpy()
    times = np.r_[t, [v for v in ev.values() if v is not None]]
    box = Box(*_A, (float(times.min()), float(times.max())), (lo - pad, hi + pad))
    for name, color in (("motor_speed_rpm", COLORS[0]), ("input_speed_rpm", COLORS[1])):
        pts = [p for run in _paths(svg, color) for p in run]
        peak = float(np.nanmax(tr[name].to_numpy()))
        assert abs(min(p[1] for p in pts) - box.y_at(peak)) <= 1.0, name


def test_panel_size_is_bounded_by_the_figure_not_the_samples(startup_data: Startups) -> None:
    obs, tr, ev = startup_data(1)
    small = startup_panel(obs, "t", tr, ev)
    assert len(small.encode()) < 20_000
    # the same start-up with its trace at 40 times the rate, and noisy
    t = tr["t_s"].to_numpy()
    fine_t = np.linspace(t[0], t[-1], 40 * t.size)
    rng = np.random.default_rng(1)
    dense = pl.DataFrame(
        {"t_s": fine_t}
        | {n: np.interp(fine_t, t, tr[n].to_numpy()) + rng.normal(0, 2.0, fine_t.size)
           for n in ("motor_speed_rpm", "input_speed_rpm", "output_speed_rpm",
                     "clutch_position_mm")}
    )  # fmt: skip
    big = startup_panel(obs, "t", dense, ev)
    assert len(big.encode()) < 60_000  # four curves of at most 4 points per column each


def test_fonts_are_9_pt_or_more_and_every_axis_has_its_unit(startup_data: Startups) -> None:
    obs, tr, ev = startup_data(0)
    svg = startup_panel(obs, "start-up 0", tr, ev)
    sizes = [float(v) for v in re.findall(r'font-size="([0-9.]+)"', svg)]
    assert sizes and min(sizes) / UNITS_PER_IN * 72 >= MIN_FONT_PT >= 9
    assert "font-size:" not in svg and "<style" not in svg  # no CSS that could shrink it
    # shown at its size in inches: the user unit is 1/UNITS_PER_IN in at 96 CSS px an inch
    size = re.search(r'viewBox="0 0 (\d+) (\d+)" width="(\d+)" height="(\d+)"', svg)
    assert size is not None
    w, h, css_w, css_h = (float(v) for v in size.groups())
    assert css_w / w * UNITS_PER_IN == pytest.approx(96, abs=0.5)
    assert css_h / h * UNITS_PER_IN == pytest.approx(96, abs=0.5)
    texts = re.findall(r'<text x="\d+" y="\d+" transform="rotate[^"]*">([^<]*)</text>', svg)
    labels = [html_unescape(t) for t in texts]  # the y labels, rotated
    assert set(labels) == {
        "speed n (rpm)", "output nₒ (rpm)", "clutch x (mm)", "momentum Mₘ (N·m·s)",
        "inertia J (kg·m²)", "|Jₘ − Jₘ₋₁| / |Jₘ₋₁| (–)",
    }  # fmt: skip
    for x_label in ("time t (s)", "observation m (–)"):
        assert f">{x_label}</text>" in svg
    for text in ("half engagement", "breakaway", "lock-up", "motor nₘ", "docs/method.md"):
        assert text in svg, text


def html_unescape(s: str) -> str:
    import html

    return html.unescape(s)


def test_without_traces_panel_a_shows_the_readings_and_events_inside_the_frame(
    startup_data: Startups,
) -> None:
    obs, _, ev = startup_data(0)
    svg = startup_panel(obs, "start-up 0", None, ev)
    shown = ("input shaft", "output shaft", "speed ω (rad/s)", "clutch x (mm)",
             "no clutch position (no traces.parquet)", "half engagement", "lock-up")  # fmt: skip
    for text in shown:
        assert text in svg, text
    # an event at the first or last reading is drawn inside the frame, not on it
    lines = [int(x) for x in re.findall(r'<path d="M(\d+) 62V282" stroke="#4d4d4d"', svg)]
    assert len(lines) == sum(v is not None for v in ev.values())
    assert all(_A[0] < x < _A[2] for x in lines)


def test_panels_without_traces_or_history_say_so() -> None:
    empty = pl.DataFrame({"method": [], "observation": [], "t_s": []},
                         schema={"method": pl.String, "observation": pl.Int64,
                                 "t_s": pl.Float64})  # fmt: skip
    svg = startup_panel(empty, "nothing", None, {})
    for what in ("no speed data", "no momentum observations", "no RLS history",
                 "no estimation accuracy"):  # fmt: skip
        assert what in svg


def test_every_start_up_in_the_page_in_order_and_batches_change_no_byte(
    results: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    def page(name: str) -> str:
        with pytest.raises(SystemExit) as e:
            main(["report", str(results), "--format", "html", "--figures", "all", "-j", "2",
                  "--out", str(tmp_path / name)])  # fmt: skip
        assert e.value.code in (0, 1)
        return (tmp_path / name).read_text(encoding="utf-8")

    from amtlog import workers

    def no_pool(*_: object) -> None:
        raise AssertionError("--figures all in HTML draws no matplotlib figure in workers")

    monkeypatch.setattr(workers, "spawn_pool", no_pool)
    monkeypatch.setattr("amtlog.report.plots.PARALLEL_MIN_FIGURES", 1)
    one = page("a.html")
    for svg in re.findall(r"<svg .*?</svg>", one, flags=re.S):
        ET.fromstring(svg)  # each panel is well-formed XML: it can be saved as a .svg file
    ids = re.findall(r'<figure id="([^"]+)"><svg ', one)
    assert ids == [f"new_clutch-startup{k:03d}" for k in range(3)] == sorted(ids)
    assert one.count("<img ") == 2  # the summary figures
    monkeypatch.setattr(panels, "BATCH", 1)
    assert page("b.html") == one


def test_ctrl_c_while_drawing_panels_leaves_no_page(
    results: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    drawn: list[str] = []
    real = panels.startup_panel

    def interrupted(*args: object, **kw: object) -> str:
        if drawn:
            raise KeyboardInterrupt
        drawn.append("one")
        return real(*args, **kw)  # type: ignore[arg-type]

    monkeypatch.setattr(panels, "startup_panel", interrupted)
    out = tmp_path / "r.html"
    with pytest.raises(SystemExit) as e:
        main(["report", str(results), "--format", "html", "--figures", "all", "--out", str(out)])
    assert e.value.code == 130
    assert list(tmp_path.iterdir()) == []
