"""`amtlog info` in blocks: the streaming statistics against the whole-file ones."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from numpy.typing import NDArray

from amtlog.align import gap_stats
from amtlog.cli.info_cmd import describe
from amtlog.config import load_bed
from amtlog.io.ingest import load_recording
from amtlog.io.streaminfo import EXACT_VALUES, IntervalStats, describe_streamed


def _streamed(
    t: NDArray[np.float64], cuts: NDArray[np.int64], event: bool = False
) -> IntervalStats:
    st = IntervalStats(event=event)
    for part in np.split(t, cuts):
        st.add(part)
    return st


@pytest.mark.parametrize("seed", range(6))
def test_intervals_on_a_clock_are_exact(seed: int) -> None:
    rng = np.random.default_rng(seed)
    t = np.arange(20_000, dtype=np.float64) * 0.01
    drop = rng.choice(t.size - 10, size=8, replace=False)  # dropouts of 2 to 5 samples
    for k in drop:
        t = np.delete(t, slice(k, k + int(rng.integers(2, 6))))
    cuts = np.sort(rng.choice(np.arange(1, t.size), size=7, replace=False))
    assert _streamed(t, cuts).stats() == gap_stats(t)
    assert _streamed(t, cuts, event=True).stats() == gap_stats(t, event=True)


@pytest.mark.parametrize("seed", range(4))
def test_jittered_intervals_give_the_rate_within_the_bin_and_every_gap(seed: int) -> None:
    rng = np.random.default_rng(seed)
    # far more distinct intervals than are kept exactly
    t: NDArray[np.float64] = np.cumsum(rng.normal(0.01, 0.0005, 30_000))
    t[5000:] += 0.07  # a gap of 8 periods
    t[20000:] += 0.035
    cuts = np.sort(rng.choice(np.arange(1, t.size), size=5, replace=False))
    st = _streamed(t, cuts)
    assert st.exact is None and len(set(np.diff(t).tolist())) > EXACT_VALUES
    got, want = st.stats(), gap_stats(t)
    assert got.samples == want.samples
    assert got.rate_hz == pytest.approx(want.rate_hz, rel=1e-4)
    assert (got.gaps, got.longest_gap_s) == (want.gaps, want.longest_gap_s) and want.gaps >= 2


def _holed_csv(src: Path, dst: Path) -> Path:
    """The sample CSV with a stretch of rows and a few single rows taken out."""
    lines = src.read_text().splitlines(keepends=True)
    keep = [ln for k, ln in enumerate(lines) if not (3000 <= k < 3050 or k in (100, 4001, 4003))]
    dst.write_text("".join(keep))
    return dst


def test_streamed_description_is_the_whole_files(samples: Path, tmp_path: Path) -> None:
    bed = load_bed(samples / "bed.toml")
    for path in (
        samples / "new_clutch.mcap",
        samples / "worn_clutch.mcap",
        _holed_csv(samples / "new_clutch.csv", tmp_path / "holed.csv"),
    ):
        whole = describe(load_recording(path, bed), bed)
        streamed = describe_streamed(path, bed)
        assert streamed is not None
        assert describe(streamed, bed) == whole
        if path.suffix == ".csv":
            assert any(c["gaps"] for c in whole["channels"])
