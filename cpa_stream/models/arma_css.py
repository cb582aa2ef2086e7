"""Compiled CSS refinement of ARMA(p, q) fits, one Levenberg–Marquardt run per row (numba).

The same estimator and the same iteration as :func:`cpa_stream.models.arma.refine` on
:func:`cpa_stream.models.arma.css_objective` — conditional sum of squares
``S = Σ_{t≥h} a_t²``, Levenberg–Marquardt with Nielsen damping on the
unconstrained reflection-coefficient parameters ``u = artanh κ`` (every iterate
stationary and invertible), the same acceptance and stopping rules — compiled
and run row by row, so that bootstrap refits of ``B`` replicates cost no Python
per iteration. Rows are independent in the batched version too (per-row damping,
acceptance and convergence), so the two agree to rounding: tested in
``tests/test_arma_css.py``.

Why it is faster than the numpy version, beyond compilation:

* Rows run in blocks of ``_CHUNK`` with every inner loop over the rows of the
  block (the contiguous axis), so the recursions in time are vectorised across
  replicates; the LM bookkeeping (k × k solves, the u-space transform) is per row.
* ``∂a_t/∂α_i = (1/C)[y_{t−i} 1(t ≥ h)]`` needs ``p`` recursive filters in the
  numpy version. By linearity, channel ``i`` is channel ``i − 1`` delayed one
  sample plus ``y_{h−i}`` times the impulse response ``ψ`` of ``1/C``:
  ``d_{i,s} = d_{i−1,s−1} + y_{h−i} ψ_s`` (``s = t − h``). So one filter of the
  data, one of the impulse and ``p − 1`` shifted axpys give all AR channels.
* ``∂a_t/∂c_j = −v_{t−j}`` with ``v = (1/C) a``: one filter, ``q`` shifts.
* The same shift structure gives ``J Jᵀ`` from ``3p + 3q`` running products
  instead of ``(p+q)(p+q+1)/2`` (:func:`_assemble`).

Examples
--------
>>> import numpy as np
>>> from scipy.signal import lfilter
>>> y = lfilter([1, 0.4], [1, -0.6], np.random.default_rng(1).standard_normal((2, 1500)), axis=1)
>>> x = y - y.mean(axis=1, keepdims=True)
>>> theta, resid, conv, n_iter = refine_css(x, 1, 1, 1, np.array([[-0.5, 0.3], [-0.5, 0.3]]), 50, 1e-8,
...                                        np.array([0.999, 1 - 1e-7]))
>>> theta.shape, resid.shape, bool(conv.all())
((2, 2), (2, 1499), True)
"""
from __future__ import annotations

import numba
import numpy as np

__all__ = ["refine_css", "warm_up"]

#: Iteration constants shared with the numpy reference :func:`cpa_stream.models.arma.refine`.
_U_STEP = 1e-7  # forward-difference step of ∂θ/∂u
_LAMBDA0 = 1e-3  # initial Levenberg–Marquardt damping
_LAMBDA_MAX = 1e10  # a row whose damping passes this has no admissible step left


@numba.njit(cache=True, nogil=True)
def _step_up(kappa, out):  # pragma: no cover (compiled twin of models.lagpoly.step_up; tested through refine_css)
    """Monic lag polynomial ``out`` (m+1,) from reflection coefficients ``kappa`` (m,)."""
    m = kappa.size
    out[0] = 1.0
    for i in range(1, m + 1):
        out[i] = 0.0
    for k in range(m):
        kap = kappa[k]
        # new[i] = old[i] + κ old[k+1−i], i = 0..k+1, old[k+1] = 0: update pairs in place
        lo, hi = 1, k
        while lo < hi:
            a, b = out[lo], out[hi]
            out[lo] = a + kap * b
            out[hi] = b + kap * a
            lo += 1
            hi -= 1
        if lo == hi:
            out[lo] = out[lo] * (1.0 + kap)
        out[k + 1] = kap


@numba.njit(cache=True, nogil=True)
def _step_down(poly, kappa):  # pragma: no cover
    """Reflection coefficients ``kappa`` (m,) of a monic lag polynomial ``poly`` (m+1,)."""
    m = poly.size - 1
    cur = poly.copy()
    nxt = np.empty(m + 1)
    for k in range(m, 0, -1):
        kap = cur[k]
        kappa[k - 1] = kap
        den = 1.0 - kap * kap
        for i in range(k):
            nxt[i] = (cur[i] - kap * cur[k - i]) / den
        for i in range(k):
            cur[i] = nxt[i]


@numba.njit(cache=True, nogil=True)
def _to_theta(u, p, theta, poly_a, poly_c):  # pragma: no cover
    """``θ = [α, c]`` from ``u``: ``κ = tanh u``, step-up per polynomial."""
    k = u.size
    kap = np.tanh(u)
    _step_up(kap[:p], poly_a)
    _step_up(kap[p:], poly_c)
    for i in range(p):
        theta[i] = poly_a[i + 1]
    for j in range(k - p):
        theta[p + j] = poly_c[j + 1]


@numba.njit(cache=True, nogil=True)
def _to_u(theta, p, bound):  # pragma: no cover
    k = theta.size
    poly_a = np.ones(p + 1)
    poly_c = np.ones(k - p + 1)
    poly_a[1:] = theta[:p]
    poly_c[1:] = theta[p:]
    kap = np.empty(k)
    _step_down(poly_a, kap[:p])
    _step_down(poly_c, kap[p:])
    u = np.empty(k)
    for i in range(k):
        u[i] = np.arctanh(min(max(kap[i], -bound[i]), bound[i]))
    return u


@numba.njit(cache=True, nogil=True)
def _dtheta_du(u, p, theta, dmat, poly_a, poly_c):  # pragma: no cover
    """Forward-difference ``∂θ/∂u`` into ``dmat`` (k, k), as :func:`cpa_stream.models.arma._dtheta_du`."""
    k = u.size
    kap = np.tanh(u)
    for j in range(k):
        keep = kap[j]
        kap[j] = np.tanh(u[j] + _U_STEP)
        if j < p:
            _step_up(kap[:p], poly_a)
            for i in range(p):
                dmat[i, j] = (poly_a[i + 1] - theta[i]) / _U_STEP
            for i in range(p, k):
                dmat[i, j] = 0.0
        else:
            _step_up(kap[p:], poly_c)
            for i in range(p):
                dmat[i, j] = 0.0
            for i in range(p, k):
                dmat[i, j] = (poly_c[i - p + 1] - theta[i]) / _U_STEP
        kap[j] = keep


_CHUNK = 64  # rows per block pass: the block's recent history stays in L1


@numba.njit(cache=True, nogil=True, fastmath={"contract"})
def _block_pass(xt, h, p, q, rows, theta, ssr, gram, grad, resid, store, xb, hist):  # pragma: no cover
    """CSS pass of the rows ``rows`` (m ≤ ``_CHUNK``) at ``theta`` (m, k), vectorised across the rows.

    ``xt`` (N, B) holds the demeaned series time-major. Writes ``S`` into ``ssr``
    (m,), the θ-space ``J Jᵀ`` into ``gram`` (m, k, k) and ``J a`` into ``grad``
    (m, k); with ``store`` the residuals into ``resid[rows[b]]``. ``xb`` (N, _CHUNK)
    and ``hist`` (4, L, _CHUNK), ``L`` a power of two > q, are work space.

    Per sample: ``a`` (``A y`` then the ``1/C`` recursion), the impulse response
    ``ψ`` and AR channel 1 of ``1/C``, and ``v = a / C``, each summing the oldest
    lag first (ring buffers of the last ``L`` samples); AR channels ``i ≥ 2`` by
    ``d_{i,s} = d_{i−1,s−1} + y_{h−i} ψ_s``; MA channels ``−v_{s−j}``; then the
    Gram and gradient updates. Every inner loop runs over the rows of the block
    (the contiguous axis).
    """
    m, k = rows.size, p + q
    n_all = xt.shape[0]
    n = n_all - h
    mask = hist.shape[1] - 1
    for t in range(n_all):
        for b in range(m):
            xb[t, b] = xt[t, rows[b]]
    hist[:, :, :m] = 0.0
    coef = np.ascontiguousarray(theta.T)  # (k, m)
    jac = np.zeros((max(p, 1), m))  # AR channels d_1..d_p at the current sample, updated in place
    pz = max(p - 1, 1)
    y1 = np.zeros((max(p, 1), m))  # Σ d_1 d_c
    zz = np.zeros((pz, m))  # Σ ψ_s d_{l,s−1}
    x0 = np.zeros((pz, m))  # Σ d_l w_0 = −Σ d_l v
    x1 = np.zeros((q + 1, m))  # Σ d_1 w_j
    uu = np.zeros((q + 1, m))  # Σ ψ w_j
    m0 = np.zeros((max(q, 1), m))  # Σ v_s v_{s−j}
    pp = np.zeros(m)  # Σ ψ²
    r = np.zeros((k, m))
    sq = np.zeros(m)
    cur = np.empty((4, m))  # a, ψ, AR channel 1, v at the current sample
    # 2-D indexing only in the inner loops: a row view per loop would cost a reference count each
    for s in range(n):
        t, w = h + s, (s + q) & mask
        first = 1.0 if s == 0 else 0.0
        for b in range(m):
            cur[0, b] = xb[t, b]
        for i in range(1, p + 1):
            for b in range(m):
                cur[0, b] += coef[i - 1, b] * xb[t - i, b]
        for b in range(m):
            cur[1, b] = first
        for b in range(m):
            cur[2, b] = xb[t - 1, b] if p else 0.0
        for b in range(m):
            cur[3, b] = 0.0
        for j in range(q, 0, -1):  # oldest lag first: the newest value enters last
            o = (s + q - j) & mask
            c = p + j - 1
            for z in range(4):  # one loop per recursion: few pointers for the vectoriser's alias checks
                for b in range(m):
                    cur[z, b] -= coef[c, b] * hist[z, o, b]
        for b in range(m):
            cur[3, b] += cur[0, b]
        for z in range(4):
            for b in range(m):
                hist[z, w, b] = cur[z, b]
        for b in range(m):
            sq[b] += cur[0, b] * cur[0, b]
        for b in range(m):
            pp[b] += cur[1, b] * cur[1, b]
        if store:
            for b in range(m):
                resid[rows[b], s] = cur[0, b]
        for i in range(p - 1, 0, -1):  # d_{i+1,s} = d_{i,s−1} + y_{h−i−1} ψ_s; Σ ψ_s d_{i,s−1} on the way
            for b in range(m):
                zz[i - 1, b] += cur[1, b] * jac[i - 1, b]
                jac[i, b] = jac[i - 1, b] + xb[h - i - 1, b] * cur[1, b]
        if p:
            for b in range(m):
                jac[0, b] = cur[2, b]
        for i in range(p):
            for b in range(m):
                r[i, b] += jac[i, b] * cur[0, b]
            for b in range(m):
                y1[i, b] += jac[0, b] * jac[i, b]
        for i in range(p - 1):
            for b in range(m):
                x0[i, b] -= jac[i, b] * cur[3, b]
        for j in range(q):
            o = (s + q - j) & mask  # v_{s−j}
            if j:
                for b in range(m):
                    r[p + j - 1, b] -= hist[3, o, b] * cur[0, b]
                for b in range(m):
                    uu[j, b] -= cur[1, b] * hist[3, o, b]
                if p:
                    for b in range(m):
                        x1[j, b] -= jac[0, b] * hist[3, o, b]
            for b in range(m):
                m0[j, b] += cur[3, b] * hist[3, o, b]
        if q:
            o = s & mask  # v_{s−q}
            for b in range(m):
                r[p + q - 1, b] -= hist[3, o, b] * cur[0, b]
            for b in range(m):
                uu[q, b] -= cur[1, b] * hist[3, o, b]
            if p:
                for b in range(m):
                    x1[q, b] -= jac[0, b] * hist[3, o, b]
    wend = np.empty(max(q, 1))
    for b in range(m):
        ssr[b] = sq[b]
        for i in range(k):
            grad[b, i] = r[i, b]
        for j in range(q):  # w_{j,n−1} = −v_{n−1−j}
            wend[j] = -hist[3, (n - 1 - j + q) & mask, b]
        _assemble(p, q, xb[:h, b], jac[:, b], wend, y1[:, b], zz[:, b], pp[b], x0[:, b], x1[:, b], uu[:, b],
                  m0[:, b], gram[b])


@numba.njit(cache=True, nogil=True)
def _assemble(p, q, xh, dend, wend, y1, zz, pp, x0, x1, uu, m0, gram):  # pragma: no cover
    """``J Jᵀ`` of one row from the base products (1-based channels in the comments).

    With ``S`` the one-sample delay, ``D_i = S D_{i−1} + y_{h−i} Ψ`` and
    ``W_j = S W_{j−1}``, and ``⟨S A, S B⟩ = ⟨A, B⟩ − A_{n−1} B_{n−1}``:

    * ``⟨D_i, D_j⟩ = ⟨D_{i−1}, D_{j−1}⟩ − d_{i−1,n−1} d_{j−1,n−1}``
      ``+ y_{h−i} Z_{j−1} + y_{h−j} Z_{i−1} + y_{h−i} y_{h−j} P``
    * ``⟨D_i, W_j⟩ = ⟨D_{i−1}, W_{j−1}⟩ − d_{i−1,n−1} w_{j−1,n−1} + y_{h−i} U_j``
    * ``⟨W_i, W_j⟩ = ⟨W_{i−1}, W_{j−1}⟩ − w_{i−1,n−1} w_{j−1,n−1}``

    from ``⟨D_1, D_j⟩``, ``Z_l = ⟨Ψ, S D_l⟩``, ``P = ⟨Ψ, Ψ⟩``, ``⟨D_l, W_0⟩``,
    ``⟨D_1, W_j⟩``, ``U_j = ⟨Ψ, W_j⟩`` and ``⟨W_0, W_m⟩`` (accumulated in the time loop).
    """
    hh = xh.size
    for j in range(p):  # AR–AR, row 1 then the recursion along diagonals
        gram[0, j] = y1[j]
    for i in range(1, p):
        xi = xh[hh - i - 1]
        for j in range(i, p):
            xj = xh[hh - j - 1]
            gram[i, j] = (gram[i - 1, j - 1] - dend[i - 1] * dend[j - 1] + xi * zz[j - 1] + xj * zz[i - 1]
                          + xi * xj * pp)
    for i in range(p):
        for j in range(i):
            gram[i, j] = gram[j, i]
    if p and q:  # AR–MA: column j = 0 (⟨D_l, W_0⟩) seeds the recursion; row 1 is direct
        xam = np.empty((p, q + 1))
        for i in range(p - 1):
            xam[i, 0] = x0[i]
        xam[p - 1, 0] = 0.0  # unused
        for j in range(1, q + 1):
            xam[0, j] = x1[j]
        for i in range(1, p):
            xi = xh[hh - i - 1]
            for j in range(1, q + 1):
                xam[i, j] = xam[i - 1, j - 1] - dend[i - 1] * wend[j - 1] + xi * uu[j]
        for i in range(p):
            for j in range(1, q + 1):
                gram[i, p + j - 1] = xam[i, j]
                gram[p + j - 1, i] = xam[i, j]
    for i in range(q):  # MA–MA: ⟨W_{i+1}, W_{j+1}⟩ from ⟨W_0, W_m⟩
        for j in range(i, q):
            val = m0[j - i]
            for l in range(i + 1):  # ⟨W_{i+1}, W_{j+1}⟩ = ⟨W_0, W_{j−i}⟩ − Σ_{l=0..i} w_{l} w_{l+j−i}
                val -= wend[l] * wend[l + j - i]
            gram[p + i, p + j] = val
            gram[p + j, p + i] = val


@numba.njit(cache=True, nogil=True)
def _normal_eqs(xt, h, p, q, rows, u, resid, store, ssr, gram, grad):  # pragma: no cover
    """``S``, u-space ``Dᵀ (J Jᵀ) D`` and ``Dᵀ J a`` of the rows ``rows`` at ``u`` (B, k), row-indexed outputs."""
    k = p + q
    poly_a, poly_c = np.empty(p + 1), np.empty(q + 1)
    dmat = np.empty((k, k))
    ring = 1
    while ring <= q:
        ring *= 2
    xb, hist = np.empty((xt.shape[0], _CHUNK)), np.empty((4, ring, _CHUNK))
    theta = np.empty((_CHUNK, k))
    s_blk, g_blk, r_blk = np.empty(_CHUNK), np.empty((_CHUNK, k, k)), np.empty((_CHUNK, k))
    for lo in range(0, rows.size, _CHUNK):
        sel = rows[lo:lo + _CHUNK]
        m = sel.size
        for b in range(m):
            _to_theta(u[sel[b]], p, theta[b], poly_a, poly_c)
        _block_pass(xt, h, p, q, sel, theta[:m], s_blk, g_blk, r_blk, resid, store, xb, hist)
        for b in range(m):
            row = sel[b]
            ssr[row] = s_blk[b]
            _dtheta_du(u[row], p, theta[b], dmat, poly_a, poly_c)
            _congruence(dmat, g_blk[b], r_blk[b], gram[row], grad[row])


@numba.njit(cache=True, nogil=True)
def _finite(ssr, gram):  # pragma: no cover
    if not np.isfinite(ssr):
        return False
    for v in gram.ravel():
        if not np.isfinite(v):
            return False
    return True


# Small dense algebra by hand: numba's np.linalg / BLAS bindings take most of a cold compile (~30 s).
@numba.njit(cache=True, nogil=True)
def _dot(a, b):  # pragma: no cover
    acc = 0.0
    for i in range(a.size):
        acc += a[i] * b[i]
    return acc


@numba.njit(cache=True, nogil=True)
def _quad(mat, v):  # pragma: no cover
    acc = 0.0
    for i in range(v.size):
        for j in range(v.size):
            acc += v[i] * mat[i, j] * v[j]
    return acc


@numba.njit(cache=True, nogil=True)
def _congruence(dmat, g_theta, r_theta, gram, grad):  # pragma: no cover
    """``gram = Dᵀ G D``, ``grad = Dᵀ r``."""
    k = dmat.shape[0]
    tmp = np.zeros((k, k))
    for i in range(k):
        for m in range(k):
            gim = g_theta[i, m]
            for j in range(k):
                tmp[i, j] += gim * dmat[m, j]
    for i in range(k):
        acc = 0.0
        for m in range(k):
            acc += dmat[m, i] * r_theta[m]
        grad[i] = acc
        for j in range(k):
            acc = 0.0
            for m in range(k):
                acc += dmat[m, i] * tmp[m, j]
            gram[i, j] = acc


@numba.njit(cache=True, nogil=True)
def _solve(a, rhs):  # pragma: no cover
    """``a⁻¹ rhs`` by Gaussian elimination with partial pivoting (``a`` is overwritten)."""
    k = rhs.size
    x = rhs.copy()
    for c in range(k):
        piv = c
        for i in range(c + 1, k):
            if abs(a[i, c]) > abs(a[piv, c]):
                piv = i
        if piv != c:
            for j in range(k):
                a[c, j], a[piv, j] = a[piv, j], a[c, j]
            x[c], x[piv] = x[piv], x[c]
        d = a[c, c]
        for i in range(c + 1, k):
            f = a[i, c] / d
            if f != 0.0:
                for j in range(c, k):
                    a[i, j] -= f * a[c, j]
                x[i] -= f * x[c]
    for c in range(k - 1, -1, -1):
        acc = x[c]
        for j in range(c + 1, k):
            acc -= a[c, j] * x[j]
        x[c] = acc / a[c, c]
    return x


@numba.njit(cache=True, nogil=True)
def _lm_step(gram, grad, lam):  # pragma: no cover
    """``(G + λ diag G) δ = −g`` with the diagonal floored at ``1e-12 max diag``."""
    k = grad.size
    floor = 0.0
    for i in range(k):
        floor = max(floor, gram[i, i])
    floor = 1e-12 * floor + 1e-300
    damped = gram.copy()
    for i in range(k):
        damped[i, i] += lam * max(gram[i, i], floor)
    return _solve(damped, -grad)


@numba.njit(cache=True, nogil=True)
def _refine_rows(xt, h, p, q, theta0, bound, max_iter, tol, lam0):  # pragma: no cover
    """Levenberg–Marquardt of every row (the loop of :func:`cpa_stream.models.arma.refine`), passes batched over rows.

    One call site of :func:`_normal_eqs` (start, iterations, final residuals): the
    compiler inlines the large pass once, not three times (a cold compile halves).
    """
    bsz, k, n = theta0.shape[0], p + q, xt.shape[0] - h
    u = np.empty((bsz, k))
    for b in range(bsz):
        u[b] = _to_u(theta0[b], p, bound)
    u_max = np.arctanh(bound)
    resid = np.empty((bsz, n))
    ssr, gram, grad = np.empty(bsz), np.empty((bsz, k, k)), np.empty((bsz, k))
    s_new, g_new, d_new = np.empty(bsz), np.empty((bsz, k, k)), np.empty((bsz, k))
    lam, nu = np.full(bsz, lam0), np.full(bsz, 2.0)
    pred = np.empty(bsz)
    cand = u.copy()
    active = np.ones(bsz, dtype=np.bool_)
    everyone = np.arange(bsz)
    n_iter = 0
    stage = 0  # 0: objective at the start, 1: iterations, 2: final residuals
    while True:
        rows, pts, store = everyone, u, False
        o_s, o_g, o_d = ssr, gram, grad
        if stage == 1:
            rows = np.flatnonzero(active)
            if rows.size == 0 or n_iter >= max_iter:
                stage = 2
        if stage == 1:
            n_iter += 1
            for row in rows:
                step = _lm_step(gram[row], grad[row], lam[row])
                pred[row] = -(2.0 * _dot(step, grad[row]) + _quad(gram[row], step))
                for i in range(k):
                    cand[row, i] = min(max(u[row, i] + step[i], -u_max[i]), u_max[i])
            pts, o_s, o_g, o_d = cand, s_new, g_new, d_new
        elif stage == 2:
            rows, store, o_s, o_g, o_d = everyone, True, s_new, g_new, d_new
        _normal_eqs(xt, h, p, q, rows, pts, resid, store, o_s, o_g, o_d)
        if stage == 0:
            stage = 1
            continue
        if stage == 2:
            break
        for row in rows:
            gain = ssr[row] - s_new[row] if _finite(s_new[row], g_new[row]) else -np.inf
            better = gain > 0
            rel = 0.0
            if better:
                rel = gain / ssr[row]
                u[row] = cand[row]
                ssr[row] = s_new[row]
                gram[row] = g_new[row]
                grad[row] = d_new[row]
                r = min(max(gain / max(pred[row], 1e-300), 0.0), 1.0)
                lam[row] = max(lam[row] * max(1.0 / 3.0, 1.0 - (2.0 * r - 1.0) ** 3), 1e-12)
                nu[row] = 2.0
            else:
                lam[row] *= nu[row]
                nu[row] *= 2.0
            if (better and rel < tol) or lam[row] > _LAMBDA_MAX:
                active[row] = False
    theta = np.empty((bsz, k))
    poly_a, poly_c = np.empty(p + 1), np.empty(q + 1)
    for b in range(bsz):
        _to_theta(u[b], p, theta[b], poly_a, poly_c)
    return theta, resid, ~active, n_iter


def refine_css(x: np.ndarray, h: int, p: int, q: int, theta: np.ndarray, max_iter: int, tol: float,
               bound: np.ndarray, lambda0: float = _LAMBDA0):
    """CSS Levenberg–Marquardt for every row of ``x`` from ``theta``; as ``refine(css_objective(x, h, p), …)``.

    Parameters
    ----------
    x : ndarray, shape (B, N)
        Demeaned series.
    h, p, q : int
        Hold-back (``h ≥ p``) and orders (``p + q ≥ 1``).
    theta : ndarray, shape (B, p+q)
        Start ``[α, c]`` (the sign convention of docs/methods.md#conventions-and-signals), stationary and invertible.
    max_iter : int
    tol : float
        Stop a row when an accepted step lowers ``S`` by less than ``tol·S``.
    bound : ndarray, shape (p+q,)
        Bounds on ``|κ|``, AR part first (:func:`cpa_stream.models.arma.fit_arma` passes
        :data:`~cpa_stream.models.arma.AR_KAPPA_LIMIT` and :data:`~cpa_stream.models.arma.MA_KAPPA_LIMIT`).
    lambda0 : float
        Initial damping (as :func:`cpa_stream.models.arma.refine`).

    Returns
    -------
    theta (B, p+q), resid (B, N − h), converged (B,) bool, n_iter (the largest over rows)
    """
    x = np.asarray(x, dtype=float)
    xt = np.ascontiguousarray(x.T)
    theta = np.ascontiguousarray(np.broadcast_to(theta, (x.shape[0], p + q)), dtype=float)
    out, resid, conv, n_iter = _refine_rows(xt, int(h), int(p), int(q), theta, np.ascontiguousarray(bound, float),
                                            int(max_iter), float(tol), float(lambda0))
    return out, resid, conv, int(n_iter)


def warm_up() -> None:
    """Compile (or load from numba's cache) the kernels now, not on the first window."""
    x = np.random.default_rng(0).standard_normal((1, 40))
    refine_css(x, 1, 1, 1, np.array([[-0.1, 0.1]]), 2, 1e-8, np.array([0.9, 0.9]))
