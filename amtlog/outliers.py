"""Glitch samples: single readings a sensor got wrong (an error code such as 65535, a spike).

A Hampel test: a sample is a glitch when it lies further from the median of its neighbours than
``k`` robust standard deviations of all such deviations (1.4826 MAD), plus a floor that a
real signal never moves by between neighbouring samples.  A monotone run (a speed rising
through a start-up, a clutch ramp) is its own running median, so real motion is never taken
for a glitch, and a fast actuator stroke only at its corners, which the floor covers.

>>> import numpy as np
>>> v = np.array([1.0, 1.1, 1.2, 65535.0, 1.4, 1.5, 1.6, 1.7])
>>> np.nonzero(glitches(v, floor=0.5))[0].tolist()
[3]
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

HALF_WINDOW = 3  # neighbours on each side
K_SIGMA = 8.0
MAX_GLITCHES = 50  # per signal: beyond that it is a sensor fault, not a few glitches


def running_median(v: NDArray[np.float64], half: int = HALF_WINDOW) -> NDArray[np.float64]:
    """Median of each sample's window of 2*half + 1 (the ends padded with the end values)."""
    if v.size == 0:
        return v.copy()
    padded = np.concatenate([np.full(half, v[0]), v, np.full(half, v[-1])])
    win = np.lib.stride_tricks.sliding_window_view(padded, 2 * half + 1)
    if np.isnan(v).any():  # numpy.median's nan for every window that holds one
        return np.asarray(np.median(win, axis=1), dtype=np.float64)
    # the middle of an odd count: numpy.median's value (which is that value's mean, so a -0.0
    # comes out as 0.0: the + 0.0), at a third of its cost
    return np.partition(win, half, axis=1)[:, half] + 0.0


def glitches(
    v: NDArray[np.float64],
    floor: float,
    rel_floor: float = 0.0,
    k: float = K_SIGMA,
    half: int = HALF_WINDOW,
) -> NDArray[np.bool_]:
    """Which samples of ``v`` are glitches (see the module's docstring).

    ``floor`` (the signal's unit) and ``rel_floor`` (a share of the local median) set the
    least deviation that can count; fewer than 2*half + 2 samples are never judged.
    """
    if v.size < 2 * half + 2:
        return np.zeros(v.size, dtype=bool)
    bad = np.zeros(v.size, dtype=bool)
    idx = np.arange(v.size)
    # one glitch at a time, the worst first (as the generalised ESD test does): a glitch moves
    # its neighbours' medians by a sample's step, so each pass judges the samples against
    # medians of the signal with the glitches found so far bridged by straight lines
    for _ in range(min(MAX_GLITCHES, v.size // 4)):
        w = v if not bad.any() else np.interp(idx, idx[~bad], v[~bad])
        med = running_median(w, half)
        dev = np.abs(v - med)
        sigma = 1.4826 * float(np.median(dev[~bad]))
        ratio = dev / (k * sigma + floor + rel_floor * np.abs(med))
        ratio[bad] = 0.0
        worst = int(np.argmax(ratio))
        if not ratio[worst] > 1.0:
            break
        bad[worst] = True
    return bad
