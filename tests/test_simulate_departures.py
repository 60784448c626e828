"""The simulator's departures from the estimator's model: each does what it says, with a known
answer from the physics it was given, and the clean bed stays what it was."""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from numpy.testing import assert_allclose

from amtlog import units
from amtlog.cli import cli
from amtlog.config import ClutchCurve, load_bed
from amtlog.simulate import (
    GLITCH_CHANNELS,
    GLITCH_KINDS,
    MOTOR_SYNC_RPM,
    TOPIC_CLUTCH,
    TOPIC_SPEEDS,
    Departures,
    SimConfig,
    StartupSpec,
    _integrate,
    mcap_messages,
    simulate,
    tile,
    to_recording,
    tone_wheel,
    true_clutch,
    truth_document,
    with_sensor_departures,
)

LOAD = 1285.2


def one(gear: int = 1, seed: int = 2, **dep: object) -> SimConfig:
    return SimConfig(startups=(StartupSpec(gear, LOAD),), seed=seed, departures=Departures(**dep))  # type: ignore[arg-type]


def slip(hi: dict[str, np.ndarray], st: dict[str, object], pad_s: float = 0.05) -> np.ndarray:
    t = hi["t"]
    return np.asarray(
        (t > float(st["t_breakaway_s"]) + pad_s) & (t < float(st["t_lockup_s"]) - pad_s)  # type: ignore[arg-type]
    )


def test_clean_config_has_no_departure_anywhere() -> None:
    a = simulate(SimConfig(startups=(StartupSpec(1, LOAD),), seed=4))
    b = simulate(one(seed=4))
    for k in a.samples:
        assert np.array_equal(a.samples[k], b.samples[k])
    assert "departures" not in a.truth
    doc = truth_document(a)
    assert "departures" not in doc["config"]
    assert set(doc["startups"][0]) == set(truth_document(b)["startups"][0])
    assert "glitches" not in doc["startups"][0] and "mode_hz" not in doc["startups"][0]


@pytest.mark.parametrize("f_hz", [2.0, 4.0, 8.0])
@pytest.mark.parametrize("gear", [1, 4])
def test_compliance_mode_identified_from_the_slip(f_hz: float, gear: int) -> None:
    # in the slip the clutch torque is a force on the transmission-side mass j1, so the twist
    # rate v = w1 - w_load obeys v'' + 2 zeta w_n v' + w_n^2 v = d(T_drive / j1)/dt (the
    # constant load drops out): regress and get the mode back
    hi, ev = _integrate(one(gear, compliance_hz=f_hz))
    st = ev["startups"][0]
    assert_allclose(st["inertia_gear_side_kgm2"] + st["inertia_load_side_kgm2"], st["inertia_kgm2"])
    assert_allclose(st["inertia_gear_side_kgm2"], 0.2 * st["inertia_kgm2"])
    dt = hi["t"][1] - hi["t"][0]
    m = slip(hi, st) & (hi["wl"] > 0)
    v = hi["wo"] - hi["wl"]
    dv = np.gradient(v, dt)
    rhs = np.gradient(hi["to"] / st["inertia_gear_side_kgm2"], dt) - np.gradient(dv, dt)
    (a, b), *_ = np.linalg.lstsq(np.column_stack([dv[m], v[m]]), rhs[m], rcond=None)
    assert_allclose(math.sqrt(b) / (2 * math.pi), f_hz, rtol=0.01)
    assert_allclose(a / (2 * math.sqrt(b)), 0.05, rtol=0.02)
    assert st["mode_hz"] == f_hz


@pytest.mark.parametrize("f_hz", [4.0, 8.0])
def test_compliance_output_speed_oscillates_at_the_mode(f_hz: float) -> None:
    # a static friction 25 % above the running load rings the mode at breakaway; the output
    # shaft's speed minus the drive line's mean (centre-of-mass) speed, less a quadratic trend,
    # is best fitted by a damped sinusoid at the mode
    cfg = SimConfig(
        startups=(StartupSpec(4, LOAD, breakaway_nm=1.25 * LOAD),),
        seed=2,
        departures=Departures(compliance_hz=f_hz),
    )
    hi, ev = _integrate(cfg)
    st = ev["startups"][0]
    m = slip(hi, st, 0.0)
    t = hi["t"][m][::10]
    x = t - t[0]
    w1, wl = hi["wo"][m][::10], hi["wl"][m][::10]
    y = w1 - (0.2 * w1 + 0.8 * wl)
    assert np.ptp(y) > 0.05  # rad/s: a visible oscillation, not rounding
    grid = np.linspace(1.0, 12.0, 1101)
    sse = []
    for g in grid:
        e = np.exp(-0.05 * 2 * math.pi * g * x)
        a = np.column_stack(
            [
                np.ones_like(x),
                x,
                x * x,
                e * np.cos(2 * math.pi * g * x),
                e * np.sin(2 * math.pi * g * x),
            ]
        )
        r = y - a @ np.linalg.lstsq(a, y, rcond=None)[0]
        sse.append(float(r @ r))
    assert_allclose(grid[int(np.argmin(sse))], f_hz, rtol=0.05)


def test_compliance_recorded_output_speed_comes_from_the_transmission_side() -> None:
    cfg = one(compliance_hz=4.0)
    sim = simulate(cfg)
    rigid = simulate(one())
    st = sim.truth["startups"][0]
    assert st["status"] == "ok"
    # the same bed, the same breakaway (the spring carries the drive torque at rest)
    assert_allclose(st["t_breakaway_s"], rigid.truth["startups"][0]["t_breakaway_s"])
    hi, _ = _integrate(cfg)
    assert np.max(np.abs(hi["wo"] - hi["wl"])[slip(hi, st)]) > 0.01  # the two masses differ
    # the output tone wheel turns with the transmission-side mass: replay the sensor's draws
    rng = np.random.default_rng(cfg.seed)
    rng.normal(0.0, cfg.motor_speed_noise_rpm, sim.t.size)
    rng.uniform(0, 2 * math.pi)
    phase = rng.uniform(0, 2 * math.pi)
    to_rpm = 30 / math.pi
    gear_side = tone_wheel(hi["t"], hi["wo"], cfg.output_teeth, sim.t, phase) * to_rpm
    load_side = tone_wheel(hi["t"], hi["wl"], cfg.output_teeth, sim.t, phase) * to_rpm
    assert np.array_equal(sim.samples[units.OUTPUT_SPEED], gear_side)
    assert not np.array_equal(sim.samples[units.OUTPUT_SPEED], load_side)


def test_viscous_load_regressed_from_the_slip() -> None:
    hi, ev = _integrate(one(1, viscous_frac=0.15))
    st = ev["startups"][0]
    w_lock_nominal = MOTOR_SYNC_RPM * math.pi / 30 / 14.28
    c = st["viscous_nm_s_per_rad"]
    assert_allclose(c * w_lock_nominal, 0.15 * LOAD)
    assert st["load_torque_nm"] == LOAD
    # the load at lock-up: T0 + c*w at the true lock-up speed
    assert_allclose(st["load_at_lockup_nm"], LOAD + c * st["output_speed_at_lockup_rad_s"])
    assert 0.9 * w_lock_nominal < st["output_speed_at_lockup_rad_s"] < w_lock_nominal
    # J dw/dt = T_drive - T0 - c w in the slip: regress the load on [1, w]
    dt = hi["t"][1] - hi["t"][0]
    m = slip(hi, st)
    load = hi["to"][m] - st["inertia_kgm2"] * np.gradient(hi["wo"], dt)[m]
    (t0, c_fit), *_ = np.linalg.lstsq(
        np.column_stack([np.ones(m.sum()), hi["wo"][m]]), load, rcond=None
    )
    assert_allclose(t0, LOAD, rtol=2e-3)
    assert_allclose(c_fit, c, rtol=0.02)


def test_stribeck_load_follows_its_law() -> None:
    hi, ev = _integrate(one(1, stribeck_frac=0.2))
    st = ev["startups"][0]
    ts_nm = st["static_load_nm"]
    assert_allclose(ts_nm, 1.2 * LOAD)
    assert st["load_torque_nm"] == LOAD
    # the breakaway is where the drive reaches the static value
    c = true_clutch(one())
    assert_allclose(st["clutch_torque_breakaway_nm"], ts_nm / (0.9 * 14.28))
    assert_allclose(st["x_breakaway_mm"], c.position_mm(ts_nm / (0.9 * 14.28)))
    dt = hi["t"][1] - hi["t"][0]
    m = slip(hi, st)
    w = hi["wo"][m]
    load = hi["to"][m] - st["inertia_kgm2"] * np.gradient(hi["wo"], dt)[m]
    law = LOAD + (ts_nm - LOAD) * np.exp(-((w / 2.0) ** 2))
    assert np.max(np.abs(load - law)) < 0.01 * LOAD
    assert w.min() < 1.0 and w.max() > 6.0  # the decay and the running level are both seen
    assert np.max(np.abs(load[w > 6.0] - LOAD)) < 0.01 * LOAD


@pytest.mark.parametrize("offset_ms", [30.0, -45.0])
def test_clock_offset_shifts_the_clutch_stamps_exactly(offset_ms: float) -> None:
    clean = simulate(one())
    late = simulate(one(clock_offset_s=offset_ms * 1e-3))
    # the positions are the same samples, only their stamps move
    for k in clean.samples:
        assert np.array_equal(clean.samples[k], late.samples[k])
    stamps = {}
    for name, sim in (("clean", clean), ("late", late)):
        msgs = mcap_messages(sim)
        sp = np.array([t for topic, t, _ in msgs if topic == TOPIC_SPEEDS])
        cl = np.array([t for topic, t, _ in msgs if topic == TOPIC_CLUTCH])
        stamps[name] = (sp, cl)
    assert np.array_equal(stamps["clean"][0], stamps["late"][0])
    shift = stamps["late"][1] - stamps["clean"][1]
    assert np.all(shift == round(offset_ms * 1e6))
    assert np.all(stamps["late"][1] - stamps["late"][0] == round((0.003 + offset_ms * 1e-3) * 1e9))
    rec_c, rec_l = to_recording(clean), to_recording(late)
    assert_allclose(
        rec_l.streams[units.CLUTCH_POSITION].t - rec_c.streams[units.CLUTCH_POSITION].t,
        offset_ms * 1e-3,
        atol=1e-12,
    )
    assert late.truth["departures"]["clock_offset_s"] == offset_ms * 1e-3


def test_clutch_curve_off_in_the_physics_not_in_the_bed(tmp_path: Path) -> None:
    cfg = one(clutch_scale=1.05, kiss_offset_mm=0.15)
    c = true_clutch(cfg)
    assert_allclose(c.coefficients, [1.05 * k for k in ClutchCurve().coefficients])
    assert c.kiss_point_mm == 10.15
    sim = simulate(cfg)
    clean = simulate(one())
    st, st0 = sim.truth["startups"][0], clean.truth["startups"][0]
    # the same breakaway torque at the true curve's position
    assert_allclose(st["clutch_torque_breakaway_nm"], st0["clutch_torque_breakaway_nm"])
    assert_allclose(c.torque_nm(st["x_breakaway_mm"]), st["clutch_torque_breakaway_nm"])
    tb = st["clutch_torque_breakaway_nm"]
    assert_allclose(
        st["x_breakaway_mm"] - st0["x_breakaway_mm"],
        c.position_mm(tb) - ClutchCurve().position_mm(tb),
    )
    assert abs(st["x_breakaway_mm"] - st0["x_breakaway_mm"]) > 0.05
    assert sim.truth["clutch"]["kiss_point_mm"] == 10.15
    assert sim.truth["departures"]["nominal_clutch"]["kiss_point_mm"] == 10.0
    # the simulated clutch torque is the true curve's at the actuator position
    hi, _ = _integrate(cfg)
    m = (hi["tc"] > 1) & (hi["wo"] > 0) & ~slip(hi, st, -0.5)
    m &= (hi["t"] > st["t_ramp_start_s"]) & (hi["t"] < st["t_lockup_s"] - 0.01)
    assert_allclose(hi["tc"][m], c.torque_nm(hi["x"][m]), rtol=2e-3, atol=0.05)
    # the bed keeps the nominal curve
    from amtlog.simulate import bed_toml

    p = tmp_path / "bed.toml"
    p.write_text(bed_toml(cfg))
    bed = load_bed(p)
    assert bed.clutch.coefficients == ClutchCurve().coefficients
    assert bed.clutch.kiss_point_mm == 10.0


def test_efficiency_falls_with_torque() -> None:
    cfg = one(2, efficiency_slope=0.05)
    hi, ev = _integrate(cfg)
    st = ev["startups"][0]
    m = slip(hi, st)
    eta = hi["to"][m] / (10.62 * hi["tc"][m])
    assert_allclose(eta, 0.9 - 0.05 * hi["tc"][m] / 600.0, rtol=1e-12)
    # the breakaway: eta(T) * i * T = load
    tb = st["clutch_torque_breakaway_nm"]
    assert_allclose((0.9 - 0.05 * tb / 600.0) * 10.62 * tb, LOAD)
    assert_allclose(st["efficiency_at_breakaway"], 0.9 - 0.05 * tb / 600.0)
    assert st["efficiency"] == 0.9


@pytest.mark.parametrize("kind", GLITCH_KINDS)
@pytest.mark.parametrize("channel", GLITCH_CHANNELS)
def test_glitches_placed_in_the_slip(kind: str, channel: str) -> None:
    cfg = replace(
        one(glitches=2, glitch_kind=kind, glitch_channel=channel),
        startups=(StartupSpec(1, LOAD), StartupSpec(3, 1000.0)),
    )
    sim = simulate(cfg)
    clean = simulate(replace(cfg, departures=Departures()))
    v, v0 = sim.samples[channel], clean.samples[channel]
    changed = np.nonzero(v != v0)[0]
    listed = []
    for st in sim.truth["startups"]:
        assert len(st["glitches"]) == 2
        for g in st["glitches"]:
            j = g["sample_index"]
            listed.append(j)
            assert st["t_breakaway_s"] < g["t_s"] == sim.t[j] < st["t_lockup_s"]
            assert g["clean_value_rpm"] == v0[j]
            want = {"65535": 65535.0, "zero": 0.0, "spike": v0[j] + 200.0}[kind]
            assert v[j] == g["value_rpm"] == want
            assert g["channel"] == channel and g["kind"] == kind
    # nothing else touched
    assert sorted(listed) == changed.tolist()
    for k in sim.samples:
        if k != channel:
            assert np.array_equal(sim.samples[k], clean.samples[k])


def test_sensor_departures_without_running_the_physics_again() -> None:
    base = SimConfig(startups=(StartupSpec(1, LOAD), StartupSpec(2, 900.0)), seed=8)
    clean = simulate(base)
    for changes in (
        {"clock_offset_s": 0.04},
        {"glitches": 1, "glitch_kind": "spike", "glitch_channel": units.INPUT_SPEED},
        {"speed_quantum_rpm": 1.0},
    ):
        direct = simulate(replace(base, departures=Departures(**changes)))
        reused = with_sensor_departures(clean, **changes)
        assert reused.config == direct.config
        assert reused.truth == direct.truth
        for k in direct.samples:
            assert np.array_equal(reused.samples[k], direct.samples[k])
    assert "glitches" not in clean.truth["startups"][0]  # the clean one is left as it was
    with pytest.raises(ValueError, match="not a sensor departure"):
        with_sensor_departures(clean, viscous_frac=0.1)


def test_speeds_logged_with_a_quantum_lie_on_its_lattice_and_nothing_else_moves() -> None:
    base = SimConfig(startups=(StartupSpec(1, LOAD),), seed=8)
    clean = simulate(base)
    rounded = with_sensor_departures(clean, speed_quantum_rpm=0.5)
    for k in clean.samples:
        if k in (units.MOTOR_SPEED, units.INPUT_SPEED, units.OUTPUT_SPEED):
            v = rounded.samples[k]
            assert np.array_equal(v, np.round(v / 0.5) * 0.5)
            assert np.abs(v - clean.samples[k]).max() <= 0.25
            assert not np.array_equal(v, clean.samples[k])
        else:
            assert np.array_equal(rounded.samples[k], clean.samples[k])
    with pytest.raises(ValueError, match="rounded speeds"):
        with_sensor_departures(rounded, clock_offset_s=0.01)


def test_tile_shifts_glitches() -> None:
    sim = simulate(one(glitches=1))
    long = tile(sim, 2)
    g0 = long.truth["startups"][0]["glitches"][0]
    g1 = long.truth["startups"][1]["glitches"][0]
    assert g1["sample_index"] == g0["sample_index"] + sim.t.size
    assert long.samples[units.OUTPUT_SPEED][g1["sample_index"]] == 65535.0
    assert_allclose(long.t[g1["sample_index"]], g1["t_s"])


def test_cli_departures_in_truth_and_nominal_bed(tmp_path: Path) -> None:
    out = tmp_path / "run.mcap"
    bed = tmp_path / "bed.toml"
    r = CliRunner().invoke(
        cli,
        [
            "simulate", str(out), "--startups", "2", "--compliance-hz", "4",
            "--viscous-frac", "0.15", "--clock-offset-ms", "30", "--clutch-scale", "1.05",
            "--kiss-offset-mm", "0.15", "--efficiency-slope", "0.05", "--glitches", "1",
            "--glitch-kind", "zero", "--glitch-channel", "input_speed", "--bed-out", str(bed),
        ],
    )  # fmt: skip
    assert r.exit_code == 0, r.output
    truth = json.loads((tmp_path / "run.truth.json").read_text())
    d = truth["departures"]
    assert d["compliance_hz"] == 4.0 and d["viscous_frac"] == 0.15
    assert d["clock_offset_ms"] == 30.0 and d["clutch_scale"] == 1.05
    assert d["kiss_offset_mm"] == 0.15 and d["efficiency_slope"] == 0.05
    assert d["glitch_channel"] == "input_speed" and d["glitch_kind"] == "zero"
    assert all(len(s["glitches"]) == 1 and "mode_hz" in s for s in truth["startups"])
    assert load_bed(bed).clutch == ClutchCurve()


def test_cli_clean_truth_has_no_departures(tmp_path: Path) -> None:
    out = tmp_path / "run.csv"
    r = CliRunner().invoke(cli, ["simulate", str(out), "--startups", "1"])
    assert r.exit_code == 0, r.output
    assert "departures" not in json.loads((tmp_path / "run.truth.json").read_text())


def test_cli_bad_departure_is_a_usage_error(tmp_path: Path) -> None:
    r = CliRunner().invoke(cli, ["simulate", str(tmp_path / "x.mcap"), "--compliance-hz", "0"])
    assert r.exit_code == 2
    assert "--compliance-hz" in r.output
    assert not (tmp_path / "x.mcap").exists()


def test_cli_help_shows_departure_examples() -> None:
    r = CliRunner().invoke(cli, ["simulate", "--help"])
    for opt in ("--compliance-hz 4", "--viscous-frac", "--clock-offset-ms", "--glitch-kind"):
        assert opt in r.output


def test_clock_offset_in_a_csv_moves_the_position_column(tmp_path: Path) -> None:
    import polars as pl

    from amtlog.simulate import write_csv

    clean, late = simulate(one()), simulate(one(clock_offset_s=0.03))
    write_csv(clean, tmp_path / "clean.csv")
    write_csv(late, tmp_path / "late.csv")
    a = pl.read_csv(tmp_path / "clean.csv")[units.CLUTCH_POSITION].to_numpy()
    b = pl.read_csv(tmp_path / "late.csv")[units.CLUTCH_POSITION].to_numpy()
    # a row holds the position stamped with its time: sampled 30 ms (3 rows) earlier
    assert_allclose(b[3:-3], a[:-6], atol=1e-9)
    assert not np.allclose(b[3:-3], a[3:-3])
