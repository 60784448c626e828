"""Accuracy of fit-clutch on a worn clutch, and what it buys the start-up estimates.

Run: .venv/bin/python benchmarks/clutch_accuracy.py [--runs N] [--seed S] [--wear 0.3 0.6]

Per seed: a recording of the simulated bed with a worn clutch, one neutral kiss-point test and
two start-ups (gears 1-4, loads 500-2000 N*m, ramps 0.5-1.5 mm/s) with the clutch_torque
channel.  The wear offset is found (a) from the kiss-point test, with the bed's input inertia,
(b) from the clutch_torque channel alone (kiss point fitted); the start-ups are then estimated
(joint estimator) with the true clutch (the baseline: the estimator's own error), the
new-clutch bed, the kiss-test clutch and the clutch_torque clutch.
Prints |error| median / 95th percentile / max: wear offset in mm, inertia and load torque in %.

First, the calibration-points fit of the issue (8 points over 50-400 N*m on the paper's curve,
1 N*m noise): RMS error against the true curve, kiss point given and fitted, over
--points-seeds seeds, and the coverage of the fitted kiss point's 95% interval.
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

from amtlog import clutch
from amtlog.config import Bed, ClutchCurve
from amtlog.estimate import estimate_recording
from amtlog.segment import find_startups
from amtlog.simulate import J_IN_KGM2, SimConfig, StartupSpec, simulate, to_recording


def draw(rng: np.random.Generator, wear_mm: float, seed: int) -> SimConfig:
    starts = tuple(
        StartupSpec(
            gear=int(rng.integers(1, 5)),
            load_nm=float(rng.uniform(500, 2000)),
            ramp_mm_s=float(rng.uniform(0.5, 1.5)),
        )
        for _ in range(2)
    )
    return SimConfig(
        startups=starts,
        clutch=ClutchCurve(wear_offset_mm=wear_mm),
        kiss_tests=1,
        clutch_torque=True,
        seed=seed,
    )


def one(cfg: SimConfig, bed: Bed) -> dict[str, list[float]]:
    sim = simulate(cfg)
    rec = to_recording(sim)
    true_wear = cfg.clutch.wear_offset_mm
    res = clutch.fit_recordings([rec], bed)
    starts = find_startups(rec, bed)
    torque_fit, *_ = clutch.fit_clutch_torque(rec, starts, "slipping", bed.clutch, None)
    torque_curve = torque_fit.curve(torque_fit.kiss_point_mm - bed.clutch.kiss_point_mm)
    out: dict[str, list[float]] = {
        "wear kiss-test": [res.wear_offset_mm - true_wear],
        "wear clutch-torque": [torque_curve.wear_offset_mm - true_wear],
    }
    truth = sim.truth["startups"]
    for name, b in (
        ("true clutch (baseline)", bed.with_clutch(cfg.clutch)),
        ("new-clutch bed", bed),
        ("kiss-test clutch", bed.with_clutch(res.curve)),
        ("clutch-torque clutch", bed.with_clutch(torque_curve)),
    ):
        est = estimate_recording(rec, b)
        for e, tr in zip(est.startups, truth, strict=True):
            j = np.nan if e.inertia_kgm2 is None else e.inertia_kgm2 / tr["inertia_kgm2"] - 1
            t = np.nan if e.load_torque_nm is None else e.load_torque_nm / tr["load_torque_nm"] - 1
            out.setdefault(f"inertia {name}", []).append(100 * j)
            out.setdefault(f"load {name}", []).append(100 * t)
    return out


def stats(v: list[float]) -> str:
    a = np.abs(np.asarray(v, dtype=float))
    bad = int(np.count_nonzero(~np.isfinite(a)))
    a = a[np.isfinite(a)]
    tail = f"  ({bad} failed)" if bad else ""
    return f"{np.median(a):8.3f} {np.percentile(a, 95):8.3f} {a.max():8.3f}{tail}"


def calibration_points(seeds: int) -> None:
    curve = ClutchCurve()
    x = np.array([curve.position_mm(t) for t in np.linspace(50.0, 400.0, 8)])
    g = np.linspace(x.min(), x.max(), 400)
    print(f"calibration points: {seeds} seeds, 8 points, 1 N*m noise")
    print(f"{'RMS error vs true curve (N*m)':40s} {'mean':>8s} {'p95':>8s} {'max':>8s}")
    for fixed in (True, False):
        errs, covered = [], 0
        for seed in range(seeds):
            y = curve.torque_nm(x) + np.random.default_rng(seed).normal(0.0, 1.0, x.size)
            f = clutch.fit_points(x, y, kiss_point_mm=10.0 if fixed else None)
            errs.append(float(np.sqrt(np.mean((f.torque_nm(g) - curve.torque_nm(g)) ** 2))))
            ci = f.kiss_point_ci95_mm
            covered += ci is not None and ci[0] <= 10.0 <= ci[1]
        e = np.array(errs)
        tail = "" if fixed else f"   kiss 95% interval covers: {covered / seeds:.1%}"
        name = "kiss point given" if fixed else "kiss point fitted"
        print(f"{name:40s} {e.mean():8.3f} {np.percentile(e, 95):8.3f} {e.max():8.3f}{tail}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=20, help="seeds per wear offset")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--wear", type=float, nargs="+", default=[0.3, 0.6], help="wear offsets, mm")
    ap.add_argument("--points-seeds", type=int, default=200, help="0 skips the points fit")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    if args.points_seeds:
        calibration_points(args.points_seeds)
    bed = Bed(input_inertia_kgm2=J_IN_KGM2)
    for wear in args.wear:
        rng = np.random.default_rng(args.seed)
        acc: dict[str, list[float]] = {}
        for k in range(args.runs):
            for key, v in one(draw(rng, wear, args.seed + k), bed).items():
                acc.setdefault(key, []).extend(v)
        n_st = len(acc["inertia new-clutch bed"])
        print(f"\nwear offset {wear} mm: {args.runs} recordings, {n_st} start-ups")
        print(f"{'|error|':40s} {'median':>8s} {'p95':>8s} {'max':>8s}")
        for key, v in acc.items():
            unit = "mm" if key.startswith("wear") else "%"
            print(f"{key + ' (' + unit + ')':40s} {stats(v)}")
    print(f"\n{time.perf_counter() - t0:.0f} s", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
