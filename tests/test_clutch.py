"""Clutch stage: eq. (1) fits against known answers, kiss-point tests against simulated truth."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from amtlog import clutch
from amtlog.config import PAPER_COEFFICIENTS, ClutchCurve
from amtlog.errors import FitError
from amtlog.simulate import SimConfig, simulate, tone_wheel

PAPER = ClutchCurve()
SEEDS = 30


def calibration(seed: int, noise_nm: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """8 points over 50-400 N*m on the paper's curve, with Gaussian torque noise."""
    rng = np.random.default_rng(seed)
    x = np.array([PAPER.position_mm(t) for t in np.linspace(50.0, 400.0, 8)])
    return x, PAPER.torque_nm(x) + rng.normal(0.0, noise_nm, x.size)


def rms_error(fit: clutch.ClutchFit, x: np.ndarray) -> float:
    g = np.linspace(x.min(), x.max(), 400)
    return float(np.sqrt(np.mean((fit.torque_nm(g) - PAPER.torque_nm(g)) ** 2)))


# --- calibration points ---------------------------------------------------------------------


def test_paper_eq10_torque_at_1_8_mm_past_kiss() -> None:
    assert float(PAPER.torque_nm(11.8)) == pytest.approx(100.0, rel=0.01)


def test_exact_cubic_recovered_with_kiss_fixed() -> None:
    x = np.array([10.8, 11.4, 12.0, 12.7, 13.3])
    f = clutch.fit_points(x, PAPER.torque_nm(x), kiss_point_mm=10.0, friction=0.25)
    assert_allclose(f.coefficients, PAPER_COEFFICIENTS, rtol=1e-9)
    assert f.kiss_point_ci95_mm is None
    assert f.rmse_nm < 1e-9
    assert f.k_coefficients is not None
    assert_allclose(f.k_coefficients, np.array(PAPER_COEFFICIENTS) / 0.25, rtol=1e-9)


def test_exact_cubic_and_kiss_point_recovered_when_fitted() -> None:
    truth = ClutchCurve((12.0, 15.0, 1.5), kiss_point_mm=9.3)
    x = np.linspace(10.0, 12.5, 7)
    f = clutch.fit_points(x, truth.torque_nm(x))
    assert f.kiss_point_mm == pytest.approx(9.3, abs=1e-8)
    assert_allclose(f.coefficients, truth.coefficients, rtol=1e-7)
    assert f.kiss_point_ci95_mm is not None
    assert f.kiss_point_ci95_mm[0] <= 9.3 <= f.kiss_point_ci95_mm[1]
    assert not f.warnings


@pytest.mark.parametrize(("fixed", "limit"), [(True, 1.5), (False, 2.0)])
def test_accuracy_eight_noisy_points_over_30_seeds(fixed: bool, limit: float) -> None:
    # 30 seeds keep the file fast; benchmarks/clutch_accuracy.py runs 200 (docs/clutch.md)
    errs, covered = [], 0
    for seed in range(SEEDS):
        x, y = calibration(seed)
        f = clutch.fit_points(x, y, kiss_point_mm=10.0 if fixed else None)
        errs.append(rms_error(f, x))
        if f.kiss_point_ci95_mm is not None:
            covered += f.kiss_point_ci95_mm[0] <= 10.0 <= f.kiss_point_ci95_mm[1]
    errs_a = np.array(errs)
    # measured: fixed mean 0.53, 95th pct 0.97, max 1.41; free mean 0.57, 95th 1.01, max 1.39
    assert np.mean(errs_a < limit) >= 0.95
    if not fixed:
        assert covered / SEEDS >= 0.9  # measured 0.965 over 200


def test_curve_band_brackets_fit_and_is_zero_below_kiss() -> None:
    x, y = calibration(3)
    f = clutch.fit_points(x, y, kiss_point_mm=10.0)
    t, lo, hi = clutch.curve_band(f, np.array([9.0, 11.5, 12.0, 13.0]))
    assert t[0] == lo[0] == hi[0] == 0.0
    assert np.all(lo[1:] < t[1:]) and np.all(t[1:] < hi[1:])
    assert np.all(hi - lo < 8.0)


@pytest.mark.parametrize(
    ("x", "y", "kiss", "match"),
    [
        ([11.0, 12.0], [50.0, 150.0], 10.0, "need at least 4"),
        ([11.0, 11.5, 12.0, 12.5], [50.0, 100.0, 150.0, 210.0], None, "need at least 5"),
        ([11.0, 11.5, 12.0, 12.5, 13.0], [300.0, 250.0, 200.0, 120.0, 60.0], 10.0, "does not rise"),
        ([11.0, 11.5, 12.0, 12.5, 13.0], [300.0, 250.0, 200.0, 120.0, 60.0], None, "does not rise"),
        ([9.5, 11.5, 12.0, 12.5, 13.0], [40.0, 100.0, 150.0, 210.0, 280.0], 10.0, "below the kiss"),
    ],
)
def test_bad_points_raise_fit_error(
    x: list[float], y: list[float], kiss: float | None, match: str
) -> None:
    with pytest.raises(FitError, match=match):
        clutch.fit_points(x, y, kiss_point_mm=kiss)


def test_non_monotone_points_fall_back_to_constrained_fit_with_warning() -> None:
    # rises, then sags at the top: the free cubic would turn down inside the range
    x = np.array([11.0, 11.5, 12.0, 12.5, 13.0, 13.5])
    y = np.array([60.0, 140.0, 200.0, 230.0, 235.0, 236.0])
    f = clutch.fit_points(x, y, kiss_point_mm=10.0)
    assert f.warnings and "coefficients >= 0" in f.warnings[0]
    assert all(c >= 0 for c in f.coefficients)
    assert np.all(np.diff(f.torque_nm(np.linspace(10.0, 13.5, 50))) >= 0)


# --- kiss-point test ------------------------------------------------------------------------


def neutral_test(
    seed: int,
    wear_mm: float,
    ramp_mm_s: float,
    drag_nm: float,
    j_in: float = 0.135,
) -> tuple[dict[str, np.ndarray], float]:
    """Own generator: input shaft in neutral with Coulomb drag, tone wheel 40 teeth at 100 Hz.

    The shaft stays put until the clutch torque exceeds the drag; the readings are made with
    the simulator's tone-wheel model (mean over the last tooth period, held, 0 until 2 edges).
    """
    rng = np.random.default_rng(seed)
    c = ClutchCurve(wear_offset_mm=wear_mm)
    h = 2e-4
    t = np.arange(0.0, 12.0, h)
    x = np.minimum(c.kiss_point_mm - 1.0 + ramp_mm_s * t, c.kiss_point_mm + 6.0)
    w_motor = 150.0
    tcs = c.torque_nm(x).tolist()
    wl = [0.0] * t.size
    for i in range(1, t.size):
        tc = tcs[i - 1]
        wi = wl[i - 1]
        if wi <= 0.0 and tc <= drag_nm:
            continue
        wl[i] = min(w_motor, max(0.0, wi + (tc - drag_nm) / j_in * h))
    w = np.asarray(wl)
    ts = np.arange(0.0, 12.0 - 0.01, 0.01)
    v = tone_wheel(t, w, 40, ts, float(rng.uniform(0, 2 * math.pi))) * 30.0 / math.pi
    xs = np.round((np.interp(ts, t, x) + rng.normal(0, 0.005, ts.size)) / 0.01) * 0.01
    return {"t": ts, "x": xs, "v": v}, c.engage_mm


@pytest.mark.parametrize(
    ("seed", "wear", "ramp", "drag"),
    [(0, 0.0, 0.2, 1.0), (1, 0.25, 0.3, 2.0), (2, 0.5, 0.5, 3.0), (3, 0.8, 0.35, 1.5)],
)
def test_kiss_point_own_generator_with_inertia_known(
    seed: int, wear: float, ramp: float, drag: float
) -> None:
    d, truth = neutral_test(seed, wear, ramp, drag)
    k = clutch.find_kiss_point(d["t"], d["x"], d["t"], d["v"], 40, inertia_kgm2=0.135)
    assert abs(k.kiss_point_mm - truth) < 0.03
    assert k.wear_offset_mm == pytest.approx(k.kiss_point_mm - 10.0)
    assert k.drag_nm == pytest.approx(drag, abs=0.3)
    # the tone wheel alone shows it far later
    assert k.first_reading_mm - truth > 0.1


def test_kiss_point_without_inertia_is_where_the_shaft_turns() -> None:
    d, truth = neutral_test(5, 0.3, 0.3, 2.0)
    k = clutch.find_kiss_point(d["t"], d["x"], d["t"], d["v"], 40)
    onset_truth = PAPER.position_mm(2.0) - 10.0 + truth  # where T_c exceeds the drag
    assert abs(k.onset_mm - onset_truth) < 0.03
    assert k.kiss_point_mm == pytest.approx(k.onset_mm, abs=1e-3)
    assert any("inertia not given" in w for w in k.warnings)


def test_kiss_point_never_turning_raises() -> None:
    d, _ = neutral_test(0, 0.0, 0.3, 2.0)
    with pytest.raises(FitError, match="never turns"):
        clutch.find_kiss_point(d["t"], d["x"], d["t"], np.zeros_like(d["v"]), 40)


def test_several_kiss_tests_in_lead_simulator_recording() -> None:
    from amtlog.recording import Recording, Stream

    sim = simulate(SimConfig(startups=(), kiss_tests=3, clutch=ClutchCurve(wear_offset_mm=0.35)))
    s = sim.samples
    streams = {
        name: Stream(sim.t + (0.003 if name == "clutch_position" else 0.0), s[name])
        for name in ("clutch_position", "input_speed", "gear")
    }
    import polars as pl

    rec = Recording("sim", "mcap", 0.01, pl.DataFrame({"time": sim.t}), streams, ())
    res = clutch.find_kiss_tests(rec, PAPER, 40, inertia_kgm2=0.135, max_wear_offset_mm=1.0)
    assert len(res.tests) == 3
    for k in res.tests:
        assert k.wear_offset_mm is not None
        assert abs(k.wear_offset_mm - 0.35) < 0.03
    assert res.trend is not None and res.trend.points == 3
    # the same clutch in all three: no meaningful trend
    assert abs(res.trend.offset_mm_per_s) < 1e-3


def test_wear_trend_known_line_and_limit() -> None:
    w = clutch.fit_wear_trend([0.0, 1e5, 2e5, 3e5], [0.1, 0.2, 0.3, 0.4], [0, 100, 200, 300], 0.6)
    assert w.offset_mm_per_s == pytest.approx(1e-6)
    assert w.t_limit_s == pytest.approx(5e5)
    assert w.startups_limit == pytest.approx(500.0)
    flat = clutch.fit_wear_trend([0.0, 1.0, 2.0], [0.3, 0.3, 0.29], None, 0.6)
    assert flat.t_limit_s is None and flat.startups_limit is None
    with pytest.raises(FitError):
        clutch.fit_wear_trend([0.0], [0.1])
