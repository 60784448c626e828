"""fit-clutch from recordings: kiss test with the bed's input inertia, clutch_torque curve,
several recordings, and the issue's target: the worn clutch's start-ups within 4% in inertia
when estimated with the fitted clutch."""

from __future__ import annotations

import json
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path
from typing import cast

import pytest
from click.testing import CliRunner

from amtlog import clutch
from amtlog.cli import cli
from amtlog.config import Bed, ClutchCurve, load_clutch
from amtlog.errors import FitError
from amtlog.estimate import estimate_recording
from amtlog.recording import Recording
from amtlog.results import Limits
from amtlog.segment import find_startups
from amtlog.simulate import (
    SimConfig,
    Simulation,
    StartupSpec,
    bed_toml,
    simulate,
    to_recording,
    write_mcap,
)

WEAR_MM = 0.3
J_IN = 0.135


@pytest.fixture(scope="session")
def worn_sim() -> Simulation:
    """Worn clutch (0.3 mm), one kiss-point test, two start-ups, clutch_torque measured."""
    cfg = SimConfig(
        startups=(StartupSpec(1, 1285.2, 1.0), StartupSpec(3, 1000.0, 0.8)),
        clutch=ClutchCurve(wear_offset_mm=WEAR_MM),
        kiss_tests=1,
        clutch_torque=True,
        seed=3,
    )
    return simulate(cfg)


@pytest.fixture(scope="session")
def worn_rec(worn_sim: Simulation) -> Recording:
    return to_recording(worn_sim, path="worn")


@pytest.fixture(scope="session")
def bed() -> Bed:
    return Bed(input_inertia_kgm2=J_IN, limits=Limits(max_wear_offset_mm=1.0))


@pytest.fixture(scope="session")
def fitted(worn_rec: Recording, bed: Bed) -> clutch.RecordingsFit:
    return clutch.fit_recordings([worn_rec], bed)


def test_kiss_point_uses_the_beds_input_inertia(
    worn_rec: Recording, bed: Bed, fitted: clutch.RecordingsFit
) -> None:
    assert fitted.source == "kiss-test"
    assert abs(fitted.wear_offset_mm - WEAR_MM) < 0.03
    assert not any("inertia not given" in w for w in fitted.warnings)
    kt = fitted.recordings[0].kiss_tests
    assert kt is not None and kt.tests[0].inertia_kgm2 == pytest.approx(J_IN)
    # without it, the fit falls back to "where the shaft turns" and says so
    bare = clutch.find_kiss_tests(worn_rec, bed.clutch, bed.input_teeth)
    assert any("inertia not given" in w for w in bare.warnings)
    assert bare.wear_offset_mm > fitted.wear_offset_mm


def test_curve_from_slipping_samples_with_kiss_point_from_the_test(
    fitted: clutch.RecordingsFit,
) -> None:
    fit = fitted.fit
    assert fit is not None and not fit.kiss_point_fitted
    assert fit.points > 500
    true = ClutchCurve(wear_offset_mm=WEAR_MM)
    x = fitted.recordings[0].torque_position_mm
    err = fit.torque_nm(x) - true.torque_nm(x)
    assert float((err**2).mean()) ** 0.5 < 1.5  # N*m, over the slipping range
    assert fitted.curve.kiss_point_mm == pytest.approx(10.0)
    assert fitted.curve.engage_mm == pytest.approx(fitted.kiss_point_mm)


def test_curve_and_kiss_point_from_clutch_torque_alone(worn_rec: Recording, bed: Bed) -> None:
    starts = find_startups(worn_rec, bed)
    x, y, used = clutch.clutch_torque_points(worn_rec, starts)
    assert used == (0, 1) and x.size > 500
    fit = clutch.fit_points(x, y)
    assert abs(fit.kiss_point_mm - (10.0 + WEAR_MM)) < 0.05
    # only after the half-engagement event (the curve above the breakaway torque): far worse
    late = [replace(s, t_start_s=cast(float, s.t_half_engagement_s)) for s in starts]
    xl, yl, _ = clutch.clutch_torque_points(worn_rec, late)
    assert abs(clutch.fit_points(xl, yl).kiss_point_mm - (10.0 + WEAR_MM)) > 0.2


def test_half_engagement_points_too_few_for_a_curve_warns(worn_rec: Recording, bed: Bed) -> None:
    res = clutch.fit_recordings([worn_rec], bed, torque_points="half-engagement")
    assert res.fit is None and res.source == "kiss-test"
    assert any("clutch_torque fit" in w and "need at least" in w for w in res.warnings)


def test_worn_clutch_start_ups_within_4_percent_with_the_fitted_clutch(
    worn_sim: Simulation, worn_rec: Recording, bed: Bed, fitted: clutch.RecordingsFit
) -> None:
    truth = worn_sim.truth["startups"]
    new = estimate_recording(worn_rec, bed)
    worn = estimate_recording(worn_rec, bed.with_clutch(fitted.curve))
    for e_new, e, tr in zip(new.startups, worn.startups, truth, strict=True):
        assert e.inertia_kgm2 is not None and e.load_torque_nm is not None
        assert abs(e.inertia_kgm2 / tr["inertia_kgm2"] - 1) < 0.04
        assert abs(e.load_torque_nm / tr["load_torque_nm"] - 1) < 0.04
        assert e_new.inertia_kgm2 is not None
        assert abs(e_new.inertia_kgm2 / tr["inertia_kgm2"] - 1) > 0.04  # the new-clutch bed


def test_several_recordings_run_on_in_command_line_order(
    worn_rec: Recording, bed: Bed, two_gear_sim: Simulation
) -> None:
    plain = to_recording(two_gear_sim, path="plain")  # no kiss test, no clutch_torque
    res = clutch.fit_recordings([worn_rec, plain, worn_rec], bed)
    assert [r.startup_offset for r in res.recordings] == [0, 2, 4]
    assert res.recordings[2].t_offset_s == pytest.approx(worn_rec.duration_s + plain.duration_s)
    assert any("plain: skipped" in w for w in res.warnings)
    assert [w.startups for w in res.wear] == [0, 4]
    assert res.trend is not None and res.trend.points == 2
    assert abs(res.trend.offset_mm_per_startup or 0.0) < 0.01  # the same clutch twice
    with pytest.raises(FitError, match="no recording holds"):
        clutch.fit_recordings([plain], bed)


def test_recordings_are_taken_one_at_a_time(worn_rec: Recording, bed: Bed) -> None:
    """fit-clutch over many files holds one recording at a time (the CLI reads each file
    as fit_recordings asks for it)."""
    import gc
    import weakref

    alive: list[weakref.ref[Recording]] = []

    def reading() -> Iterator[Recording]:
        for path in ("a", "b", "c"):
            gc.collect()
            assert all(r() is None for r in alive), "an earlier recording is still held"
            rec = replace(worn_rec, path=path)  # a new object, as a file read anew is
            alive.append(weakref.ref(rec))
            yield rec
            del rec

    res = clutch.fit_recordings(reading(), bed)
    assert [r.path for r in res.recordings] == ["a", "b", "c"]
    assert [w.startups for w in res.wear] == [0, 2, 4]


def test_cli_recordings_json_out_and_plot(tmp_path: Path, worn_sim: Simulation) -> None:
    rec = tmp_path / "worn.mcap"
    write_mcap(worn_sim, rec)
    bed = tmp_path / "bed.toml"
    bed.write_text(bed_toml(worn_sim.config, extra="max_wear_offset_mm = 1.0\n"))
    out = tmp_path / "clutch.toml"
    res = CliRunner().invoke(
        cli, ["fit-clutch", str(rec), str(rec), "--bed", str(bed), "--json", "--out", str(out)]
    )
    assert res.exit_code == 0, (res.output, res.exception)
    doc = json.loads(res.output[res.output.index("{") :])
    for key in ("coefficients", "kiss_point_mm", "wear_offset_mm", "recordings", "wear", "trend"):
        assert key in doc
    assert abs(doc["wear_offset_mm"] - WEAR_MM) < 0.03
    assert [w["startups_before"] for w in doc["wear"]] == [0, 2]
    assert doc["trend"]["limit_mm"] == 1.0
    c = load_clutch(out)
    assert c.wear_offset_mm == pytest.approx(doc["wear_offset_mm"], abs=1e-5)
    assert out.with_suffix(".png").read_bytes()[:4] == b"\x89PNG"
    table = CliRunner().invoke(cli, ["fit-clutch", str(rec), "--bed", str(bed)])
    assert table.exit_code == 0 and "wear offset" in table.output
