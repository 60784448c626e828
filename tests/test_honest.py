"""Honest estimates when the drive line departs from the model (issue 11): the residual
diagnostics, the model-mismatch verdict, the extended load models and glitch rejection,
each against a simulated recording whose truth is known."""

from __future__ import annotations

from dataclasses import replace
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from amtlog import units
from amtlog.config import Bed, load_bed, parse_bed
from amtlog.errors import ConfigError
from amtlog.estimate import RecordingEstimate, StartupEstimate, estimate_recording
from amtlog.outliers import glitches, running_median
from amtlog.pipeline import estimate_file
from amtlog.simulate import (
    TOPIC_SPEEDS,
    Departures,
    SimConfig,
    Simulation,
    StartupSpec,
    bed_toml,
    simulate,
    to_recording,
    with_sensor_departures,
    write_mcap,
)

STARTS = (StartupSpec(1, 1285.2), StartupSpec(3, 1000.0, ramp_mm_s=0.8))


@cache
def _sim(**dep: Any) -> Simulation:
    return simulate(SimConfig(startups=STARTS, seed=5, departures=Departures(**dep)))


def _estimates(sim: Simulation, bed: Bed | None = None) -> list[tuple[StartupEstimate, Any]]:
    est = estimate_recording(to_recording(sim), bed or Bed(), detail=False)
    return list(zip(est.startups, sim.truth["startups"], strict=True))


def _err(e: StartupEstimate, tr: dict[str, Any]) -> tuple[float, float]:
    assert e.inertia_kgm2 is not None and e.load_torque_nm is not None
    return (
        abs(e.inertia_kgm2 / tr["inertia_kgm2"] - 1),
        abs(e.load_torque_nm / tr["load_torque_nm"] - 1),
    )


def test_clean_start_ups_are_not_flagged_and_carry_their_diagnostics() -> None:
    for e, tr in _estimates(_sim()):
        assert e.status == "ok"
        assert e.model_mismatch is False
        assert e.load_model == "constant" and e.clutch_lag_s is None
        assert not any(w.startswith("model mismatch") for w in e.warnings)
        j, t = _err(e, tr)
        assert j < 0.01 and t < 0.01
        assert e.residual_chi2_per_dof is not None and 0.7 < e.residual_chi2_per_dof < 1.3
        assert e.residual_ljung_box_p is not None and e.residual_ljung_box_p > 1e-3
        assert e.observations_effective is not None
        assert 0 < e.observations_effective <= e.observations


def test_a_clutch_clock_offset_is_estimated_and_corrected() -> None:
    # the clutch-position topic stamped 30 ms late: the constant fit was 2-23 % off
    sim = with_sensor_departures(_sim(), clock_offset_s=0.03)
    for e, tr in _estimates(sim):
        assert e.status == "ok"
        assert e.clutch_lag_s is not None and e.clutch_lag_ci95_s is not None
        assert abs(e.clutch_lag_s - 0.03) < 0.01
        assert e.clutch_lag_ci95_s[0] <= 0.03 <= e.clutch_lag_ci95_s[1]
        j, t = _err(e, tr)
        assert j < 0.03 and t < 0.03
        assert any("clock lags the speeds" in w for w in e.warnings)


def test_the_constant_model_forced_on_a_clock_offset_is_flagged() -> None:
    sim = with_sensor_departures(_sim(), clock_offset_s=0.03)
    for e, tr in _estimates(sim, Bed(load_model="constant")):
        j, t = _err(e, tr)
        inside = (
            e.inertia_ci95_kgm2 is not None
            and e.inertia_ci95_kgm2[0] <= tr["inertia_kgm2"] <= e.inertia_ci95_kgm2[1]
        )
        # never wrong without saying so
        assert e.model_mismatch or inside or max(j, t) < 0.03


def test_a_viscous_load_is_chosen_by_the_test_and_estimated() -> None:
    for e, tr in _estimates(_sim(viscous_frac=0.2)):
        assert e.load_model == "viscous"
        j, t = _err(e, tr)  # T0: the load at breakaway
        assert j < 0.03 and t < 0.03
        c = tr["departures"]["viscous_nm_s_per_rad"] if "departures" in tr else None
        c = c if c is not None else tr["viscous_nm_s_per_rad"]
        assert e.viscous_nms_rad is not None and e.viscous_ci95_nms_rad is not None
        assert abs(e.viscous_nms_rad / c - 1) < 0.25


def test_stribeck_friction_is_flagged_not_trusted() -> None:
    for e, tr in _estimates(_sim(stribeck_frac=0.25)):
        j, t = _err(e, tr)
        if max(j, t) > 0.03:
            assert e.model_mismatch is True
            assert any(w.startswith("model mismatch:") and "Stribeck" in w for w in e.warnings), (
                e.warnings
            )


def _covers(ci: tuple[float, float] | None, truth: float) -> bool:
    return ci is not None and ci[0] <= truth <= ci[1]


def test_a_small_stribeck_excess_is_never_wrong_without_saying_so() -> None:
    # static friction 5 % above running, fading by 2 rad/s: the constant fit's residuals can
    # stay white while its J and T_L are 3-8 % off (benchmarks/mismatch.py).  Each start-up is
    # then within 3 %, or flagged, or its intervals hold the truth; where the Stribeck load is
    # chosen, it gives the excess and its speed back
    chosen = 0
    for seed in (8, 10):
        sim = simulate(
            SimConfig(startups=STARTS, seed=seed, departures=Departures(stribeck_frac=0.05))
        )
        for e, tr in _estimates(sim):
            j, t = _err(e, tr)
            held = _covers(e.inertia_ci95_kgm2, tr["inertia_kgm2"]) and _covers(
                e.load_torque_ci95_nm, tr["load_torque_nm"]
            )
            assert max(j, t) < 0.03 or e.model_mismatch or held, (seed, j, t, e.warnings)
            if e.load_model == "stribeck":
                chosen += 1
                assert max(j, t) < 0.035
                excess = tr["static_load_nm"] - tr["load_torque_nm"]
                assert _covers(e.stribeck_excess_ci95_nm, excess), e.stribeck_excess_ci95_nm
                assert e.stribeck_speed_rad_s is not None
                assert 1.0 < e.stribeck_speed_rad_s < 4.0
    assert chosen >= 2


def test_a_coarse_clutch_position_quantum_is_not_taken_for_a_stribeck_excess(
    tmp_path: Path,
) -> None:
    # an outside trial's clean recording (its seed 3703): a 0.05 mm position quantum that
    # 0.003 mm of noise does not dither chose a Stribeck load for start-up 3, J 7 % off; the
    # search now runs under the position error's long-run variance, as the intervals do
    starts = (
        StartupSpec(3, 1638.8542993924175, ramp_mm_s=0.8083369257895335),
        StartupSpec(2, 1179.1408819678986, ramp_mm_s=0.6600053331922965),
        StartupSpec(3, 1604.4840794384909, ramp_mm_s=0.5719384512036927),
        StartupSpec(1, 1301.4388081019324, ramp_mm_s=0.7859646085096367),
    )
    cfg = SimConfig(
        startups=starts, output_teeth=58, input_teeth=30, position_noise_mm=0.0030238955332751835,
        motor_speed_noise_rpm=0.7891595264734808, seed=3703, position_quantum_mm=0.05,
    )  # fmt: skip
    sim = simulate(cfg)
    write_mcap(sim, tmp_path / "run.mcap", compression="none")
    (tmp_path / "bed.toml").write_text(bed_toml(cfg))
    got = estimate_file(str(tmp_path / "run.mcap"), load_bed(tmp_path / "bed.toml"), "joint")
    assert len(got.startups) == 4
    for e, tr in zip(got.startups, sim.truth["startups"], strict=True):
        assert e.load_model != "stribeck", e.index
        j, t = _err(e, tr)
        held = _covers(e.inertia_ci95_kgm2, tr["inertia_kgm2"])
        assert max(j, t) < 0.03 or e.model_mismatch or held


def test_the_constant_load_forced_on_a_small_stribeck_excess_is_off_without_the_search() -> None:
    # the control: what the score test saves the user from (the bias is real, not a test's)
    forced = _estimates(_sim(stribeck_frac=0.05), Bed(load_model="constant"))
    assert max(max(_err(e, tr)) for e, tr in forced) > 0.03


def test_clean_start_ups_do_not_choose_a_stribeck_load() -> None:
    for seed in (5, 6, 7):
        sim = simulate(SimConfig(startups=STARTS, seed=seed))
        for e, tr in _estimates(sim):
            assert e.load_model == "constant" and e.stribeck_excess_nm is None
            j, t = _err(e, tr)
            assert j < 0.01 and t < 0.01


def test_compliance_is_flagged_with_its_frequency() -> None:
    for e, _tr in _estimates(_sim(compliance_hz=4.0)):
        assert e.model_mismatch is True
        assert e.residual_oscillation_hz is not None
        assert 3.0 < e.residual_oscillation_hz < 5.0
        assert any("oscillate at" in w for w in e.warnings)


@pytest.mark.parametrize("kind", ["65535", "zero", "spike"])
@pytest.mark.parametrize("channel", [units.INPUT_SPEED, units.OUTPUT_SPEED])
def test_one_glitch_sample_leaves_the_estimate_within_1_percent(kind: str, channel: str) -> None:
    clean = _estimates(_sim())
    bad = _estimates(
        with_sensor_departures(_sim(), glitches=1, glitch_kind=kind, glitch_channel=channel)
    )
    for (c, _), (g, _) in zip(clean, bad, strict=True):
        assert g.inertia_kgm2 is not None and c.inertia_kgm2 is not None
        flagged = g.model_mismatch or g.status != "ok"
        assert flagged or abs(g.inertia_kgm2 / c.inertia_kgm2 - 1) < 0.01
        assert g.load_torque_nm is not None and c.load_torque_nm is not None
        assert flagged or abs(g.load_torque_nm / c.load_torque_nm - 1) < 0.01


def test_a_65535_sample_is_rejected_and_counted() -> None:
    sim = with_sensor_departures(_sim(), glitches=1, glitch_channel=units.INPUT_SPEED)
    for e, _ in _estimates(sim):
        assert e.rejected_samples >= 1
        assert any("glitch sample" in w for w in e.warnings)


def test_glitches_spares_a_monotone_ramp_and_finds_a_spike() -> None:
    ramp = np.linspace(0.0, 50.0, 200)
    assert not glitches(ramp, floor=0.2).any()
    ramp[120] = 65535.0
    assert np.nonzero(glitches(ramp, floor=0.2))[0].tolist() == [120]


def test_the_running_median_is_numpys_median_bit_for_bit() -> None:
    # its partition stands for numpy.median: the same values, -0.0 and nan windows included
    rng = np.random.default_rng(3)
    for n in (1, 2, 7, 8, 50, 301):
        v = np.round(rng.normal(0, 1, n), 1)
        v[rng.integers(0, n)] = -0.0
        for with_nan in (False, True):
            if with_nan:
                v[rng.integers(0, n)] = np.nan
            for half in (1, 3):
                padded = np.concatenate([np.full(half, v[0]), v, np.full(half, v[-1])])
                win = np.lib.stride_tricks.sliding_window_view(padded, 2 * half + 1)
                want = np.median(win, axis=1)
                assert running_median(v, half).tobytes() == want.tobytes()


def test_an_estimate_below_the_transmissions_own_inertia_is_implausible() -> None:
    # an input inertia ten times too large makes every estimate impossible: not "ok"
    bed = Bed(input_inertia_kgm2=5.0)
    for e, _ in _estimates(_sim(), bed):
        assert e.status == "implausible"
        assert any("implausible" in w for w in e.warnings)


def test_the_bed_sets_the_load_model_and_refuses_an_unknown_one() -> None:
    bed = parse_bed({"estimate": {"load_model": "viscous"}}, "", "bed.toml")
    assert bed.load_model == "viscous"
    with pytest.raises(ConfigError, match="load_model"):
        parse_bed({"estimate": {"load_model": "quadratic"}}, "", "bed.toml")
    assert replace(bed, load_model="constant").load_model == "constant"


def test_a_wheel_that_reads_off_is_caught_after_lock_up() -> None:
    # the input tone wheel 4 % high (a wrong tooth count or scale): both wheels enter the fit,
    # the inertia goes about 4 % off, and locked in gear the two wheels disagree
    from amtlog.align import align

    rec = to_recording(_sim())
    s = rec.streams[units.INPUT_SPEED]
    streams = {**rec.streams, units.INPUT_SPEED: replace(s, v=s.v * 1.04)}
    bad = replace(rec, streams=streams, frame=align(streams, rec.dt_s))
    for e in estimate_recording(bad, Bed(), detail=False).startups:
        assert e.model_mismatch is True
        assert any("input tone wheel reads +4.0 %" in w for w in e.warnings)


def test_a_clutch_lag_only_one_start_up_needs_is_flagged() -> None:
    # a clock offset is the recording's: a start-up whose lag the others do not share is not
    # corrected silently (fast ramps and low loads made the lag model stand in for the
    # constant fit's poor conditioning: inertia 20-27 % off, unflagged, before this)
    plan = [(1, 500.0, 3.0), (3, 550.0, 4.0), (1, 600.0, 3.0), (3, 500.0, 4.0)] * 2
    starts = tuple(StartupSpec(g, load, ramp_mm_s=ramp) for g, load, ramp in plan)
    sim = simulate(SimConfig(startups=starts, output_teeth=100, input_teeth=50, seed=4))
    for e, tr in _estimates(sim, Bed(output_teeth=100, input_teeth=50)):
        j, t = _err(e, tr)
        inside = (
            e.inertia_ci95_kgm2 is not None
            and e.inertia_ci95_kgm2[0] <= tr["inertia_kgm2"] <= e.inertia_ci95_kgm2[1]
        )
        assert e.model_mismatch or e.status != "ok" or inside or max(j, t) < 0.03, (
            e.index, j, t, e.clutch_lag_s, e.warnings,
        )  # fmt: skip


def _planned(plan: list[tuple[int, float, float]], **kw: Any) -> SimConfig:
    """A recording of benchmarks/mismatch.py: (gear, load N*m, ramp mm/s) per start-up."""
    return SimConfig(startups=tuple(StartupSpec(g, load, ramp_mm_s=r) for g, load, r in plan), **kw)


def _estimated_as_mcap(
    cfg: SimConfig, tmp_path: Path, **sensor: Any
) -> tuple[Simulation, RecordingEstimate]:
    """``cfg`` simulated with the ``sensor`` departures, written as MCAP with its bed file and
    estimated as `amtlog estimate` does it."""
    sim = with_sensor_departures(simulate(cfg), **sensor)
    write_mcap(sim, tmp_path / "run.mcap", compression="none")
    (tmp_path / "bed.toml").write_text(bed_toml(cfg))
    got = estimate_file(str(tmp_path / "run.mcap"), load_bed(tmp_path / "bed.toml"), "joint")
    return sim, got


def test_a_friction_law_standing_in_for_the_recordings_clock_offset_is_flagged(
    tmp_path: Path,
) -> None:
    # benchmarks/mismatch.py, seed 21, its 11th recording with the clutch topic 50 ms late:
    # three start-ups fit the lag; start-up 1 fitted a Stribeck excess fading by 0.35 rad/s
    # instead, J 74 % off with an interval missing the truth, unflagged
    plan = [
        (3, 1515.9292820944174, 1.4300307419705158),
        (3, 513.2740613403569, 1.1998449639364521),
        (1, 1061.500181885606, 0.7368347516796376),
        (4, 1354.640523339271, 0.5300322063228348),
    ]
    cfg = _planned(
        plan, output_teeth=85, input_teeth=103, position_noise_mm=0.0059048564020248925,
        motor_speed_noise_rpm=0.7308747528501256, seed=210010,
    )  # fmt: skip
    sim, got = _estimated_as_mcap(cfg, tmp_path, clock_offset_s=0.05)
    assert sum(e.clutch_lag_s is not None for e in got.startups) >= 2
    for e, tr in zip(got.startups, sim.truth["startups"], strict=True):
        j, t = _err(e, tr)
        held = _covers(e.inertia_ci95_kgm2, tr["inertia_kgm2"]) and _covers(
            e.load_torque_ci95_nm, tr["load_torque_nm"]
        )
        assert max(j, t) < 0.03 or e.model_mismatch or held, (e.index, j, t, e.warnings)
        if e.load_model == "stribeck" and e.clutch_lag_s is None:
            assert any("may stand in for it" in w for w in e.warnings)


@pytest.mark.parametrize("noise_mm", [0.002, 0.008])
def test_undithered_position_noise_widens_the_interval_not_the_estimate(
    noise_mm: float, monkeypatch: pytest.MonkeyPatch
) -> None:
    # a quantum of 0.01 mm: noise of 0.002 mm does not dither it, 0.008 mm does
    from amtlog.estimate import joint
    from amtlog.estimate.readings import position_noise_mm, undithered_noise_mm

    sim = simulate(SimConfig(startups=STARTS, seed=5, position_noise_mm=noise_mm))
    rec = to_recording(sim)
    xs = rec.streams[units.CLUTCH_POSITION]
    # the constant load: with auto, the Stribeck search runs under the wider noise too, and a
    # rival found under the narrow one would widen the other interval for its own reason
    bed = Bed(load_model="constant")
    est = estimate_recording(rec, bed, detail=False).startups
    st = est[0]
    assert st.t_half_engagement_s is not None and st.t_lockup_s is not None
    window = (st.t_half_engagement_s - 1.0, st.t_lockup_s)
    wide = undithered_noise_mm(xs, *window)
    monkeypatch.setattr(joint, "position_noise_levels", lambda *a: (position_noise_mm(*a), None))
    floor_only = estimate_recording(rec, bed, detail=False).startups
    for a, b in zip(est, floor_only, strict=True):
        assert (a.inertia_kgm2, a.load_torque_nm) == (b.inertia_kgm2, b.load_torque_nm)
        assert a.inertia_ci95_kgm2 is not None and b.inertia_ci95_kgm2 is not None
        width, width0 = (ci[1] - ci[0] for ci in (a.inertia_ci95_kgm2, b.inertia_ci95_kgm2))
        if noise_mm < 0.005:
            assert width > 1.2 * width0
        else:
            assert width == width0
    if noise_mm < 0.005:
        assert wide is not None and wide > position_noise_mm(xs, *window)
    else:
        assert wide is None


def _silent(e: StartupEstimate, tr: dict[str, Any]) -> bool:
    """benchmarks/mismatch.py's silent wrong: over 3 % off, the interval missing, unflagged."""
    j, t = _err(e, tr)
    missed = (j > 0.03 and not _covers(e.inertia_ci95_kgm2, tr["inertia_kgm2"])) or (
        t > 0.03 and not _covers(e.load_torque_ci95_nm, tr["load_torque_nm"])
    )
    return missed and not e.model_mismatch


def _none_silent(sim: Simulation, got: RecordingEstimate) -> None:
    """No start-up of ``got`` is silent wrong against ``sim``'s truth."""
    for e, tr in zip(got.startups, sim.truth["startups"], strict=True):
        assert not _silent(e, tr), (e.index, _err(e, tr), e.inertia_ci95_kgm2, e.warnings)


def test_a_stribeck_load_and_a_clock_offset_are_fitted_together(tmp_path: Path) -> None:
    # benchmarks/mismatch.py's recordings(24, 31, 4)[3]: static friction 20 % above running,
    # fading by 1 rad/s, and the clutch topic 30 ms early.  Without the lag profiled with the
    # Stribeck load, start-ups 1 and 3 took the offset for part of the excess (J 7-10 % off) and
    # start-up 2 chose the Stribeck load without a lag, J 29 % off, unflagged; the lagged fit was
    # 0.2 apart in BIC and right
    plan = [
        (2, 849.9786637719967, 0.8926199246988747),
        (3, 1126.597761172049, 0.5416550753485889),
        (2, 625.4519644041452, 1.4702534439833927),
        (4, 1688.8743218275647, 0.7222749404022095),
    ]
    cfg = _planned(
        plan, output_teeth=107, input_teeth=63, position_noise_mm=0.003983191820774293,
        motor_speed_noise_rpm=0.6951462012811152, seed=310003,
        departures=Departures(stribeck_frac=0.2, stribeck_speed_rad_s=1.0),
    )  # fmt: skip
    sim, got = _estimated_as_mcap(cfg, tmp_path, clock_offset_s=-0.03)
    lagged = 0
    for e, tr in zip(got.startups, sim.truth["startups"], strict=True):
        assert not _silent(e, tr), (e.index, _err(e, tr), e.warnings)
        if e.load_model == "stribeck" and e.clutch_lag_ci95_s is not None:
            lagged += 1
            assert _covers(e.clutch_lag_ci95_s, -0.03), e.clutch_lag_ci95_s
            # within 3 %, or an interval that says how little the start-up can tell (start-up
            # 2, ramped fastest at the lowest load: the lag [-70, -15] ms, J 5.4 % off within
            # +-22 %, since the (lag, w_s) profile is scanned at every w_s)
            held = _covers(e.inertia_ci95_kgm2, tr["inertia_kgm2"]) and _covers(
                e.load_torque_ci95_nm, tr["load_torque_nm"]
            )
            assert max(_err(e, tr)) < 0.03 or held, (e.index, _err(e, tr))
    assert lagged >= 2


def test_the_speed_filter_departure_is_a_first_order_lag() -> None:
    t = np.arange(0.0, 1.0, 0.001)
    v = np.where(t >= 0.5, 100.0, 0.0)
    cfg = SimConfig(startups=STARTS, seed=5)
    sim = Simulation(cfg, t, {ch: v.copy() for ch in SPEEDS}, {"startups": []})
    got = with_sensor_departures(sim, speed_filter_s=0.02)
    for ch in SPEEDS:
        y = got.samples[ch]
        assert y[t < 0.5].max() == 0.0
        # one time constant after the step: 1 - 1/e of it
        assert y[np.searchsorted(t, 0.52)] == pytest.approx(100 * (1 - np.exp(-1)), rel=0.03)
        assert y[-1] == pytest.approx(100.0, rel=1e-6)
    assert got.config.departures.speed_filter_s == 0.02
    with pytest.raises(ValueError, match="filtered"):
        with_sensor_departures(got, speed_filter_s=0.01)


SPEEDS = (units.MOTOR_SPEED, units.INPUT_SPEED, units.OUTPUT_SPEED)


@pytest.mark.parametrize("tau_s", [0.01, 0.02])
def test_filtered_speeds_are_flagged_not_trusted(tau_s: float) -> None:
    # an outside trial: a TCU's first-order speed filter of 10-20 ms put J 3.6-6.6 % off with
    # intervals of +-1-2 %, unflagged; the readings model of a tone wheel does not hold
    sim = with_sensor_departures(_sim(), speed_filter_s=tau_s)
    for e, _ in _estimates(sim):
        assert e.status == "ok", e.warnings
        assert e.model_mismatch is True
        assert any("filtered or resampled" in w for w in e.warnings), e.warnings
    for e, _ in _estimates(_sim()):
        assert not any("filtered or resampled" in w for w in e.warnings)


def test_the_recordings_clock_offset_rules_out_the_models_without_a_lag(tmp_path: Path) -> None:
    # benchmarks/mismatch.py, seed 11, clutch topic 20 ms late, its first recording: start-up 1
    # chose a Stribeck load without the lag, J 12 % off (flagged).  Three of four start-ups show
    # the lag: the models without one are ruled out for the recording, and its numbers are
    # those of its fit with the lag; its flag stays (a Stribeck excess common to a recording's
    # start-ups can pass for a clock offset: an outside trial)
    plan = [
        (1, 1248.9167936601725, 1.1014983576233575),
        (1, 543.0335125579168, 0.6479260845774559),
        (2, 605.6308642312953, 0.629773949399298),
        (4, 1922.4926799376626, 1.1218835927963828),
    ]
    cfg = _planned(
        plan, output_teeth=109, input_teeth=63, position_noise_mm=0.006091120174426101,
        motor_speed_noise_rpm=0.7302743620134395, seed=110000,
    )  # fmt: skip
    sim, got = _estimated_as_mcap(cfg, tmp_path, clock_offset_s=0.02)
    _none_silent(sim, got)
    e, tr = got.startups[1], sim.truth["startups"][1]
    assert e.clutch_lag_ci95_s is not None and _covers(e.clutch_lag_ci95_s, 0.02)
    assert max(_err(e, tr)) < 0.03
    assert any("the models without a lag are ruled out" in w for w in e.warnings)
    assert e.model_mismatch is True
    assert any("the lag may stand for a friction law" in w for w in e.warnings)


def test_speeds_logged_to_1_rpm_are_named_as_the_cause_not_compliance(tmp_path: Path) -> None:
    # benchmarks/mismatch.py, seed 11, its 4th recording with speeds logged to 1 rpm: start-ups
    # 0 and 3 (gear 4, 30-tooth output wheel) were flagged for oscillations at 13 and 4 Hz, "a
    # compliant belt or shaft", with J within 0.3 %: the rounding's pattern dominates the
    # residuals (chi2/dof 10-13), and the warning now says so
    plan = [
        (4, 549.612031066143, 0.7007689541612193),
        (1, 1018.6218106334593, 0.9689081634224846),
        (2, 1546.0416331044466, 0.8393206607424453),
        (4, 525.3158226462467, 0.659823694104981),
    ]
    cfg = _planned(
        plan, output_teeth=30, input_teeth=120, position_noise_mm=0.005677727839145477,
        motor_speed_noise_rpm=0.7528319330550075, seed=110003,
    )  # fmt: skip
    sim, got = _estimated_as_mcap(cfg, tmp_path, speed_quantum_rpm=1.0)
    rounded = 0
    for e, tr in zip(got.startups, sim.truth["startups"], strict=True):
        assert max(_err(e, tr)) < 0.01
        assert not any("compliant" in w for w in e.warnings), e.warnings
        rounded += any("the speeds are logged rounded" in w for w in e.warnings)
    assert rounded >= 2
    # unrounded, the same recording has neither warning
    _, got = _estimated_as_mcap(cfg, tmp_path)
    assert not any("logged rounded" in w for e in got.startups for w in e.warnings)


def test_a_flat_stribeck_profile_widens_the_constant_loads_interval(tmp_path: Path) -> None:
    # an outside trial, seed 75, its 7th recording, start-up 3: static friction 10 % above
    # running, fading by 1 rad/s, no offset.  The constant fit's residuals were white, the
    # Stribeck profile flat (w_s 0.25-8 rad/s within 2.6 in SSR, J 124-148 kg*m^2) and its
    # likelihood ratio 0: J came out 12.4 % low with +-0.6 %, unflagged
    plan = [
        (2, 1252.7174210268424, 1.3620187921861897),
        (2, 1262.6304388864119, 0.8863372484561138),
        (4, 1534.7411484095148, 1.2406672619091688),
        (4, 804.3538366801165, 1.216573038008431),
    ]
    cfg = _planned(
        plan, output_teeth=76, input_teeth=73, position_noise_mm=0.0032953920126405096,
        motor_speed_noise_rpm=0.624378061534369, seed=750006,
        departures=Departures(stribeck_frac=0.1, stribeck_speed_rad_s=1.0),
    )  # fmt: skip
    sim, got = _estimated_as_mcap(cfg, tmp_path)
    _none_silent(sim, got)
    assert any("the intervals are widened to hold" in w for w in got.startups[3].warnings)


def test_a_lag_that_disagrees_with_the_recordings_takes_an_agreeing_fit(tmp_path: Path) -> None:
    # benchmarks/mismatch.py, seed 11, its 38th recording with the clutch topic 50 ms late:
    # start-up 3 fitted a Stribeck load with a 24 ms lag, taking half the offset for friction,
    # J 26.6 % off (flagged); the constant load at 50 ms, within dBIC 10 of it, is right
    plan = [
        (4, 986.6782547375874, 1.0750044697370882),
        (2, 999.1550109268837, 0.8268611586401614),
        (2, 518.2145489463969, 0.5052596832331911),
        (4, 585.6749508158322, 1.3655452041910494),
    ]
    cfg = _planned(
        plan, output_teeth=77, input_teeth=87, position_noise_mm=0.007823705673594184,
        motor_speed_noise_rpm=0.9661510084132381, seed=110037,
    )  # fmt: skip
    sim, got = _estimated_as_mcap(cfg, tmp_path, clock_offset_s=0.05)
    _none_silent(sim, got)
    e, tr = got.startups[3], sim.truth["startups"][3]
    assert max(_err(e, tr)) < 0.03, (_err(e, tr), e.warnings)
    assert e.clutch_lag_ci95_s is not None and _covers(e.clutch_lag_ci95_s, 0.05)
    assert e.model_mismatch is True
    assert any("disagreed with the recording's" in w for w in e.warnings)


def test_half_the_start_ups_with_a_lag_flag_the_ones_without(tmp_path: Path) -> None:
    # an outside trial: the clutch topic 20 ms late, start-up 0 ramped at 3 mm/s and the others
    # at 0.4; two start-ups fitted the lag (flagged: only 2 of 4), two fitted none, and start-up
    # 0 among them was J 9.8 % off with an interval missing the truth, unflagged
    plan = [
        (3, 938.2787750107952, 3.0),
        (3, 1623.1031456154226, 0.4),
        (2, 886.7586727387106, 0.4),
        (4, 618.9329836555822, 0.4),
    ]
    cfg = _planned(
        plan, output_teeth=63, input_teeth=71, position_noise_mm=0.0064690789859428435,
        motor_speed_noise_rpm=0.7966925378890741, seed=630005,
    )  # fmt: skip
    sim, got = _estimated_as_mcap(cfg, tmp_path, clock_offset_s=0.02)
    _none_silent(sim, got)
    lagged = [e for e in got.startups if e.clutch_lag_s is not None]
    assert len(lagged) >= 2
    for e in got.startups:
        if e.status == "ok" and e.clutch_lag_s is None:
            assert e.model_mismatch is True
            assert any("so the lag or its absence is wrong" in w for w in e.warnings), e.warnings


def test_a_friction_law_with_its_own_lag_among_lag_only_fits_is_flagged(tmp_path: Path) -> None:
    # an outside trial: static friction 15 % above the running load on start-up 0, the clutch
    # topic 30 ms late; the three others fitted the constant load with a lag of 27-31 ms, start-up
    # 0 a Stribeck load with a lag of 23 ms (z -1.9: it agrees), J 6.8 % off, unflagged
    plan = [
        (2, 734.9379661433725, 1.132463896640361),
        (2, 1819.4506584253063, 1.1373557564331631),
        (3, 1110.745844484646, 1.2226758102853514),
        (3, 931.4846997582658, 0.5142341121187982),
    ]
    cfg = _planned(
        plan, output_teeth=32, input_teeth=93, position_noise_mm=0.00670652924947594,
        motor_speed_noise_rpm=0.43590616021660333, seed=620008,
    )  # fmt: skip
    starts = list(cfg.startups)
    starts[0] = replace(starts[0], breakaway_nm=starts[0].load_nm * 1.15)
    cfg = replace(cfg, startups=tuple(starts))
    sim, got = _estimated_as_mcap(cfg, tmp_path, clock_offset_s=0.03)
    _none_silent(sim, got)
    e = got.startups[0]
    assert e.load_model == "stribeck" and e.clutch_lag_s is not None, (e.load_model, e.warnings)
    assert e.model_mismatch is True
    assert any("may stand in for part of the lag" in w for w in e.warnings), e.warnings


def test_a_lag_2_5_sigma_from_the_recordings_is_flagged(tmp_path: Path) -> None:
    # an outside trial: a Stribeck excess of 10 % fading by 1 rad/s and the clutch topic 20 ms
    # late; three start-ups fitted both at 19-20 ms, start-up 3 the constant load at 29 ms
    # (z +2.8, under the 3 sigma that flagged then), J 13 % off, unflagged
    plan = [
        (3, 1246.057725968495, 0.8622362289555693),
        (4, 1276.213734283574, 0.7182845576626807),
        (2, 1680.8547514544443, 0.9216948916793452),
        (1, 1736.8494948392017, 1.4808366169864566),
    ]
    cfg = _planned(
        plan, output_teeth=99, input_teeth=97, position_noise_mm=0.003492056088262343,
        motor_speed_noise_rpm=0.8809003233313053, seed=410007,
        departures=Departures(stribeck_frac=0.1, stribeck_speed_rad_s=1.0),
    )  # fmt: skip
    sim, got = _estimated_as_mcap(cfg, tmp_path, clock_offset_s=0.02)
    _none_silent(sim, got)
    assert got.startups[3].model_mismatch is True, got.startups[3].warnings


def test_most_start_ups_with_a_stribeck_load_flag_the_one_without(tmp_path: Path) -> None:
    # benchmarks/mismatch.py, seed 11, the Stribeck row "+10 %, 1 rad/s", its 2nd recording:
    # start-ups 0, 2 and 3 fitted the Stribeck load; start-up 1 passed the score test with the
    # constant load, J 11.9 % off and its interval missing the truth, unflagged
    plan = [
        (3, 1125.344060949654, 0.9536161218532765),
        (2, 1202.2198864158509, 1.4275167008723262),
        (1, 781.8353161768068, 1.1705104740545003),
        (2, 1919.9280550279666, 1.4228108754437514),
    ]
    cfg = _planned(
        plan, output_teeth=118, input_teeth=110, position_noise_mm=0.0025148455673889183,
        motor_speed_noise_rpm=0.9493568999433071, seed=120001,
        departures=Departures(stribeck_frac=0.1, stribeck_speed_rad_s=1.0),
    )  # fmt: skip
    sim, got = _estimated_as_mcap(cfg, tmp_path)
    _none_silent(sim, got)
    assert sum(e.load_model == "stribeck" for e in got.startups) >= 3
    e = got.startups[1]
    assert e.load_model == "constant" and e.model_mismatch is True, (e.load_model, e.warnings)
    assert any("fit a friction law" in w for w in e.warnings), e.warnings


def test_speeds_averaged_over_two_samples_are_flagged(tmp_path: Path) -> None:
    # an outside trial: every speed channel a 2-sample moving average (10 ms log); start-up 0
    # was J 3.1 % off with an interval missing the truth, unflagged: only 13-17 readings of a
    # start-up were slow enough to show the averaging, and the check wanted 20
    plan = [
        (1, 898.4687838393688, 1.462811952352277),
        (1, 1225.4792266378472, 0.959789931325672),
        (2, 1068.5589436424611, 1.1410683833872262),
        (3, 1976.8004442206593, 1.0327090200841944),
    ]
    cfg = _planned(
        plan, output_teeth=119, input_teeth=62, position_noise_mm=0.00616711278567252,
        motor_speed_noise_rpm=0.6042166225159886, seed=520003,
    )  # fmt: skip
    sim = simulate(cfg)
    speeds = (units.MOTOR_SPEED, units.INPUT_SPEED, units.OUTPUT_SPEED)
    samples = dict(sim.samples)
    for ch in speeds:
        x = np.asarray(samples[ch], dtype=np.float64)
        samples[ch] = np.concatenate([x[:1], 0.5 * (x[1:] + x[:-1])])
    sim = Simulation(sim.config, sim.t, samples, sim.truth)
    write_mcap(sim, tmp_path / "run.mcap", compression="none")
    (tmp_path / "bed.toml").write_text(bed_toml(cfg))
    got = estimate_file(str(tmp_path / "run.mcap"), load_bed(tmp_path / "bed.toml"), "joint")
    _none_silent(sim, got)
    for e in got.startups:
        assert any("filtered or resampled" in w for w in e.warnings), (e.index, e.warnings)


def test_lags_that_mostly_disagree_leave_no_lag_borne_out(tmp_path: Path) -> None:
    # benchmarks/mismatch.py, seed 11, "stribeck+clock +20 % 1 rad/s, -30 ms", its 4th
    # recording: lags of -30, -76, -40 and -34 ms, three flagged for disagreeing; the -40 ms one
    # agreed with their mean and was J 4.8 % off, its interval missing the truth, unflagged
    plan = [
        (2, 1128.5105720172023, 0.8238950521340761),
        (3, 755.3694073454069, 1.2803828012931047),
        (3, 1593.3070727918102, 1.1002847875670536),
        (4, 1567.1808054478834, 1.0360886065111568),
    ]
    cfg = _planned(
        plan, output_teeth=78, input_teeth=80, position_noise_mm=0.009248670961196609,
        motor_speed_noise_rpm=0.42611232843546265, seed=120003,
        departures=Departures(stribeck_frac=0.2, stribeck_speed_rad_s=1.0),
    )  # fmt: skip
    sim, got = _estimated_as_mcap(cfg, tmp_path, clock_offset_s=-0.03)
    _none_silent(sim, got)
    lagged = [e for e in got.startups if e.clutch_lag_s is not None]
    assert len(lagged) >= 3
    assert all(e.model_mismatch for e in lagged), [(e.index, e.warnings) for e in lagged]


def test_a_rival_with_no_load_does_not_widen_the_interval(tmp_path: Path) -> None:
    # an outside trial, clean physics, fast ramps: a Stribeck rival whose w_s interval ended at
    # a fit with an excess of +2.4e4 N*m and a negative load took J's interval to [-7047 %,
    # +13950 %], status ok, unflagged
    plan = [(3, 771.5901176802381, 2.965978715356961), (2, 1734.1929121717608, 3.6111729439513045)]
    cfg = _planned(
        plan, output_teeth=108, input_teeth=67, position_noise_mm=0.005827723705740129,
        motor_speed_noise_rpm=0.4596878512380824, seed=80027,
    )  # fmt: skip
    sim, got = _estimated_as_mcap(cfg, tmp_path)
    _none_silent(sim, got)
    e = got.startups[0]
    assert e.inertia_ci95_kgm2 is not None and e.inertia_ci95_kgm2[0] > 0, e.inertia_ci95_kgm2
    assert e.inertia_ci95_kgm2[1] < 2 * sim.truth["startups"][0]["inertia_kgm2"]


def test_an_interval_that_reaches_zero_inertia_is_flagged(tmp_path: Path) -> None:
    # an outside trial, clean physics: a flat Stribeck profile's rivals took start-up 0's J
    # interval to [-26, 455] kg*m^2 (the estimate within 0.3 %), status ok, unflagged
    plan = [(1, 562.949003385572, 0.8230126652424967), (1, 560.7467825656324, 1.1291480954502058)]
    cfg = _planned(
        plan, output_teeth=74, input_teeth=32, position_noise_mm=0.004831426877966196,
        motor_speed_noise_rpm=0.3532359626457837, seed=20019,
    )  # fmt: skip
    _, got = _estimated_as_mcap(cfg, tmp_path)
    for e in got.startups:
        assert e.inertia_ci95_kgm2 is not None
        if e.inertia_ci95_kgm2[0] <= 0:
            assert e.model_mismatch is True
            assert any("cannot pin the inertia down" in w for w in e.warnings), e.warnings
    assert any(e.model_mismatch for e in got.startups)


def _restamped(src: Path, dst: Path, topic: str, every: int) -> int:
    """``src`` written again to ``dst`` with every ``every``-th message of ``topic`` stamped
    with the time of the one before (a logger that batches messages); how many were."""
    from mcap.reader import make_reader
    from mcap.writer import Writer

    done = 0
    with src.open("rb") as f, dst.open("wb") as g:
        w = Writer(g)
        w.start(profile="", library="test")
        schemas: dict[int, int] = {}
        channels: dict[int, int] = {}
        last: int | None = None
        k = 0
        for schema, channel, message in make_reader(f).iter_messages(log_time_order=True):
            if schema is not None and schema.id not in schemas:
                schemas[schema.id] = w.register_schema(schema.name, schema.encoding, schema.data)
            if channel.id not in channels:
                channels[channel.id] = w.register_channel(
                    channel.topic,
                    channel.message_encoding,
                    schemas.get(channel.schema_id, 0),
                    dict(channel.metadata),
                )
            t = message.log_time
            if channel.topic == topic:
                k += 1
                if k % every == 0 and last is not None:
                    t, done = last, done + 1
                last = message.log_time
            w.add_message(channels[channel.id], t, message.data, t, message.sequence)
        w.finish()
    return done


def test_speed_messages_stamped_alike_are_flagged(tmp_path: Path) -> None:
    # an outside trial: 1-10 % of the speed messages stamped with the time of the one before (a
    # logger batching them) hid a 5-60 ms clutch clock offset from the lag model, and 61 of
    # 400 start-ups were up to 10.6 % off with intervals missing the truth, unflagged
    sim = with_sensor_departures(_sim(), clock_offset_s=0.04)
    write_mcap(sim, tmp_path / "plain.mcap", compression="none")
    (tmp_path / "bed.toml").write_text(bed_toml(sim.config))
    assert _restamped(tmp_path / "plain.mcap", tmp_path / "run.mcap", TOPIC_SPEEDS, 15) > 20
    bed = load_bed(tmp_path / "bed.toml")
    got = estimate_file(str(tmp_path / "run.mcap"), bed, "joint")
    _none_silent(sim, got)
    for e in got.startups:
        assert any("carry the timestamp of the one before" in w for w in e.warnings), e.warnings
        assert e.model_mismatch is True
    plain = estimate_file(str(tmp_path / "plain.mcap"), bed, "joint")
    assert not any("timestamp of the one before" in w for e in plain.startups for w in e.warnings)


def test_one_lagged_start_up_against_one_plain_flags_both(tmp_path: Path) -> None:
    # an outside trial, low loads with the clutch topic 48 ms late: start-up 0 implausible,
    # start-up 3 flagged, start-up 1 fitted the lag (flagged: only 1 of 3) and start-up 2 none,
    # J 17.4 % off with an interval missing the truth, unflagged: the flag fell on the right one
    plan = [
        (1, 180.88448078509674, 1.1700580979427428),
        (3, 402.09981861472676, 0.7456155927081543),
        (3, 276.0370262455773, 1.1147796025839698),
        (1, 231.22760278893952, 0.7136580239935267),
    ]
    cfg = _planned(
        plan, output_teeth=52, input_teeth=47, position_noise_mm=0.006725647095130666,
        motor_speed_noise_rpm=0.7338976707021267, seed=30008,
    )  # fmt: skip
    sim, got = _estimated_as_mcap(cfg, tmp_path, clock_offset_s=0.04825814834689381)
    _none_silent(sim, got)
    e = got.startups[2]
    assert e.clutch_lag_s is None and e.model_mismatch is True, e.warnings
    assert any("so the lag or its absence is wrong" in w for w in e.warnings), e.warnings
