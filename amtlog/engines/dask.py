"""``amtlog estimate --dask``: one Dask task per recording on a distributed cluster.

The workers read the recordings themselves (shared storage, or fsspec URLs) and write each
recording's details into the ``--out`` folder's part files (:class:`amtlog.details.DetailSpill`),
so only the start-up results travel back.  A worker that dies has its task run again by the
scheduler (``distributed.scheduler.allowed-failures``); only the result the client receives is
kept, and the part files of a run that died are never adopted (they go with the part folder),
so no start-up is lost or written twice.  A bad file fails alone, as with ``--jobs``.

dask and distributed are an optional extra: ``pip install 'amtlog[dask]'``.
"""

from __future__ import annotations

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
    from amtlog.progress import Progress

INSTALL_HINT = "pip install 'amtlog[dask]'  (adds dask and distributed)"
LOCAL_SPEC = re.compile(r"^local(?::(\d+))?$")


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


@contextmanager
def client_for(spec: DaskSpec) -> Iterator[Any]:
    """A ``distributed.Client``: on a LocalCluster of worker processes started (and ended)
    here, or connected to the scheduler at ``spec.address``."""
    require()
    import dask
    from distributed import Client, LocalCluster

    # no dashboard (its port may be taken, and it needs bokeh); quiet worker logs
    with dask.config.set({"distributed.worker.daemon": False, "logging.distributed": "error"}):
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
        cluster = LocalCluster(
            n_workers=spec.workers,
            threads_per_worker=1,
            processes=True,
            dashboard_address=None,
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


def run(
    client: Any,
    paths: list[str],
    bed: Bed,
    method: str,
    detail: bool,
    folder: Path | None,
    progress: Progress | None = None,
) -> tuple[dict[str, RecordingEstimate | AmtlogError], dict[str, Parts]]:
    """Every path as one task on ``client``'s cluster; results by path as they finish."""
    from distributed import as_completed

    bed_future = client.scatter(bed, broadcast=True)
    futures = {
        client.submit(_task, p, bed_future, method, detail, folder, pure=False): p for p in paths
    }
    outcome: dict[str, RecordingEstimate | AmtlogError] = {}
    parts: dict[str, Parts] = {}
    try:
        for fut in as_completed(list(futures)):
            path = futures[fut]
            outcome[path], parts[path] = fut.result()
            if progress is not None:
                progress.step(path)
    except BaseException:
        client.cancel(list(futures))
        raise
    return outcome, parts
