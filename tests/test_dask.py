"""`estimate --dask`: a LocalCluster of 2 worker processes gives the results of --jobs 1, also
with a long recording split into spans over several tasks, and a worker killed mid-run loses and
duplicates nothing (issue 14)."""

from __future__ import annotations

import itertools
import json
import os
import signal
from pathlib import Path
from typing import Any

import click
import polars as pl
import pytest
from click.testing import CliRunner

pytest.importorskip("distributed")

from amtlog.cli import main
from amtlog.simulate import SimConfig, StartupSpec, bed_toml, simulate, write_mcap

LOADS = (700.0, 1100.0, 1500.0, 900.0)
# six start-ups over 72 s: split past 30 s, three spans of 24 s, of 2, 3 and 1 start-ups (the
# night's 29 s recordings are one task each)
LONG = ((1, 700.0), (3, 900.0), (2, 1200.0), (1, 1500.0), (4, 800.0), (2, 1000.0))
SPLIT_S = "30"


@pytest.fixture(scope="module")
def night(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list[str]]:
    """Four small simulated recordings (two start-ups each) and a bad file, with their bed."""
    folder = tmp_path_factory.mktemp("night")
    files = []
    for k, load in enumerate(LOADS):
        cfg = SimConfig(
            startups=(StartupSpec(1, load, 1.0), StartupSpec(3, load * 0.8, 0.8)), seed=11 + k
        )
        p = folder / f"rec{k}.mcap"
        write_mcap(simulate(cfg), p)
        files.append(str(p))
    (folder / "bed.toml").write_text(bed_toml(cfg))
    bad = folder / "broken.mcap"
    bad.write_bytes(b"not an mcap file")
    files.insert(2, str(bad))
    return folder / "bed.toml", files


def _estimate(args: list[str]) -> tuple[int, str, str]:
    """The command as the entry point runs it (its exit code, stdout, stderr)."""
    r = CliRunner().invoke(main_cli, ["estimate", *args])
    return r.exit_code, r.stdout, r.stderr


@click.command(context_settings={"ignore_unknown_options": True})
@click.argument("args", nargs=-1, type=click.UNPROCESSED)
def main_cli(args: tuple[str, ...]) -> None:
    main(list(args))


def _same_outputs(a: Path, b: Path) -> None:
    da, db = (json.loads((d / "estimate.json").read_text()) for d in (a, b))
    assert da == db
    assert (a / "startups.csv").read_text() == (b / "startups.csv").read_text()
    for name in ("observations.parquet", "traces.parquet"):
        fa, fb = pl.read_parquet(a / name), pl.read_parquet(b / name)
        assert fa.height > 0
        assert fa.equals(fb), name


def test_a_local_cluster_gives_the_results_of_one_job(
    night: tuple[Path, list[str]], tmp_path: Path
) -> None:
    bed, files = night
    code1, out1, _ = _estimate([*files, "--bed", str(bed), "-j", "1", "-o", str(tmp_path / "a")])
    code2, out2, err2 = _estimate(
        [*files, "--bed", str(bed), "--dask", "local:2", "-o", str(tmp_path / "b")]
    )
    assert code1 == code2 == 8  # the bad file fails alone: partial
    assert "broken.mcap" in err2 and "Traceback" not in err2
    assert out1 == out2
    doc = json.loads((tmp_path / "b" / "estimate.json").read_text())
    assert [r["path"] for r in doc["recordings"]] == [f for f in files if "broken" not in f]
    assert sum(len(r["startups"]) for r in doc["recordings"]) == 2 * len(LOADS)
    _same_outputs(tmp_path / "a", tmp_path / "b")


def test_a_killed_worker_loses_and_duplicates_nothing(
    night: tuple[Path, list[str]], tmp_path: Path
) -> None:
    from amtlog.config import load_bed
    from amtlog.details import DetailSpill
    from amtlog.engines.dask import DaskSpec, client_for
    from amtlog.pipeline import estimate_files
    from amtlog.progress import Progress
    from amtlog.results import recording_json

    bed_path, files = night
    bed = load_bed(bed_path)
    good = [f for f in files if "broken" not in f]
    (tmp_path / "ref").mkdir()
    with DetailSpill(tmp_path / "ref") as ref_spill:  # with details, as --out runs
        ref, _ = estimate_files(good, bed, "joint", jobs=1, detail=False, spill=ref_spill)
        ref_spill.write(tmp_path / "ref" / "observations.parquet", tmp_path / "ref" / "t.parquet")

    killed: list[int] = []

    class KillFirst(Progress):
        """After the first recording is done, kill a worker that is busy with another."""

        def __init__(self, client: Any) -> None:
            self.client = client

        def step(self, name: str) -> None:
            if killed:
                return
            busy = self.client.processing()
            pids = self.client.run(os.getpid)
            for addr, tasks in busy.items():
                if tasks:
                    killed.append(pids[addr])
                    os.kill(pids[addr], signal.SIGKILL)
                    return

    out = tmp_path / "k"
    out.mkdir()
    with client_for(DaskSpec(workers=2)) as client, DetailSpill(out) as spill:
        watcher = KillFirst(client)
        results, failures = estimate_files(
            good, bed, "joint", progress=watcher, detail=False, spill=spill, dask_client=client
        )
        spill.write(out / "observations.parquet", out / "traces.parquet")
    assert failures == []
    assert killed  # a worker was killed with a recording in hand
    assert [recording_json(r) for r in results] == [recording_json(r) for r in ref]
    obs = pl.read_parquet(out / "observations.parquet")
    per = obs.group_by("recording", "startup", "method", "observation").len()
    assert per["len"].max() == 1  # no observation written twice
    assert sorted(obs["recording"].unique()) == sorted(good)


def test_without_the_extra_the_message_says_how_to_add_it(
    night: tuple[Path, list[str]], monkeypatch: pytest.MonkeyPatch
) -> None:
    import builtins

    real = builtins.__import__

    def no_distributed(name: str, *args: Any, **kwargs: Any) -> Any:
        if name == "distributed" or name.startswith("distributed."):
            raise ImportError(f"No module named {name!r}", name=name)
        return real(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_distributed)
    bed, files = night
    code, out, err = _estimate([files[0], "--bed", str(bed), "--dask", "local:2"])
    assert code == 2 and out == ""
    assert "--dask needs the optional packages dask and distributed" in err
    assert "pip install 'amtlog[dask]'" in err and "Traceback" not in err


def test_a_bad_dask_address_is_a_usage_error(night: tuple[Path, list[str]]) -> None:
    bed, files = night
    code, _, err = _estimate([files[0], "--bed", str(bed), "--dask", "nowhere"])
    assert code == 2 and "--dask nowhere: expected local, local:N" in err
    code, _, err = _estimate([files[0], "--bed", str(bed), "--dask", "local:2", "-j", "2"])
    assert code == 2 and "--dask and --jobs" in err


def test_a_dataset_made_on_dask_has_the_rows_of_one_job(
    night: tuple[Path, list[str]], tmp_path: Path
) -> None:
    from amtlog.dataset import scan

    bed, files = night
    good = [f for f in files if "broken" not in f]
    frames = []
    for name, how in (("a", ["-j", "1"]), ("b", ["--dask", "local:2"])):
        code, _, err = _estimate(
            [*good, "--bed", str(bed), *how, "-o", str(tmp_path / name), "--dataset"]
        )
        assert code == 0, err
        frames.append(scan(tmp_path / name).collect().drop("estimated_unix_s"))
    assert frames[0].height == 2 * len(LOADS)
    assert frames[0].equals(frames[1])


def test_a_scheduler_address_runs_on_that_cluster(
    night: tuple[Path, list[str]], tmp_path: Path
) -> None:
    from distributed import LocalCluster

    bed, files = night
    good = [f for f in files if "broken" not in f][:2]
    code1, out1, _ = _estimate([*good, "--bed", str(bed), "-j", "1", "--json"])
    with LocalCluster(  # type: ignore[no-untyped-call]
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
    ) as cluster:
        address = cluster.scheduler_address
        assert address.startswith("tcp://127.0.0.1:")
        code2, out2, err2 = _estimate([*good, "--bed", str(bed), "--dask", address, "--json"])
    assert code1 == code2 == 0, err2
    assert json.loads(out1) == json.loads(out2)


@pytest.fixture(scope="module")
def long_night(
    night: tuple[Path, list[str]], tmp_path_factory: pytest.TempPathFactory
) -> tuple[Path, list[str]]:
    """The night's files and a longer recording (six start-ups over 72 s) first."""
    bed, files = night
    cfg = SimConfig(startups=tuple(StartupSpec(g, load, 1.0) for g, load in LONG), seed=5)
    p = tmp_path_factory.mktemp("long") / "long.mcap"
    write_mcap(simulate(cfg), p)
    return bed, [str(p), *files]


def test_the_spans_of_a_recording_give_its_startups_once(
    long_night: tuple[Path, list[str]],
) -> None:
    """In process, with blocks of 5 s: the spans' start-ups, merged, are the one pass's."""
    from amtlog.config import load_bed
    from amtlog.engines.dask import spans_of
    from amtlog.pipeline import SpanEstimate, estimate_file, estimate_span
    from amtlog.results import recording_json

    bed_path, files = long_night
    bed = load_bed(bed_path)
    path = files[0]
    spans = spans_of(path, float(SPLIT_S))
    assert spans is not None and len(spans) == 3
    assert spans[0][0] == -float("inf") and spans[-1][1] == float("inf")
    assert all(a[1] == b[0] for a, b in itertools.pairwise(spans))
    assert spans_of(files[1], float(SPLIT_S)) is None  # 29 s: one task
    whole = estimate_file(path, bed, "joint", block_s=5.0)
    parts = [estimate_span(path, bed, "joint", True, sp, block_s=5.0) for sp in spans]
    assert [len(p.estimates) for p in parts] == [2, 3, 1]
    merged = SpanEstimate.merged(path, "joint", parts)
    assert recording_json(merged) == recording_json(whole)
    assert [e.index for e in merged.startups] == list(range(len(LONG)))
    for a, b in zip(merged.startups, whole.startups, strict=True):
        assert a.history is not None and b.history is not None
        assert a.history.equals(b.history)


def test_a_long_recording_split_over_tasks_gives_the_results_of_one_job(
    long_night: tuple[Path, list[str]], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    bed, files = long_night
    monkeypatch.setenv("AMTLOG_DASK_SPLIT_S", SPLIT_S)  # the long recording: three tasks
    code1, out1, _ = _estimate([*files, "--bed", str(bed), "-j", "1", "-o", str(tmp_path / "a")])
    code2, out2, err2 = _estimate(
        [*files, "--bed", str(bed), "--dask", "local:2", "-o", str(tmp_path / "b")]
    )
    assert code1 == code2 == 8, err2  # the bad file fails alone
    assert out1 == out2
    doc = json.loads((tmp_path / "b" / "estimate.json").read_text())
    assert doc["recordings"][0]["path"] == files[0]
    assert [s["index"] for s in doc["recordings"][0]["startups"]] == list(range(len(LONG)))
    _same_outputs(tmp_path / "a", tmp_path / "b")


def test_bad_engine_settings_are_usage_errors(
    night: tuple[Path, list[str]], monkeypatch: pytest.MonkeyPatch
) -> None:
    from amtlog.engines.dask import DaskSpecError, split_s

    for bad in ("-3", "0", "inf", "soon"):
        monkeypatch.setenv("AMTLOG_DASK_SPLIT_S", bad)
        with pytest.raises(DaskSpecError, match=f"AMTLOG_DASK_SPLIT_S={bad}: expected a positive"):
            split_s()
    monkeypatch.delenv("AMTLOG_DASK_SPLIT_S")
    monkeypatch.setenv("AMTLOG_DASK_START", "fork")
    bed, files = night
    code, out, err = _estimate([files[0], "--bed", str(bed), "--dask", "local:2"])
    assert code == 2 and out == ""
    assert "AMTLOG_DASK_START=fork: expected forkserver or spawn" in err


def test_spawned_workers_give_the_same_results(
    night: tuple[Path, list[str]], monkeypatch: pytest.MonkeyPatch
) -> None:
    bed, files = night
    good = [f for f in files if "broken" not in f][:2]
    code1, out1, _ = _estimate([*good, "--bed", str(bed), "-j", "1", "--json"])
    monkeypatch.setenv("AMTLOG_DASK_START", "spawn")  # distributed's default, not forked
    code2, out2, err2 = _estimate([*good, "--bed", str(bed), "--dask", "local:2", "--json"])
    assert code1 == code2 == 0, err2
    assert json.loads(out1) == json.loads(out2)
