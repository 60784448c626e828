"""Channel names, their units and conversions: the one place that spells them.

The canonical recording is one table, one row per time step, with the columns below in the
units below.  Everything that reads or writes a recording goes through these names.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Final

import numpy as np
from numpy.typing import ArrayLike, NDArray

TIME: Final = "time"
MOTOR_SPEED: Final = "motor_speed"
INPUT_SPEED: Final = "input_speed"
OUTPUT_SPEED: Final = "output_speed"
CLUTCH_POSITION: Final = "clutch_position"
GEAR: Final = "gear"
CLUTCH_TORQUE: Final = "clutch_torque"
OUTPUT_TORQUE: Final = "output_torque"

RPM: Final = "rpm"
RAD_S: Final = "rad/s"
MM: Final = "mm"
M: Final = "m"
NM: Final = "N*m"
S: Final = "s"
NS: Final = "ns"
ONE: Final = "1"


@dataclass(frozen=True)
class Channel:
    """One canonical channel: its name, canonical unit, how it is aligned, and whether required."""

    name: str
    unit: str
    kind: str  # "held" (step signal: hold the last value) or "interp" (continuous)
    required: bool
    description: str


CHANNELS: Final[tuple[Channel, ...]] = (
    Channel(MOTOR_SPEED, RPM, "interp", True, "motor shaft speed"),
    Channel(INPUT_SPEED, RPM, "held", True, "transmission input shaft speed (tone wheel)"),
    Channel(OUTPUT_SPEED, RPM, "held", True, "transmission output shaft speed (tone wheel)"),
    Channel(CLUTCH_POSITION, MM, "interp", True, "clutch actuator displacement"),
    Channel(GEAR, ONE, "held", True, "engaged gear, 0 = neutral"),
    Channel(CLUTCH_TORQUE, NM, "interp", False, "clutch torque from the efficiency instrument"),
    Channel(OUTPUT_TORQUE, NM, "interp", False, "transmission output torque"),
)
CHANNEL_BY_NAME: Final[dict[str, Channel]] = {c.name: c for c in CHANNELS}
REQUIRED: Final[tuple[str, ...]] = tuple(c.name for c in CHANNELS if c.required)
TONE_WHEEL_CHANNELS: Final[tuple[str, ...]] = (INPUT_SPEED, OUTPUT_SPEED)

# Unit spelling accepted in a bed file -> (canonical unit, factor to canonical)
_RPM_PER_RAD_S: Final = 30.0 / math.pi
RPM_PER_RAD_S: Final = _RPM_PER_RAD_S  # for code that converts without numpy (amtlog/_jointfit.c)
UNIT_FACTORS: Final[dict[str, tuple[str, float]]] = {
    RPM: (RPM, 1.0),
    # as MDF4 tools (Vector, ETAS; ASAM's spelling) and German DAQs write rpm
    "1/min": (RPM, 1.0),
    "rev/min": (RPM, 1.0),
    "U/min": (RPM, 1.0),
    RAD_S: (RPM, _RPM_PER_RAD_S),
    MM: (MM, 1.0),
    M: (MM, 1000.0),
    NM: (NM, 1.0),
    "N.m": (NM, 1.0),
    "Nm": (NM, 1.0),
    ONE: (ONE, 1.0),
    "-": (ONE, 1.0),  # a count (the gear) as MDF4 tools and DAQs write "no unit"
}


# Units of a time column (CSV, Parquet) -> factor to seconds
TIME_UNITS: Final[dict[str, float]] = {S: 1.0, "ms": 1e-3, "us": 1e-6, NS: 1e-9}


def to_canonical_factor(channel: str, unit: str) -> float:
    """Factor that turns a value of ``channel`` in ``unit`` into the channel's canonical unit.

    Raises ``ValueError`` when the unit does not fit the channel.
    """
    canon = CHANNEL_BY_NAME[channel].unit
    if unit not in UNIT_FACTORS or UNIT_FACTORS[unit][0] != canon:
        allowed = sorted(u for u, (c, _) in UNIT_FACTORS.items() if c == canon)
        raise ValueError(f"unit {unit!r} does not fit {channel} (use one of {', '.join(allowed)})")
    return UNIT_FACTORS[unit][1]


def rpm_to_rad_s(x: ArrayLike) -> NDArray[np.float64]:
    """Shaft speed in rpm -> angular velocity in rad/s."""
    return np.asarray(x, dtype=np.float64) / _RPM_PER_RAD_S


def rad_s_to_rpm(x: ArrayLike) -> NDArray[np.float64]:
    """Angular velocity in rad/s -> shaft speed in rpm."""
    return np.asarray(x, dtype=np.float64) * _RPM_PER_RAD_S
