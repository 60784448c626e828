"""Monte Carlo accuracy of the paper's estimator and amtlog's, on simulated recordings.

Run: python benchmarks/accuracy.py [--runs N] [--seed S] [--json FILE]

Draws gears 1-4, loads 500-2000 N*m, clutch ramps 0.5-1.5 mm/s, tone wheels 30-120 teeth and
sensor noise; prints, per method, median and 95th-percentile |error| of inertia and load torque
and the coverage of amtlog's 95% intervals (inertia and load torque, each against the 93-97 %
target of issue 11).  Then the paper's own scenario (1st gear, 18
observations; 3rd gear, 41) beside the paper's 4.80% and 1.85%.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import replace
from typing import Any

import numpy as np
from results import target

from amtlog.config import Bed, ClutchCurve
from amtlog.estimate import estimate_recording, paper_estimate
from amtlog.segment import find_startups
from amtlog.simulate import SimConfig, StartupSpec, simulate, to_recording


def draw(rng: np.random.Generator, seed: int, n: int = 2) -> SimConfig:
    """A recording of ``n`` start-ups with drawn gears, loads, ramps, tone wheels and noise."""
    starts = tuple(
        StartupSpec(
            gear=int(rng.integers(1, 5)),
            load_nm=float(rng.uniform(500, 2000)),
            ramp_mm_s=float(rng.uniform(0.5, 1.5)),
        )
        for _ in range(n)
    )
    teeth = int(rng.integers(30, 121))
    return SimConfig(
        startups=starts,
        output_teeth=teeth,
        input_teeth=int(rng.integers(30, 121)),
        position_noise_mm=float(rng.uniform(0.002, 0.01)),
        motor_speed_noise_rpm=float(rng.uniform(0.2, 1.0)),
        seed=seed,
    )


def run_one(cfg: SimConfig, bed_clutch: ClutchCurve | None = None) -> list[dict[str, Any]]:
    sim = simulate(cfg)
    rec = to_recording(sim)
    bed = Bed(
        output_teeth=cfg.output_teeth, input_teeth=cfg.input_teeth, clutch=bed_clutch or cfg.clutch
    )
    rows: list[dict[str, Any]] = []
    # the paper's RLS fed the true load torque: what is left is the regressor-noise bias
    for st, tr in zip(find_startups(rec, bed), sim.truth["startups"], strict=False):
        if st.status != "ok" or st.gear not in bed.ratios:
            continue
        eta, ratio = bed.efficiency[st.gear], bed.ratios[st.gear]
        p = paper_estimate(rec, st, bed.clutch, eta, ratio, tr["load_torque_nm"])
        if p.inertia_kgm2 is not None:
            rows.append(
                {
                    "method": "paper_rls_true_load",
                    "status": "ok",
                    "gear": st.gear,
                    "observations": p.observations,
                    "inertia_err": p.inertia_kgm2 / tr["inertia_kgm2"] - 1,
                    "load_err": 0.0,
                }
            )
    for method in ("joint", "paper"):
        est = estimate_recording(rec, bed, method)
        for e, tr in zip(est.startups, sim.truth["startups"], strict=False):
            if e.status != "ok" or e.inertia_kgm2 is None or e.load_torque_nm is None:
                rows.append({"method": method, "status": e.status})
                continue
            row = {
                "method": method,
                "status": e.status,
                "gear": e.gear,
                "teeth": cfg.output_teeth,
                "observations": e.observations,
                "inertia_err": e.inertia_kgm2 / tr["inertia_kgm2"] - 1,
                "load_err": e.load_torque_nm / tr["load_torque_nm"] - 1,
            }
            if e.inertia_ci95_kgm2 is not None and e.load_torque_ci95_nm is not None:
                lo, hi = e.inertia_ci95_kgm2
                row["inertia_cover"] = lo <= tr["inertia_kgm2"] <= hi
                lo, hi = e.load_torque_ci95_nm
                row["load_cover"] = lo <= tr["load_torque_nm"] <= hi
            rows.append(row)
    return rows


def summarise(rows: list[dict[str, Any]]) -> dict[str, dict[str, float]]:
    out = {}
    for method in ("paper", "paper_rls_true_load", "joint"):
        ok = [r for r in rows if r["method"] == method and r["status"] == "ok"]
        if not ok:
            continue
        bad = sum(1 for r in rows if r["method"] == method and r["status"] != "ok")
        ji = np.abs([r["inertia_err"] for r in ok]) * 100
        lt = np.abs([r["load_err"] for r in ok]) * 100
        d = {
            "startups": len(ok),
            "not_ok": bad,
            "inertia_median_pct": float(np.median(ji)),
            "inertia_p95_pct": float(np.percentile(ji, 95)),
            "inertia_max_pct": float(np.max(ji)),
            "load_median_pct": float(np.median(lt)),
            "load_p95_pct": float(np.percentile(lt, 95)),
            "load_max_pct": float(np.max(lt)),
        }
        if method == "joint":
            d["inertia_coverage_pct"] = 100 * float(np.mean([r["inertia_cover"] for r in ok]))
            d["load_coverage_pct"] = 100 * float(np.mean([r["load_cover"] for r in ok]))
        out[method] = d
    return out


def print_table(title: str, s: dict[str, dict[str, float]]) -> None:
    print(f"\n{title}")
    cols = ["J med %", "J p95 %", "J max %", "T med %", "T p95 %", "T max %", "J cov %", "T cov %"]
    print(f"{'method':20} {'n':>4} " + " ".join(f"{c:>8}" for c in cols))
    for m, d in s.items():
        cov_j = f"{d['inertia_coverage_pct']:8.1f}" if "inertia_coverage_pct" in d else f"{'-':>8}"
        cov_t = f"{d['load_coverage_pct']:8.1f}" if "load_coverage_pct" in d else f"{'-':>8}"
        print(
            f"{m:20} {d['startups']:4d} {d['inertia_median_pct']:8.2f} {d['inertia_p95_pct']:8.2f} "
            f"{d['inertia_max_pct']:8.2f} {d['load_median_pct']:8.2f} {d['load_p95_pct']:8.2f} "
            f"{d['load_max_pct']:8.2f} {cov_j} {cov_t}"
        )


def paper_scenario() -> list[dict[str, Any]]:
    """1st gear at the paper's 1285.2 N*m, 3rd gear at the same load, tone wheels giving about
    the paper's 18 and 41 output-speed observations."""
    rows = []
    for gear, teeth in ((1, 16), (3, 12)):
        cfg = SimConfig(
            startups=(StartupSpec(gear=gear, load_nm=1285.2, ramp_mm_s=1.0),), output_teeth=teeth
        )
        for seed in range(10):
            for r in run_one(replace(cfg, seed=seed)):
                r["scenario_gear"] = gear
                rows.append(r)
    return rows


def main() -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--runs", type=int, default=60, help="simulated recordings (2 start-ups each)")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--json", help="also write the summary here")
    a = ap.parse_args()
    rng = np.random.default_rng(a.seed)
    t0 = time.perf_counter()
    rows: list[dict[str, Any]] = []
    for k in range(a.runs):
        rows.extend(run_one(draw(rng, a.seed * 1000 + k)))
        print(f"\r{k + 1}/{a.runs} recordings", end="", file=sys.stderr)
    print(file=sys.stderr)
    s = summarise(rows)
    print_table(
        f"Monte Carlo, clutch curve known ({a.runs} recordings, {time.perf_counter() - t0:.0f} s)",
        s,
    )
    j = s.get("joint")
    if j is not None:
        # the clean-data coverage of both intervals, against issue 11's 93-97 % target
        for key, label in (
            ("inertia_coverage_pct", "inertia"),
            ("load_coverage_pct", "load torque"),
        ):
            c = j[key]
            verdict = "within" if 93.0 <= c <= 97.0 else "OUTSIDE"
            print(f"joint 95 % interval coverage, {label}: {c:.1f} % ({verdict} 93-97 %)")
            target(f"joint 95 % interval coverage, {label}, 93-97 %", f"{c:.1f} %",
                   93.0 <= c <= 97.0, issue=11, note=f"{a.runs} recordings")  # fmt: skip
    pr = paper_scenario()
    summary: dict[str, Any] = {"monte_carlo": s}
    for gear, paper_err in ((1, 4.80), (3, 1.85)):
        sub = [r for r in pr if r.get("scenario_gear") == gear]
        ss = summarise(sub)
        nobs = int(
            np.median(
                [r["observations"] for r in sub if r["method"] == "paper" and r["status"] == "ok"]
            )
        )
        print_table(
            f"Paper's scenario, gear {gear} (paper's error {paper_err:.2f}%, ~{nobs} observations)",
            ss,
        )
        summary[f"paper_scenario_gear{gear}"] = ss
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(summary, fh, indent=2)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
