"""estimates.mcap is written as its messages are made (issue 13, item 3: ``estimate --out``
on 480 start-ups peaked at 500 MiB holding every observation as a message): the messages, in
their order, and so the file's bytes, are those of the former whole-list writer."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl
import pytest

from amtlog.config import load_bed
from amtlog.details import DetailSpill
from amtlog.estimate import RecordingEstimate
from amtlog.io import estimates_mcap as em
from amtlog.pipeline import estimate_files


def whole_list(
    results: Sequence[RecordingEstimate], observations: pl.DataFrame, origins: Mapping[str, int]
) -> list[tuple[str, int, dict[str, Any]]]:
    """The writer's messages as they were made before: all in one list, sorted by time."""
    from amtlog.results import StartupRecord

    out: list[tuple[str, int, dict[str, Any]]] = []
    for r in results:
        origin = origins.get(r.path, 0)
        for s in r.startups:
            rec = em._clean({"recording": r.path, **StartupRecord.of(s).to_json()})
            t0 = 0.0 if s.t_start_s is None else s.t_start_s
            out.append((em.TOPIC_STARTUP, em._ns(origin, t0), rec))
            for event, attr in em.EVENTS.items():
                t = getattr(s, attr, None)
                if t is not None and math.isfinite(t):
                    msg = {"recording": r.path, "startup": s.index, "event": event, "t_s": t}
                    out.append((em.TOPIC_EVENT, em._ns(origin, t), msg))
    cols = ["recording", "startup", "method", *em.ESTIMATE_FIELDS]
    obs = observations.select([c for c in cols if c in observations.columns])
    for row in obs.iter_rows(named=True):
        origin = origins.get(row["recording"], 0)
        msg = {"recording": row["recording"], "startup": row["startup"]}
        msg["method"] = row.get("method")
        for col, name in em.ESTIMATE_FIELDS.items():
            msg[name] = em._clean(row.get(col))
        out.append((em.TOPIC_ESTIMATE, em._ns(origin, row["t_s"]), msg))
    out.sort(key=lambda m: m[1])
    return out


def test_streamed_messages_and_file_are_the_whole_lists(
    samples: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    bed = load_bed(samples / "bed.toml")
    # two recordings in one file: their messages interleave by time, with equal times too
    files = [str(samples / "new_clutch.mcap"), str(samples / "new_clutch.csv")]
    with DetailSpill(tmp_path) as spill:
        results, failures = estimate_files(files, bed, "joint", spill=spill)
        assert not failures
        spill.write(tmp_path / "observations.parquet", tmp_path / "traces.parquet")
    obs = pl.read_parquet(tmp_path / "observations.parquet")
    origins = {files[0]: 1_700_000_000_123_456_789, files[1]: 0}
    want = whole_list(results, obs, origins)
    assert len(want) > 100 and len({t for _, t, _ in want}) < len(want)  # ties are there
    for batch in (1, 7, 10_000):
        assert list(em.messages(results, obs, origins, batch=batch)) == want
    # the file scanned, its rows read a few at a time (two runs: one per recording)
    scan = pl.scan_parquet(tmp_path / "observations.parquet")
    first = int((obs["recording"] == obs["recording"][0]).sum())
    out = np.empty(obs.height, dtype=np.int64)
    assert em._obs_ns_into(scan, origins, out).tolist() == [0, first]
    for rows, budget in ((5, 8), (1000, 1 << 19)):
        monkeypatch.setattr(em, "READ_ROWS", rows)
        monkeypatch.setattr(em, "READ_BUDGET_ROWS", budget)
        for batch in (1, 7, 10_000):
            assert list(em.messages(results, scan, origins, batch=batch)) == want
    monkeypatch.undo()
    # the file: the same bytes as written from the whole list
    em.write_estimates_mcap(tmp_path / "streamed.mcap", results, obs, origins)
    monkeypatch.setattr(em, "messages", lambda *a, **k: iter(whole_list(*a[:3])))
    em.write_estimates_mcap(tmp_path / "listed.mcap", results, obs, origins)
    assert (tmp_path / "streamed.mcap").read_bytes() == (tmp_path / "listed.mcap").read_bytes()
