"""Estimators against simulated recordings with known truth."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from amtlog.config import Bed
from amtlog.estimate import estimate_recording
from amtlog.recording import Recording, Stream
from amtlog.results import STATUS_ABORTED, STATUS_NO_BREAKAWAY, STATUS_UNKNOWN_GEAR
from amtlog.segment import find_startups
from amtlog.simulate import SimConfig, Simulation, StartupSpec, simulate, to_recording


def test_joint_within_target_and_covers(two_gear_sim: Simulation, default_bed: Bed) -> None:
    est = estimate_recording(to_recording(two_gear_sim), default_bed)
    truth = two_gear_sim.truth["startups"]
    assert len(est.startups) == 2
    for e, tr in zip(est.startups, truth, strict=True):
        assert e.status == "ok"
        assert e.inertia_kgm2 is not None and e.load_torque_nm is not None
        assert abs(e.inertia_kgm2 / tr["inertia_kgm2"] - 1) < 0.02
        assert abs(e.load_torque_nm / tr["load_torque_nm"] - 1) < 0.02
        assert e.inertia_ci95_kgm2 is not None and e.load_torque_ci95_nm is not None
        lo, hi = e.inertia_ci95_kgm2
        assert lo < e.inertia_kgm2 < hi
        # the true breakaway is found to within 50 ms and 0.05 mm
        assert abs(e.t_breakaway_s - tr["t_breakaway_s"]) < 0.05
        assert abs(e.clutch_position_breakaway_mm - tr["x_breakaway_mm"]) < 0.05
        # the paper's event comes late: after the true breakaway
        assert e.t_half_engagement_s > tr["t_breakaway_s"]


def test_paper_recipe_biased_where_joint_is_not(two_gear_sim: Simulation, default_bed: Bed) -> None:
    joint = estimate_recording(to_recording(two_gear_sim), default_bed)
    paper = estimate_recording(to_recording(two_gear_sim), default_bed, method="paper")
    for j, p, tr in zip(
        joint.startups, paper.startups, two_gear_sim.truth["startups"], strict=True
    ):
        assert p.status == "ok" and p.inertia_kgm2 is not None and p.load_torque_nm is not None
        # eq. (2) at the late first output-speed signal overestimates the load
        assert p.load_torque_nm > tr["load_torque_nm"] * 1.1
        assert abs(j.load_torque_nm - tr["load_torque_nm"]) < abs(
            p.load_torque_nm - tr["load_torque_nm"]
        )
        assert abs(j.inertia_kgm2 - tr["inertia_kgm2"]) < abs(p.inertia_kgm2 - tr["inertia_kgm2"])
        assert p.observations == j.observations_paper


def _shifted(rec: Recording, dt: float) -> Recording:
    from amtlog.align import align

    streams = {k: Stream(s.t + dt, s.v) for k, s in rec.streams.items()}
    return replace(rec, streams=streams, frame=align(streams, rec.dt_s))


def test_time_shift_changes_no_estimate(two_gear_sim: Simulation, default_bed: Bed) -> None:
    rec = to_recording(two_gear_sim)
    a = estimate_recording(rec, default_bed)
    # a whole number of grid steps keeps the paper's grid identical too
    b = estimate_recording(_shifted(rec, 0.5), default_bed)
    for x, y in zip(a.startups, b.startups, strict=True):
        assert x.inertia_kgm2 == pytest.approx(y.inertia_kgm2, rel=1e-6)
        assert x.load_torque_nm == pytest.approx(y.load_torque_nm, rel=1e-6)
        assert x.inertia_paper_rls_kgm2 == pytest.approx(y.inertia_paper_rls_kgm2, rel=1e-6)
        assert y.t_half_engagement_s == pytest.approx(x.t_half_engagement_s + 0.5)  # type: ignore[operator]


def test_recursive_history_ends_at_batch(two_gear_sim: Simulation, default_bed: Bed) -> None:
    est = estimate_recording(to_recording(two_gear_sim), default_bed)
    for e in est.startups:
        assert e.history is not None
        h = e.history.filter(e.history["method"] == "joint")
        assert h.height == e.observations
        assert h["inertia_rls_kgm2"][-1] == pytest.approx(e.inertia_kgm2, rel=1e-6)
        assert h["load_torque_rls_nm"][-1] == pytest.approx(e.load_torque_nm, rel=1e-6)
        # the interval narrows as observations accumulate
        w = (h["inertia_hi_kgm2"] - h["inertia_lo_kgm2"]).to_numpy()
        assert w[-1] < np.nanmax(w[:20])
        p = e.history.filter(e.history["method"] == "paper")
        assert p["inertia_rls_kgm2"][-1] == pytest.approx(e.inertia_paper_rls_kgm2, rel=1e-9)


def test_unknown_gear_is_reported_others_estimated(two_gear_sim: Simulation) -> None:
    bed = Bed(ratios={1: 14.28}, efficiency={1: 0.9})
    est = estimate_recording(to_recording(two_gear_sim), bed)
    assert est.startups[0].status == "ok"
    assert est.startups[1].status == STATUS_UNKNOWN_GEAR
    assert any("gear 3" in w for w in est.startups[1].warnings)


def test_no_startup_found_is_an_empty_list() -> None:
    # a kiss-point test only: gear never engaged
    sim = simulate(SimConfig(startups=(), kiss_tests=1, seed=2))
    est = estimate_recording(to_recording(sim), Bed())
    assert est.startups == ()
    assert any("no start-up found" in w for w in est.warnings)


def test_aborted_and_no_breakaway_statuses() -> None:
    cfg = SimConfig(
        startups=(
            StartupSpec(1, 1285.2, 1.0, abort_after_s=1.2),  # opens before breakaway
            StartupSpec(1, 1285.2, 1.0, abort_after_s=2.9),  # opens while slipping
            StartupSpec(3, 1000.0, 1.0),
        ),
        seed=9,
    )
    sim = simulate(cfg)
    starts = find_startups(to_recording(sim), Bed())
    assert [s.status for s in starts] == [STATUS_NO_BREAKAWAY, STATUS_ABORTED, "ok"]
    est = estimate_recording(to_recording(sim), Bed())
    assert est.startups[2].status == "ok"
    assert est.startups[0].inertia_kgm2 is None  # nothing invented


def test_static_friction_above_running_load_falls_back() -> None:
    # a breakaway torque 30 % above the running load breaks the breakaway constraint: the
    # likelihood-ratio test notices, the start-up is flagged as a model mismatch naming static
    # or Stribeck friction, and the fit from the slip alone is still within 2 %
    sim = simulate(SimConfig(startups=(StartupSpec(1, 1285.2, breakaway_nm=1285.2 * 1.3),), seed=2))
    (e,) = estimate_recording(to_recording(sim), Bed()).startups
    tr = sim.truth["startups"][0]
    assert e.model_mismatch is True
    assert any(
        w.startswith("model mismatch:") and "static or Stribeck friction" in w for w in e.warnings
    )
    assert e.breakaway_constrained is False
    assert abs(e.inertia_kgm2 / tr["inertia_kgm2"] - 1) < 0.02
    assert abs(e.load_torque_nm / tr["load_torque_nm"] - 1) < 0.02
