"""estimates.mcap: the results of ``amtlog estimate --out DIR`` as an MCAP file, on the
recordings' own time base, to open beside the raw recording (Foxglove, any MCAP viewer).

Three JSON topics, each with a JSON schema (docs/json.md lists their fields):

- ``/amtlog/startup``: one message per start-up, at its start: the start-up's record as in
  estimate.json (load torque, inertia, their 95 % intervals, status...) plus ``recording``;
- ``/amtlog/event``: the start-up's instants -- ``start``, ``half_engagement``,
  ``breakaway``, ``lockup`` -- one message each, at that instant;
- ``/amtlog/estimate``: one message per observation of the recursive estimate, at its
  time: inertia and load torque with their interval (observations.parquet's columns).

log_time (= publish_time) is the recording's origin (:func:`amtlog.io.ingest.
recording_origin_ns`: an MCAP file's first log_time of a mapped channel, 0 for CSV, MDF4
and Parquet) plus the instant in s; several recordings share the file, ``recording`` in
each message telling them apart.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import polars as pl
from numpy.typing import NDArray

from amtlog import __version__
from amtlog.io.fileio import atomic_write

if TYPE_CHECKING:
    from amtlog.estimate import RecordingEstimate

ESTIMATES_MCAP = "estimates.mcap"
TOPIC_STARTUP = "/amtlog/startup"
TOPIC_EVENT = "/amtlog/event"
TOPIC_ESTIMATE = "/amtlog/estimate"

# observations.parquet column -> field of an /amtlog/estimate message
ESTIMATE_FIELDS: dict[str, str] = {
    "observation": "observation",
    "t_s": "t_s",
    "inertia_rls_kgm2": "inertia_kgm2",
    "inertia_lo_kgm2": "inertia_lo_kgm2",
    "inertia_hi_kgm2": "inertia_hi_kgm2",
    "load_torque_rls_nm": "load_torque_nm",
    "load_torque_lo_nm": "load_torque_lo_nm",
    "load_torque_hi_nm": "load_torque_hi_nm",
}
EVENTS: dict[str, str] = {  # event -> StartupEstimate attribute (s)
    "start": "t_start_s",
    "half_engagement": "t_half_engagement_s",
    "breakaway": "t_breakaway_s",
    "lockup": "t_lockup_s",
}


def _schema(title: str, props: Mapping[str, str]) -> bytes:
    return json.dumps(
        {
            "title": title,
            "type": "object",
            "properties": {k: {"type": t} for k, t in props.items()},
        }
    ).encode()


def _ns(origin_ns: int, t_s: float) -> int:
    return max(0, origin_ns + round(t_s * 1e9))


def _clean(v: Any) -> Any:
    """JSON has no NaN or infinity: those become null (in lists and objects too)."""
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, list | tuple):
        return [_clean(x) for x in v]
    if isinstance(v, dict):
        return {k: _clean(x) for k, x in v.items()}
    return v


OBSERVATION_BATCH = 8_192  # observation rows turned into messages at a time
READ_ROWS = 65_536  # observation rows read from the file at a time (each stretch of rows)
READ_BUDGET_ROWS = 1 << 19  # at most this many rows held, over all stretches


def messages(
    results: Sequence[RecordingEstimate],
    observations: pl.DataFrame | pl.LazyFrame,
    origins: Mapping[str, int],
    batch: int = OBSERVATION_BATCH,
) -> Iterator[tuple[str, int, dict[str, Any]]]:
    """(topic, log_time_ns, message) of every start-up, event and observation, by time (the
    start-ups and events first among equal times, then the observations in row order).

    Made as they are written: a day's 5 M observations held as messages at once were about
    1 kB each (``estimate --out`` on 480 start-ups peaked at 500 MiB for this), and held as a
    frame of their columns about 100 B each.  Only the order is worked out for all of them
    (two int64 per message, the times read a stretch of rows at a time); ``batch`` rows at a
    time become messages, read from ``observations`` (a frame, or a scan of
    observations.parquet) as :class:`_Rows` says.
    """
    from amtlog.results import StartupRecord

    head: list[tuple[str, int, dict[str, Any]]] = []
    for r in results:
        origin = origins.get(r.path, 0)
        for s in r.startups:
            rec = _clean({"recording": r.path, **StartupRecord.of(s).to_json()})
            t0 = 0.0 if s.t_start_s is None else s.t_start_s  # always there in an estimate
            head.append((TOPIC_STARTUP, _ns(origin, t0), rec))
            for event, attr in EVENTS.items():
                t = getattr(s, attr, None)
                if t is not None and math.isfinite(t):
                    msg = {"recording": r.path, "startup": s.index, "event": event, "t_s": t}
                    head.append((TOPIC_EVENT, _ns(origin, t), msg))
    lf = observations.lazy()
    names = lf.collect_schema().names()
    cols = [c for c in ["recording", "startup", "method", *ESTIMATE_FIELDS] if c in names]
    n_obs = int(lf.select(pl.len()).collect().item()) if "t_s" in names else 0
    n_head = len(head)
    times = np.empty(n_head + n_obs, dtype=np.int64)
    times[:n_head] = np.fromiter((t for _, t, _ in head), dtype=np.int64, count=n_head)
    runs = _obs_ns_into(lf, origins, times[n_head:])
    rows = _Rows(lf.select(cols), n_obs, runs)
    # a stable sort, as list.sort: equal times keep the order above
    order = np.argsort(times, kind="stable")
    for lo in range(0, order.size, batch):
        part = order[lo : lo + batch]
        want = part[part >= n_head] - n_head
        # rows in ascending order, then each message found by its row (a sorted gather)
        want.sort()
        batch_rows = rows.take(want).iter_rows(named=True) if want.size else iter(())
        made = dict(zip(want.tolist(), batch_rows, strict=True))
        for i, t in zip(part.tolist(), times[part].tolist(), strict=True):
            if i < n_head:
                yield head[i]
                continue
            row = made.pop(i - n_head)
            msg = {"recording": row["recording"], "startup": row["startup"]}
            msg["method"] = row.get("method")
            for col, name in ESTIMATE_FIELDS.items():
                msg[name] = _clean(row.get(col))
            yield TOPIC_ESTIMATE, t, msg


def _obs_ns(obs: pl.DataFrame, origins: Mapping[str, int]) -> NDArray[np.int64]:
    """Each observation's log_time (ns), as :func:`_ns` gives it (round half to even)."""
    origin = (
        obs["recording"].replace_strict(dict(origins), default=0, return_dtype=pl.Int64).to_numpy()
    )
    rel = np.rint(obs["t_s"].to_numpy().astype(np.float64) * 1e9).astype(np.int64)
    return np.asarray(np.maximum(origin + rel, 0), dtype=np.int64)


def _obs_ns_into(
    lf: pl.LazyFrame, origins: Mapping[str, int], out: NDArray[np.int64]
) -> NDArray[np.int64]:
    """Every observation's log_time (ns) into ``out``, the rows read a stretch at a time;
    returns the first row of each run of rows of one recording."""
    starts = [0]
    n = 0
    last: str | None = None
    if out.size:
        for b in lf.select("recording", "t_s").collect_batches(chunk_size=READ_ROWS):
            if not b.height:
                continue
            out[n : n + b.height] = _obs_ns(b, origins)
            rec = b["recording"]
            new = (rec != rec.shift(1)).fill_null(rec[0] != last).to_numpy()
            starts.extend((n + np.flatnonzero(new)).tolist())
            last = rec[-1]
            n += b.height
    if n != out.size:
        raise ValueError(f"observations: {n} rows read, {out.size} counted")
    return np.unique(np.asarray(starts, dtype=np.int64))


class _Rows:
    """Rows of the observations by index, asked for in the order of their log_time.

    With at most :data:`READ_BUDGET_ROWS` rows, they are read at once.  Otherwise each run of
    one recording's rows (the results folder holds them one recording after another) is read
    forward a stretch of :data:`READ_ROWS` rows at a time (less with many recordings), and
    the rows before the first one not yet asked for are let go.  Rows asked for in time order
    lie close together within a recording: its start-ups follow one another in time, and
    only the rows of one start-up (its methods' observations) interleave.  So a few
    stretches are held, however long the recordings.
    """

    def __init__(self, lf: pl.LazyFrame, n: int, starts: NDArray[np.int64]) -> None:
        self.lf = lf
        self.whole = lf.collect() if n <= READ_BUDGET_ROWS else None
        self.starts = starts
        self.ends = np.concatenate([starts[1:], [n]]).astype(np.int64)
        self.step = max(1024, min(READ_ROWS, READ_BUDGET_ROWS // max(1, starts.size)))
        # per run: the index of the first row held, the rows held, and which were taken
        self.held: dict[int, tuple[int, pl.DataFrame, NDArray[np.bool_]]] = {}

    def take(self, want: NDArray[np.int64]) -> pl.DataFrame:
        """The rows ``want`` (ascending, each asked for once), in that order."""
        if self.whole is not None:
            return self.whole[want]
        run_of = np.searchsorted(self.starts, want, side="right") - 1
        cuts = np.flatnonzero(np.diff(run_of)) + 1
        firsts = np.concatenate([[0], cuts]).astype(np.int64)
        frames = [
            self._from_run(int(run_of[i]), g)
            for i, g in zip(firsts.tolist(), np.split(want, cuts), strict=True)
        ]
        return frames[0] if len(frames) == 1 else pl.concat(frames, how="vertical")

    def _from_run(self, run: int, want: NDArray[np.int64]) -> pl.DataFrame:
        start = int(self.starts[run])
        first, frame, taken = self.held.pop(run, (start, None, np.zeros(0, dtype=bool)))
        top = first + taken.size
        if int(want[-1]) >= top:
            end = min(int(self.ends[run]), max(int(want[-1]) + 1, top + self.step))
            more = self.lf.slice(top, end - top).collect()
            frame = more if frame is None else pl.concat([frame, more], rechunk=True)
            taken = np.concatenate([taken, np.zeros(end - top, dtype=bool)])
        assert frame is not None
        got = frame[want - first]
        taken[want - first] = True
        k = int(np.argmin(taken)) if not taken.all() else taken.size
        if first + k < int(self.ends[run]):  # rows of this run still to come
            self.held[run] = (first + k, frame.slice(k), taken[k:])
        return got


def write_estimates_mcap(
    path: Path,
    results: Sequence[RecordingEstimate],
    observations: pl.DataFrame | pl.LazyFrame,
    origins: Mapping[str, int],
) -> None:
    """Write estimates.mcap atomically (zstd chunks, a summary with statistics)."""
    from mcap.writer import CompressionType, Writer

    msgs = messages(results, observations, origins)
    schemas = {
        TOPIC_STARTUP: _schema(
            "amtlog.Startup",
            {
                "recording": "string",
                "index": "integer",
                "gear": "integer",
                "status": "string",
                "load_torque_nm": "number",
                "inertia_kgm2": "number",
            },
        ),
        TOPIC_EVENT: _schema(
            "amtlog.Event",
            {"recording": "string", "startup": "integer", "event": "string", "t_s": "number"},
        ),
        TOPIC_ESTIMATE: _schema(
            "amtlog.Estimate",
            {
                "recording": "string",
                "startup": "integer",
                "method": "string",
                **{
                    n: ("integer" if n == "observation" else "number")
                    for n in ESTIMATE_FIELDS.values()
                },
            },
        ),
    }

    def writer(p: Path) -> None:
        with p.open("wb") as fh:
            w = Writer(fh, compression=CompressionType.ZSTD)
            w.start(profile="", library=f"amtlog {__version__}")
            ids = {}
            for topic, data in schemas.items():
                title = json.loads(data)["title"]
                sid = w.register_schema(name=title, encoding="jsonschema", data=data)
                ids[topic] = w.register_channel(topic=topic, message_encoding="json", schema_id=sid)
            seq = dict.fromkeys(ids, 0)
            for topic, t, msg in msgs:
                data = json.dumps(msg, separators=(",", ":"), allow_nan=False).encode()
                w.add_message(
                    ids[topic], log_time=t, data=data, publish_time=t, sequence=seq[topic]
                )
                seq[topic] += 1
            w.finish()

    atomic_write(path, writer)


def read_estimates_mcap(path: str | Path) -> dict[str, list[tuple[int, dict[str, Any]]]]:
    """Topic -> [(log_time_ns, message)] of an estimates.mcap, read by the official reader."""
    from mcap.reader import make_reader

    out: dict[str, list[tuple[int, dict[str, Any]]]] = {}
    with Path(path).open("rb") as f:
        for _s, ch, m in make_reader(f).iter_messages():
            out.setdefault(ch.topic, []).append((m.log_time, json.loads(m.data)))
    return out
