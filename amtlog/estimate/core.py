"""The constant-load joint fit of one start-up in numpy: the reference of the C fit
(amtlog/_jointfit.c), and what runs where it was not built.

It is :class:`amtlog.estimate.loadmodel.Problem`'s constant-load fit with the C fit's
iteration counts, so that the two implementations agree to rounding
(tests/test_jointfit.py).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from amtlog.estimate import loadmodel as lm


@dataclass(frozen=True)
class CoreFit:
    """What the constant-load joint fit of one start-up gives (:func:`constant_fit_numpy`, or
    the C version in amtlog/_jointfit.c): speed = a*F - b*(t - t_half) + c, with or without
    the breakaway constraint (``p`` = 2 or 3 parameters)."""

    ok: bool  # the slope a is positive (else there is no inertia)
    a: float
    b: float
    cov_ab: NDArray[np.float64]  # (2, 2) of (a, b), unscaled: (X^T X)^-1 of the whitened fit
    ssr: float
    p: int
    lr: float  # likelihood ratio of the constraint; nan when there was no constrained fit
    t_breakaway_s: float
    clutch_position_breakaway_mm: float
    xw: NDArray[np.float64] | None  # the chosen fit's whitened regressors (n, p)
    yw: NDArray[np.float64] | None


def constant_fit_numpy(slip: lm.Slip) -> CoreFit:
    """The constant-load joint fit in numpy, as the C fit does it: the free fit with one
    refinement of its weights, the breakaway-constrained one in two rounds, and the
    likelihood-ratio test between them."""
    pb = lm.Problem(slip)
    free = pb.fit_numpy(False, False, refine=1)
    if free is None:  # singular (a clutch that never moved) or no positive slope: no fit
        nan = float("nan")
        return CoreFit(False, nan, nan, np.full((2, 2), nan), nan, 3, nan, nan, nan, None, None)
    cons = pb.constrained_from(free.theta, False, rounds=2)
    lr = float("nan")
    chosen = free
    if cons is not None:
        # likelihood-ratio test of the constraint: a breakaway torque above the running load
        # (static friction) shows up here, and then the three-parameter fit is used
        n = slip.readings.speed_rad_s.size
        lr = (cons.ssr - free.ssr) / max(1.0, free.ssr / (n - 3))
        chosen = cons if not lr > lm.BREAKAWAY_LR_LIMIT else free
    return _core_fit(chosen, lr)


def _core_fit(fit: lm.ModelFit, lr: float) -> CoreFit:
    """A load-model fit in the form the C fit returns."""
    p = fit.p
    fitted = fit.theta[:2] if fit.constrained else fit.theta[:3]
    yw = fit.residuals + fit.design @ fitted
    return CoreFit(
        True, float(fit.theta[0]), float(fit.theta[1]), fit.cov[:2, :2].copy(), fit.ssr, p, lr,
        fit.t_breakaway_s, fit.clutch_position_breakaway_mm, fit.design, yw,
    )  # fmt: skip
