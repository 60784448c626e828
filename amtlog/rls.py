"""Weighted least squares, batch and recursive (the seed paper's eqs. (6)-(9), in vector form).

The recursion is started from the batch estimate of the first ``n_init`` observations, as the
paper starts its RLS from the first four, and then updated one observation at a time.  It is
exactly the batch weighted least squares of all observations seen so far (tests check it).
"""

from __future__ import annotations

import contextlib
import math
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


# up to this many problems each is whitened alone, on plain floats (the variance recursion) and
# by a prefix scan (the mean); beyond, all at once in blocks (_blocked_*): the same numbers to
# rounding, at a fraction of the array operations
_ALONE_ROWS = 4


def _prior_variances(q: NDArray[np.float64], incr: NDArray[np.float64]) -> NDArray[np.float64]:
    """The Kalman filter's prior variances (L, n) of the random walk (its increments ``incr``)
    plus white noise (``q``): the variance recursion (Riccati), a scalar loop on plain floats."""
    rows, n = q.shape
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


def _blocks(x: NDArray[np.float64], size: int, fill: float) -> NDArray[np.float64]:
    """(L, n, ...) as (size, L, blocks, ...): observation t of every block of ``size``
    consecutive ones at [t], one contiguous array; the last block padded with ``fill``."""
    rows, n = x.shape[:2]
    pad = [(0, 0)] * x.ndim
    pad[1] = (0, -(-n // size) * size - n)
    padded = np.pad(x, pad, constant_values=fill).reshape(rows, -1, size, *x.shape[2:])
    return np.ascontiguousarray(np.moveaxis(padded, 2, 0))


def _unblocks(x: NDArray[np.float64], n: int) -> NDArray[np.float64]:
    """The inverse of :func:`_blocks`: (L, n, ...)."""
    rows = x.shape[1]
    return np.moveaxis(x, 0, 2).reshape(rows, -1, *x.shape[3:])[:, :n]


def _block_size(n: int) -> int:
    # the sequential pass over blocks and the two passes within them balance near sqrt(n/2)
    return max(2, math.isqrt(n // 2))


def _blocked_prior_variances(
    q: NDArray[np.float64], incr: NDArray[np.float64]
) -> NDArray[np.float64]:
    """:func:`_prior_variances` of many rows, in array steps.  One step of the recursion maps
    the posterior variance P to (P + i) q / (P + i + q): a Moebius map, the matrix
    [[q, i q], [1, i + q]].  The maps of each block of observations are composed (array steps
    over all blocks and rows, the matrices normalised), then the blocks' starting variances
    follow one from the other, then each block is run from its start."""
    n = q.shape[1]
    size = _block_size(n)
    qb, ib = _blocks(q, size, 1.0), _blocks(incr, size, 0.0)
    # M = [[a, b], [c, 1]]: the block's maps composed so far
    c = 1.0 / (ib[0] + qb[0])
    a, b = qb[0] * c, ib[0] * qb[0] * c
    for t in range(1, size):
        qt, it = qb[t], ib[t]
        ud, ub = it + qt, it * qt
        nd = b + ud
        a, b, c = (qt * a + ub * c) / nd, (qt * b + ub) / nd, (a + ud * c) / nd
    starts = np.empty(a.shape[::-1])  # (blocks, L)
    s = np.zeros(a.shape[0])
    at, bt, ct = a.T.copy(), b.T.copy(), c.T.copy()
    for j in range(at.shape[0]):
        starts[j] = s
        s = (at[j] * s + bt[j]) / (ct[j] * s + 1.0)
    prior = np.empty(qb.shape)
    p_post = starts.T
    for t in range(size):
        p = p_post + ib[t]
        prior[t] = p
        p_post = p * qb[t] / (p + qb[t])
    return _unblocks(prior, n)


def _blocked_means(gain: NDArray[np.float64], z: NDArray[np.float64]) -> NDArray[np.float64]:
    """The filtered means m_k (L, n, m), m_0 = 0, m_{k+1} = (1 - g_k) m_k + g_k z_k, in array
    steps: each block's affine maps composed, the blocks' starts one from the other, then each
    block run from its start (the recursion itself, as amtlog/_jointfit.c runs it)."""
    n = z.shape[1]
    size = _block_size(n)
    gb, zb = _blocks(gain, size, 0.0)[..., None], _blocks(z, size, 0.0)
    ab = 1.0 - gb
    # x -> A x + B: the block's maps composed so far
    big_a, big_b = ab[0], gb[0] * zb[0]
    for t in range(1, size):
        big_a, big_b = ab[t] * big_a, ab[t] * big_b + gb[t] * zb[t]
    starts = np.empty(big_b.shape)
    m = np.zeros((z.shape[0], z.shape[2]))
    for j in range(big_b.shape[1]):
        starts[:, j] = m
        m = big_a[:, j] * m + big_b[:, j]
    means = np.empty(zb.shape)
    m_b = starts
    for t in range(size):
        means[t] = m_b
        m_b = ab[t] * m_b + gb[t] * zb[t]
    return _unblocks(means, n)


def whiten_random_walk_many(
    z: NDArray[np.float64], q: NDArray[np.float64], walk: NDArray[np.float64]
) -> NDArray[np.float64]:
    """:func:`whiten_random_walk` of L problems of n observations at once: ``z`` (L, n, m),
    ``q`` and ``walk`` (L, n).  Up to a few problems each one's numbers are those it gets
    alone; beyond, the same to rounding (the recursions run in blocks).

    The variance recursion is a scalar loop; the filtered mean, m_{k+1} = (1 - g_k) m_k +
    g_k z_k, is a first-order linear recurrence, solved for all columns at once by a prefix
    scan of its affine maps: log2(n) vector steps, no Python loop.
    """
    rows, n = q.shape
    incr = np.diff(walk, axis=1, prepend=0.0)
    if rows > _ALONE_ROWS:
        p_prior = _blocked_prior_variances(q, incr)
        v = p_prior + q
        out = np.array(z, dtype=np.float64)
        out -= _blocked_means(p_prior / v, out)
        out /= np.sqrt(v)[:, :, None]
        return out
    p_prior = _prior_variances(q, incr)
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
