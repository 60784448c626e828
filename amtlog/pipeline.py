"""The whole job for one or many files: ingest -> segment -> estimate, and the result files."""

from __future__ import annotations

import functools
import glob
import math
import os
from collections.abc import Callable, Iterator
from contextlib import nullcontext
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeVar

import polars as pl

from amtlog.config import Bed
from amtlog.errors import AmtlogError, InputNotFound
from amtlog.estimate import (
    RecordingEstimate,
    StartupEstimate,
    estimate_window,
    recording_estimate,
)
from amtlog.io.fileio import atomic_write, atomic_write_text, json_text, refuse_overwrite_inputs
from amtlog.io.remote import is_url
from amtlog.progress import Progress
from amtlog.results import StartupRecord, startup_table_columns, startup_table_row
from amtlog.segment import Startup

# takes what an estimate carries for the result files, returns the estimate to keep
Keep = Callable[[str, StartupEstimate], StartupEstimate]

if TYPE_CHECKING:
    from amtlog.details import DetailSpill, Parts
    from amtlog.recording import StreamBlock

RECORDING_SUFFIXES = (".mcap", ".mf4", ".mdf", ".parquet", ".csv", ".tsv")


def expand_inputs(inputs: list[str]) -> list[str]:
    """Files, folders (their recordings: files named as in :data:`RECORDING_SUFFIXES`) and
    globs, in the order given, without repeats.  A folder with no recording is an error
    (InputNotFound): a nightly job given an empty or wrong folder must not pass."""
    out: list[str] = []
    for item in inputs:
        p = Path(item)
        if is_url(item):  # fsspec: a file or a glob (amtlog.io.remote)
            from amtlog.io.remote import expand_url

            found = expand_url(item)
        elif p.is_dir():
            found = sorted(str(f) for f in p.iterdir() if f.suffix.lower() in RECORDING_SUFFIXES)
            if not found:
                others = sorted(f.name for f in p.iterdir())
                there = f"; it holds {', '.join(others[:8])}" if others else " (it is empty)"
                if len(others) > 8:
                    there += f" and {len(others) - 8} more"
                raise InputNotFound(
                    f"{item}: no recording in this folder (files named"
                    f" {', '.join('*' + s for s in RECORDING_SUFFIXES)}){there}"
                )
        elif any(c in item for c in "*?[") and not p.exists():
            found = sorted(glob.glob(item, recursive=True))
            if not found:
                raise InputNotFound(f"{item}: no file matches")
        else:
            found = [item]
        out.extend(f for f in found if f not in out)
    return out


BLOCK_S = 600.0  # recording read this many seconds at a time: memory bounded for any length


def estimate_file(
    path: str,
    bed: Bed,
    method: str,
    detail: bool = True,
    block_s: float = BLOCK_S,
    on_startup: Callable[[int, float], None] | None = None,
    keep: Keep | None = None,
    local: str | None = None,
    threads: int = 1,
) -> RecordingEstimate:
    """One recording (read from ``local`` when given: a local copy of the URL ``path``),
    read block by block (:mod:`amtlog.windows`): memory stays bounded however long it is.
    ``on_startup(count, t_s)`` is called as each start-up is done and as each block has been
    used (the count so far, how far into the recording), and ``keep(path, estimate)`` may
    take what the estimate carries for the result files (:class:`amtlog.details.DetailSpill`):
    it returns the estimate to keep.

    The start-ups are estimated on ``threads`` threads (:mod:`amtlog.estimate.threads`: the
    same results, in the same order; one with the numpy kernel), the reading stays on this
    one.  They are not spread over processes: measured on 2 cores, the spawned workers'
    imports and the pickling cost more than they saved (polars already reads on every
    core); see docs/performance.md.  (A Dask cluster splits a long recording:
    :func:`estimate_span`.)
    """
    part = estimate_span(path, bed, method, detail, None, block_s, on_startup, keep, local, threads)
    return part.recording(path, method)


@dataclass(frozen=True)
class SpanEstimate:
    """The start-ups of one span of a recording (those whose gear-in lies in it), before the
    recording's own checks; :meth:`merged` makes the recording's result of all its spans."""

    startups: tuple[Startup, ...]
    estimates: tuple[StartupEstimate, ...]
    # of every block read: the whole recording's when the span reaches its end
    warnings: tuple[str, ...]

    def recording(self, path: str, method: str) -> RecordingEstimate:
        """The recording's result, this being its only span."""
        return recording_estimate(
            path, method, list(self.startups), list(self.estimates), list(self.warnings)
        )

    @staticmethod
    def merged(path: str, method: str, spans: list[SpanEstimate]) -> RecordingEstimate:
        """The recording's result from all its spans, in time order (the last reaches the
        recording's end: its warnings are the recording's)."""
        return recording_estimate(
            path,
            method,
            [s for p in spans for s in p.startups],
            [e for p in spans for e in p.estimates],
            list(spans[-1].warnings),
        )


def estimate_span(
    path: str,
    bed: Bed,
    method: str,
    detail: bool,
    span: tuple[float, float] | None,
    block_s: float = BLOCK_S,
    on_startup: Callable[[int, float], None] | None = None,
    keep: Keep | None = None,
    local: str | None = None,
    threads: int = 1,
) -> SpanEstimate:
    """The start-ups whose gear-in lies in ``span`` (``[from, to)`` s of the recording; None:
    all of them), as :func:`estimate_file` estimates them.

    The blocks are read from the recording's start (a start-up's window and number depend on
    what came before it: the carry of :func:`amtlog.windows.startup_windows`) up to the first
    start-up past the span, but only the span's own start-ups are estimated: spans that cover
    the time axis give every start-up once, numbered and estimated as in one pass.  They are
    estimated on ``threads`` threads (:func:`estimate_file`).
    """
    from amtlog.estimate.threads import in_order, useful_threads
    from amtlog.io.ingest import iter_blocks
    from amtlog.windows import StartupWindow, startup_windows

    t_lo, t_hi = (-math.inf, math.inf) if span is None else span
    warnings: list[str] = []
    starts: list[Startup] = []
    ests: list[StartupEstimate] = []

    def blocks() -> Iterator[StreamBlock]:
        # reading is most of the time: the progress moves as each block is done with too;
        # closed here when the work stops early (an error, Ctrl-C), not by the collector
        it = iter_blocks(path if local is None else local, bed, block_s)
        try:
            for b in it:
                yield b
                if on_startup is not None:
                    on_startup(len(ests), b.t_to_s)
        finally:
            _close(it)

    windows = startup_windows(blocks(), bed, path, warnings)

    def ours() -> Iterator[StartupWindow]:
        for w in windows:
            if w.startup.t_start_s >= t_hi:
                return  # the windows come in time order: the rest are later spans'
            if w.startup.t_start_s >= t_lo:
                yield w

    def estimate(w: StartupWindow) -> StartupEstimate:
        return estimate_window(w, bed, method, detail)

    done = in_order(estimate, ours(), useful_threads(threads))
    try:
        for w, est in done:
            starts.append(w.startup)
            ests.append(est if keep is None else keep(path, est))
            if on_startup is not None:
                on_startup(len(ests), w.startup.t_end_s)
    finally:
        _close(done)
        _close(windows)
    return SpanEstimate(tuple(starts), tuple(ests), tuple(warnings))


def _close(it: Iterator[Any]) -> None:
    """Close a generator now (its files with it) rather than when it is collected."""
    close = getattr(it, "close", None)
    if close is not None:
        close()


R = TypeVar("R")


def _guarded(path: str, work: Callable[[str | None], R]) -> R | AmtlogError:
    """``work(local)`` on ``path`` (``local``: a local copy of a URL, else None), its library
    warnings named by the file; an AmtlogError is returned, not raised (a bad file fails
    alone)."""
    from amtlog.pywarnings import reading

    try:
        with reading(path):
            if not is_url(path):
                return work(None)
            from amtlog.io.remote import local_copy, renamed

            with local_copy(path) as local:
                try:
                    return work(local)
                except AmtlogError as exc:
                    raise renamed(exc, local, path) from None
    except AmtlogError as exc:
        return exc


def _estimate_one(
    path: str,
    bed: Bed,
    method: str,
    detail: bool,
    on_startup: Callable[[int, float], None] | None = None,
    keep: Keep | None = None,
    threads: int = 1,
) -> RecordingEstimate | AmtlogError:
    return _guarded(
        path,
        lambda local: estimate_file(
            path, bed, method, detail, on_startup=on_startup, keep=keep, local=local,
            threads=threads,
        ),
    )  # fmt: skip


def _estimate_in_worker(
    path: str, bed: Bed, method: str, detail: bool, folder: Path | None
) -> tuple[RecordingEstimate | AmtlogError, Parts]:
    """In a worker: one file; with ``folder``, its details written to part files there."""
    if folder is None:
        return _estimate_one(path, bed, method, detail), {}
    from amtlog.details import DetailSpill

    spill = DetailSpill.joining(folder)
    return _estimate_one(path, bed, method, True, keep=spill.keep), spill.parts()


def estimate_span_in_worker(
    path: str,
    bed: Bed,
    method: str,
    detail: bool,
    folder: Path | None,
    span: tuple[float, float],
) -> tuple[SpanEstimate | AmtlogError, Parts]:
    """In a worker: one span of a file (:func:`estimate_span`), as :func:`_estimate_in_worker`
    does a whole file."""
    keep = None
    spill = None
    if folder is not None:
        from amtlog.details import DetailSpill

        spill = DetailSpill.joining(folder)
        keep, detail = spill.keep, True
    out = _guarded(
        path,
        lambda local: estimate_span(path, bed, method, detail, span, keep=keep, local=local),
    )
    return out, ({} if spill is None else spill.parts())


def estimate_files(
    inputs: list[str],
    bed: Bed,
    method: str,
    jobs: int = 1,
    progress: Progress | None = None,
    detail: bool = True,
    spill: DetailSpill | None = None,
    dask_client: Any = None,
) -> tuple[list[RecordingEstimate], list[tuple[str, Exception]]]:
    """Estimate every file, ``jobs`` at a time in worker processes; results keep the input
    order.  A bad file is reported and skipped, the others still run.  ``progress.step(path)``
    is called as each file finishes, and ``progress.tick`` as a file read here (not in a
    worker) yields its start-ups.  With ``spill`` the details (``detail`` is then implied) go
    to its part files as they come, in the input order.  With ``dask_client`` (a
    ``distributed.Client``) each file is one task on its cluster (:mod:`amtlog.engines.dask`)
    and ``jobs`` is not used.  One file's start-ups are estimated on ``jobs`` threads (at
    most the cores; :func:`estimate_file`)."""
    paths = expand_inputs(inputs)
    outcome: dict[str, RecordingEstimate | AmtlogError] = {}
    if dask_client is not None:
        from amtlog.engines import dask as dask_engine

        folder = None if spill is None else spill.folder
        outcome, dparts = dask_engine.run(dask_client, paths, bed, method, detail, folder, progress)
        if spill is not None:
            for path in paths:
                spill.adopt(dparts[path])
    elif jobs <= 1 or len(paths) <= 1:
        threads = min(jobs, os.cpu_count() or 1)
        for path in paths:
            tick = None
            if progress is not None:
                tick = functools.partial(progress.tick, path)
            keep = None if spill is None else spill.keep
            outcome[path] = _estimate_one(
                path, bed, method, detail or keep is not None, tick, keep, threads
            )
            if progress is not None:
                progress.step(path)
    else:
        folder = None if spill is None else spill.folder
        from amtlog.workers import as_done, spawn_pool

        parts: dict[str, Parts] = {}
        with spawn_pool(min(jobs, len(paths))) as pool:
            # each worker writes its file's details itself: they never travel back here
            futures = {
                pool.submit(_estimate_in_worker, p, bed, method, detail, folder): p for p in paths
            }
            for fut in as_done(futures):
                path = futures[fut]
                outcome[path], parts[path] = fut.result()
                if progress is not None:
                    progress.step(path)
        if spill is not None:
            for path in paths:
                spill.adopt(parts[path])
    results: list[RecordingEstimate] = []
    failures: list[tuple[str, Exception]] = []
    for path in paths:
        r = outcome[path]
        if isinstance(r, AmtlogError):
            failures.append((path, r))
        else:
            results.append(r)
    return results, failures


def startups_frame(results: list[RecordingEstimate]) -> pl.DataFrame:
    """startups.csv / .parquet: one row per start-up (columns: results.startup_table_columns)."""
    schema = startup_schema()
    rows = [startup_table_row(r.path, StartupRecord.of(s)) for r in results for s in r.startups]
    return pl.DataFrame(
        [{k: row.get(k) for k in schema} for row in rows], schema=schema, orient="row"
    )


_POLARS_KINDS = {"str": pl.Utf8(), "int": pl.Int64(), "float": pl.Float64(), "bool": pl.Boolean()}


def startup_schema() -> dict[str, pl.DataType]:
    """The polars schema of startups.parquet."""
    return {n: _POLARS_KINDS[k] for n, k in startup_table_columns()}


OUT_FILES = (
    "startups.csv",
    "startups.parquet",
    "observations.parquet",
    "traces.parquet",
    "estimates.mcap",
    "estimate.json",
)


def refuse_inputs_in(out_dir: Path, inputs: list[str]) -> None:
    """BadInput when a result file of ``out_dir`` would be one of the inputs."""
    from amtlog.errors import BadInput

    clash = refuse_overwrite_inputs([out_dir / n for n in OUT_FILES], inputs)
    if clash is not None:
        raise BadInput(f"{clash}: refusing to overwrite an input file")


def write_outputs(
    out_dir: Path,
    results: list[RecordingEstimate],
    doc: dict[str, Any],
    inputs: list[str],
    spill: DetailSpill | None = None,
    bed: Bed | None = None,
) -> None:
    """startups.csv/.parquet, observations.parquet, traces.parquet, estimates.mcap and
    estimate.json in ``out_dir``, atomically.  The histories and traces are those ``spill``
    took as the estimates were made, and those still in ``results``; ``bed`` maps the
    channels whose first sample is each MCAP recording's time origin (estimates.mcap)."""
    from amtlog.details import DetailSpill

    targets = {n: out_dir / n for n in OUT_FILES}
    refuse_inputs_in(out_dir, inputs)
    with DetailSpill(out_dir) if spill is None else nullcontext(spill) as sp:
        for r in results:
            for s in r.startups:
                sp.keep(r.path, s)
        sp.write(targets["observations.parquet"], targets["traces.parquet"])
    _write_estimates_mcap(targets["estimates.mcap"], results, targets["observations.parquet"], bed)
    st = startups_frame(results)
    atomic_write(targets["startups.csv"], lambda p: st.write_csv(p))
    atomic_write(targets["startups.parquet"], lambda p: st.write_parquet(p))
    atomic_write_text(targets["estimate.json"], json_text(doc))


def _write_estimates_mcap(
    target: Path, results: list[RecordingEstimate], observations: Path, bed: Bed | None
) -> None:
    """estimates.mcap (:mod:`amtlog.io.estimates_mcap`) on each recording's own time base."""
    from amtlog.io.estimates_mcap import write_estimates_mcap
    from amtlog.io.ingest import recording_origin_ns

    origins: dict[str, int] = {}
    for r in results:
        try:
            origins[r.path] = recording_origin_ns(r.path, bed)
        except (AmtlogError, OSError):
            origins[r.path] = 0  # it was read a moment ago; if not now, seconds from 0
    cols = ["recording", "startup", "method", "observation", "t_s"]
    cols += [c for c in OBSERVATION_COLUMNS if c not in cols]
    # scanned, not read: its rows are read a stretch at a time as the messages are made
    obs = pl.scan_parquet(observations).select(cols)
    write_estimates_mcap(target, results, obs, origins)


OBSERVATION_COLUMNS = (
    "inertia_rls_kgm2",
    "inertia_lo_kgm2",
    "inertia_hi_kgm2",
    "load_torque_rls_nm",
    "load_torque_lo_nm",
    "load_torque_hi_nm",
)
