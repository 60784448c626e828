"""Regenerate the bundled samples and their golden outputs (`make samples`).

Every file here is made by `amtlog simulate` logic with a fixed seed, so this script is the
record of how each was made; samples/README.md describes them.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from amtlog.config import PAPER_COEFFICIENTS, ClutchCurve
from amtlog.simulate import (
    SimConfig,
    bed_toml,
    simulate,
    startup_plan,
    write_csv,
    write_mcap,
    write_truth,
)

HERE = Path(__file__).resolve().parent


def calibration_points(path: Path, seed: int = 3) -> None:
    """8 half-engagement points of the new clutch, torque noise 1 N*m (the paper's section 4.1)."""
    rng = np.random.default_rng(seed)
    c = ClutchCurve()
    torques = np.linspace(50.0, 400.0, 8)
    x = np.array([c.position_mm(t) for t in torques])
    y = c.torque_nm(x) + rng.normal(0.0, 1.0, x.size)
    lines = ["clutch_position,clutch_torque"] + [
        f"{a:.4f},{b:.3f}" for a, b in zip(x, y, strict=True)
    ]
    path.write_text("\n".join(lines) + "\n")


def main() -> int:
    new = SimConfig(
        startups=startup_plan(3, [1, 3, 2], [1285.2, 1000.0, 1500.0], [1.0, 0.8, 1.2]), seed=11
    )
    (HERE / "bed.toml").write_text(bed_toml(new))
    sim = simulate(new)
    write_mcap(sim, HERE / "new_clutch.mcap")
    write_csv(sim, HERE / "new_clutch.csv")
    write_truth(sim, HERE / "new_clutch.truth.json")
    worn = SimConfig(
        startups=startup_plan(2, [1, 3], [1285.2, 1000.0], [1.0]),
        clutch=ClutchCurve(PAPER_COEFFICIENTS, 10.0, 0.3),
        kiss_tests=1,
        clutch_torque=True,
        seed=12,
    )
    sim = simulate(worn)
    write_mcap(sim, HERE / "worn_clutch.mcap", compression="lz4")
    write_truth(sim, HERE / "worn_clutch.truth.json")
    calibration_points(HERE / "calibration_points.csv")
    print("samples written", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
