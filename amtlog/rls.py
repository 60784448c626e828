"""Weighted least squares, batch and recursive (the seed paper's eqs. (6)-(9), in vector form).

The recursion is started from the batch estimate of the first ``n_init`` observations, as the
paper starts its RLS from the first four, and then updated one observation at a time.  It is
exactly the batch weighted least squares of all observations seen so far (tests check it).
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray


@dataclass(frozen=True)
class RlsHistory:
    """Estimates after each observation; rows before ``n_init - 1`` are nan.

    ``theta[m]`` and ``cov[m]`` (= (H^T Q^-1 H)^-1, the paper's P^-1) use observations 0..m;
    ``ssr[m]`` is the weighted sum of squared residuals at that estimate.
    """

    theta: NDArray[np.float64]  # (n, p)
    cov: NDArray[np.float64]  # (n, p, p)
    ssr: NDArray[np.float64]  # (n,)
    n_init: int


def wls(
    x: NDArray[np.float64], y: NDArray[np.float64], q: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64], float]:
    """Batch weighted least squares, eq. (7): theta, (H^T Q^-1 H)^-1, weighted SSR.

    ``x`` is (n, p), ``y`` (n,), ``q`` (n,) the observation variances (Q = diag(q)).
    """
    w = 1.0 / q
    a = (x * w[:, None]).T @ x
    cov = np.asarray(np.linalg.inv(a), dtype=np.float64)
    theta = cov @ ((x * w[:, None]).T @ y)
    r = y - x @ theta
    return theta, cov, float(np.sum(w * r * r))


def rls(
    x: NDArray[np.float64], y: NDArray[np.float64], q: NDArray[np.float64], n_init: int
) -> RlsHistory:
    """Recursive weighted least squares, eqs. (8)-(9), started from the batch of ``n_init``."""
    n, p = x.shape
    if n_init < p or n < n_init:
        raise ValueError(f"need n >= n_init >= {p} observations, got n={n}, n_init={n_init}")
    theta_h = np.full((n, p), np.nan)
    cov_h = np.full((n, p, p), np.nan)
    ssr_h = np.full(n, np.nan)
    theta, cov, ssr = wls(x[:n_init], y[:n_init], q[:n_init])
    theta_h[n_init - 1], cov_h[n_init - 1], ssr_h[n_init - 1] = theta, cov, ssr
    for m in range(n_init, n):
        h = x[m]
        ph = cov @ h
        s = q[m] + h @ ph
        k = ph / s
        innov = y[m] - h @ theta
        theta = theta + k * innov
        cov = cov - np.outer(k, ph)
        ssr = ssr + innov * innov / s
        theta_h[m], cov_h[m], ssr_h[m] = theta, cov, ssr
    return RlsHistory(theta_h, cov_h, ssr_h, n_init)


def wls_history(x: NDArray[np.float64], y: NDArray[np.float64], n_init: int) -> RlsHistory:
    """The same history as :func:`rls` with unit variances, from cumulative normal equations.

    Vectorised (no Python loop over observations); used for long observation sequences.
    """
    n, p = x.shape
    if n_init < p or n < n_init:
        raise ValueError(f"need n >= n_init >= {p} observations, got n={n}, n_init={n_init}")
    xtx = np.cumsum(x[:, :, None] * x[:, None, :], axis=0)
    xty = np.cumsum(x * y[:, None], axis=0)
    yty = np.cumsum(y * y)
    theta = np.full((n, p), np.nan)
    cov = np.full((n, p, p), np.nan)
    ssr = np.full(n, np.nan)
    s = slice(n_init - 1, n)
    try:
        cov[s] = np.linalg.inv(xtx[s])
    except np.linalg.LinAlgError:
        # a singular prefix (noise-free data can make the first observations collinear):
        # nan there, the estimate from where the observations determine it
        for m in range(n_init - 1, n):
            with contextlib.suppress(np.linalg.LinAlgError):
                cov[m] = np.linalg.inv(xtx[m])
    theta[s] = np.einsum("nij,nj->ni", cov[s], xty[s])
    ssr[s] = np.maximum(yty[s] - np.einsum("ni,ni->n", theta[s], xty[s]), 0.0)
    return RlsHistory(theta, cov, ssr, n_init)


def whiten_random_walk(
    z: NDArray[np.float64], q: NDArray[np.float64], walk: NDArray[np.float64]
) -> NDArray[np.float64]:
    """L^-1 z for the covariance  Sigma_jk = q_k [j == k] + walk[min(j, k)]  (walk nondecreasing).

    That is white noise of variance ``q`` plus a random walk whose variance has reached
    ``walk[k]`` at observation k.  The Kalman filter's normalised innovations are exactly the
    Cholesky whitening of Sigma, in O(n) instead of O(n^3).  ``z`` is (n,) or (n, m).

    :func:`whiten_random_walk_many` does the same for L problems at once.
    """
    n = q.size
    zz = np.asarray(z, dtype=np.float64).reshape(1, n, -1)
    out = whiten_random_walk_many(zz, q.reshape(1, n), walk.reshape(1, n))
    return out.reshape(np.shape(z))


# below this many problems the variance recursion runs on plain floats, one problem after the
# other; above, one array step per observation for all of them (the same arithmetic either way)
_RICCATI_ROWS_AS_FLOATS = 4


def _prior_variances(q: NDArray[np.float64], walk: NDArray[np.float64]) -> NDArray[np.float64]:
    """The Kalman filter's prior variances (L, n) of the random walk plus white noise: the
    variance recursion (Riccati), a scalar loop over the observations."""
    incr = np.diff(walk, axis=1, prepend=0.0)
    rows, n = q.shape
    if rows <= _RICCATI_ROWS_AS_FLOATS:
        out = []
        for ql, il in zip(q.tolist(), incr.tolist(), strict=True):
            prior = [0.0] * n
            p_post = 0.0
            # plain floats: a Python loop over numpy scalars would be ten times slower
            for k in range(n):
                p = p_post + il[k]
                prior[k] = p
                qk = ql[k]
                p_post = p * qk / (p + qk)
            out.append(prior)
        return np.array(out).reshape(rows, n)
    qt, it = np.ascontiguousarray(q.T), np.ascontiguousarray(incr.T)
    prior_t = np.empty((n, rows))
    p_post_v = np.zeros(rows)
    for k in range(n):
        p_v = p_post_v + it[k]
        prior_t[k] = p_v
        p_post_v = p_v * qt[k] / (p_v + qt[k])
    return prior_t.T


def whiten_random_walk_many(
    z: NDArray[np.float64], q: NDArray[np.float64], walk: NDArray[np.float64]
) -> NDArray[np.float64]:
    """:func:`whiten_random_walk` of L problems of n observations at once: ``z`` (L, n, m),
    ``q`` and ``walk`` (L, n).  Each problem's numbers are the ones it gets alone.

    The variance recursion is a scalar loop (:func:`_prior_variances`); the filtered mean,
    m_{k+1} = (1 - g_k) m_k + g_k z_k, is a first-order linear recurrence, solved for all
    columns and problems at once by a prefix scan of its affine maps: log2(n) array steps.
    """
    n = q.shape[1]
    p_prior = _prior_variances(q, walk)
    v = p_prior + q
    # observations on the first axis (n, L, m): each step of the scan is then two contiguous
    # blocks of memory
    gain = np.ascontiguousarray((p_prior / v).T)
    zt = np.array(np.transpose(z, (1, 0, 2)), dtype=np.float64, order="C")  # a copy: z is kept
    # composing x -> a1 x + b1 after x -> a0 x + b0 gives (a1 a0, a1 b0 + b1); |a| <= 1, so
    # the products only shrink (Hillis-Steele scan)
    a = 1.0 - gain
    b = gain[:, :, None] * zt
    step = 1
    while step < n:
        b[step:] += a[step:, :, None] * b[:-step]
        a[step:] *= a[:-step]
        step *= 2
    zt[1:] -= b[:-1]  # b[k] is now the mean predicted for observation k + 1
    zt /= np.sqrt(v.T)[:, :, None]
    return zt.transpose(1, 0, 2)
