"""The C kernel (amtlog/_jointfit.c) against its numpy reference (amtlog.estimate.kernels)."""

from __future__ import annotations

import math
import os
import shutil
from dataclasses import replace
from typing import Any

import numpy as np
import polars as pl
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from slips import slips_of

from amtlog import estimate, units
from amtlog.config import Bed
from amtlog.estimate import (
    Readings,
    StartupEstimate,
    estimate_recording,
    kernels,
    loadmodel,
    readings,
    stribeck,
)
from amtlog.recording import Recording, Stream
from amtlog.segment import find_startups
from amtlog.simulate import (
    Departures,
    SimConfig,
    Simulation,
    StartupSpec,
    simulate,
    to_recording,
    with_sensor_departures,
)

if os.environ.get("AMTLOG_PURE_PYTHON"):
    # `make test` runs the whole suite a second time on the numpy backend; the C one is off
    pytest.skip("AMTLOG_PURE_PYTHON=1: the C fit is not loaded", allow_module_level=True)
if kernels.C_MODULE is None:
    # the build is optional (setup.py) only for machines without a C compiler; where there is
    # one, a C fit that was not built is a fault to see, not to skip
    if shutil.which("cc") or shutil.which("gcc"):
        raise AssertionError(
            "amtlog._jointfit was not built though a C compiler is here: "
            "reinstall with `pip install -e .` and read its build log"
        )
    pytest.skip("no C compiler: the numpy fit runs instead", allow_module_level=True)

C = kernels.kernels()["C"]


def _both(
    sim: Simulation, bed: Bed, monkeypatch: pytest.MonkeyPatch, detail: bool
) -> list[tuple[StartupEstimate, StartupEstimate]]:
    rec = to_recording(sim)
    monkeypatch.setattr(kernels, "KERNEL", kernels.NUMPY)
    py = estimate_recording(rec, bed, detail=detail)
    monkeypatch.setattr(kernels, "KERNEL", C)
    c = estimate_recording(rec, bed, detail=detail)
    return list(zip(py.startups, c.startups, strict=True))


FIELDS = (
    "inertia_kgm2", "load_torque_nm", "t_breakaway_s", "clutch_position_breakaway_mm",
)  # fmt: skip


def _same(a: StartupEstimate, b: StartupEstimate) -> None:
    assert a.status == b.status == "ok"
    assert a.breakaway_constrained == b.breakaway_constrained
    assert a.observations == b.observations
    assert a.warnings == b.warnings
    for f in FIELDS:
        assert getattr(b, f) == pytest.approx(getattr(a, f), rel=1e-9, abs=1e-12), f
    assert b.inertia_ci95_kgm2 == pytest.approx(a.inertia_ci95_kgm2, rel=1e-9)
    assert b.load_torque_ci95_nm == pytest.approx(a.load_torque_ci95_nm, rel=1e-9)


def test_c_fit_is_the_numpy_fit(
    two_gear_sim: Simulation, default_bed: Bed, monkeypatch: pytest.MonkeyPatch
) -> None:
    pairs = _both(two_gear_sim, default_bed, monkeypatch, detail=False)
    assert len(pairs) == 2
    for a, b in pairs:
        assert a.breakaway_constrained  # the constrained branch
        _same(a, b)


def test_c_fit_is_the_numpy_fit_when_the_constraint_is_refused(
    default_bed: Bed, monkeypatch: pytest.MonkeyPatch
) -> None:
    # static friction 30 % above the running load: the likelihood-ratio test refuses the
    # breakaway constraint, and the three-parameter fit is the one returned (the constant load
    # model, so that the C core is what is compared: auto would try the numpy models too)
    sim = simulate(SimConfig(startups=(StartupSpec(1, 1285.2, breakaway_nm=1285.2 * 1.3),), seed=2))
    bed = replace(default_bed, load_model="constant")
    [(a, b)] = _both(sim, bed, monkeypatch, detail=False)
    assert a.breakaway_constrained is False
    assert a.model_mismatch is True
    assert any("static or Stribeck friction" in w for w in a.warnings)
    _same(a, b)


def test_c_fit_gives_the_same_history(
    two_gear_sim: Simulation, default_bed: Bed, monkeypatch: pytest.MonkeyPatch
) -> None:
    for a, b in _both(two_gear_sim, default_bed, monkeypatch, detail=True):
        assert a.history is not None and b.history is not None
        assert a.history.columns == b.history.columns
        assert a.history.height == b.history.height
        for col in ("inertia_rls_kgm2", "load_torque_rls_nm", "inertia_lo_kgm2"):
            x, y = a.history[col].to_numpy(), b.history[col].to_numpy()
            ok = np.isfinite(x)
            assert np.array_equal(ok, np.isfinite(y)), col
            np.testing.assert_allclose(y[ok], x[ok], rtol=1e-8, err_msg=col)


def test_c_fit_refuses_what_is_not_a_float64_array() -> None:
    ok = np.ones(8)
    args: list[object] = [ok, ok, ok, ok, ok, ok, *([1.0] * 11), False]
    assert kernels.C_MODULE is not None
    bad = list(args)
    bad[0] = np.ones(8, dtype=np.float32)
    with pytest.raises(TypeError, match="t_edge"):
        kernels.C_MODULE.fit(*bad)
    short = list(args)
    short[2] = np.ones(7)
    with pytest.raises(ValueError, match="lengths"):
        kernels.C_MODULE.fit(*short)


def _rec_with(streams: dict[str, Stream]) -> Recording:
    return Recording("<test>", "csv", 0.01, pl.DataFrame(), streams, ())


def _same_table(a: Readings, b: Readings) -> None:
    assert a.table.shape == b.table.shape
    np.testing.assert_array_equal(a.table, b.table)  # nan where nan: the same readings


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    with_input=st.booleans(),
    lo=st.floats(0.0, 1.0),
    span=st.floats(0.0, 2.0),
)
def test_c_readings_are_the_numpy_readings(
    seed: int, with_input: bool, lo: float, span: float
) -> None:
    # speeds that rise and fall, repeat, stop: the readings' time order is not the sample order
    rng = np.random.default_rng(seed)
    streams = {}
    for name in (units.OUTPUT_SPEED, units.INPUT_SPEED)[: 1 + with_input]:
        n = int(rng.integers(0, 200))
        t = np.cumsum(rng.uniform(0.001, 0.03, n))
        v = np.round(rng.choice([0.0, 1.0, 50.0, 800.0], n) * rng.uniform(0, 1, n), 1)
        v[rng.uniform(0, 1, n) < 0.3] = 0.0
        streams[name] = Stream(t, np.repeat(v[::2], 2)[:n] if n % 3 == 0 else v)
    rec = _rec_with(streams)
    bed = Bed()
    a = readings.output_speed_readings_numpy(rec, bed, 14.28, lo, lo + span)
    b = C.readings(rec, bed, 14.28, lo, lo + span)
    _same_table(a, b)


def test_c_readings_of_a_simulated_startup(two_gear_sim: Simulation, default_bed: Bed) -> None:
    rec = to_recording(two_gear_sim)
    for s in find_startups(rec, default_bed):
        a = readings.output_speed_readings_numpy(rec, default_bed, 14.28, s.t_start_s, s.t_end_s)
        b = C.readings(rec, default_bed, 14.28, s.t_start_s, s.t_end_s)
        assert a.table.shape[1] > 100
        _same_table(a, b)
        assert set(b.source.tolist()) == {"output", "input"}


@pytest.mark.parametrize("load_nm", [None, 1285.2])
def test_c_paper_recipe_is_the_numpy_one(
    two_gear_sim: Simulation, default_bed: Bed, load_nm: float | None
) -> None:
    # the same numbers from either kernel, and with or without the history (numpy's RLS)
    rec = to_recording(two_gear_sim)
    clutch = default_bed.clutch
    for s in find_startups(rec, default_bed):
        ratio, eta = default_bed.ratios[s.gear], default_bed.efficiency[s.gear]
        w = rec.window(s.t_start_s - 1.0, s.t_end_s)
        py = estimate.paper_estimate(w, s, clutch, eta, ratio, load_nm, True, kernels.NUMPY)
        c = estimate.paper_estimate(w, s, clutch, eta, ratio, load_nm, False, C)
        c_hist = estimate.paper_estimate(w, s, clutch, eta, ratio, load_nm, True, C)
        assert c.history is None and py.history is not None and c_hist.history is not None
        assert (c_hist.load_torque_nm, c_hist.inertia_kgm2) == (c.load_torque_nm, c.inertia_kgm2)
        assert c.observations == py.observations > 20
        assert c.load_torque_nm == pytest.approx(py.load_torque_nm, rel=1e-12)
        assert c.inertia_kgm2 == pytest.approx(py.inertia_kgm2, rel=1e-9)
        # the history ends at the estimate
        assert py.history["inertia_rls_kgm2"][-1] == pytest.approx(c.inertia_kgm2, rel=1e-9)


def test_c_paper_recipe_with_too_few_updates(two_gear_sim: Simulation, default_bed: Bed) -> None:
    rec = to_recording(two_gear_sim)
    s = find_startups(rec, default_bed)[0]
    assert s.t_half_engagement_s is not None
    # lock-up moved to just after the half-engagement event: fewer than four speed updates
    short = replace(s, t_lockup_s=s.t_half_engagement_s + 0.02)
    w = rec.window(s.t_start_s - 1.0, s.t_end_s)
    for detail in (False, True):
        got = estimate.paper_estimate(w, short, default_bed.clutch, 0.9, 14.28, detail=detail)
        assert got.inertia_kgm2 is None and got.observations < 4


def _core_args(sim: Simulation, bed: Bed) -> tuple[Any, ...]:
    """The joint fit's arguments for the first start-up of ``sim``."""
    s = slips_of(sim, bed)[0]
    return (s.readings, s.xs, s.clutch, s.gain, s.t_ref, s.t_start, s.sigma_x)


@pytest.mark.parametrize("case", ["no position noise estimate", "clutch that never moves"])
def test_c_fit_and_numpy_fit_fail_alike(
    two_gear_sim: Simulation, default_bed: Bed, case: str
) -> None:
    # degenerate input: both say "no fit" (ok False), neither raises nor makes one up
    args = list(_core_args(two_gear_sim, default_bed))
    if case == "no position noise estimate":
        args[6] = float("nan")  # a nan random walk: numpy's maximum keeps it
    else:
        xs = args[1]
        args[1] = Stream(xs.t, np.full(xs.t.size, 5.0), xs.period_s)  # below the kiss point
    slip = loadmodel.Slip(*args)
    py = kernels.NUMPY.constant_fit(slip)
    c = C.constant_fit(slip)
    assert py.ok is False and c.ok is False
    assert c.p == py.p


def test_c_paper_recipe_keeps_a_nan_as_numpy_does(
    two_gear_sim: Simulation, default_bed: Bed
) -> None:
    rec = to_recording(two_gear_sim)
    s = find_startups(rec, default_bed)[0]
    w = rec.window(s.t_start_s - 1.0, s.t_end_s)
    t = w.frame[units.TIME].to_numpy()
    assert s.t_half_engagement_s is not None
    h = int(np.searchsorted(t, s.t_half_engagement_s))
    speed = w.frame[units.OUTPUT_SPEED].to_numpy().copy()
    speed[h + 30] = np.nan  # one sample without a number inside the slip
    w = replace(w, frame=w.frame.with_columns(pl.Series(units.OUTPUT_SPEED, speed)))
    got = [
        estimate.paper_estimate(w, s, default_bed.clutch, 0.9, 14.28, detail=d)
        for d in (True, False)
    ]
    assert got[0].observations == got[1].observations >= 4
    assert all(g.inertia_kgm2 is not None and math.isnan(g.inertia_kgm2) for g in got)


# --- the load models' fit at one clutch lag (loadmodel.Problem.fit: candidates, lag profile) --


MODEL_FIELDS = ("theta", "cov", "ssr", "residuals", "design")


def _model_slips(sim: Simulation, bed: Bed) -> list[loadmodel.Slip]:
    return slips_of(sim, bed)


def _same_model(
    a: loadmodel.ModelFit | None,
    b: loadmodel.ModelFit | None,
    rtol: float = 1e-9,
    t_rtol: float = 1e-12,
) -> None:
    assert a is not None and b is not None
    assert (a.viscous, a.constrained, a.lag_s, a.p) == (b.viscous, b.constrained, b.lag_s, b.p)
    for f in MODEL_FIELDS:
        x, y = np.asarray(getattr(a, f)), np.asarray(getattr(b, f))
        assert x.shape == y.shape, f
        # relative to the largest entry of each column (a whitened residual near 0 is no scale)
        scale = np.max(np.abs(x), axis=0) if x.ndim else abs(x)
        worst = float(np.max(np.abs(y - x) / scale))
        assert worst <= rtol, f"{f}: {worst:.2e}"
    assert b.t_breakaway_s == pytest.approx(a.t_breakaway_s, rel=t_rtol)
    assert b.clutch_position_breakaway_mm == pytest.approx(a.clutch_position_breakaway_mm, rel=1e-9)


@pytest.mark.parametrize("viscous", [False, True])
@pytest.mark.parametrize("constrained", [False, True])
def test_c_model_fit_is_the_numpy_fit(
    two_gear_sim: Simulation, default_bed: Bed, viscous: bool, constrained: bool
) -> None:
    # every load model of the candidates, at lags of the profile on either side of 0
    for slip in _model_slips(two_gear_sim, default_bed):
        for lag in (-0.05, 0.0, 0.02, 0.07):
            py = loadmodel.Problem(slip, lag).fit_numpy(viscous, constrained)
            c = C.model_fits([loadmodel.Problem(slip, lag)], viscous, constrained, 2)[0]
            _same_model(py, c)


def test_c_model_fit_with_one_refinement_and_a_viscous_load(default_bed: Bed) -> None:
    sim = simulate(SimConfig(startups=(StartupSpec(2, 1100.0),), seed=4))
    sim_v = simulate(
        SimConfig(
            startups=(StartupSpec(2, 1100.0),), seed=4, departures=Departures(viscous_frac=0.3)
        )
    )
    for slip in _model_slips(sim, default_bed) + _model_slips(sim_v, default_bed):
        for viscous in (False, True):
            py = loadmodel.Problem(slip).fit_numpy(viscous, True, refine=1)
            _same_model(py, C.model_fits([loadmodel.Problem(slip)], viscous, True, 1)[0])


@pytest.mark.parametrize("frac", [0.0, 0.3])
def test_c_stribeck_fit_is_the_numpy_fit(default_bed: Bed, frac: float) -> None:
    # the Stribeck profile's fits, at every w_s of its grid and one between, at two lags, on
    # clean start-ups and on a 30 % static excess.  The whitened design and the covariance to
    # 1e-8, the breakaway to 1e-10: they are that sensitive (the numpy fit's own design moves
    # by 2e-9 when its readings move by 2e-16)
    starts = (StartupSpec(1, 1285.2), StartupSpec(3, 1000.0, ramp_mm_s=0.8))
    sim = simulate(SimConfig(startups=starts, seed=5, departures=Departures(stribeck_frac=frac)))
    fitted = 0
    for slip in _model_slips(sim, default_bed):
        for lag in (0.0, 0.03):
            for w in (*stribeck.SPEEDS_RAD_S, 0.77):
                pb = loadmodel.Problem(slip, lag)
                py = stribeck.fit_at_numpy(pb, stribeck.Columns(pb), w)
                c = C.stribeck_fit(loadmodel.Problem(slip, lag), None, w)
                if py is None:
                    assert c is None
                    continue
                fitted += 1
                assert c is not None
                _same_model(py, c, rtol=1e-8, t_rtol=1e-10)
                assert c.inertia_kgm2 == pytest.approx(py.inertia_kgm2, rel=1e-9)
                # relative to the load at rest, T0 + dT (at a w_s far from the excess's, T0
                # alone can be a small difference of large terms)
                static = py.load_torque_nm + stribeck.excess_nm(py)
                assert c.load_torque_nm == pytest.approx(py.load_torque_nm, abs=1e-9 * static)
                assert c.stribeck_speed_rad_s == py.stribeck_speed_rad_s == w
    assert fitted > 40


def test_c_stribeck_fits_of_many_speeds_are_each_fit_alone(default_bed: Bed) -> None:
    # the profile's w_s in one call (the grid laid once, the Stribeck column anew for each):
    # bit for bit the fits one call each, at two lags, clean and with an excess
    starts = (StartupSpec(1, 1285.2), StartupSpec(3, 1000.0, ramp_mm_s=0.8))
    fitted = 0
    for frac in (0.0, 0.3):
        sim = simulate(
            SimConfig(startups=starts, seed=5, departures=Departures(stribeck_frac=frac))
        )
        for slip in _model_slips(sim, default_bed):
            for lag in (0.0, 0.03):
                pb = loadmodel.Problem(slip, lag)
                speeds = (*stribeck.SPEEDS_RAD_S, 0.77)
                many = C.stribeck_fits([(pb, stribeck.Columns(pb), w) for w in speeds])
                for w, f in zip(speeds, many, strict=True):
                    one = C.stribeck_fit(loadmodel.Problem(slip, lag), None, w)
                    assert (f is None) == (one is None)
                    if f is None or one is None:
                        continue
                    fitted += 1
                    for name in ("theta", "cov", "residuals", "design"):
                        assert np.array_equal(getattr(f, name), getattr(one, name)), name
                    assert (f.ssr, f.t_breakaway_s, f.clutch_position_breakaway_mm) == (
                        one.ssr,
                        one.t_breakaway_s,
                        one.clutch_position_breakaway_mm,
                    )
    assert fitted > 40
    with pytest.raises(ValueError, match="speeds must be positive"):
        C.stribeck_fits([(pb, stribeck.Columns(pb), 1.0), (pb, stribeck.Columns(pb), -1.0)])


def test_c_stribeck_score_is_the_numpy_score(default_bed: Bed) -> None:
    # the score test at the constrained constant fit: small (clean) and large (an excess)
    sims = [
        simulate(SimConfig(startups=(StartupSpec(1, 1285.2), StartupSpec(3, 1000.0)), seed=s,
                           departures=Departures(stribeck_frac=f)))
        for s, f in ((5, 0.0), (6, 0.0), (5, 0.15))
    ]  # fmt: skip
    scores = []
    for sim in sims:
        for slip in _model_slips(sim, default_bed):
            for lag in (0.0, 0.03):
                const = loadmodel.Problem(slip, lag).fit_numpy(False, True)
                assert const is not None
                py = stribeck.score_numpy(loadmodel.Problem(slip, lag), const)
                c = C.stribeck_score(loadmodel.Problem(slip, lag), const)
                assert c == pytest.approx(py, rel=1e-9, abs=1e-11)
                scores.append(py)
    assert min(scores) < stribeck.SCORE_LIMIT < max(scores)


def test_c_stribeck_functions_refuse_bad_arguments(
    two_gear_sim: Simulation, default_bed: Bed
) -> None:
    assert kernels.C_MODULE is not None
    (slip, *_) = _model_slips(two_gear_sim, default_bed)
    args = list(kernels._slip_args(slip))
    with pytest.raises(ValueError, match="positive"):
        kernels.C_MODULE.stribeck_fit(*args, 0.0, 0.0, 2, 3)
    with pytest.raises(TypeError, match="speeds"):
        kernels.C_MODULE.stribeck_score(*args, 0.0, 1.0, 1.0, 3.0, np.ones(3, dtype=np.float32))
    with pytest.raises(ValueError, match="speeds"):
        kernels.C_MODULE.stribeck_score(*args, 0.0, 1.0, 1.0, 3.0, np.ones(13))


@pytest.mark.parametrize("case", ["no position noise estimate", "clutch that never moves"])
def test_c_model_fit_and_numpy_fit_fail_alike(
    two_gear_sim: Simulation, default_bed: Bed, case: str
) -> None:
    (slip, *_) = _model_slips(two_gear_sim, default_bed)
    if case == "no position noise estimate":
        slip = replace(slip, sigma_x=float("nan"))
    else:
        xs = slip.xs
        slip = replace(slip, xs=Stream(xs.t, np.full(xs.t.size, 5.0), xs.period_s))
    for viscous in (False, True):
        for constrained in (False, True):
            assert loadmodel.Problem(slip).fit_numpy(viscous, constrained) is None
            assert C.model_fits([loadmodel.Problem(slip)], viscous, constrained, 2)[0] is None
    pb = loadmodel.Problem(slip)
    assert stribeck.fit_at_numpy(pb, stribeck.Columns(pb), 1.0) is None
    assert C.stribeck_fit(loadmodel.Problem(slip), None, 1.0) is None


def test_c_model_fit_refuses_bad_arguments(two_gear_sim: Simulation, default_bed: Bed) -> None:
    assert kernels.C_MODULE is not None
    ok = np.ones(8)
    args: list[object] = [ok, ok, ok, ok, ok, ok, *([1.0] * 11), False, True, 2, 3]
    bad = list(args)
    bad[4] = np.ones(8, dtype=np.float32)
    with pytest.raises(TypeError, match="x_t"):
        kernels.C_MODULE.model_fit(*bad)
    short = list(args)
    short[3] = np.ones(7)
    with pytest.raises(ValueError, match="lengths"):
        kernels.C_MODULE.model_fit(*short)
    none = list(args)
    none[19] = 0
    with pytest.raises(ValueError, match="refine"):
        kernels.C_MODULE.model_fit(*none)


@pytest.mark.parametrize(
    "departure",
    [{"viscous_frac": 0.2}, {"stribeck_frac": 0.3}, {"compliance_hz": 4.0}, {"clock": 0.03}],
)
def test_c_candidates_give_the_numpy_estimates(
    departure: dict[str, Any], monkeypatch: pytest.MonkeyPatch
) -> None:
    # start-ups that fail the whiteness test: every load model and both lag profiles run,
    # in C and in numpy, and choose the same model with the same estimates
    starts = (StartupSpec(1, 1285.2), StartupSpec(3, 1000.0, ramp_mm_s=0.8))
    if "clock" in departure:
        sim = with_sensor_departures(
            simulate(SimConfig(startups=starts, seed=5)), clock_offset_s=departure["clock"]
        )
    else:
        sim = simulate(SimConfig(startups=starts, seed=5, departures=Departures(**departure)))
    ran = []
    candidates = loadmodel.candidates

    def counted(make: Any) -> list[loadmodel.Candidate]:
        ran.append(1)
        return candidates(make)

    monkeypatch.setattr(loadmodel, "candidates", counted)
    pairs = _both(sim, Bed(), monkeypatch, detail=False)
    assert ran  # the candidates ran
    for a, b in pairs:
        assert (a.load_model, a.model_mismatch) == (b.load_model, b.model_mismatch)
        _same(a, b)
        for f in ("viscous_nms_rad", "clutch_lag_s"):
            x, y = getattr(a, f), getattr(b, f)
            assert (x is None) == (y is None), f
            if x is not None:
                assert y == pytest.approx(x, rel=1e-9, abs=1e-12), f


def test_c_glitches_are_the_numpy_glitches() -> None:
    # ramps, steps, constants, quantised noise, with error codes, spikes, nan and inf, at the
    # readings' and the clutch position's floors: the same samples, as the arithmetic is the same
    rng = np.random.default_rng(1)
    flagged = 0
    for trial in range(600):
        n = int(rng.integers(0, 300))
        shape = [
            np.cumsum(rng.normal(0.1, 0.05, n)), np.round(rng.normal(0, 1, n), 1),
            np.full(n, 3.0), np.linspace(0, 10, n) + rng.normal(0, 0.01, n),
            rng.integers(0, 3, n).astype(float),
        ][trial % 5]  # fmt: skip
        for _ in range(int(rng.integers(0, 6)) if n else 0):
            shape[rng.integers(0, n)] = rng.choice([65535.0, 0.0, -50.0, np.nan, np.inf])
        for floor, rel in ((0.2, 0.05), (0.3, 0.0), (0.0, 0.0)):
            with np.errstate(all="ignore"):  # the nan and inf samples
                want = kernels.NUMPY.glitches(shape, floor, rel)
            got = C.glitches(shape, floor, rel)
            assert got.dtype == want.dtype and np.array_equal(got, want), (trial, floor, rel)
            flagged += int(want.any())
    assert flagged > 300


def test_c_diagnostics_are_the_numpy_diagnostics() -> None:
    # white, AR(1) and oscillating residuals at irregular instants, constant residuals and a
    # constant input, the joint fit's band and wider ones: the same fields to 1e-10
    rng = np.random.default_rng(2)
    for trial in range(300):
        n = int(rng.integers(4, 500))
        t = np.sort(rng.uniform(0, rng.uniform(0.3, 8), n)) + rng.uniform(0, 100)
        e = rng.normal(0, 1, n)
        if trial % 5 == 1:
            for i in range(1, n):
                e[i] += 0.8 * e[i - 1]
        elif trial % 5 == 2:
            e += 2 * np.sin(2 * np.pi * rng.uniform(1, 20) * t)
        elif trial % 10 == 3:
            e = np.full(n, 0.5)
        u = np.cumsum(rng.normal(0, 1, n)) if trial % 7 else np.full(n, 2.0)
        band = (1.5, 15.0) if trial % 3 else (0.0, float(rng.uniform(0.5, 40)))
        want, got = kernels.NUMPY.diagnose(e, t, u, 2, band), C.diagnose(e, t, u, 2, band)
        for key, x in want.to_json().items():
            y = got.to_json()[key]
            if isinstance(x, int) or x is None:
                assert y == x, (trial, key)
            else:
                assert y == pytest.approx(x, rel=1e-10, abs=1e-300), (trial, key)


def test_c_hac_cov_is_the_numpy_one(default_bed: Bed) -> None:
    # the Newey-West covariance: random designs of 1-4 columns (correlated, AR(1) scores) and
    # every load model's whitened design and residuals on simulated start-ups, clean and with
    # a viscous or Stribeck load.  To 1e-8 of the matrix's largest element: X^T X is
    # ill-conditioned (its inverse moves by 1e-9 when X moves by 1e-16)
    rng = np.random.default_rng(3)
    for trial in range(200):
        p = int(rng.integers(1, 5))
        n = int(rng.integers(p + 2, 400))
        x = rng.normal(size=(n, p)) @ rng.normal(size=(p, p)) + rng.normal(size=p)
        e = rng.normal(size=n)
        if trial % 2:
            for i in range(1, n):
                e[i] += 0.9 * e[i - 1]
        want, got = kernels.NUMPY.hac_cov(x, e), C.hac_cov(x, e)
        assert np.max(np.abs(got - want)) <= 1e-8 * np.max(np.abs(want)), trial
    fits = 0
    for dep in (Departures(), Departures(viscous_frac=0.3), Departures(stribeck_frac=0.2)):
        sim = simulate(SimConfig(startups=(StartupSpec(2, 1100.0),), seed=4, departures=dep))
        for slip in _model_slips(sim, default_bed):
            pb = loadmodel.Problem(slip, 0.01)
            for f in (pb.fit_numpy(v, c) for v in (False, True) for c in (False, True)):
                if f is None:
                    continue
                fits += 1
                want = kernels.NUMPY.hac_cov(f.design, f.residuals)
                got = C.hac_cov(f.design, f.residuals)
                assert np.max(np.abs(got - want)) <= 1e-8 * np.max(np.abs(want))
                for g in f.gradients().values():  # the variances the intervals take
                    assert g @ got @ g == pytest.approx(g @ want @ g, rel=1e-9)
    assert fits >= 6


def test_c_hac_cov_fails_as_numpy_does() -> None:
    rng = np.random.default_rng(4)
    x = rng.normal(size=(40, 3))
    for bad_x, e in ((x[:4], rng.normal(size=4)), (x, rng.normal(size=39))):
        # too few observations, or lengths that differ
        with pytest.raises(ValueError, match=r"design must be|observations"):
            kernels.NUMPY.hac_cov(bad_x, e)
        with pytest.raises(ValueError, match=r"design must be|observations"):
            C.hac_cov(bad_x, e)
    singular = np.column_stack([x[:, :2], x[:, 0]])
    with pytest.raises(np.linalg.LinAlgError):
        kernels.NUMPY.hac_cov(singular, rng.normal(size=40))
    with pytest.raises(np.linalg.LinAlgError):
        C.hac_cov(singular, rng.normal(size=40))
    # scores that vanish on a stretch: C leaves the rank-deficient lstsq to numpy
    e = rng.normal(size=40)
    e[:38] = 0.0
    assert np.array_equal(C.hac_cov(x, e), kernels.NUMPY.hac_cov(x, e))


def test_a_c_module_built_from_older_sources_is_not_used(monkeypatch: pytest.MonkeyPatch) -> None:
    # an editable install whose _jointfit.c moved on without a rebuild: the module lacks a
    # function the kernel calls; numpy runs instead and --version says why (an outside trial
    # got exit 70, "module 'amtlog._jointfit' has no attribute 'model_fit'")
    import sys
    import types

    import amtlog
    from amtlog.estimate import kernels

    old = types.ModuleType("amtlog._jointfit")
    for name in ("fit", "readings", "paper"):
        setattr(old, name, lambda *a: None)
    monkeypatch.delenv("AMTLOG_PURE_PYTHON", raising=False)
    monkeypatch.setitem(sys.modules, "amtlog._jointfit", old)
    monkeypatch.setattr(amtlog, "_jointfit", old, raising=False)
    monkeypatch.setattr(kernels, "C_STALE", "")
    assert kernels._load_c() is None
    assert "model_fit" in kernels.C_STALE and "reinstall" in kernels.C_STALE
