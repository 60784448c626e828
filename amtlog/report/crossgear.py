"""Cross-gear consistency of the inertias (docs/method.md, "Cross-gear consistency").

One start-up cannot reveal a clutch curve whose scale is off, or an efficiency that is: its
residuals stay white, since every drive torque is off by the same factor.  Gears can.  The
equivalent inertia at the output is

    J_eq(g) = J_out + J_in i_g^2,

so with the transmission's own J_in (the bed's ``[transmission] input_inertia_kgm2``) the fused
inertias of two gears must differ by J_in (i_a^2 - i_b^2).  A clutch torque scaled by s makes
every J_eq(g) s times too large, and the difference with it; a kiss point that is off changes
the torque by a share that depends on the torque, so on the gear.  With three or more gears
J_out and J_in are fitted by weighted least squares, with or without the bed's J_in.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from itertools import combinations
from typing import Any, Protocol

import numpy as np

from amtlog.numerics import fuse_inverse_variance, t975
from amtlog.results import STATUS_OK

Z_LIMIT = 4.0  # |z| of a pair beyond this fails (two-sided p about 6e-5 per pair)
CHECK_CROSS_GEAR = "cross_gear"
SUSPECTS = "suspect the clutch curve (its coefficients or kiss point) or the efficiency"


class _Row(Protocol):
    """What the check reads of a start-up (a report's row)."""

    @property
    def gear(self) -> int: ...
    @property
    def status(self) -> str: ...
    @property
    def inertia_kgm2(self) -> float | None: ...
    @property
    def inertia_ci95_kgm2(self) -> tuple[float, float] | None: ...
    @property
    def model_mismatch(self) -> bool | None: ...


@dataclass(frozen=True)
class GearInertia:
    """The inverse-variance fused inertia of one gear's trusted start-ups."""

    gear: int
    ratio: float
    inertia_kgm2: float
    sd_kgm2: float  # inflated by the scatter's Birge ratio when it exceeds the intervals
    startups: int


@dataclass(frozen=True)
class PairCheck:
    """The cross-gear check of one pair of gears: the fused inertias' difference against
    ``J_in (i_a^2 - i_b^2)`` and its z."""

    gear_a: int
    gear_b: int
    difference_kgm2: float  # J(a) - J(b), fused
    expected_kgm2: float  # J_in (i_a^2 - i_b^2)
    z: float
    passed: bool

    def detail(self) -> str:
        return (
            f"gears {self.gear_a} and {self.gear_b}: the fused inertias differ by "
            f"{self.difference_kgm2:.4g} kg·m², J_in·(i_a² − i_b²) predicts "
            f"{self.expected_kgm2:.4g} kg·m² (z = {self.z:+.1f}, limit ±{Z_LIMIT:g})"
            + ("" if self.passed else f": {SUSPECTS}")
        )


@dataclass(frozen=True)
class InertiaSplit:
    """J_out and J_in fitted over the gears (J_in fixed to the bed's when ``j_in_fixed``)."""

    output_kgm2: float
    output_ci95_kgm2: tuple[float, float]
    input_kgm2: float
    input_ci95_kgm2: tuple[float, float] | None  # None when fixed
    chi2_per_dof: float | None
    j_in_fixed: bool


@dataclass(frozen=True)
class CrossGear:
    """The cross-gear consistency of one results source."""

    source: str
    gears: tuple[GearInertia, ...]
    input_inertia_kgm2: float | None  # the bed's
    pairs: tuple[PairCheck, ...]
    free_fit: InertiaSplit | None  # three or more gears
    fixed_fit: InertiaSplit | None  # with the bed's J_in, two or more gears
    note: str  # why there is no check, when there is none

    @property
    def passed(self) -> bool:
        return all(p.passed for p in self.pairs)

    def to_json(self) -> dict[str, Any]:
        def split(s: InertiaSplit | None) -> dict[str, Any] | None:
            if s is None:
                return None
            return {
                "output_inertia_kgm2": s.output_kgm2,
                "output_inertia_ci95_kgm2": list(s.output_ci95_kgm2),
                "input_inertia_kgm2": s.input_kgm2,
                "input_inertia_ci95_kgm2": None
                if s.input_ci95_kgm2 is None
                else list(s.input_ci95_kgm2),
                "chi2_per_dof": s.chi2_per_dof,
            }

        return {
            "source": self.source,
            "input_inertia_kgm2": self.input_inertia_kgm2,
            "z_limit": Z_LIMIT,
            "gears": [
                {
                    "gear": g.gear,
                    "ratio": g.ratio,
                    "inertia_kgm2": g.inertia_kgm2,
                    "sd_kgm2": g.sd_kgm2,
                    "startups": g.startups,
                }
                for g in self.gears
            ],
            "pairs": [
                {
                    "gears": [p.gear_a, p.gear_b],
                    "difference_kgm2": p.difference_kgm2,
                    "expected_kgm2": p.expected_kgm2,
                    "z": p.z,
                    "outcome": "pass" if p.passed else "fail",
                }
                for p in self.pairs
            ],
            "fit_free": split(self.free_fit),
            "fit_with_bed_input_inertia": split(self.fixed_fit),
            "note": self.note,
        }


def _trusted(r: _Row) -> bool:
    return (
        r.status == STATUS_OK
        and r.model_mismatch is not True
        and r.inertia_kgm2 is not None
        and r.inertia_ci95_kgm2 is not None
        and r.inertia_ci95_kgm2[1] > r.inertia_ci95_kgm2[0]
    )


def gear_inertias(rows: Sequence[_Row], ratios: Mapping[int, float]) -> list[GearInertia]:
    """Per gear with a known ratio: the fused inertia of its ok, unflagged start-ups."""
    out = []
    for g in sorted({r.gear for r in rows if r.gear in ratios}):
        vals, sds = [], []
        for r in rows:
            if r.gear == g and _trusted(r):
                assert r.inertia_kgm2 is not None and r.inertia_ci95_kgm2 is not None
                vals.append(r.inertia_kgm2)
                sds.append((r.inertia_ci95_kgm2[1] - r.inertia_ci95_kgm2[0]) / (2 * 1.959964))
        if not vals:
            continue
        mean, sd, _ = fuse_inverse_variance(vals, sds)
        out.append(GearInertia(g, float(ratios[g]), mean, sd, len(vals)))
    return out


def _split(gears: Sequence[GearInertia], j_in: float | None) -> InertiaSplit | None:
    """Weighted least squares of J(g) = J_out + J_in i_g^2 (J_in known when given)."""
    n = len(gears)
    y = np.array([g.inertia_kgm2 for g in gears])
    s = np.array([g.sd_kgm2 for g in gears])
    i2 = np.array([g.ratio**2 for g in gears])
    if j_in is not None:
        if n < 2:
            return None
        w = 1.0 / s**2
        r = y - j_in * i2
        j_out = float(np.sum(w * r) / np.sum(w))
        sd = 1.0 / math.sqrt(float(np.sum(w)))
        chi2 = float(np.sum(w * (r - j_out) ** 2)) / (n - 1)
        tq = t975(n - 1) * math.sqrt(max(1.0, chi2))
        return InertiaSplit(j_out, (j_out - tq * sd, j_out + tq * sd), j_in, None, chi2, True)
    if n < 3:
        return None
    x = np.column_stack([np.ones(n), i2]) / s[:, None]
    cov = np.linalg.inv(x.T @ x)
    th = cov @ (x.T @ (y / s))
    res = y / s - x @ th
    chi2 = float(res @ res) / (n - 2)
    scale = t975(n - 2) * math.sqrt(max(1.0, chi2))
    sd_o, sd_i = (math.sqrt(cov[k, k]) * scale for k in (0, 1))
    jo, ji = float(th[0]), float(th[1])
    return InertiaSplit(jo, (jo - sd_o, jo + sd_o), ji, (ji - sd_i, ji + sd_i), chi2, False)


def cross_gear(
    source: str, rows: Sequence[_Row], ratios: Mapping[int, float], j_in: float | None
) -> CrossGear:
    """The cross-gear check of one results source (its rows and its bed's transmission)."""
    gears = gear_inertias(rows, ratios)
    pairs: list[PairCheck] = []
    note = ""
    if len(gears) < 2:
        note = "fewer than two gears with trusted estimates"
    elif j_in is None:
        note = "the bed gives no [transmission] input_inertia_kgm2: no pair check"
    else:
        for a, b in combinations(gears, 2):
            diff = a.inertia_kgm2 - b.inertia_kgm2
            expected = j_in * (a.ratio**2 - b.ratio**2)
            z = (diff - expected) / math.hypot(a.sd_kgm2, b.sd_kgm2)
            pairs.append(PairCheck(a.gear, b.gear, diff, expected, z, abs(z) <= Z_LIMIT))
    return CrossGear(
        source, tuple(gears), j_in, tuple(pairs), _split(gears, None), _split(gears, j_in), note
    )


def transmission_of(bed: Mapping[str, Any] | None) -> tuple[dict[int, float], float | None]:
    """The gear ratios and input inertia an estimate document's ``bed`` carries."""
    tr = (bed or {}).get("transmission") or {}
    ratios: dict[int, float] = {}
    for k, v in (tr.get("ratios") or {}).items():
        try:
            ratios[int(k)] = float(v)
        except (TypeError, ValueError):
            continue
    j_in = tr.get("input_inertia_kgm2")
    if isinstance(j_in, bool) or not isinstance(j_in, int | float) or not j_in > 0:
        return ratios, None
    return ratios, float(j_in)
