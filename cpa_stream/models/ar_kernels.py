"""The recursions every AR fit shares: nested least squares by one Cholesky factor, and Burg's.

:func:`nested_ls` gives the residual sum of squares of *every* nested order
``1..p`` from one factorisation of the lagged Gram matrix, and
:func:`nested_coefficients` the polynomial of any per-row order from the same
factor; :func:`burg_recursion` is Burg's method for all orders at once. Both are
batched over rows (bootstrap replicates) and used by :mod:`~cpa_stream.models.ar`
(one order) and :mod:`~cpa_stream.models.ar_select` (order selection).

:func:`nested_ls_products` and :func:`solve_nested` are the same two steps
compiled, one row at a time, for fits from lag products (the bootstrap
replicates, :class:`~cpa_stream.models.ar.LagProducts`): the Gram matrix is
built from the products inside the kernel and factored there, which numpy's
batched ``(B, p+1, p+1)`` pipeline did at several times the cost
(docs/performance-notes.md#ar-fitting-kernels). They equal the numpy steps to
rounding (tested), not bit for bit.
"""
from __future__ import annotations

import numba
import numpy as np

from cpa_stream.errors import ConstantDataError

__all__ = ["nested_ls", "nested_coefficients", "nested_ls_products", "solve_nested", "burg_recursion",
           "SINGULAR_TOL"]


#: A lag whose energy is explained by the earlier lags to within this share makes
#: the Gram matrix numerically singular (the fit would lose all accuracy).
SINGULAR_TOL = 1e-10


def _raise_singular(rows: np.ndarray, p: int):
    raise ConstantDataError(
        f"y: the lagged Gram matrix of {rows.size} series (rows {rows[:5].tolist()}) is singular or nearly so "
        f"(a lag equals a combination of the others to within {SINGULAR_TOL:g} of its energy): the series "
        f"follow an exact recursion of order < {p} (e.g. a noise-free sinusoid: no innovations to assess) or are "
        f"integrated; use difference=d or a lower order (differencing models the changes of a signal, not the signal)"
    )


def nested_ls(gram: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Cholesky of the augmented Gram matrix: RSS of every nested order in one factorisation.

    Parameters
    ----------
    gram : ndarray, shape (B, p+1, p+1)
        Lag-indexed (index 0 = regressand) Gram or Toeplitz matrices.

    Returns
    -------
    chol : ndarray, shape (B, p+1, p+1)
        Lower Cholesky factor of the matrix reordered to ``(lag 1, …, lag p, lag 0)``.
    rss : ndarray, shape (B, p+1)
        ``rss[:, m]`` = residual sum of squares of regressing lag 0 on lags ``1..m``:
        ``L_pp² + Σ_{i>=m} L_pi²`` (sums of squares, no cancellation).
    """
    p = gram.shape[1] - 1
    ordered = np.empty_like(gram, order="C")  # one copy that also moves lag 0 last
    ordered[:, :p, :p] = gram[:, 1:, 1:]
    ordered[:, :p, p] = gram[:, 1:, 0]
    ordered[:, p, :p] = gram[:, 0, 1:]
    ordered[:, p, p] = gram[:, 0, 0]
    try:
        chol = np.linalg.cholesky(ordered)
    except np.linalg.LinAlgError:
        eig = np.linalg.eigvalsh(ordered[:, :p, :p])
        _raise_singular(np.flatnonzero(eig[:, 0] <= SINGULAR_TOL * eig[:, -1]), p)
    # share of each lag's energy not explained by the lags before it; below the
    # tolerance the normal equations lose all accuracy (rounding can even keep chol alive)
    fresh = np.diagonal(chol, axis1=1, axis2=2)[:, :p] ** 2 / np.diagonal(ordered, axis1=1, axis2=2)[:, :p]
    if (fresh < SINGULAR_TOL).any():
        _raise_singular(np.flatnonzero((fresh < SINGULAR_TOL).any(axis=1)), p)
    z2 = chol[:, p, :p] ** 2
    tail = np.cumsum(z2[:, ::-1], axis=1)[:, ::-1]  # tail[:, m] = Σ_{i>=m} z_i²
    rss = chol[:, p, p, None] ** 2 + np.concatenate([tail, np.zeros((gram.shape[0], 1))], axis=1)
    return chol, rss


def nested_coefficients(chol: np.ndarray, order: np.ndarray) -> np.ndarray:
    """AR polynomials ``(B, p+1)`` of per-row order ``order`` from :func:`nested_ls`'s factor.

    Solves ``L_mmᵀ φ = z_m`` by back-substitution on the full factor with
    ``z`` zeroed beyond each row's ``m``: that forces ``φ_i = 0`` for ``i >= m``
    and leaves the leading block's solution, so one pass serves every order.
    Vectorised over rows in a loop over the ``p`` coefficients: numpy has no
    batched triangular solve, and the alternatives are slower
    (docs/performance-notes.md#ar-fitting-kernels).
    """
    bsz, p = chol.shape[0], chol.shape[1] - 1
    z = np.where(np.arange(p)[None, :] < order[:, None], chol[:, p, :p], 0.0)
    phi = np.zeros((bsz, p))
    for i in range(p - 1, -1, -1):
        acc = z[:, i] - np.einsum("bj,bj->b", chol[:, i + 1 : p, i], phi[:, i + 1 :])
        phi[:, i] = acc / chol[:, i, i]
    return np.concatenate([np.ones((bsz, 1)), -phi], axis=1)


#: rows factored together, one SIMD lane each (the Cholesky recursion has no chain across rows)
_LANES = 32


@numba.njit(cache=True, nogil=True)
def _gram_lanes(lags, head, tail, p, h, lo, width, g):  # pragma: no cover (compiled; tested through the wrapper)
    """Rows ``lo..lo+width`` of :func:`cpa_stream.models.ar.lagged_gram`, lag-indexed upper triangle, rows last."""
    have_p = tail.shape[1]
    for k in range(p + 1):
        for w in range(width):
            x, acc = head[lo + w], 0.0
            for t in range(k, h):
                acc += x[t] * x[t - k]
            g[0, k, w] = lags[lo + w, k] - acc
    for i in range(1, p + 1):  # drop the sample entering at the head, add the one leaving at the tail
        for j in range(i, p + 1):
            for w in range(width):
                r = lo + w
                g[i, j, w] = (head[r, h - i] * head[r, h - j] - tail[r, have_p - i] * tail[r, have_p - j]) \
                    + g[i - 1, j - 1, w]


@numba.njit(cache=True, nogil=True)
def _cholesky_lanes(g, p, width, tol, lo_f, ok):  # pragma: no cover (compiled; tested through the wrapper)
    """Lower Cholesky factor of every lane's Gram matrix reordered to (lag 1, …, lag p, lag 0).

    ``ok[w]`` turns false where a lag's fresh share of its energy is below ``tol`` (:func:`nested_ls`).
    """
    s, d = np.empty(width), np.empty(width)
    for j in range(p + 1):
        mjj = g[j + 1, j + 1] if j < p else g[0, 0]
        s[:width] = mjj[:width]
        for k in range(j):
            ljk = lo_f[j, k]
            for w in range(width):
                s[w] -= ljk[w] * ljk[w]
        floor = tol if j < p else 0.0
        for w in range(width):
            if not (s[w] > floor * mjj[w]):
                ok[w], s[w] = False, 1.0
            d[w] = np.sqrt(s[w])
            lo_f[j, j, w] = d[w]
        for i in range(j + 1, p + 1):
            mij = g[j + 1, i + 1] if i < p else g[0, j + 1]
            lij = lo_f[i, j]
            lij[:width] = mij[:width]
            for k in range(j):
                lik, ljk = lo_f[i, k], lo_f[j, k]
                for w in range(width):
                    lij[w] -= lik[w] * ljk[w]
            for w in range(width):
                lij[w] /= d[w]


@numba.njit(cache=True, nogil=True)
def _nested_ls_rows(lags, head, tail, p, h, tol):  # pragma: no cover (compiled; tested through the wrapper)
    """:func:`nested_ls`'s factor and RSS from the products, :data:`_LANES` rows at a time; ``ok`` false where singular."""
    rows = lags.shape[0]
    chol, rss = np.zeros((rows, p + 1, p + 1)), np.zeros((rows, p + 1))
    ok = np.ones(rows, dtype=np.bool_)
    g, lo_f = np.empty((p + 1, p + 1, _LANES)), np.zeros((p + 1, p + 1, _LANES))
    for lo in range(0, rows, _LANES):
        width = min(_LANES, rows - lo)
        _gram_lanes(lags, head, tail, p, h, lo, width, g)
        _cholesky_lanes(g, p, width, tol, lo_f, ok[lo : lo + width])
        for w in range(width):
            r = lo + w
            last = lo_f[p, p, w] * lo_f[p, p, w]
            rss[r, p] = last
            z2 = 0.0
            for i in range(p - 1, -1, -1):  # rss[m] = L_pp² + Σ_{i>=m} L_pi²
                z2 += lo_f[p, i, w] * lo_f[p, i, w]
                rss[r, i] = last + z2
            for i in range(p + 1):
                for j in range(i + 1):
                    chol[r, i, j] = lo_f[i, j, w]
    return chol, rss, ok


def nested_ls_products(lags: np.ndarray, head: np.ndarray, tail: np.ndarray, p: int,
                       hold_back: int) -> tuple[np.ndarray, np.ndarray]:
    """:func:`nested_ls` of the lagged Gram matrices that lag products give, compiled.

    Parameters
    ----------
    lags, head, tail : ndarray
        ``(B, >= p+1)`` lag products, ``(B, >= hold_back)`` first and ``(B, >= p)``
        last samples of the demeaned series (:class:`cpa_stream.models.ar.LagProducts`).
    p, hold_back : int
        Largest order and hold-back of the LS fit.

    Returns
    -------
    chol, rss : ndarray
        As :func:`nested_ls` returns them for ``LagProducts.gram(p, hold_back)``.
    """
    tail = tail[:, tail.shape[1] - p:]
    chol, rss, ok = _nested_ls_rows(np.ascontiguousarray(lags[:, : p + 1]), np.ascontiguousarray(head[:, :hold_back]),
                                    np.ascontiguousarray(tail), int(p), int(hold_back), SINGULAR_TOL)
    if not ok.all():
        _raise_singular(np.flatnonzero(~ok), p)
    return chol, rss


@numba.njit(cache=True, nogil=True)
def _solve_rows(chol, order):  # pragma: no cover (compiled; tested through the wrapper)
    rows, p = chol.shape[0], chol.shape[1] - 1
    out = np.zeros((rows, p + 1))
    phi = np.zeros(p)
    for r in range(rows):
        lo, m = chol[r], order[r]
        for i in range(m - 1, -1, -1):
            acc = lo[p, i]
            for j in range(i + 1, m):
                acc -= lo[j, i] * phi[j]
            phi[i] = acc / lo[i, i]
        out[r, 0] = 1.0
        for i in range(m):
            out[r, i + 1] = -phi[i]
    return out


def solve_nested(chol: np.ndarray, order: np.ndarray) -> np.ndarray:
    """:func:`nested_coefficients`, compiled: the AR polynomials ``(B, p+1)`` of per-row ``order``."""
    return _solve_rows(np.ascontiguousarray(chol), np.ascontiguousarray(order, dtype=np.int64))


def burg_recursion(x: np.ndarray, p: int) -> tuple[np.ndarray, np.ndarray]:
    """Burg's reflection coefficients and the AR polynomials of every order 1..p.

    Batched over rows, the recursion of statsmodels ``pacf_burg``.

    Returns
    -------
    polys : ndarray, shape (B, p, p+1)
        ``polys[:, m-1]`` is the monic AR(m) polynomial, zero-padded.
    sigma2 : ndarray, shape (B, p)
        ``(1 − k_m²) d_m / (2 (N − m))`` for ``m = 1..p`` (statsmodels' convention).
    """
    bsz, n = x.shape
    u = x[:, ::-1].copy()
    v = u.copy()
    kappa = np.zeros((bsz, p + 1))
    d = np.zeros((bsz, p + 1))
    d[:, 1] = np.einsum("bt,bt->b", u[:, :-1], u[:, :-1]) + np.einsum("bt,bt->b", v[:, 1:], v[:, 1:])
    kappa[:, 1] = 2 / d[:, 1] * np.einsum("bt,bt->b", v[:, 1:], u[:, :-1])
    for i in range(1, p):
        ki = kappa[:, i, None]
        u_new = u[:, :-1] - ki * v[:, 1:]
        v[:, 1:] = v[:, 1:] - ki * u[:, :-1]
        u[:, 1:] = u_new
        d[:, i + 1] = (1 - kappa[:, i] ** 2) * d[:, i] - v[:, i] ** 2 - u[:, -1] ** 2
        kappa[:, i + 1] = 2 / d[:, i + 1] * np.einsum("bt,bt->b", v[:, i + 1 :], u[:, i:-1])
    sigma2 = (1 - kappa[:, 1:] ** 2) * d[:, 1:] / (2.0 * (n - np.arange(1, p + 1)))
    # Levinson step-up from reflection coefficients: φ^(m)_j = φ^(m-1)_j − k_m φ^(m-1)_{m-j}
    polys = np.zeros((bsz, p, p + 1))
    phi = np.zeros((bsz, p + 1))
    for m in range(1, p + 1):
        prev = phi[:, 1:m].copy()
        phi[:, 1:m] = prev - kappa[:, m, None] * prev[:, ::-1]
        phi[:, m] = kappa[:, m]
        polys[:, m - 1, 1:] = -phi[:, 1:]
    polys[:, :, 0] = 1.0
    return polys, sigma2
