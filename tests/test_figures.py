"""The paper's figures as an engineer wants them: resolution, fonts, event marks and clutch
position in (a), whole curves in (c), the note on the paper's bias, symbols, file names."""

from __future__ import annotations

import re
import struct
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from amtlog import clutch
from amtlog.cli import main
from amtlog.report.plots import (
    DPI,
    RC,
    Figures,
    _full_ylim,
    figure_names,
    startup_figure,
)

# conftest's startup_data: start-up k's observations, traces and events
Startups = Callable[[int], tuple[Any, Any, dict[str, float | None]]]


@pytest.fixture(scope="module")
def results(new_clutch_results: Path) -> Path:
    return new_clutch_results


def _svg(startup_data: Startups, index: int) -> str:
    obs, tr, events = startup_data(index)
    return startup_figure(obs, "start-up", "svg", tr, events).decode()


def test_resolution_and_fonts() -> None:
    assert DPI >= 100
    sizes = [v for k, v in RC.items() if k.endswith("size")]
    assert sizes and min(sizes) >= 9


def test_png_files_are_100_dpi_or_more_and_zero_padded(results: Path, tmp_path: Path) -> None:
    figs = tmp_path / "figs"
    with pytest.raises(SystemExit) as e:
        main(["report", str(results), "--plots", str(figs), "--figures", "all"])
    assert e.value.code == 0
    names = sorted(p.name for p in figs.iterdir())
    assert names == [f"new_clutch-startup{k:03d}.png" for k in range(3)] + [
        "summary-1-per-gear.png", "summary-2-checks.png",
    ]  # fmt: skip
    for name in names:
        data = (figs / name).read_bytes()
        w, h = struct.unpack(">II", data[16:24])
        assert w == 10 * DPI and h >= 6 * DPI
        k = data.index(b"pHYs")  # pixels per metre
        ppm = struct.unpack(">I", data[k + 4 : k + 8])[0]
        assert ppm * 0.0254 >= 100
    assert struct.unpack(">II", (figs / names[0]).read_bytes()[16:24]) == (10 * DPI, 7 * DPI)


def test_file_names_keep_order_past_999() -> None:
    images = {("s", "run.mcap", i): b"" for i in (0, 7, 1234)}
    assert figure_names(Figures("png", images, {})) == [
        "run-startup0000.png", "run-startup0007.png", "run-startup1234.png",
    ]  # fmt: skip


def test_panel_a_marks_the_events_and_shows_the_clutch(
    startup_data: Startups,
) -> None:
    svg = _svg(startup_data, 0)
    for text in ("half engagement", "breakaway", "lock-up", "clutch x (mm)", "motor nₘ"):
        assert text in svg, text
    # a dimensionless axis has no "(1)"; the note on the paper's RLS points to the method
    assert "(1)" not in svg and "docs/method.md" in svg
    assert "|Jₘ − Jₘ₋₁| / |Jₘ₋₁|" in svg


def test_panel_c_holds_every_point_of_both_curves() -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots()
    joint = [150.0, 171.0, 167.2, 167.5]
    paper = [28.0, 55.0, 66.0, float("nan")]
    _full_ylim(ax, [joint, paper])
    lo, hi = ax.get_ylim()
    plt.close(fig)
    assert lo < 28.0 and hi > 171.0


def test_wear_plot_counts_start_ups_in_whole_numbers(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    got: list[Any] = []
    from amtlog.clutch import plots as clutch_plots

    monkeypatch.setattr(clutch_plots, "_save", lambda fig, path: got.append(fig))
    wear = [
        clutch.WearPoint("a.mcap", "kiss-test", 4.0, 0, 10.10, (10.09, 10.11), 0.10),
        clutch.WearPoint("b.mcap", "kiss-test", 36.0, 2, 10.20, (10.19, 10.21), 0.20),
        clutch.WearPoint("c.mcap", "kiss-test", 69.0, 4, 10.30, (10.29, 10.31), 0.30),
    ]
    trend = clutch.fit_wear_trend([w.t_s for w in wear], [w.wear_offset_mm for w in wear],
                                  [w.startups for w in wear])  # fmt: skip
    res = clutch.RecordingsFit.__new__(clutch.RecordingsFit)
    object.__setattr__(res, "recordings", ())
    object.__setattr__(res, "wear", tuple(wear))
    object.__setattr__(res, "trend", trend)
    clutch.plot_wear(res, tmp_path / "w.png")
    fig = got[0]
    fig.canvas.draw()
    ax_n = fig.axes[1]
    ticks = [t for t in ax_n.get_xticks() if ax_n.get_xlim()[0] <= t <= ax_n.get_xlim()[1]]
    assert ticks and all(float(t).is_integer() for t in ticks), ticks
    assert ax_n.get_xlabel() == "start-ups before N"
    assert re.search(r"\((s|h|d)\)$", fig.axes[0].get_xlabel())
    assert np.isfinite(ax_n.get_ylim()).all()
