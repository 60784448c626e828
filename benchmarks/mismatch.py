"""The estimator on recordings whose physics departs from its model (issue 11).

Run: python benchmarks/mismatch.py [--clean N] [--per-case N] [--seed S] [--json FILE]

For the clean bed and every departure of `amtlog simulate` (docs/simulate.md) at 2-3
severities, a seeded set of start-ups (gears 1-4, loads 500-2000 N*m, clutch ramps 0.5-1.5
mm/s, tone wheels 30-120 teeth, sensor noise as benchmarks/accuracy.py) is written as MCAP with
its bed file (the nominal clutch curve and efficiency), and estimated as `amtlog estimate`
does it: `pipeline.estimate_file` with method joint, then method paper.  Per departure and
severity it prints median and max |error| of inertia and load torque (joint and paper), the
coverage of the joint 95 % intervals, the flag rate, and the SILENT WRONG start-ups:

- flagged: the result has `model_mismatch` true, or its status is not ok;
- silent wrong: an estimate whose error exceeds 3 % in inertia or load torque, with that
  quantity's 95 % interval missing the truth, and not flagged.

Clean rows give the false-alarm rate (target <= 1 %) and the coverage (target 93-97 % for
both).  The clock-offset and glitch rows reuse the clean simulations
(`simulate.with_sensor_departures`: their physics is the clean bed's), so the clean set is
both the baseline and the paired control.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
from accuracy import draw
from results import target

from amtlog import units
from amtlog.config import load_bed
from amtlog.estimate import StartupEstimate
from amtlog.pipeline import estimate_file
from amtlog.simulate import (
    Departures,
    SimConfig,
    Simulation,
    bed_toml,
    simulate,
    with_sensor_departures,
    write_mcap,
)

LIMIT_PCT = 3.0  # the issue's "wrong" and the extended models' target


@dataclass(frozen=True)
class Case:
    """One departure at one severity; ``sensor`` cases reuse the clean simulations."""

    name: str
    severity: str
    departures: dict[str, Any]
    sensor: bool = False
    # sensor departures on top of a physics departure's simulations (a combination)
    then: dict[str, Any] | None = None


CASES = [
    Case("compliance", "2 Hz", {"compliance_hz": 2.0}),
    Case("compliance", "4 Hz", {"compliance_hz": 4.0}),
    Case("compliance", "8 Hz", {"compliance_hz": 8.0}),
    Case("viscous", "c*w_lock 5 %", {"viscous_frac": 0.05}),
    Case("viscous", "c*w_lock 15 %", {"viscous_frac": 0.15}),
    Case("viscous", "c*w_lock 30 %", {"viscous_frac": 0.30}),
    Case("stribeck", "static +5 %", {"stribeck_frac": 0.05}),
    Case("stribeck", "static +15 %", {"stribeck_frac": 0.15}),
    Case("stribeck", "static +30 %", {"stribeck_frac": 0.30}),
    # a fast fade, most of it at speeds the tone wheels read poorly (an outside trial's case)
    Case("stribeck", "+10 %, 1 rad/s", {"stribeck_frac": 0.10, "stribeck_speed_rad_s": 1.0}),
    Case(
        "stribeck+clock",
        "+15 %, +20 ms",
        {"stribeck_frac": 0.15},
        then={"clock_offset_s": 0.020},
    ),
    Case(
        "stribeck+clock",
        "+20 % 1 rad/s, -30 ms",
        {"stribeck_frac": 0.20, "stribeck_speed_rad_s": 1.0},
        then={"clock_offset_s": -0.030},
    ),
    Case("clock_offset", "+20 ms", {"clock_offset_s": 0.020}, sensor=True),
    Case("clock_offset", "+50 ms", {"clock_offset_s": 0.050}, sensor=True),
    Case("clock_offset", "-30 ms", {"clock_offset_s": -0.030}, sensor=True),
    Case("clutch_scale", "x1.03", {"clutch_scale": 1.03}),
    Case("clutch_scale", "x1.10", {"clutch_scale": 1.10}),
    Case("kiss_offset", "+0.05 mm", {"kiss_offset_mm": 0.05}),
    Case("kiss_offset", "+0.30 mm", {"kiss_offset_mm": 0.30}),
    Case("efficiency", "k 0.05", {"efficiency_slope": 0.05}),
    Case("efficiency", "k 0.15", {"efficiency_slope": 0.15}),
    Case("rounding", "speeds 0.125 rpm", {"speed_quantum_rpm": 0.125}, sensor=True),
    Case("rounding", "speeds 1 rpm", {"speed_quantum_rpm": 1.0}, sensor=True),
    Case("speed_filter", "tau 10 ms", {"speed_filter_s": 0.010}, sensor=True),
    Case("speed_filter", "tau 20 ms", {"speed_filter_s": 0.020}, sensor=True),
    Case(
        "glitch",
        "65535 output",
        {"glitches": 1, "glitch_kind": "65535", "glitch_channel": units.OUTPUT_SPEED},
        sensor=True,
    ),
    Case(
        "glitch",
        "zero output",
        {"glitches": 1, "glitch_kind": "zero", "glitch_channel": units.OUTPUT_SPEED},
        sensor=True,
    ),
    Case(
        "glitch",
        "spike input",
        {"glitches": 1, "glitch_kind": "spike", "glitch_channel": units.INPUT_SPEED},
        sensor=True,
    ),
]
# the departures that show in a start-up's own data: the silent-wrong target applies to these
# (the clutch-curve and efficiency ones are the cross-gear check's to catch, issue 11)
OWN_DATA = {
    "clean",
    "compliance",
    "viscous",
    "stribeck",
    "stribeck+clock",
    "clock_offset",
    "rounding",
    "speed_filter",
    "glitch",
}


def truth_of(case: str, st: dict[str, Any]) -> tuple[float, float]:
    """(inertia kg*m^2, load torque N*m) the estimator should report for this start-up."""
    if case == "compliance":
        # the total equivalent inertia, both masses of the two-mass drive line
        return st["inertia_gear_side_kgm2"] + st["inertia_load_side_kgm2"], st["load_torque_nm"]
    if case == "viscous":
        # T0: the load at breakaway (w = 0), not the load at lock-up
        return st["inertia_kgm2"], st["load_torque_nm"]
    if case in ("stribeck", "stribeck+clock"):
        # the running load T0, not the static (breakaway) value st["static_load_nm"]
        assert st["static_load_nm"] > st["load_torque_nm"]
        return st["inertia_kgm2"], st["load_torque_nm"]
    # clean, clock offset, clutch curve, efficiency, glitches: the bed's own inertia and load
    return st["inertia_kgm2"], st["load_torque_nm"]


def startup_rows(sim: Simulation, case: str, work: Path) -> list[dict[str, Any]]:
    """Estimate one simulated recording as `amtlog estimate` would, joint and paper."""
    rec = work / "run.mcap"
    bed_path = work / "bed.toml"
    write_mcap(sim, rec, compression="none")
    bed_path.write_text(bed_toml(sim.config))  # the nominal clutch curve and efficiency
    bed = load_bed(bed_path)
    truths = [t for t in sim.truth["startups"] if t["status"] == "ok"]
    joint = _match(truths, estimate_file(str(rec), bed, "joint", detail=False).startups)
    paper = _match(truths, estimate_file(str(rec), bed, "paper", detail=False).startups)
    rows = []
    for tr, e, p in zip(truths, joint, paper, strict=True):
        j_true, t_true = truth_of(case, tr)
        row: dict[str, Any] = {"found": e is not None}
        if e is not None:
            row["status"] = e.status
            row["has_verdict"] = hasattr(e, "model_mismatch")
            row["model_mismatch"] = bool(getattr(e, "model_mismatch", False))
            row["flagged"] = row["model_mismatch"] or e.status != "ok"
            if e.inertia_kgm2 is not None and e.load_torque_nm is not None:
                row["j_err_pct"] = 100 * (e.inertia_kgm2 / j_true - 1)
                row["t_err_pct"] = 100 * (e.load_torque_nm / t_true - 1)
                if e.inertia_ci95_kgm2 is not None:
                    lo, hi = e.inertia_ci95_kgm2
                    row["j_cover"] = bool(lo <= j_true <= hi)
                if e.load_torque_ci95_nm is not None:
                    lo, hi = e.load_torque_ci95_nm
                    row["t_cover"] = bool(lo <= t_true <= hi)
        else:
            row["flagged"] = True  # not found: the user sees a start-up missing
        if p is not None and p.inertia_kgm2 is not None and p.load_torque_nm is not None:
            row["paper_j_err_pct"] = 100 * (p.inertia_kgm2 / j_true - 1)
            row["paper_t_err_pct"] = 100 * (p.load_torque_nm / t_true - 1)
        rows.append(row)
    return rows


def _match(truths: list[dict[str, Any]], ests: Sequence[StartupEstimate]) -> list[Any]:
    """Each true start-up's estimate: the one whose gear engaged within 0.5 s of it (None if
    the segmentation found none)."""
    out: list[StartupEstimate | None] = []
    for tr in truths:
        near = [e for e in ests if abs(e.t_start_s - tr["t_gear_s"]) < 0.5]
        out.append(near[0] if near else None)
    return out


def _stats(vals: list[float]) -> tuple[float | None, float | None]:
    if not vals:
        return None, None
    a = np.abs(vals)
    return float(np.median(a)), float(np.max(a))


def summarise(case: Case | None, rows: list[dict[str, Any]]) -> dict[str, Any]:
    name = "clean" if case is None else case.name
    est = [r for r in rows if "j_err_pct" in r]
    out: dict[str, Any] = {
        "departure": name,
        "severity": "-" if case is None else case.severity,
        "departures": {} if case is None else case.departures,
        "startups": len(rows),
        "estimated": len(est),
        "own_data": name in OWN_DATA,
    }
    for q in ("j", "t"):
        out[f"{q}_median_pct"], out[f"{q}_max_pct"] = _stats([r[f"{q}_err_pct"] for r in est])
        pv = [r[f"paper_{q}_err_pct"] for r in rows if f"paper_{q}_err_pct" in r]
        out[f"paper_{q}_median_pct"], out[f"paper_{q}_max_pct"] = _stats(pv)
        cov = [r[f"{q}_cover"] for r in est if f"{q}_cover" in r]
        out[f"{q}_coverage_pct"] = 100 * float(np.mean(cov)) if cov else None
    out["flag_rate_pct"] = 100 * float(np.mean([r["flagged"] for r in rows])) if rows else None
    out["model_mismatch_rate_pct"] = (
        100 * float(np.mean([r.get("model_mismatch", False) for r in rows])) if rows else None
    )
    silent = 0
    for r in est:
        bad = any(
            abs(r[f"{q}_err_pct"]) > LIMIT_PCT and r.get(f"{q}_cover") is False for q in ("j", "t")
        )
        silent += bool(bad and not r["flagged"])
    out["silent_wrong"] = silent
    # an estimator without the verdict reads as never flagging: say so rather than hide it
    out["verdict_present"] = any(r.get("has_verdict", False) for r in rows)
    within = [abs(r["j_err_pct"]) <= LIMIT_PCT and abs(r["t_err_pct"]) <= LIMIT_PCT for r in est]
    out["within_3pct_pct"] = 100 * float(np.mean(within)) if within else None
    return out


def _f(v: float | None, w: int = 6, p: int = 1) -> str:
    return f"{'-':>{w}}" if v is None else f"{v:{w}.{p}f}"


def print_table(rows: list[dict[str, Any]]) -> None:
    head = (
        f"{'departure':14} {'severity':21} {'n':>4} {'J med%':>6} {'J max%':>6} {'T med%':>6} "
        f"{'T max%':>6} {'Jcov%':>6} {'Tcov%':>6} {'flag%':>6} {'SILENT':>6} "
        f"{'pJ med':>6} {'pT med':>6} {'<=3%':>6}"
    )
    print(head)
    print("-" * len(head))
    for s in rows:
        tag = "" if s["own_data"] else "  (cross-gear check's)"
        print(
            f"{s['departure']:14} {s['severity']:21} {s['startups']:4d} "
            f"{_f(s['j_median_pct'], p=2)} {_f(s['j_max_pct'])} {_f(s['t_median_pct'], p=2)} "
            f"{_f(s['t_max_pct'])} {_f(s['j_coverage_pct'])} {_f(s['t_coverage_pct'])} "
            f"{_f(s['flag_rate_pct'])} {s['silent_wrong']:6d} "
            f"{_f(s['paper_j_median_pct'])} {_f(s['paper_t_median_pct'])} "
            f"{_f(s['within_3pct_pct'], p=0)}{tag}"
        )


def verdicts(rows: list[dict[str, Any]]) -> list[str]:
    """The issue's targets, each with its measured number."""
    return [f"{name} {got}: {word}" for name, got, _ok, word in verdict_rows(rows)]


def verdict_rows(rows: list[dict[str, Any]]) -> list[tuple[str, str, bool, str]]:
    """(target, measured, met, verdict word) of each of the issue's targets."""
    out = []
    clean = rows[0]
    fa = clean["flag_rate_pct"]
    out.append(("clean false alarms", f"{fa:.1f} % (target <= 1 %)", fa <= 1, ""))
    for q, label in (("j", "inertia"), ("t", "load torque")):
        c = clean[f"{q}_coverage_pct"]
        ok = c is not None and 93 <= c <= 97
        out.append((f"clean {label} coverage", f"{_f(c, 0)} % (target 93-97 %)", ok, ""))
    silent = sum(s["silent_wrong"] for s in rows if s["own_data"])
    out.append(
        (
            "silent wrong start-ups under departures in the start-up's own data:",
            f"{silent} (target 0)",
            silent == 0,
            "",
        )
    )
    for s in rows:
        if s["departure"] in ("viscous", "clock_offset"):
            mx = max(s["j_max_pct"] or np.inf, s["t_max_pct"] or np.inf)
            ok = mx <= LIMIT_PCT
            out.append(
                (
                    f"{s['departure']} {s['severity']}: max |error|",
                    f"{mx:.1f} % ({_f(s['within_3pct_pct'], 0).strip()} % of start-ups within 3 %)",
                    ok,
                    "within 3 %" if ok else "NOT within 3 %",
                )
            )
    return [(n, g, ok, w or ("met" if ok else "NOT met")) for n, g, ok, w in out]


def _commit() -> str:
    try:
        return subprocess.run(
            ["git", "-C", str(Path(__file__).resolve().parent), "rev-parse", "--short", "HEAD"],
            capture_output=True,
            text=True,
            check=True,
        ).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def recordings(n_startups: int, seed: int, per_recording: int) -> list[SimConfig]:
    rng = np.random.default_rng(seed)
    n = -(-n_startups // per_recording)
    return [draw(rng, seed * 10_000 + k, per_recording) for k in range(n)]


def main() -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--clean", type=int, default=320, help="clean start-ups (also reused)")
    ap.add_argument("--per-case", type=int, default=48, help="start-ups per physics departure")
    ap.add_argument("--sensor-case", type=int, default=160, help="start-ups per sensor departure")
    ap.add_argument("--per-recording", type=int, default=4, help="start-ups per recording")
    ap.add_argument("--seed", type=int, default=11)
    ap.add_argument("--only", help="comma-separated departure names (default: all)")
    ap.add_argument("--json", help="also write the summary here")
    a = ap.parse_args()
    t0 = time.perf_counter()
    only = set(a.only.split(",")) if a.only else None
    cases = [c for c in CASES if only is None or c.name in only]
    summary_rows: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory(prefix="amtlog-mismatch-") as tmp:
        work = Path(tmp)
        clean_cfgs = recordings(a.clean, a.seed, a.per_recording)
        clean_sims = []
        rows: list[dict[str, Any]] = []
        for k, cfg in enumerate(clean_cfgs):
            sim = simulate(cfg)
            clean_sims.append(sim)
            rows.extend(startup_rows(sim, "clean", work))
            print(f"\rclean {k + 1}/{len(clean_cfgs)}", end="", file=sys.stderr)
        summary_rows.append(summarise(None, rows))
        t_clean = time.perf_counter() - t0
        # physics departures: their own seeds, apart from the clean set's
        phys_cfgs = recordings(a.per_case, a.seed + 1, a.per_recording)
        n_sensor = -(-a.sensor_case // a.per_recording)
        for c in cases:
            rows = []
            if c.sensor:
                for sim in clean_sims[:n_sensor]:
                    rows.extend(
                        startup_rows(with_sensor_departures(sim, **c.departures), c.name, work)
                    )
            else:
                for cfg in phys_cfgs:
                    dep_cfg = replace(cfg, departures=Departures(**c.departures))
                    sim = simulate(dep_cfg)
                    if c.then:
                        sim = with_sensor_departures(sim, **c.then)
                    rows.extend(startup_rows(sim, c.name, work))
            summary_rows.append(summarise(c, rows))
            print(f"\r{c.name} {c.severity:16}", end="", file=sys.stderr)
    print(file=sys.stderr)
    elapsed = time.perf_counter() - t0
    commit = _commit()
    print(
        f"\nEstimator on departures from its model (commit {commit}, seed {a.seed}; "
        f"{elapsed:.0f} s, clean set {t_clean:.0f} s)"
    )
    print(
        "|error| % of inertia (J) and load torque (T) against the truth of docs/simulate.md; "
        "cov: joint 95 % intervals holding the truth;\nflag: model_mismatch or status not ok; "
        "SILENT: > 3 % off, interval missing the truth, not flagged; pJ/pT: method paper; "
        "<=3%: share of start-ups within 3 % in both"
    )
    if not any(s["verdict_present"] for s in summary_rows):
        print(
            "NOTE: no result has a model_mismatch field (read as false): "
            "flagged here means status not ok only"
        )
    print_table(summary_rows)
    print()
    for line in verdicts(summary_rows):
        print(line)
    for name, got, ok, _word in verdict_rows(summary_rows):
        target(name.rstrip(":"), got, ok, issue=11, note=f"seed {a.seed}")
    if a.json:
        doc = {
            "commit": commit,
            "seed": a.seed,
            "elapsed_s": elapsed,
            "limit_pct": LIMIT_PCT,
            "rows": summary_rows,
            "verdicts": verdicts(summary_rows),
        }
        Path(a.json).write_text(json.dumps(doc, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
