"""Load torque and equivalent inertia for every start-up (docs/method.md has the equations).

Two estimators:

* ``paper``: the seed paper, faithfully.  Eq. (2) at the first output-speed signal for the load
  torque; momentum observations (3)-(5) between consecutive output-speed updates on the 10 ms
  grid; weighted RLS (6)-(9) started from batch least squares on the first four observations.
* ``joint`` (default): load torque and inertia together from the momentum balance over the
  slipping phase.  Each tone-wheel reading (output shaft, and input shaft divided by the gear
  ratio) is modelled as what it is, the mean speed over its last tooth period, and regressed on
  the integrated clutch torque; the late half-engagement signal and the noisy differenced
  speeds of the paper's recipe never enter.

The package, by stage (docs/architecture.md):

* :mod:`~amtlog.estimate.readings`: tone-wheel readings, glitch samples, position noise;
* :mod:`~amtlog.estimate.paper`: the paper's recipe, eqs. (2)-(9);
* :mod:`~amtlog.estimate.core`: the constant-load joint fit in numpy;
* :mod:`~amtlog.estimate.kernels`: the one seam between C and numpy, chosen at import;
* :mod:`~amtlog.estimate.loadmodel`: the extended load models and the choice among them;
* :mod:`~amtlog.estimate.joint`: the joint estimator, its diagnostics and intervals;
* :mod:`~amtlog.estimate.checks`: wheel agreement, plausibility, one clock lag per recording;
* :mod:`~amtlog.estimate.startup`: every start-up of a recording, and the recording's result;
* :mod:`~amtlog.estimate.types`: the results.
"""

from amtlog.estimate.kernels import BACKEND
from amtlog.estimate.paper import (
    PaperResult,
    paper_inertia,
    paper_load_torque,
    paper_observations,
)
from amtlog.estimate.readings import Readings, position_noise_mm
from amtlog.estimate.startup import (
    METHODS,
    estimate_recording,
    estimate_startup,
    estimate_window,
    paper_estimate,
    recording_estimate,
    startup_trace,
)
from amtlog.estimate.types import RecordingEstimate, StartupEstimate

__all__ = [
    "BACKEND",
    "METHODS",
    "PaperResult",
    "Readings",
    "RecordingEstimate",
    "StartupEstimate",
    "estimate_recording",
    "estimate_startup",
    "estimate_window",
    "paper_estimate",
    "paper_inertia",
    "paper_load_torque",
    "paper_observations",
    "position_noise_mm",
    "recording_estimate",
    "startup_trace",
]
