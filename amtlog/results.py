"""The public result documents: their one owner, for writing and for reading.

Everything amtlog promises about its JSON output lives here: the format names and versions,
the status vocabulary, the limits a report checks against, the JSON form of a start-up
(:class:`StartupRecord`), and the builders of the ``amtlog estimate`` and ``amtlog fit-clutch``
documents.  The CLI only calls these builders; the report reads estimate results through
:func:`load_result`.  docs/json.md and docs/clutch.md describe the documents, and
tests/test_docs.py checks that every field written here is documented there and that nothing
documented is missing here.

Adding a field to a start-up's result: add it to :class:`StartupRecord` (its JSON form, the
columns of startups.csv/.parquet and the report's reading follow) and to the estimator's
``StartupEstimate`` (where the value is computed); tests/test_results.py names a field that is
in one and not the other, and tests/test_docs.py one that docs/json.md does not describe.

Only the standard library is imported here, so ``amtlog report`` reads results without
loading numpy or polars.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Mapping
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import TYPE_CHECKING, Any

from amtlog import __version__
from amtlog.errors import AmtlogError, BadInput, InputNotFound
from amtlog.io import MCAP_MAGIC

if TYPE_CHECKING:
    from amtlog.clutch import ClutchFit, RecordingsFit
    from amtlog.config import Bed
    from amtlog.estimate import RecordingEstimate

# --- formats ----------------------------------------------------------------------------------

ESTIMATE_FORMAT = "amtlog.estimate"
SUPPORTED_MAJOR = 1
ESTIMATE_FORMAT_ID = f"{ESTIMATE_FORMAT}/{SUPPORTED_MAJOR}"
REPORT_FORMAT = "amtlog.report/1"
ESTIMATE_JSON = "estimate.json"  # in an `estimate --out` folder
OBSERVATIONS_PARQUET = "observations.parquet"

# --- a start-up's status ----------------------------------------------------------------------

STATUS_OK = "ok"
STATUS_ABORTED = "aborted"  # clutch opened / gear left before lock-up
STATUS_NO_BREAKAWAY = "no_breakaway"  # the output shaft never turned
STATUS_INCOMPLETE = "incomplete"  # the recording ends before lock-up
STATUS_NOT_FROM_REST = "not_from_rest"  # output already turning when the gear was engaged
STATUS_UNKNOWN_GEAR = "unknown_gear"  # the bed has no ratio for the gear
STATUS_TOO_FEW = "too_few_observations"
STATUS_FIT_FAILED = "fit_failed"
STATUS_IMPLAUSIBLE = "implausible"  # an estimate outside physical bounds (the warning says why)
STATUSES: tuple[str, ...] = (
    STATUS_OK,
    STATUS_ABORTED,
    STATUS_INCOMPLETE,
    STATUS_NO_BREAKAWAY,
    STATUS_NOT_FROM_REST,
    STATUS_UNKNOWN_GEAR,
    STATUS_TOO_FEW,
    STATUS_FIT_FAILED,
    STATUS_IMPLAUSIBLE,
)

# --- limits -----------------------------------------------------------------------------------

DEFAULT_MAX_CI_WIDTH_PCT = 5.0
DEFAULT_MIN_OBSERVATIONS = 10


@dataclass(frozen=True)
class Limits:
    """Soft-start limits; ``None`` means the check is not made ("not checked").

    A bed's ``[limits]`` table sets the fields of :data:`BED_LIMIT_KEYS`; ``amtlog report``
    checks those of :data:`REPORT_LIMIT_KEYS` (its flags override the bed's).
    """

    max_belt_accel_m_s2: float | None = None
    max_start_time_s: float | None = None
    max_wear_offset_mm: float | None = None
    inertia_nominal_kgm2: float | None = None
    load_nominal_nm: float | None = None
    tolerance_pct: float | None = None
    max_ci_width_pct: float | None = None
    min_observations: int | None = None


BED_LIMIT_KEYS: tuple[str, ...] = (
    "max_belt_accel_m_s2",
    "max_start_time_s",
    "max_wear_offset_mm",
    "inertia_nominal_kgm2",
    "load_nominal_nm",
    "tolerance_pct",
)
REPORT_LIMIT_KEYS: tuple[str, ...] = (
    "max_belt_accel_m_s2",
    "max_start_time_s",
    "inertia_nominal_kgm2",
    "load_nominal_nm",
    "tolerance_pct",
    "max_ci_width_pct",
    "min_observations",
)


def effective_limits(bed_limits: Mapping[str, Any], flags: Limits) -> Limits:
    """The bed's ``[limits]`` (as the estimate ran with them), each overridden by a set flag.

    The quality limits have defaults (:data:`DEFAULT_MAX_CI_WIDTH_PCT`,
    :data:`DEFAULT_MIN_OBSERVATIONS`); the others are ``None`` unless the bed or a flag sets them.
    """
    base: dict[str, Any] = {k: _num(bed_limits.get(k)) for k in REPORT_LIMIT_KEYS}
    base["max_ci_width_pct"] = DEFAULT_MAX_CI_WIDTH_PCT
    base["min_observations"] = DEFAULT_MIN_OBSERVATIONS
    for k in REPORT_LIMIT_KEYS:
        v = getattr(flags, k)
        if v is not None:
            base[k] = v
    return Limits(**base)


def report_limits_json(lim: Limits) -> dict[str, Any]:
    """The limits a report checked, as its JSON lists them."""
    return {k: getattr(lim, k) for k in REPORT_LIMIT_KEYS}


# --- JSON values ------------------------------------------------------------------------------


def _is_number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


def _num(v: Any) -> float | None:
    return float(v) if _is_number(v) else None


def _interval(v: Any) -> tuple[float, float] | None:
    if isinstance(v, list | tuple) and len(v) == 2 and all(_is_number(x) for x in v):
        return (float(v[0]), float(v[1]))
    return None


def _out(v: Any) -> Any:
    """A value as the JSON documents write it: a tuple as a list, a non-finite float as null
    (inside an interval too: an implausible estimate's interval may have a nan end)."""
    if isinstance(v, tuple):
        return [_out(x) for x in v]
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


# how each kind of field of StartupRecord is read back from JSON (tolerant: a value of the
# wrong type reads as "not there", as a value that could not be computed is written)
_READERS: dict[str, Any] = {
    "int": lambda v: int(v or 0),
    "str": str,
    "str | None": lambda v: None if v is None else str(v),
    "float | None": _num,
    "tuple[float, float] | None": _interval,
    "bool | None": lambda v: v if isinstance(v, bool) else None,
    "tuple[str, ...]": lambda v: tuple(str(w) for w in v) if isinstance(v, list) else (),
}

# the start-up fields a reader refuses a document without
REQUIRED_STARTUP_KEYS = ("index", "gear", "status")


@dataclass(frozen=True)
class StartupRecord:
    """One start-up's result as documented in docs/json.md: the fields in the order written.

    Built from an estimator's ``StartupEstimate`` by :meth:`of` (same field names), read back
    from a document by :meth:`from_json`.
    """

    index: int
    gear: int
    t_start_s: float | None
    t_half_engagement_s: float | None = None
    t_breakaway_s: float | None = None
    t_lockup_s: float | None = None
    clutch_position_half_mm: float | None = None
    clutch_torque_half_nm: float | None = None
    clutch_position_breakaway_mm: float | None = None
    load_torque_nm: float | None = None
    load_torque_ci95_nm: tuple[float, float] | None = None
    load_torque_half_engagement_nm: float | None = None
    inertia_kgm2: float | None = None
    inertia_ci95_kgm2: tuple[float, float] | None = None
    inertia_paper_rls_kgm2: float | None = None
    observations: int = 0
    observations_paper: int = 0
    start_time_s: float | None = None
    max_belt_accel_m_s2: float | None = None
    breakaway_constrained: bool | None = None
    load_model: str | None = None
    viscous_nms_rad: float | None = None
    viscous_ci95_nms_rad: tuple[float, float] | None = None
    stribeck_excess_nm: float | None = None
    stribeck_excess_ci95_nm: tuple[float, float] | None = None
    stribeck_speed_rad_s: float | None = None
    clutch_lag_s: float | None = None
    clutch_lag_ci95_s: tuple[float, float] | None = None
    model_mismatch: bool | None = None
    rejected_samples: int = 0
    observations_effective: float | None = None
    residual_chi2_per_dof: float | None = None
    residual_lag1_autocorr: float | None = None
    residual_ljung_box_p: float | None = None
    residual_input_xcorr: float | None = None
    residual_input_xcorr_p: float | None = None
    residual_oscillation_hz: float | None = None
    residual_oscillation_p: float | None = None
    method: str | None = None
    status: str = STATUS_OK
    warnings: tuple[str, ...] = ()

    @classmethod
    def of(cls, estimate: Any) -> StartupRecord:
        """The record of an estimator's start-up result (any object with these attributes)."""
        return cls(**{f.name: getattr(estimate, f.name) for f in fields(cls)})

    def to_json(self) -> dict[str, Any]:
        """The JSON object of the start-up, in the documented field order."""
        return {f.name: _out(getattr(self, f.name)) for f in fields(self)}

    @classmethod
    def from_json(cls, d: Mapping[str, Any]) -> StartupRecord:
        """Read a start-up back; a missing or unusable value reads as ``None`` (or 0, ``()``).

        ``index``, ``gear`` and ``status`` must be there (:func:`check_estimate_document`).
        """
        return cls(**{f.name: _READERS[str(f.type)](d.get(f.name)) for f in fields(cls)})


STARTUP_FIELDS: tuple[str, ...] = tuple(f.name for f in fields(StartupRecord))


def startup_table_columns() -> list[tuple[str, str]]:
    """(name, kind) of startups.csv / .parquet: ``recording``, the start-up's identity, then
    the other fields in JSON order, each interval split into ``*_ci95_lo_*`` / ``*_ci95_hi_*``.

    kind is one of ``str``, ``int``, ``float``, ``bool`` (warnings are joined by ``"; "``).
    """
    ident = ("index", "gear", "status", "method")
    cols: list[tuple[str, str]] = [("recording", "str")]
    order = [*ident, *(n for n in STARTUP_FIELDS if n not in ident)]
    types = {f.name: str(f.type) for f in fields(StartupRecord)}
    for n in order:
        t = types[n]
        if t.startswith("tuple[float"):
            stem, _, unit = n.rpartition("_ci95_")
            cols += [(f"{stem}_ci95_lo_{unit}", "float"), (f"{stem}_ci95_hi_{unit}", "float")]
        elif t.startswith("tuple[str"):
            cols.append((n, "str"))
        else:
            cols.append((n, t.removesuffix(" | None")))
    return cols


def startup_table_row(recording: str, s: StartupRecord) -> dict[str, Any]:
    """One row of startups.csv / .parquet (the columns of :func:`startup_table_columns`)."""
    d = s.to_json()
    for n in STARTUP_FIELDS:
        if n.rpartition("_ci95_")[1]:
            stem, _, unit = n.rpartition("_ci95_")
            d[f"{stem}_ci95_lo_{unit}"], d[f"{stem}_ci95_hi_{unit}"] = d.pop(n) or [None, None]
    d["warnings"] = "; ".join(d["warnings"])
    d["recording"] = recording
    return d


# --- the estimate document --------------------------------------------------------------------


def bed_summary(bed: Bed) -> dict[str, Any]:
    """What a report needs to know about the bed the estimate ran with."""
    return {
        "path": bed.path,
        "limits": {k: getattr(bed.limits, k) for k in BED_LIMIT_KEYS},
        "conveyor": None if bed.conveyor is None else asdict(bed.conveyor),
        "clutch": asdict(bed.clutch),
        # the report's cross-gear check reads these (docs/method.md, Cross-gear consistency)
        "transmission": {
            "ratios": {str(g): i for g, i in sorted(bed.ratios.items())},
            "efficiency": {str(g): e for g, e in sorted(bed.efficiency.items())},
            "input_inertia_kgm2": bed.input_inertia_kgm2,
        },
    }


def recording_json(r: RecordingEstimate) -> dict[str, Any]:
    """One recording's object in the estimate document."""
    return {
        "path": r.path,
        "method": r.method,
        "warnings": list(r.warnings),
        "startups": [StartupRecord.of(s).to_json() for s in r.startups],
    }


def estimate_document(
    results: Iterable[RecordingEstimate],
    bed: Bed,
    clutch: str | Path | None,
    failures: Iterable[tuple[str, BaseException]],
) -> dict[str, Any]:
    """The ``amtlog estimate --json`` document (also ``--out DIR/estimate.json``)."""
    return {
        "amtlog_version": __version__,
        "format": ESTIMATE_FORMAT_ID,
        "bed": bed_summary(bed),
        "clutch": None if clutch is None else str(clutch),
        "recordings": [recording_json(r) for r in results],
        "failed": [{"path": p, "error": getattr(e, "message", str(e))} for p, e in failures],
    }


def check_estimate_document(doc: Any, where: str) -> None:
    """Refuse (:class:`BadInput`, naming ``where``) what is not an estimate document we read."""
    if not isinstance(doc, dict) or "format" not in doc:
        raise BadInput(f'{where}: not an amtlog estimate result (no "format" field)')
    fmt = doc["format"]
    name, _, version = str(fmt).partition("/")
    if name != ESTIMATE_FORMAT:
        raise BadInput(f"{where}: not an amtlog estimate result (format {fmt!r})")
    try:
        major = int(version.split(".")[0])
    except ValueError:
        raise BadInput(f"{where}: unreadable format version {fmt!r}") from None
    if major != SUPPORTED_MAJOR:
        made_by = doc.get("amtlog_version", "an unknown version")
        raise BadInput(
            f"{where}: format {fmt} (written by amtlog {made_by}) is not supported; "
            f"amtlog {__version__} reads {ESTIMATE_FORMAT_ID}"
        )
    recs = doc.get("recordings")
    if not isinstance(recs, list):
        raise BadInput(f'{where}: "recordings" is missing or not a list')
    for i, r in enumerate(recs):
        if not isinstance(r, dict) or not isinstance(r.get("startups"), list):
            raise BadInput(f'{where}: recordings[{i}] has no "startups" list')
        for j, s in enumerate(r["startups"]):
            if not isinstance(s, dict):
                raise BadInput(f"{where}: recordings[{i}].startups[{j}] is not an object")
            for k in REQUIRED_STARTUP_KEYS:
                if k not in s:
                    raise BadInput(f"{where}: recordings[{i}].startups[{j}] has no {k!r}")


@dataclass(frozen=True)
class ResultSet:
    """One readable results input: an estimate JSON document and, if present, its observations."""

    source: str  # the path as given (a file or an --out folder)
    json_path: str
    doc: Mapping[str, Any] = field(repr=False)
    observations_path: str | None = None

    @property
    def bed_limits(self) -> Mapping[str, Any]:
        """The bed's ``[limits]`` as the estimate ran with them."""
        bed = self.doc.get("bed")
        lim = bed.get("limits") if isinstance(bed, dict) else None
        return lim if isinstance(lim, dict) else {}

    @property
    def recordings(self) -> list[dict[str, Any]]:
        """The recordings' objects of the document."""
        return list(self.doc["recordings"])

    def startups(self) -> Iterable[tuple[str, StartupRecord]]:
        """(recording path, start-up) of every start-up, in document order."""
        for r in self.recordings:
            path = str(r.get("path", "?"))
            for s in r["startups"]:
                yield path, StartupRecord.from_json(s)

    @property
    def estimate_failures(self) -> list[tuple[str, str]]:
        """(path, error) of each recording the estimate could not read."""
        out = []
        for f in self.doc.get("failed") or []:
            if isinstance(f, dict):
                out.append((str(f.get("path", "?")), str(f.get("error", "?"))))
        return out


def _estimate_first(recordings: str) -> str:
    return (
        "estimate the recordings first, then report the results:\n"
        f"amtlog estimate {recordings} --bed BED.toml -o results/\n"
        "amtlog report results/"
    )


def _refuse_other_kinds(p: Path) -> None:
    """A recording or a TOML file given as a result: say what it is and what to run."""
    try:
        with p.open("rb") as f:
            head = f.read(4096)
    except OSError:
        return  # the read below reports it
    from amtlog.io.detect import MDF_MAGIC, PARQUET_MAGIC

    # the binary recording formats by their first bytes (any MCAP version)
    for magic, kind in (
        (MCAP_MAGIC[:5], "an MCAP"),
        (MDF_MAGIC, "an MDF4"),
        (PARQUET_MAGIC, "a Parquet"),
    ):
        if head.startswith(magic):
            raise BadInput(
                f"{p}: {kind} recording, not an amtlog estimate result", _estimate_first(str(p))
            )
    first = head.decode("utf-8", "replace").lstrip().splitlines()[:1]
    if p.suffix.lower() == ".csv" or (first and first[0].split(",")[0].strip() == "time"):
        raise BadInput(
            f"{p}: a CSV recording, not an amtlog estimate result", _estimate_first(str(p))
        )
    if p.suffix.lower() == ".toml":
        raise BadInput(
            f"{p}: a TOML file (a bed or clutch file?), not an amtlog estimate result",
            "`amtlog report` reads `amtlog estimate --json` files and `--out` folders; "
            f"a bed file goes to `amtlog estimate RECORDINGS --bed {p}`",
        )


def load_result(path: str | Path) -> ResultSet:
    """Read one `amtlog estimate` result: a ``--json`` file or an ``--out`` folder.

    A folder must hold estimate.json; its observations.parquet (also the one beside a file
    named estimate.json) is used for the HTML figures.  Raises :class:`InputNotFound` or
    :class:`BadInput` with a message naming the file.
    """
    from amtlog.io.detect import refuse_non_regular

    p = Path(path)
    refuse_non_regular(p)  # a FIFO would wait for a writer
    if not p.exists():
        raise InputNotFound(f"{p}: no such file or folder")
    if p.is_dir():
        jp = p / ESTIMATE_JSON
        if not jp.is_file():
            recs = sorted(f.name for f in p.iterdir() if f.suffix.lower() in (".mcap", ".csv"))
            raise BadInput(
                f"{p}: no {ESTIMATE_JSON} (not an `amtlog estimate --out` folder)",
                _estimate_first(str(p)) if recs else None,
            )
    else:
        jp = p
        _refuse_other_kinds(jp)
    try:
        text = jp.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise BadInput(f"{jp}: cannot read: {exc}") from None
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise BadInput(f"{jp}: not an amtlog estimate result (not JSON: {exc})") from None
    check_estimate_document(doc, str(jp))
    obs = jp.parent / OBSERVATIONS_PARQUET if jp.name == ESTIMATE_JSON else None
    return ResultSet(
        source=str(path),
        json_path=str(jp),
        doc=doc,
        observations_path=str(obs) if obs is not None and obs.is_file() else None,
    )


def load_results(
    paths: Iterable[str | Path],
) -> tuple[list[ResultSet], list[tuple[str, AmtlogError]]]:
    """Every readable result, and (path, error) of the others, in the order given."""
    good: list[ResultSet] = []
    bad: list[tuple[str, AmtlogError]] = []
    for p in paths:
        try:
            good.append(load_result(p))
        except AmtlogError as exc:
            bad.append((str(p), exc))
    return good, bad


# --- the fit-clutch documents -----------------------------------------------------------------


def _ci(v: tuple[float, float] | None) -> list[float] | None:
    return None if v is None else list(v)


def clutch_points_document(fit: ClutchFit, wear_offset_mm: float) -> dict[str, Any]:
    """The ``amtlog fit-clutch POINTS.csv --json`` document (docs/clutch.md, Outputs)."""
    doc: dict[str, Any] = {
        "coefficients": list(fit.coefficients),
        "kiss_point_mm": fit.kiss_point_mm,
        "kiss_point_ci95_mm": _ci(fit.kiss_point_ci95_mm),
        "wear_offset_mm": wear_offset_mm,
        "rmse_nm": fit.rmse_nm,
        "points": fit.points,
        "warnings": list(fit.warnings),
    }
    if fit.k_coefficients is not None:
        doc["friction"] = fit.friction
        doc["k_coefficients"] = list(fit.k_coefficients)
    return doc


def clutch_recordings_document(res: RecordingsFit) -> dict[str, Any]:
    """The ``amtlog fit-clutch RECORDING... --json`` document (docs/clutch.md, Outputs)."""
    fit = res.fit
    tr = res.trend
    tests = []
    for r in res.recordings:
        if r.kiss_tests is None:
            continue
        for k, before in zip(r.kiss_tests.tests, r.kiss_tests.startups_before, strict=True):
            tests.append(
                {
                    "path": r.path,
                    "t_kiss_s": k.t_kiss_s,
                    "t_s": r.t_offset_s + k.t_kiss_s,
                    "startups_before": r.startup_offset + before,
                    "kiss_point_mm": k.kiss_point_mm,
                    "kiss_point_ci95_mm": list(k.kiss_point_ci95_mm),
                    "wear_offset_mm": k.wear_offset_mm,
                    "onset_mm": k.onset_mm,
                    "first_reading_mm": k.first_reading_mm,
                    "ramp_mm_s": k.ramp_mm_s,
                    "drag_nm": k.drag_nm,
                    "inertia_kgm2": k.inertia_kgm2,
                    "rmse_rpm": k.rmse_rpm,
                }
            )
    return {
        "coefficients": list(res.curve.coefficients),
        "kiss_point_mm": res.kiss_point_mm,
        "kiss_point_ci95_mm": _ci(res.kiss_point_ci95_mm),
        "wear_offset_mm": res.wear_offset_mm,
        "rmse_nm": None if fit is None else fit.rmse_nm,
        "points": len(tests) if fit is None else fit.points,
        "warnings": list(res.warnings),
        "source": res.source,
        "torque_points": res.torque_points,
        "recordings": [
            {
                "path": r.path,
                "t_offset_s": r.t_offset_s,
                "duration_s": r.duration_s,
                "startup_offset": r.startup_offset,
                "startups": r.startups,
                "kiss_tests": 0 if r.kiss_tests is None else len(r.kiss_tests.tests),
                "torque_points": 0 if r.torque_fit is None else r.torque_fit.points,
                "torque_fit": None
                if r.torque_fit is None
                else {
                    "coefficients": list(r.torque_fit.coefficients),
                    "kiss_point_mm": r.torque_fit.kiss_point_mm,
                    "kiss_point_ci95_mm": _ci(r.torque_fit.kiss_point_ci95_mm),
                    "kiss_point_fitted": r.torque_fit.kiss_point_fitted,
                    "rmse_nm": r.torque_fit.rmse_nm,
                    "startups_used": list(r.torque_startups),
                },
            }
            for r in res.recordings
        ],
        "tests": tests,
        "wear": [
            {
                "path": w.path,
                "source": w.source,
                "t_s": w.t_s,
                "startups_before": w.startups,
                "kiss_point_mm": w.kiss_point_mm,
                "kiss_point_ci95_mm": _ci(w.kiss_point_ci95_mm),
                "wear_offset_mm": w.wear_offset_mm,
            }
            for w in res.wear
        ],
        "trend": None
        if tr is None
        else {
            "points": tr.points,
            "offset_mm_per_s": tr.offset_mm_per_s,
            "offset_at_t0_mm": tr.offset_at_t0_mm,
            "offset_mm_per_startup": tr.offset_mm_per_startup,
            "offset_at_start0_mm": tr.offset_at_start0_mm,
            "limit_mm": tr.limit_mm,
            "t_limit_s": tr.t_limit_s,
            "startups_limit": tr.startups_limit,
        },
    }
