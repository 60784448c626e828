"""Progress moves within one file (by recorded time, files weighed by bytes), not 0/1 until
the end; the span it needs is read cheaply from the file."""

from __future__ import annotations

import functools
from pathlib import Path

import pytest

from amtlog.config import load_bed
from amtlog.io.span import recorded_span_s
from amtlog.pipeline import estimate_file, estimate_files
from amtlog.progress import Meter


class _Seen:
    def __init__(self) -> None:
        self.done: list[float] = []
        self.labels: list[str] = []
        self.total = 0.0

    def __call__(self, done: float, total: float, label: str) -> None:
        self.done.append(done)
        self.total = total
        self.labels.append(label)


def test_meter_weighs_files_and_moves_within_one() -> None:
    seen = _Seen()
    m = Meter(seen, {"a.mcap": 100.0, "b.csv": 300.0}, {"a.mcap": 10.0, "b.csv": None})
    m.tick("a.mcap", 1, 5.0)
    assert seen.done[-1] == pytest.approx(50.0) and seen.total == 400.0
    assert seen.labels[-1] == "a.mcap: 1 start-up, 5 s/10 s"
    m.step("a.mcap")
    assert seen.done[-1] == pytest.approx(100.0)
    m.tick("b.csv", 2, 30.0)  # no span known: the label moves, the bar waits for the file
    assert seen.done[-1] == pytest.approx(100.0) and "2 start-ups, 30 s in" in seen.labels[-1]
    m.step("b.csv")
    assert seen.done[-1] == pytest.approx(400.0)


def test_figures_are_counted() -> None:
    seen = _Seen()
    m = Meter(seen)
    m.total(4)
    for k in range(4):
        m.step(f"figure {k}")
    assert seen.done == [0.0, 1.0, 2.0, 3.0, 4.0] and seen.total == 4.0


def test_spans_read_without_reading_the_data(samples: Path) -> None:
    assert recorded_span_s(samples / "new_clutch.mcap") == pytest.approx(32.7, abs=0.05)
    assert recorded_span_s(samples / "new_clutch.csv") == pytest.approx(32.7, abs=0.05)
    assert recorded_span_s(samples / "bed.toml") is None


def test_a_fifo_has_no_span_and_does_not_block(tmp_path: Path) -> None:
    # --dask measures every input's span before its task runs: a FIFO named *.csv hung the
    # whole run (an outside trial); the reader refuses it in its task, exit 8, as with --jobs
    import os

    fifo = tmp_path / "pipe.csv"
    os.mkfifo(fifo)
    assert recorded_span_s(fifo) is None


def test_one_file_moves_the_bar_as_it_is_read(samples: Path) -> None:
    path = str(samples / "new_clutch.mcap")
    bed = load_bed(samples / "bed.toml")
    seen = _Seen()
    m = Meter(seen, {path: 1000.0}, {path: recorded_span_s(path)})
    # blocks of 5 s: the bar moves as each is read, and as each start-up is estimated
    estimate_file(path, bed, "joint", block_s=5.0, on_startup=functools.partial(m.tick, path))
    inner = [d for d in seen.done if 0.0 < d < 1000.0]
    assert len(set(inner)) >= 5, seen.done
    assert inner == sorted(inner)  # never back
    m.step(path)
    assert seen.done[-1] == pytest.approx(1000.0)


def test_estimate_files_ticks_within_a_file(samples: Path) -> None:
    path = str(samples / "new_clutch.mcap")
    seen = _Seen()
    m = Meter(seen, {path: 1000.0}, {path: recorded_span_s(path)})
    estimate_files([path], load_bed(samples / "bed.toml"), "joint", 1, m, detail=False)
    assert any(0.0 < d < 1000.0 for d in seen.done) and seen.done[-1] == pytest.approx(1000.0)
    assert any("3 start-ups" in label for label in seen.labels)
