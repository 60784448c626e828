"""observations.parquet and traces.parquet, written as the start-ups come.

Every start-up's recursive history (one row per observation, both methods) and its signal
trace are ten times the size of its estimates: a day's recording has 6720 start-ups and
about 5 M observation rows.  Held until the end, they would make ``estimate --out`` grow
with the recording.  :class:`DetailSpill` takes them from each estimate as it is made, writes
them to part files in a hidden folder beside the outputs every ``rows`` rows, and in the end
streams the parts into the two result files (``sink_parquet``: bounded memory too).
"""

from __future__ import annotations

import functools
import shutil
import tempfile
import uuid
from dataclasses import replace
from pathlib import Path
from types import TracebackType

import numpy as np
import polars as pl

from amtlog.errors import OutputError, output_error
from amtlog.estimate import StartupEstimate
from amtlog.io.fileio import atomic_write

# every column either file can have, in file order (docs/json.md)
OBSERVATION_SCHEMA: dict[str, pl.DataType] = {
    "recording": pl.Utf8(),
    "startup": pl.Int64(),
    "method": pl.Utf8(),
    "observation": pl.Int64(),
    "t_s": pl.Float64(),
    "source": pl.Utf8(),
    "speed_rad_s": pl.Float64(),
    "window_s": pl.Float64(),
    "inertia_rls_kgm2": pl.Float64(),
    "inertia_lo_kgm2": pl.Float64(),
    "inertia_hi_kgm2": pl.Float64(),
    "load_torque_rls_nm": pl.Float64(),
    "load_torque_lo_nm": pl.Float64(),
    "load_torque_hi_nm": pl.Float64(),
    "estimation_accuracy": pl.Float64(),
    "momentum_nms": pl.Float64(),
    "delta_speed_rad_s": pl.Float64(),
}
TRACE_SCHEMA: dict[str, pl.DataType] = {
    "recording": pl.Utf8(),
    "startup": pl.Int64(),
    "t_s": pl.Float64(),
    "motor_speed_rpm": pl.Float64(),
    "input_speed_rpm": pl.Float64(),
    "output_speed_rpm": pl.Float64(),
    "clutch_position_mm": pl.Float64(),
    "gear": pl.Int64(),
}


def conform(parts: list[pl.DataFrame], schema: dict[str, pl.DataType]) -> pl.DataFrame:
    """``parts`` stacked with exactly ``schema``'s columns (a missing one is null)."""
    if not parts:
        return pl.DataFrame(schema=schema)
    df = pl.concat(parts, how="diagonal_relaxed")
    return df.select(
        [
            pl.col(c).cast(t) if c in df.columns else pl.lit(None, dtype=t).alias(c)
            for c, t in schema.items()
        ]
    )


Parts = dict[str, list[Path]]  # "observations" / "traces" -> part files, in order


class DetailSpill:
    """Collects histories and traces out of the estimates, on disk; a context manager that
    removes its part files however it ends.

    A worker process spills into the same folder (:meth:`joining`) and hands its part files
    back (:meth:`parts`, :meth:`adopt`): a file's details never travel between processes.
    """

    def __init__(self, out_dir: Path, rows: int = 200_000, *, folder: Path | None = None) -> None:
        self._owner = folder is None
        if folder is None:
            try:
                out_dir.mkdir(parents=True, exist_ok=True)
                folder = Path(tempfile.mkdtemp(prefix=".amtlog-parts-", dir=out_dir))
            except OSError as exc:
                raise output_error(out_dir, exc) from None
        self.folder = folder
        self.rows = rows
        self._tag = uuid.uuid4().hex[:12]  # part names unique across processes
        self._obs: list[pl.DataFrame] = []
        self._traces: list[pl.DataFrame] = []
        self._held = 0
        self._parts: Parts = {"observations": [], "traces": []}

    @classmethod
    def joining(cls, folder: Path, rows: int = 200_000) -> DetailSpill:
        """A spill writing into another one's folder (which it does not remove)."""
        return cls(folder.parent, rows, folder=folder)

    def parts(self) -> Parts:
        """Everything taken so far, on disk."""
        self._flush()
        return {k: list(v) for k, v in self._parts.items()}

    def adopt(self, parts: Parts) -> None:
        """Part files another spill in this folder wrote, after this one's own."""
        self._flush()
        for k, v in parts.items():
            self._parts[k].extend(v)

    def __enter__(self) -> DetailSpill:
        return self

    def __exit__(
        self,
        kind: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if self._owner:
            shutil.rmtree(self.folder, ignore_errors=True)

    def keep(self, recording: str, est: StartupEstimate) -> StartupEstimate:
        """Take ``est``'s history and trace; the estimate without them."""
        for frame, held in ((est.history, self._obs), (est.trace, self._traces)):
            if frame is not None and frame.height:
                n = frame.height
                # eager columns: with_columns would run a query per start-up
                tag = [
                    pl.Series("recording", [recording] * n, dtype=pl.Utf8),
                    pl.Series("startup", np.full(n, est.index, dtype=np.int64)),
                ]
                held.append(frame.hstack(tag))
                self._held += n
        if self._held >= self.rows:
            self._flush()
        return replace(est, history=None, trace=None)

    def _flush(self) -> None:
        for name, held, schema in (
            ("observations", self._obs, OBSERVATION_SCHEMA),
            ("traces", self._traces, TRACE_SCHEMA),
        ):
            if held:
                part = self.folder / f"{name}-{self._tag}-{len(self._parts[name]):06d}.parquet"
                try:
                    conform(held, schema).write_parquet(part)
                except OSError as exc:
                    raise output_error(part, exc) from None
                except pl.exceptions.PolarsError as exc:  # ENOSPC, EFBIG inside polars
                    first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
                    raise OutputError(f"{part}: cannot write: {first}") from None
                self._parts[name].append(part)
                held.clear()
        self._held = 0

    def write(self, observations: Path, traces: Path) -> None:
        """Both result files, atomically, from the parts (streamed, not loaded)."""
        self._flush()
        for target, name, schema in (
            (observations, "observations", OBSERVATION_SCHEMA),
            (traces, "traces", TRACE_SCHEMA),
        ):
            parts = self._parts[name]
            frame = pl.scan_parquet(parts) if parts else pl.LazyFrame(schema=schema)
            atomic_write(target, functools.partial(_sink, frame))


def _sink(frame: pl.LazyFrame, path: Path) -> None:
    frame.sink_parquet(path)
