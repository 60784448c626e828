"""The one seam between C and numpy.

The hot loops of the estimators exist twice: in C (amtlog/_jointfit.c, built by setup.py on
install) and in numpy (the reference, and what runs where no compiler was at hand).  This module
chooses one **once, at import**, as :data:`KERNEL`, and every estimator calls through it, with
or without ``--out``:

* ``readings``: both tone wheels' readings of a start-up as output-shaft speeds;
* ``glitches``: the glitch samples of a signal (:func:`amtlog.outliers.glitches`: each
  wheel's readings and the clutch position of every start-up);
* ``diagnose``: the residual diagnostics of a fit (:func:`amtlog.diagnostics.diagnose`);
* ``hac_cov``: the Newey-West covariance of a fit's parameters
  (:func:`amtlog.diagnostics.newey_west_cov`: every chosen fit's intervals, and the Stribeck
  profile's);
* ``constant_fit``: the constant-load joint fit (:class:`amtlog.estimate.core.CoreFit`);
* ``model_fits``: load models' fits at clutch lags (:meth:`loadmodel.Problem.fit`: the
  load-model candidates and the clutch-lag profile);
* ``stribeck_fit``: the breakaway-constrained Stribeck fit at one w_s
  (:func:`amtlog.estimate.stribeck.fit_at`), and ``stribeck_fits`` at many (the Stribeck
  profile: :func:`amtlog.estimate.stribeck.fit_many`);
* ``stribeck_score``: the score test for a Stribeck excess (:func:`amtlog.estimate.stribeck.score`,
  on every start-up whose constant fit passes the residual tests);
* ``paper``: the paper's recipe, eqs. (2)-(9), without its history.

``AMTLOG_PURE_PYTHON=1`` in the environment chooses numpy even where C was built (the test
suite runs once each way: ``make test``).  ``amtlog --version`` says which one runs;
:data:`BACKEND` is ``"C"`` or ``"numpy"``.
"""

from __future__ import annotations

import os
from types import ModuleType
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np
from numpy.typing import NDArray

from amtlog import diagnostics, outliers, units
from amtlog.config import Bed
from amtlog.estimate import loadmodel as lm
from amtlog.estimate.core import CoreFit, constant_fit_numpy
from amtlog.estimate.paper import PAPER_N_INIT, PaperInputs, PaperResult, paper_numpy
from amtlog.estimate.readings import Readings, output_speed_readings_numpy
from amtlog.recording import Recording

if TYPE_CHECKING:  # stribeck calls through this module
    from amtlog.estimate.stribeck import Columns

FloatArray = NDArray[np.float64]
Band = tuple[float, float]  # Hz


class Kernel(Protocol):
    """What the estimators need from an implementation (numpy or C)."""

    name: str

    def readings(
        self, rec: Recording, bed: Bed, ratio: float, t_lo: float, t_hi: float
    ) -> Readings:
        """Both tone wheels' readings in (t_lo, t_hi] as output-shaft speeds, in time order."""
        ...

    def glitches(self, v: FloatArray, floor: float, rel_floor: float) -> NDArray[np.bool_]:
        """Which samples of ``v`` are glitches (:func:`amtlog.outliers.glitches` with its
        default test)."""
        ...

    def diagnose(
        self, resid: FloatArray, t: FloatArray, u: FloatArray, n_params: int, band: Band
    ) -> diagnostics.ResidualDiagnostics:
        """:func:`amtlog.diagnostics.diagnose` with the oscillation band ``band`` (Hz)."""
        ...

    def hac_cov(self, design: FloatArray, resid: FloatArray) -> FloatArray:
        """``diagnostics.newey_west_cov(design, resid).cov_hac``, its errors too."""
        ...

    def constant_fit(self, slip: lm.Slip) -> CoreFit:
        """The constant-load joint fit (docs/method.md), its whitened design kept."""
        ...

    def model_fits(
        self, problems: list[lm.Problem], viscous: bool, constrained: bool, refine: int
    ) -> list[lm.ModelFit | None]:
        """:meth:`loadmodel.Problem.fit` of each problem: the free or the breakaway-constrained
        fit of the constant or the viscous load at the problem's clutch lag; None where there
        is none."""
        ...

    def stribeck_fit(
        self, pb: lm.Problem, cols: Columns | None, speed_rad_s: float
    ) -> lm.ModelFit | None:
        """The breakaway-constrained Stribeck fit of ``pb`` at w_s = ``speed_rad_s``; ``cols``
        the problem's :class:`amtlog.estimate.stribeck.Columns` (the numpy fit's regressor; laid
        anew when None)."""
        ...

    def stribeck_fits(
        self, todo: list[tuple[lm.Problem, Columns, float]]
    ) -> list[lm.ModelFit | None]:
        """:meth:`stribeck_fit` of each (problem, its columns, w_s): the problems those of one
        start-up's readings."""
        ...

    def stribeck_score(self, pb: lm.Problem, const: lm.ModelFit) -> float:
        """The largest one-sided score statistic for a Stribeck excess at the
        breakaway-constrained constant fit ``const`` of ``pb``."""
        ...

    def paper(self, d: PaperInputs) -> PaperResult:
        """The paper's recipe on the aligned grid, without its history."""
        ...


class NumpyKernel:
    """The numpy implementations: the references of the C ones."""

    name = "numpy"

    def readings(
        self, rec: Recording, bed: Bed, ratio: float, t_lo: float, t_hi: float
    ) -> Readings:
        """:func:`amtlog.estimate.readings.output_speed_readings_numpy`."""
        return output_speed_readings_numpy(rec, bed, ratio, t_lo, t_hi)

    def glitches(self, v: FloatArray, floor: float, rel_floor: float) -> NDArray[np.bool_]:
        """:func:`amtlog.outliers.glitches`."""
        return outliers.glitches(v, floor, rel_floor)

    def diagnose(
        self, resid: FloatArray, t: FloatArray, u: FloatArray, n_params: int, band: Band
    ) -> diagnostics.ResidualDiagnostics:
        """:func:`amtlog.diagnostics.diagnose`."""
        lo, hi = band
        return diagnostics.diagnose(resid, t, u, n_params, f_min_hz=lo, f_max_hz=hi)

    def hac_cov(self, design: FloatArray, resid: FloatArray) -> FloatArray:
        """:func:`amtlog.diagnostics.newey_west_cov`'s ``cov_hac``."""
        return diagnostics.newey_west_cov(design, resid).cov_hac

    def constant_fit(self, slip: lm.Slip) -> CoreFit:
        """:func:`amtlog.estimate.core.constant_fit_numpy`."""
        return constant_fit_numpy(slip)

    def model_fits(
        self, problems: list[lm.Problem], viscous: bool, constrained: bool, refine: int
    ) -> list[lm.ModelFit | None]:
        """:func:`amtlog.estimate.loadmodel.fit_numpy_many`: all problems at once."""
        return lm.fit_numpy_many(problems, viscous, constrained, refine)

    def stribeck_fit(
        self, pb: lm.Problem, cols: Columns | None, speed_rad_s: float
    ) -> lm.ModelFit | None:
        """:func:`amtlog.estimate.stribeck.fit_at_numpy`."""
        from amtlog.estimate import stribeck  # it calls through this module

        return stribeck.fit_at_numpy(pb, cols or stribeck.Columns(pb), speed_rad_s)

    def stribeck_fits(
        self, todo: list[tuple[lm.Problem, Columns, float]]
    ) -> list[lm.ModelFit | None]:
        """:func:`amtlog.estimate.stribeck_stack.fits_many_numpy`: all at once."""
        from amtlog.estimate import stribeck_stack

        return stribeck_stack.fits_many_numpy(todo)

    def stribeck_score(self, pb: lm.Problem, const: lm.ModelFit) -> float:
        """:func:`amtlog.estimate.stribeck.score_numpy`."""
        from amtlog.estimate import stribeck

        return stribeck.score_numpy(pb, const)

    def paper(self, d: PaperInputs) -> PaperResult:
        """:func:`amtlog.estimate.paper.paper_numpy`."""
        return paper_numpy(d)


def _f64(a: NDArray[Any]) -> FloatArray:
    """A contiguous float64 array, as the C functions take them (no copy when it is one)."""
    return np.ascontiguousarray(a, dtype=np.float64)


# the first arguments of the C fits: six arrays and ten numbers (amtlog/_jointfit.pyi)
_SlipArgs = tuple[
    FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray,
    float, float, float, float, float, float, float, float, float, float,
]  # fmt: skip


def _slip_args(slip: lm.Slip) -> _SlipArgs:
    """The first 16 arguments of the C fits (``fit``, ``model_fit``): one start-up's readings,
    clutch stream and curve, gain, instants, position noise and the fine grid's step."""
    r, xs, clutch = slip.readings, slip.xs, slip.clutch
    c1, c2, c3 = clutch.coefficients
    return (
        _f64(r.t_edge_s), _f64(r.window_s), _f64(r.speed_rad_s), _f64(r.latency_s),
        _f64(xs.t), _f64(xs.v), float(xs.period_s),
        float(c1), float(c2), float(c3), float(clutch.engage_mm), float(slip.gain),
        float(slip.t_ref), float(slip.t_start), float(slip.sigma_x), lm.FINE_DT_S,
    )  # fmt: skip


class CKernel:
    """amtlog/_jointfit.c, its arguments and results converted (amtlog/_jointfit.pyi)."""

    name = "C"

    def __init__(self) -> None:
        from amtlog import _jointfit  # typed by amtlog/_jointfit.pyi

        self.module = _jointfit

    def readings(
        self, rec: Recording, bed: Bed, ratio: float, t_lo: float, t_hi: float
    ) -> Readings:
        """The C version of :func:`amtlog.estimate.readings.output_speed_readings_numpy`."""
        out = rec.streams[units.OUTPUT_SPEED]
        inp = rec.streams.get(units.INPUT_SPEED)
        table = self.module.readings(
            _f64(out.t), _f64(out.v), float(out.period_s), float(bed.output_teeth),
            None if inp is None else _f64(inp.t), None if inp is None else _f64(inp.v),
            float("nan") if inp is None else float(inp.period_s), float(bed.input_teeth),
            float(ratio), units.RPM_PER_RAD_S, float(t_lo), float(t_hi),
        )  # fmt: skip
        return Readings(np.frombuffer(table, dtype=np.float64).reshape(6, -1))

    def glitches(self, v: FloatArray, floor: float, rel_floor: float) -> NDArray[np.bool_]:
        """The C version of :func:`amtlog.outliers.glitches`."""
        got = self.module.glitches(
            _f64(v), float(floor), float(rel_floor), outliers.K_SIGMA, outliers.HALF_WINDOW,
            outliers.MAX_GLITCHES,
        )  # fmt: skip
        return np.frombuffer(got, dtype=np.bool_).copy()

    def diagnose(
        self, resid: FloatArray, t: FloatArray, u: FloatArray, n_params: int, band: Band
    ) -> diagnostics.ResidualDiagnostics:
        """:func:`amtlog.diagnostics.diagnose`, its statistics from one C call."""
        lo, hi = band
        return diagnostics.diagnose(
            resid, t, u, n_params, f_min_hz=lo, f_max_hz=hi, core=self._diagnostics
        )

    def _diagnostics(
        self, r: FloatArray, t: FloatArray, u: FloatArray, lags: int, maxlag: int,
        lo: float, hi: float,
    ) -> tuple[float, float, float, float, int, float, float, int]:  # fmt: skip
        """:data:`amtlog.diagnostics.Core` in C."""
        return self.module.diagnostics(
            _f64(r), _f64(t), _f64(u), lags, maxlag, lo, hi, diagnostics.OVERSAMPLE
        )

    def hac_cov(self, design: FloatArray, resid: FloatArray) -> FloatArray:
        """The C version of :func:`amtlog.diagnostics.newey_west_cov`'s ``cov_hac``; numpy's
        where C leaves it to numpy (a design it refuses: numpy raises its error; a singular or
        nearly rank-deficient one, whose singular values numpy's lstsq cuts)."""
        x, u = _f64(design), _f64(resid)
        if x.ndim == 2 and u.ndim == 1 and x.shape[0] == u.size and x.shape[0] > x.shape[1] + 1:
            p = x.shape[1]
            if 1 <= p <= 4:
                got = self.module.hac(x, u, p)
                if got is not None:
                    return np.frombuffer(got, dtype=np.float64).reshape(p, p).copy()
        return diagnostics.newey_west_cov(design, resid).cov_hac

    def constant_fit(self, slip: lm.Slip) -> CoreFit:
        """The C version of :func:`amtlog.estimate.core.constant_fit_numpy`."""
        got = self.module.fit(*_slip_args(slip), lm.BREAKAWAY_LR_LIMIT, True)
        ok, a, b, c00, c01, c11, ssr, p, lr, t_break, x_break, xw_b, yw_b = got
        n = slip.readings.speed_rad_s.size
        xw = None if xw_b is None else np.frombuffer(xw_b, dtype=np.float64).reshape(n, p)
        yw = None if yw_b is None else np.frombuffer(yw_b, dtype=np.float64)
        cov = np.array([[c00, c01], [c01, c11]])
        return CoreFit(ok, a, b, cov, ssr, p, lr, t_break, x_break, xw, yw)

    def model_fits(
        self, problems: list[lm.Problem], viscous: bool, constrained: bool, refine: int
    ) -> list[lm.ModelFit | None]:
        """The C version of :func:`amtlog.estimate.loadmodel.fit_numpy_many`, one problem
        after the other."""
        return [self.model_fit(pb, viscous, constrained, refine) for pb in problems]

    def model_fit(
        self, pb: lm.Problem, viscous: bool, constrained: bool, refine: int
    ) -> lm.ModelFit | None:
        """The C version of :meth:`amtlog.estimate.loadmodel.Problem.fit_numpy`."""
        got = self.module.model_fit(
            *_slip_args(pb.slip), float(pb.lag_s), viscous, constrained, refine,
            lm.CONSTRAINED_ROUNDS,
        )  # fmt: skip
        if got is None:
            return None
        a, b, c, d, cov_b, ssr, e_b, xw_b, t_break, x_break = got
        p = 2 + (not constrained) + viscous
        theta = np.array([a, b, c, d])
        cov = np.frombuffer(cov_b, dtype=np.float64).reshape(p, p)
        e = np.frombuffer(e_b, dtype=np.float64)
        xw = np.frombuffer(xw_b, dtype=np.float64).reshape(e.size, p)
        return lm.ModelFit(
            viscous, constrained, pb.lag_s, theta, cov, ssr, e, xw, t_break, x_break
        )  # fmt: skip

    def stribeck_fit(
        self, pb: lm.Problem, cols: Columns | None, speed_rad_s: float
    ) -> lm.ModelFit | None:
        """The C version of :func:`amtlog.estimate.stribeck.fit_at_numpy` (which lays its own
        columns: ``cols`` is not used)."""
        got = self.module.stribeck_fit(
            *_slip_args(pb.slip), float(pb.lag_s), float(speed_rad_s), STRIBECK_REFINE,
            STRIBECK_ROUNDS,
        )  # fmt: skip
        return _stribeck_model(pb, got, speed_rad_s)

    def stribeck_fits(
        self, todo: list[tuple[lm.Problem, Columns, float]]
    ) -> list[lm.ModelFit | None]:
        """:meth:`stribeck_fit` of each; a problem's w_s in one call (its grid laid once)."""
        out: list[lm.ModelFit | None] = []
        k = 0
        while k < len(todo):
            pb = todo[k][0]
            end = k
            while end < len(todo) and todo[end][0] is pb:
                end += 1
            speeds = [w for _, _, w in todo[k:end]]
            got = self.module.stribeck_fits(
                *_slip_args(pb.slip), float(pb.lag_s), _f64(np.array(speeds, dtype=np.float64)),
                STRIBECK_REFINE, STRIBECK_ROUNDS,
            )  # fmt: skip
            out.extend(_stribeck_model(pb, g, w) for g, w in zip(got, speeds, strict=True))
            k = end
        return out

    def stribeck_score(self, pb: lm.Problem, const: lm.ModelFit) -> float:
        """The C version of :func:`amtlog.estimate.stribeck.score_numpy`."""
        from amtlog.estimate import stribeck

        th = const.theta
        got = self.module.stribeck_score(
            *_slip_args(pb.slip), float(pb.lag_s), float(th[0]), float(th[1]),
            float(const.t_breakaway_s), _f64(np.array(stribeck.SCORE_SPEEDS_RAD_S)),
        )  # fmt: skip
        return float(got)

    def paper(self, d: PaperInputs) -> PaperResult:
        """The C version of :func:`amtlog.estimate.paper.paper_numpy`."""
        c1, c2, c3 = d.clutch.coefficients
        load, j, m = self.module.paper(
            _f64(d.t), _f64(d.n_out), _f64(d.x), d.h, d.end, c1, c2, c3, d.clutch.engage_mm,
            d.eta, d.ratio, d.dt_s, float("nan") if d.load_nm is None else d.load_nm,
        )  # fmt: skip
        return PaperResult(load, None if m < PAPER_N_INIT else j, m, None)


def _stribeck_model(pb: lm.Problem, got: Any, speed_rad_s: float) -> lm.ModelFit | None:
    """A C Stribeck fit's tuple (amtlog/_jointfit.pyi) as a :class:`loadmodel.ModelFit`."""
    if got is None:
        return None
    a, b, c, e_load, cov_b, ssr, e_b, xw_b, t_break, x_break = got
    e = np.frombuffer(e_b, dtype=np.float64)
    return lm.ModelFit(
        False, True, pb.lag_s, np.array([a, b, c, e_load]),
        np.frombuffer(cov_b, dtype=np.float64).reshape(3, 3), ssr, e,
        np.frombuffer(xw_b, dtype=np.float64).reshape(e.size, 3), t_break, x_break,
        stribeck_speed_rad_s=speed_rad_s,
    )  # fmt: skip


# stribeck.fit_at_numpy's free-fit refinements and constrained rounds, which the C fit is told
STRIBECK_REFINE = 2
STRIBECK_ROUNDS = 3

# what CKernel calls: a module built from an older _jointfit.c (an editable install whose
# sources moved on without a rebuild) lacks some, and is not used
C_FUNCTIONS = (
    "fit", "model_fit", "stribeck_fit", "stribeck_score", "readings", "glitches", "diagnostics",
    "paper", "release_scratch", "hac", "stribeck_fits",
)  # fmt: skip
C_STALE = ""  # why a built C module is not used ("" when it is, or none was built)


def _load_c() -> ModuleType | None:
    """amtlog/_jointfit.c, built by setup.py; None where it was not built, where it was built
    from older sources (:data:`C_STALE` says so), or with AMTLOG_PURE_PYTHON=1."""
    global C_STALE
    if os.environ.get("AMTLOG_PURE_PYTHON"):
        return None
    try:
        from amtlog import _jointfit
    except ImportError:
        return None
    missing = [f for f in C_FUNCTIONS if not hasattr(_jointfit, f)]
    if missing:
        C_STALE = (
            f"the built C module lacks {', '.join(missing)}: it is older than this amtlog; "
            "reinstall (pip install .) to rebuild it"
        )
        return None
    return _jointfit


C_MODULE = _load_c()  # None where the C kernel is not used
NUMPY: Kernel = NumpyKernel()
KERNEL: Kernel = NUMPY if C_MODULE is None else CKernel()
BACKEND: str = KERNEL.name


def kernels() -> dict[str, Kernel]:
    """Every kernel this installation can run, by name (the tests compare them)."""
    out: dict[str, Kernel] = {"numpy": NUMPY}
    if C_MODULE is not None:
        out["C"] = CKernel()
    return out
