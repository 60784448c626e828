"""``amtlog estimate --dask``: one Dask task per recording on a distributed cluster.

The workers read the recordings themselves (shared storage, or fsspec URLs) and write each
recording's details into the ``--out`` folder's part files (:class:`amtlog.details.DetailSpill`),
so only the start-up results travel back.  A worker that dies has its task run again by the
scheduler (``distributed.scheduler.allowed-failures``); only the result the client receives is
kept, and the part files of a run that died are never adopted (they go with the part folder),
so no start-up is lost or written twice.  A bad file fails alone, as with ``--jobs``.

A recording that spans more than :data:`SPLIT_S` is split into spans of its time axis, one
task each (:func:`spans_of`, :func:`amtlog.pipeline.estimate_span`): each task estimates the
start-ups whose gear-in lies in its span, and the client merges them into the recording's
result, the same as one pass gives.

A ``LocalCluster``'s worker processes are forked from a fork server that has imported what a
task needs once (:func:`start_fork_server`), not spawned to import it each: the start-up cost
that matters on one machine (docs/performance.md, "On a Dask cluster").

dask and distributed are an optional extra: ``pip install 'amtlog[dask]'``.
"""

from __future__ import annotations

import itertools
import math
import os
import re
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from amtlog.errors import AmtlogError, ExitCode

if TYPE_CHECKING:
    from amtlog.config import Bed
    from amtlog.details import Parts
    from amtlog.estimate import RecordingEstimate
    from amtlog.pipeline import SpanEstimate
    from amtlog.progress import Progress

INSTALL_HINT = "pip install 'amtlog[dask]'  (adds dask and distributed)"
LOCAL_SPEC = re.compile(r"^local(?::(\d+))?$")

SPLIT_S = 7200.0
"""A recording spanning longer than this (s; MCAP summary or CSV first and last rows) is
split into spans of at most this length, one task each (docs/scale.md)."""
MAX_SPANS = 4
"""At most this many spans a recording: each span's task reads the recording from its start
(a start-up's window depends on what came before it), so more spans re-read more than they
save (docs/scale.md)."""
SPLIT_ENV = "AMTLOG_DASK_SPLIT_S"  # overrides SPLIT_S (tests split short recordings)
START_ENV = "AMTLOG_DASK_START"  # spawn: a LocalCluster's workers spawned, not forked

# what a task imports, imported once by the fork server the local workers are forked from
FORK_PRELOAD = ("amtlog.engines.dask_worker",)
# a LocalCluster's servers poll less: no statistical profile of the tasks (a sample every
# 10 ms), the event loops' tick and the system monitor (psutil) seldom; only for a
# dashboard (none here) and diagnostics.  Measured on 200 recordings: 0.7 s of the Dask
# run's 3.9 s of CPU beyond --jobs 2 (docs/performance.md).  The nannies hand the workers
# their configuration.
QUIET = {
    "distributed.worker.profile.enabled": False,
    "distributed.admin.tick.interval": "1s",
    "distributed.admin.system-monitor.interval": "5s",
}
# distributed.yaml's distributed.nanny.pre-spawn-environ
PRE_SPAWN_ENVIRON = {
    "MALLOC_TRIM_THRESHOLD_": 65536,
    "OMP_NUM_THREADS": 1,
    "MKL_NUM_THREADS": 1,
    "OPENBLAS_NUM_THREADS": 1,
}


class EngineMissing(AmtlogError):
    """``--dask`` where dask or distributed is not installed (exit 2, a usage error)."""

    exit_code = ExitCode.USAGE


class DaskSpecError(AmtlogError):
    """A ``--engine dask`` specification that cannot be used (a usage error)."""

    exit_code = ExitCode.USAGE


@dataclass(frozen=True)
class DaskSpec:
    """``local`` (a LocalCluster of ``workers`` processes) or a scheduler ``address``."""

    workers: int | None = None
    address: str | None = None


def parse_spec(text: str, cores: int) -> DaskSpec:
    """``local``, ``local:N`` or a scheduler address (``tcp://host:8786``, ``tls://...``)."""
    m = LOCAL_SPEC.match(text)
    if m:
        n = int(m.group(1)) if m.group(1) else cores
        if n < 1:
            raise DaskSpecError(f"--dask {text}: the number of local workers must be at least 1")
        return DaskSpec(workers=n)
    if "://" in text or re.match(r"^[\w.-]+:\d+$", text):
        return DaskSpec(address=text)
    raise DaskSpecError(
        f"--dask {text}: expected local, local:N or a scheduler address such as"
        " tcp://scheduler:8786"
    )


def require() -> None:
    """EngineMissing, saying how to install the extra, unless dask.distributed imports."""
    try:
        import dask  # noqa: F401
        import distributed  # noqa: F401
    except ImportError as exc:
        raise EngineMissing(
            f"--dask needs the optional packages dask and distributed ({exc.name} is missing)",
            hint=f"install them with: {INSTALL_HINT}",
        ) from None


def start_method() -> str:
    """How a ``LocalCluster``'s workers start: ``forkserver`` (the default, where the platform
    has it) or ``spawn`` (``$AMTLOG_DASK_START``; distributed's own default)."""
    import multiprocessing

    text = os.environ.get(START_ENV, "forkserver")
    if text not in ("forkserver", "spawn"):
        raise DaskSpecError(f"{START_ENV}={text}: expected forkserver or spawn")
    if text == "forkserver" and "forkserver" not in multiprocessing.get_all_start_methods():
        return "spawn"  # Windows
    return text


def start_fork_server() -> None:
    """Start the fork server a ``LocalCluster``'s workers are forked from, importing what a
    task needs (:mod:`amtlog.engines.dask_worker`) in its own process, now: called before the
    client's own imports, so the two overlap.  The fork server never runs a task itself, so
    its children fork no thread of polars' pool (a fork of a threaded process can
    deadlock); the client is not forked.  Idempotent; nothing when the workers are spawned
    (:func:`start_method`)."""
    import multiprocessing
    from multiprocessing import forkserver

    if start_method() != "forkserver":
        return
    try:
        import dask
    except ImportError:
        return  # require() says what to install

    # the environment a nanny sets in its own process before it spawns a worker (one
    # thread for OpenMP, MKL and OpenBLAS, glibc's trim threshold, one hash seed for all
    # workers): the fork server, and so every worker, starts with it
    # (distributed's defaults are only known to dask once distributed is imported: they
    # are repeated here, and the user's configuration given on top)
    given = dask.config.get("distributed.nanny.pre-spawn-environ", default={})
    env = {k: str(v) for k, v in {**PRE_SPAWN_ENVIRON, **given}.items()}
    if env.get("PYTHONHASHSEED") in (None, "0"):
        env["PYTHONHASHSEED"] = "6640"
    os.environ.update(env)
    multiprocessing.get_context("forkserver").set_forkserver_preload(list(FORK_PRELOAD))
    forkserver.ensure_running()


@contextmanager
def client_for(spec: DaskSpec) -> Iterator[Any]:
    """A ``distributed.Client``: on a LocalCluster of worker processes started (and ended)
    here, or connected to the scheduler at ``spec.address``."""
    require()
    import dask
    from distributed import Client, LocalCluster

    # no dashboard (its port may be taken, and it needs bokeh); quiet worker logs
    settings: dict[str, Any] = {"distributed.worker.daemon": False, "logging.distributed": "error"}
    with dask.config.set(settings):
        if spec.address is not None:
            try:
                client = Client(spec.address, timeout="30s")
            except (OSError, TimeoutError) as exc:
                raise DaskSpecError(
                    f"--dask {spec.address}: cannot reach the scheduler: {exc}"
                ) from None
            try:
                yield client
            finally:
                client.close()
            return
        method = start_method()
        if method == "forkserver":
            start_fork_server()
            import distributed.utils

            # distributed's own fork-server preload (its packages, pandas among them, imported
            # here first) is replaced by ours, set above
            distributed.utils._forkserver_preload_set = True
        with dask.config.set({"distributed.worker.multiprocessing-method": method, **QUIET}):
            cluster = LocalCluster(
                n_workers=spec.workers,
                threads_per_worker=1,
                processes=True,
                dashboard_address=None,
                # the scheduler's HTTP routes (health, metrics) on a free port: on the default
                # one, taken by another cluster, distributed warns on stderr
                scheduler_kwargs={"dashboard_address": ":0"},
                silence_logs=40,  # logging.ERROR
            )
        try:
            with Client(cluster) as client:
                yield client
        finally:
            cluster.close()


def _task(
    path: str, bed: Bed, method: str, detail: bool, folder: Path | None
) -> tuple[RecordingEstimate | AmtlogError, Parts]:
    """On a worker: one recording, its details into part files of ``folder``."""
    from amtlog.pipeline import _estimate_in_worker
    from amtlog.pywarnings import install

    install()
    return _estimate_in_worker(path, bed, method, detail, folder)


def _span_task(
    path: str, bed: Bed, method: str, detail: bool, folder: Path | None, span: tuple[float, float]
) -> tuple[SpanEstimate | AmtlogError, Parts]:
    """On a worker: one span of a recording, its details into part files of ``folder``."""
    from amtlog.pipeline import estimate_span_in_worker
    from amtlog.pywarnings import install

    install()
    return estimate_span_in_worker(path, bed, method, detail, folder, span)


def split_s() -> float:
    """:data:`SPLIT_S`, or the seconds ``$AMTLOG_DASK_SPLIT_S`` gives."""
    text = os.environ.get(SPLIT_ENV)
    if text is None:
        return SPLIT_S
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (value > 0 and math.isfinite(value)):
        raise DaskSpecError(f"{SPLIT_ENV}={text}: expected a positive number of seconds")
    return value


def spans_of(path: str, split: float) -> list[tuple[float, float]] | None:
    """The spans ``[from, to)`` (s of the recording) of ``path``'s tasks: None (one task)
    unless it spans more than ``split`` seconds, as far as can be told cheaply
    (:func:`amtlog.io.span.recorded_span_s`: an MCAP with a summary, a CSV; not a URL).
    The spans are of equal length, at most :data:`MAX_SPANS` of them; the first begins at
    -inf and the last ends at +inf, so every start-up falls in exactly one."""
    from amtlog.io.remote import is_url
    from amtlog.io.span import recorded_span_s

    if is_url(path):
        return None
    total = recorded_span_s(path)
    if total is None or total <= split:
        return None
    n = min(math.ceil(total / split), MAX_SPANS)
    edges = [-math.inf, *(total * k / n for k in range(1, n)), math.inf]
    return list(itertools.pairwise(edges))


def run(
    client: Any,
    paths: list[str],
    bed: Bed,
    method: str,
    detail: bool,
    folder: Path | None,
    progress: Progress | None = None,
) -> tuple[dict[str, RecordingEstimate | AmtlogError], dict[str, Parts]]:
    """Every path as one task on ``client``'s cluster, or one task a span when it is long
    (:func:`spans_of`); results by path as they finish."""
    from distributed import as_completed

    split = split_s()
    bed_future = client.scatter(bed, broadcast=True)
    futures: dict[Any, tuple[str, int]] = {}
    spans: dict[str, list[tuple[float, float]]] = {}
    for p in paths:
        sp = spans_of(p, split)
        if sp is None:
            fut = client.submit(_task, p, bed_future, method, detail, folder, pure=False)
            futures[fut] = (p, -1)
            continue
        spans[p] = sp
        for k, span in enumerate(sp):
            fut = client.submit(_span_task, p, bed_future, method, detail, folder, span, pure=False)
            futures[fut] = (p, k)
    outcome: dict[str, RecordingEstimate | AmtlogError] = {}
    parts: dict[str, Parts] = {}
    done: dict[str, dict[int, tuple[SpanEstimate | AmtlogError, Parts]]] = {}
    try:
        for fut in as_completed(list(futures)):
            path, k = futures[fut]
            if k < 0:
                outcome[path], parts[path] = fut.result()
            else:
                done.setdefault(path, {})[k] = fut.result()
                if len(done[path]) < len(spans[path]):
                    continue
                outcome[path], parts[path] = _merged(path, method, done.pop(path))
            if progress is not None:
                progress.step(path)
    except BaseException:
        client.cancel(list(futures))
        raise
    return outcome, parts


def _merged(
    path: str, method: str, results: dict[int, tuple[SpanEstimate | AmtlogError, Parts]]
) -> tuple[RecordingEstimate | AmtlogError, Parts]:
    """A recording's result from its spans' (by span number).  The first span that failed
    fails the recording, as one pass would have failed there: the details of the spans
    before it and of its own start-ups before the failure are kept, as one pass keeps
    them, those of later spans are not."""
    from amtlog.pipeline import SpanEstimate

    merged: Parts = {}
    ok: list[SpanEstimate] = []
    for k in sorted(results):
        r, p = results[k]
        for name, files in p.items():
            merged.setdefault(name, []).extend(files)
        if isinstance(r, AmtlogError):
            return r, merged
        ok.append(r)
    return SpanEstimate.merged(path, method, ok), merged
