"""The paper's recipe gives the same numbers in C and in numpy on extreme inputs, so
``estimate --json`` (C, no history) and ``estimate --json --out`` (numpy, with the history)
agree (issue 17, item 5)."""

from __future__ import annotations

import functools
import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import polars as pl
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from amtlog import estimate, units
from amtlog.cli import main
from amtlog.config import Bed, ClutchCurve
from amtlog.estimate import kernels, paper
from amtlog.recording import Recording
from amtlog.segment import Startup, find_startups
from amtlog.simulate import SimConfig, StartupSpec, simulate, to_recording

pytestmark = pytest.mark.skipif(estimate.BACKEND != "C", reason="the C fit is not built")

SAMPLES = Path(__file__).resolve().parent.parent / "samples"


@functools.cache
def windows() -> list[tuple[Recording, Startup]]:
    """The start-ups of a simulated recording (1st and 3rd gear), each with its window."""
    cfg = SimConfig(startups=(StartupSpec(1, 1285.2, 1.0), StartupSpec(3, 1000.0, 0.8)), seed=5)
    rec = to_recording(simulate(cfg))
    return [(rec.window(s.t_start_s - 1.0, s.t_end_s), s) for s in find_startups(rec, Bed())]


@settings(
    max_examples=60,
    deadline=None,
    derandomize=True,
)
@given(
    which=st.integers(0, 1),
    scale=st.sampled_from([1e-6, 1e-3, 1.0, 1e3, 1e6, 1e9, 1e12]),
    speed_scale=st.sampled_from([1e-3, 1.0, 1e3, 1e6]),
    glitch=st.one_of(
        st.none(), st.tuples(st.floats(0.0, 1.0), st.sampled_from([65535.0, 0.0, -1e9]))
    ),
    ratio=st.sampled_from([0.01, 14.28, 1e4]),
    load=st.one_of(st.none(), st.floats(-1e9, 1e12, allow_nan=False)),
    x_glitch=st.one_of(st.none(), st.sampled_from([1e3, 1e5, 1e6])),
)
def test_c_and_numpy_agree_on_extreme_inputs(
    which: int,
    scale: float,
    speed_scale: float,
    glitch: tuple[float, float] | None,
    ratio: float,
    load: float | None,
    x_glitch: float | None,
) -> None:
    w, s = windows()[which]
    f = w.frame
    speed = f[units.OUTPUT_SPEED].to_numpy() * speed_scale
    if x_glitch is not None:  # one position glitch before half-engagement: a huge T_c there
        x = f[units.CLUTCH_POSITION].to_numpy().copy()
        x[5] = x_glitch
        f = f.with_columns(pl.Series(units.CLUTCH_POSITION, x))
    if glitch is not None:  # one sensor error value somewhere in the slip
        t = f[units.TIME].to_numpy()
        assert s.t_half_engagement_s is not None and s.t_lockup_s is not None
        i0, i1 = np.searchsorted(t, [s.t_half_engagement_s, s.t_lockup_s])
        speed = speed.copy()
        speed[int(i0 + glitch[0] * max(i1 - i0 - 1, 0))] = glitch[1]
    w = replace(w, frame=f.with_columns(pl.Series(units.OUTPUT_SPEED, speed)))
    c = ClutchCurve(coefficients=tuple(scale * x for x in Bed().clutch.coefficients))  # type: ignore[arg-type]
    py = estimate.paper_estimate(w, s, c, 0.9, ratio, load, False, kernels.NUMPY)
    cc = estimate.paper_estimate(w, s, c, 0.9, ratio, load, False, kernels.kernels()["C"])
    assert cc.observations == py.observations
    assert cc.load_torque_nm == pytest.approx(py.load_torque_nm, rel=1e-12)
    if py.inertia_kgm2 is None or cc.inertia_kgm2 is None:
        assert py.inertia_kgm2 is cc.inertia_kgm2 is None
    else:
        assert cc.inertia_kgm2 == pytest.approx(py.inertia_kgm2, rel=1e-9, abs=1e-300)


def test_window_sums_are_each_windows_own() -> None:
    """A window's sum is not a difference of a running sum that grew by 1e16 before it."""
    tc = np.concatenate([np.full(1000, 1e16), np.full(10, 1.0), [5.0]])
    k = np.array([999, 1004], dtype=np.int64)
    lidx = np.array([1004, 1010], dtype=np.int64)
    got = paper._window_sums(tc, k, lidx)
    assert got.tolist() == [4.0, 5.0]
    assert paper._window_sums(tc, np.array([3]), np.array([4])).tolist() == [0.0]  # empty


def test_estimate_json_and_out_give_the_same_numbers(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    args = ["estimate", str(SAMPLES / "new_clutch.mcap"), "--bed", str(SAMPLES / "bed.toml")]
    docs = []
    for extra in ([], ["--out", str(tmp_path / "res")]):
        for method in ("paper", "joint"):
            with pytest.raises(SystemExit) as e:
                main([*args, "--json", "--method", method, *extra])
            assert e.value.code == 0
            docs.append(json.loads(capsys.readouterr().out))
    for a, b in ((docs[0], docs[2]), (docs[1], docs[3])):
        sa, sb = a["recordings"][0]["startups"], b["recordings"][0]["startups"]
        for x, y in zip(sa, sb, strict=True):
            for key in ("inertia_kgm2", "inertia_paper_rls_kgm2", "load_torque_nm"):
                if x.get(key) is None:
                    assert y.get(key) is None
                else:
                    assert y[key] == pytest.approx(x[key], rel=1e-9), key
