"""The test-bed file (TOML), parsed once into frozen dataclasses; defaults live here only.

See docs/bed-file.md for the format.  Unknown keys are an error naming the key, file and line.
"""

from __future__ import annotations

import math
import re
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from amtlog import units
from amtlog.errors import ConfigError, InputNotFound
from amtlog.results import BED_LIMIT_KEYS, Limits

# The paper's eq. (10): mu' * K1..K3 of the new clutch (mu' = 0.25), N*m/mm^k
PAPER_COEFFICIENTS: tuple[float, float, float] = (17.2431, 21.0131, 0.2839)
# HW19710 ratios of the seed paper's bed; 1st and 3rd reproduce its 167.53 / 148.36 kg*m^2
PAPER_RATIOS: dict[int, float] = {1: 14.28, 2: 10.62, 3: 7.87, 4: 5.88}
DEFAULT_EFFICIENCY = 0.90
DEFAULT_DT_S = 0.01


@dataclass(frozen=True)
class ClutchCurve:
    """Eq. (1)/(10): T_c(x) = sum_k c_k (x - x_ce - dx_ce)^k for x above the kiss point, else 0.

    ``coefficients`` are mu'*K1, mu'*K2, mu'*K3 in N*m/mm, N*m/mm^2, N*m/mm^3.
    """

    coefficients: tuple[float, float, float] = PAPER_COEFFICIENTS
    kiss_point_mm: float = 10.0
    wear_offset_mm: float = 0.0

    @property
    def engage_mm(self) -> float:
        """Position where torque starts: kiss point of the new clutch plus the wear offset."""
        return self.kiss_point_mm + self.wear_offset_mm

    def torque_nm(self, x_mm: ArrayLike) -> NDArray[np.float64]:
        """Clutch transmitted torque (N*m) at actuator position ``x_mm`` (mm)."""
        d = np.clip(np.asarray(x_mm, dtype=np.float64) - self.engage_mm, 0.0, None)
        c1, c2, c3 = self.coefficients
        return np.asarray(d * (c1 + d * (c2 + d * c3)), dtype=np.float64)

    def slope_nm_per_mm(self, x_mm: ArrayLike) -> NDArray[np.float64]:
        """dT_c/dx (N*m/mm) at ``x_mm``."""
        d = np.clip(np.asarray(x_mm, dtype=np.float64) - self.engage_mm, 0.0, None)
        c1, c2, c3 = self.coefficients
        return np.asarray(c1 + d * (2 * c2 + d * 3 * c3), dtype=np.float64)

    def position_mm(self, torque_nm: float) -> float:
        """Inverse of :meth:`torque_nm` for a torque >= 0 on the rising branch (Newton)."""
        if torque_nm <= 0:
            return self.engage_mm
        c1, c2, c3 = self.coefficients
        d = torque_nm / max(c1, 1e-9)
        d = min(d, (torque_nm / max(c2, 1e-9)) ** 0.5) if c2 > 0 else d
        for _ in range(60):
            f = d * (c1 + d * (c2 + d * c3)) - torque_nm
            fp = c1 + d * (2 * c2 + d * 3 * c3)
            step = f / fp
            d -= step
            if abs(step) < 1e-12:
                break
        return self.engage_mm + d


@dataclass(frozen=True)
class ChannelMap:
    """Where a canonical channel comes from: MCAP topic/field or CSV column, and its unit."""

    name: str
    topic: str | None = None
    field: str | None = None
    column: str | None = None
    unit: str | None = None


@dataclass(frozen=True)
class CsvFormat:
    """How a CSV is laid out, where detection should not decide (``[csv]`` of the bed)."""

    separator: str | None = None  # ",", ";", "\t", "|"
    decimal: str | None = None  # "." or ","


@dataclass(frozen=True)
class Conveyor:
    """The belt drive after the transmission: reducer ratio and pulley diameter (m)."""

    reducer_ratio: float
    pulley_diameter_m: float

    def belt_speed_m_s(self, output_speed_rad_s: ArrayLike) -> NDArray[np.float64]:
        """Belt speed (m/s) from transmission output speed (rad/s)."""
        w = np.asarray(output_speed_rad_s, dtype=np.float64)
        return np.asarray(w / self.reducer_ratio * self.pulley_diameter_m / 2.0)


@dataclass(frozen=True)
class Bed:
    """The test bed: ratios, efficiencies, clutch curve, tone wheels, sampling, channel mapping,
    conveyor and limits (docs/bed-file.md)."""

    ratios: Mapping[int, float] = field(default_factory=lambda: dict(PAPER_RATIOS))
    efficiency: Mapping[int, float] = field(
        default_factory=lambda: {g: DEFAULT_EFFICIENCY for g in PAPER_RATIOS}
    )
    clutch: ClutchCurve = field(default_factory=ClutchCurve)
    output_teeth: int = 60
    input_teeth: int = 40
    dt_s: float = DEFAULT_DT_S
    channels: Mapping[str, ChannelMap] = field(default_factory=dict)
    conveyor: Conveyor | None = None
    limits: Limits = field(default_factory=Limits)
    input_inertia_kgm2: float | None = None  # input shaft + clutch driven side
    load_model: str = "auto"  # [estimate] load_model; `estimate --load-model` overrides it
    path: str | None = None
    csv: CsvFormat | None = None

    def with_clutch(self, clutch: ClutchCurve) -> Bed:
        from dataclasses import replace

        return replace(self, clutch=clutch)


# --- parsing ----------------------------------------------------------------------------------

_SCHEMA: dict[str, set[str]] = {
    "transmission": {"ratios", "efficiency", "input_inertia_kgm2"},
    "clutch": {"coefficients", "kiss_point_mm", "wear_offset_mm"},
    "sensors": {"output_teeth", "input_teeth"},
    "sampling": {"dt_s"},
    "channels": set(),  # one sub-table per canonical channel (and time)
    "csv": {"separator", "decimal"},
    "conveyor": {"reducer_ratio", "pulley_diameter_m"},
    "limits": set(BED_LIMIT_KEYS),
    "estimate": {"load_model"},
}
# the joint estimator's load models (docs/method.md): auto chooses by a test
LOAD_MODELS = ("auto", "constant", "viscous")
_CHANNEL_KEYS = {"topic", "field", "column", "unit"}


def _line_of(text: str, key: str, table: str | None = None) -> int:
    """Best-effort line number (1-based) of ``key`` in TOML ``text`` (inside ``[table]``)."""
    lines = text.splitlines()
    start = 0
    if table is not None:
        pat = re.compile(r"^\s*\[\s*" + re.escape(table) + r"\s*\]")
        for i, line in enumerate(lines):
            if pat.match(line):
                start = i
                break
    kpat = re.compile(r"^\s*(\[\s*)?([\w.\"]*\.)?\"?" + re.escape(key) + r"\"?\s*(=|\]|\.)")
    for i in range(start, len(lines)):
        if kpat.match(lines[i]):
            return i + 1
    return start + 1


def load_toml(path: str | Path) -> tuple[dict[str, Any], str]:
    """The parsed TOML file and its text (for line numbers in messages); InputNotFound or
    ConfigError naming the file."""
    from amtlog.io.detect import refuse_non_regular

    p = Path(path)
    refuse_non_regular(p)  # a FIFO would wait for a writer
    if not p.is_file():
        raise InputNotFound(f"{p}: no such file")
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{p}: cannot read: {exc}") from exc
    try:
        return tomllib.loads(text), text
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{p}: invalid TOML: {exc}") from exc


# What physics (and the grid) allow; docs/bed-file.md lists them.
MAX_TEETH = 10_000  # a tone wheel with more teeth is a typo
DT_RANGE_S = (1e-6, 1.0)  # the analysis grid step


class _At:
    """Names a key as messages do: ``file:line: table.key`` (the line when it can be found)."""

    def __init__(self, where: str, text: str) -> None:
        self.where, self.text = where, text

    def __call__(self, table: str, key: str) -> str:
        line = _line_of(self.text, key.split(".")[0], table) if self.text else None
        at = f"{self.where}:{line}" if line is not None else self.where
        return f"{at}: {table}.{key}"


def _num(
    v: Any, where: str, *, positive: bool = False, nonneg: bool = False, at_most: float = math.inf
) -> float:
    """A finite number (NaN, inf, booleans and strings refused), within the bounds asked."""
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise ConfigError(f"{where}: expected a number, got {v!r}")
    try:
        f = float(v)
    except OverflowError:  # an integer beyond float range
        f = math.inf
    if not math.isfinite(f):
        raise ConfigError(f"{where}: must be a finite number, got {v!r}")
    if positive and not f > 0:
        raise ConfigError(f"{where}: must be > 0, got {v!r}")
    if nonneg and not f >= 0:
        raise ConfigError(f"{where}: must be >= 0, got {v!r}")
    if f > at_most:
        raise ConfigError(f"{where}: must be at most {at_most:g}, got {v!r}")
    return f


def _gear_table(v: Any, where: str, *, at_most: float = math.inf) -> dict[int, float]:
    if not isinstance(v, dict):
        raise ConfigError(f"{where}: expected a table of gear = value")
    out: dict[int, float] = {}
    for k, x in v.items():
        try:
            g = int(k)
        except ValueError:
            raise ConfigError(f"{where}: gear key {k!r} is not an integer") from None
        if abs(g) > 2**31 - 1:
            raise ConfigError(f"{where}: gear key {k!r} is beyond any gear")
        out[g] = _num(x, f"{where}.{k}", positive=True, at_most=at_most)
    return out


def parse_clutch(d: Mapping[str, Any], where: str, text: str = "") -> ClutchCurve:
    """A ``[clutch]`` table as a :class:`ClutchCurve`; ConfigError naming the key at fault."""
    at = _At(where, text)
    if not isinstance(d, Mapping):
        raise ConfigError(f"{where}: [clutch] must be a table, got {d!r}")
    coeffs = d.get("coefficients", list(PAPER_COEFFICIENTS))
    if not isinstance(coeffs, list) or len(coeffs) != 3:
        raise ConfigError(f"{at('clutch', 'coefficients')} must be a list of 3 numbers")
    c = tuple(_num(x, at("clutch", "coefficients")) for x in coeffs)
    # eq. (1) rises from the kiss point: its slope there is c1 (fit-clutch keeps it >= 0)
    if c[0] < 0 or not any(x > 0 for x in c):
        raise ConfigError(
            f"{at('clutch', 'coefficients')}: the curve must rise from the kiss point"
            f" (c1 >= 0 and one coefficient > 0), got {list(coeffs)!r}"
        )
    return ClutchCurve(
        coefficients=(c[0], c[1], c[2]),
        kiss_point_mm=_num(d.get("kiss_point_mm", 10.0), at("clutch", "kiss_point_mm")),
        wear_offset_mm=_num(d.get("wear_offset_mm", 0.0), at("clutch", "wear_offset_mm")),
    )


def _check_keys(data: Mapping[str, Any], text: str, where: str) -> None:
    for table, value in data.items():
        if table not in _SCHEMA:
            raise ConfigError(f"{where}:{_line_of(text, table)}: unknown table or key [{table}]")
        if not isinstance(value, dict):
            raise ConfigError(f"{where}:{_line_of(text, table)}: [{table}] must be a table")
        if table == "channels":
            for ch, sub in value.items():
                if ch not in units.CHANNEL_BY_NAME and ch != units.TIME:
                    line = _line_of(text, ch)
                    raise ConfigError(f"{where}:{line}: unknown channel [channels.{ch}]")
                if not isinstance(sub, dict):
                    raise ConfigError(f"{where}: [channels.{ch}] must be a table")
                for k, v in sub.items():
                    line = _line_of(text, k, f"channels.{ch}")
                    if k not in _CHANNEL_KEYS:
                        raise ConfigError(f"{where}:{line}: unknown key {k!r} in [channels.{ch}]")
                    if not isinstance(v, str) or not v:
                        raise ConfigError(
                            f"{where}:{line}: channels.{ch}.{k} must be a non-empty string,"
                            f" got {v!r}"
                        )
            continue
        for k in value:
            if k not in _SCHEMA[table]:
                line = _line_of(text, k, table)
                raise ConfigError(f"{where}:{line}: unknown key {k!r} in [{table}]")


def parse_bed(data: Mapping[str, Any], text: str = "", where: str = "<bed>") -> Bed:  # noqa: C901 (one bed table after another, each checked where it is read)
    """A bed file's tables as a :class:`Bed`; unknown keys and bad values are a ConfigError
    naming the key, ``where`` and the line in ``text``."""
    _check_keys(data, text, where)
    at = _At(where, text)
    tr = data.get("transmission", {})
    ratios = _gear_table(tr.get("ratios", PAPER_RATIOS), at("transmission", "ratios"))
    eff = _gear_table(
        tr.get("efficiency", {str(g): DEFAULT_EFFICIENCY for g in ratios}),
        at("transmission", "efficiency"),
    )
    for g, e in eff.items():
        if e > 1.0:
            raise ConfigError(f"{at('transmission', 'efficiency')}.{g} = {e} is above 1")
    clutch = parse_clutch(data.get("clutch", {}), where, text)
    sensors = data.get("sensors", {})
    out_teeth = sensors.get("output_teeth", 60)
    in_teeth = sensors.get("input_teeth", 40)
    for name, v in (("output_teeth", out_teeth), ("input_teeth", in_teeth)):
        if not isinstance(v, int) or isinstance(v, bool) or not 1 <= v <= MAX_TEETH:
            raise ConfigError(
                f"{at('sensors', name)} must be an integer from 1 to {MAX_TEETH}, got {v!r}"
            )
    dt = _num(
        data.get("sampling", {}).get("dt_s", DEFAULT_DT_S),
        at("sampling", "dt_s"),
        positive=True,
        at_most=DT_RANGE_S[1],
    )
    if dt < DT_RANGE_S[0]:
        raise ConfigError(f"{at('sampling', 'dt_s')} must be at least {DT_RANGE_S[0]:g} s")
    channels: dict[str, ChannelMap] = {}
    for ch, sub in data.get("channels", {}).items():
        unit = sub.get("unit")
        if ch == units.TIME:
            if unit is not None and unit not in units.TIME_UNITS:
                line = _line_of(text, "unit", "channels.time")
                raise ConfigError(
                    f"{where}:{line}: time unit {unit!r} (use one of {', '.join(units.TIME_UNITS)})"
                )
        elif unit is not None:
            try:
                units.to_canonical_factor(ch, str(unit))
            except ValueError as exc:
                raise ConfigError(
                    f"{where}:{_line_of(text, 'unit', f'channels.{ch}')}: {exc}"
                ) from None
        channels[ch] = ChannelMap(
            name=ch,
            topic=sub.get("topic"),
            field=sub.get("field"),
            column=sub.get("column"),
            unit=unit,
        )
    conveyor = None
    if "conveyor" in data:
        cv = data["conveyor"]
        conveyor = Conveyor(
            reducer_ratio=_num(
                cv.get("reducer_ratio"), at("conveyor", "reducer_ratio"), positive=True
            ),
            pulley_diameter_m=_num(
                cv.get("pulley_diameter_m"), at("conveyor", "pulley_diameter_m"), positive=True
            ),
        )
    csv_fmt = None
    if "csv" in data:
        c = data["csv"]
        sep, dec = c.get("separator"), c.get("decimal")
        if sep is not None and sep not in (",", ";", "\t", "|"):
            line = _line_of(text, "separator", "csv")
            raise ConfigError(f'{where}:{line}: csv.separator {sep!r} (use ",", ";", "\\t" or "|")')
        if dec is not None and dec not in (".", ","):
            line = _line_of(text, "decimal", "csv")
            raise ConfigError(f'{where}:{line}: csv.decimal {dec!r} (use "." or ",")')
        csv_fmt = CsvFormat(sep, dec)
    lim = data.get("limits", {})
    bed_limits: dict[str, Any] = {
        k: _num(v, at("limits", k), positive=True) for k, v in lim.items()
    }
    limits = Limits(**bed_limits)
    j_in = tr.get("input_inertia_kgm2")
    load_model = data.get("estimate", {}).get("load_model", "auto")
    if load_model not in LOAD_MODELS:
        raise ConfigError(
            f"{where}:{_line_of(text, 'load_model', 'estimate')}: estimate.load_model must be "
            f"one of {', '.join(LOAD_MODELS)}, got {load_model!r}"
        )
    return Bed(
        load_model=load_model,
        input_inertia_kgm2=None
        if j_in is None
        else _num(j_in, at("transmission", "input_inertia_kgm2"), positive=True),
        ratios=ratios,
        efficiency=eff,
        clutch=clutch,
        output_teeth=out_teeth,
        input_teeth=in_teeth,
        dt_s=dt,
        channels=channels,
        conveyor=conveyor,
        limits=limits,
        path=where,
        csv=csv_fmt,
    )


def load_bed(path: str | Path) -> Bed:
    """Read and validate a test-bed TOML file."""
    data, text = load_toml(path)
    return parse_bed(data, text, str(path))


def load_clutch(path: str | Path) -> ClutchCurve:
    """Read the clutch file that ``amtlog fit-clutch --out`` writes (a [clutch] table)."""
    data, text = load_toml(path)
    for table, value in data.items():
        if table != "clutch":
            raise ConfigError(f"{path}:{_line_of(text, table)}: unknown table or key [{table}]")
        if not isinstance(value, dict):
            line = _line_of(text, table)
            raise ConfigError(f"{path}:{line}: clutch must be a [clutch] table, got {value!r}")
        for k in value:
            if k not in _SCHEMA["clutch"]:
                line = _line_of(text, k, "clutch")
                raise ConfigError(f"{path}:{line}: unknown key {k!r} in [clutch]")
    if "clutch" not in data:
        raise ConfigError(f"{path}: no [clutch] table")
    return parse_clutch(data["clutch"], str(path), text)


def clutch_toml(c: ClutchCurve) -> str:
    """A [clutch] table for ``c``, readable by :func:`load_clutch` and as a bed's [clutch]."""
    co = ", ".join(f"{x:.6g}" for x in c.coefficients)
    return (
        "[clutch]\n"
        f"coefficients = [{co}]   # mu'*K1, mu'*K2, mu'*K3 of eq. (1)/(10), N*m/mm^k\n"
        f"kiss_point_mm = {c.kiss_point_mm:.6g}\n"
        f"wear_offset_mm = {c.wear_offset_mm:.6g}\n"
    )
