"""Batched ARMA(p, q) fitting: conditional least squares or exact ML (docs/methods.md#arma-estimators).

Why ARMA: a loop with integral action puts a zero of ``ψ = C/A`` on the unit
circle, so no finite AR approximates ``y`` well and the AR-route Harris index
converges to the wrong value (worked example: AR(10) → 1.30 instead of 1.516).

Series come as ``(B, N)`` arrays, one series per row (1-D input is one series);
all rows are fitted at once. Models are monic lag polynomials in the sign
convention of docs/methods.md#conventions-and-signals, ``A(z⁻¹) y_t = C(z⁻¹) a_t``:

* ``ar = [1, α₁, …, α_p]`` — the *negative* of statsmodels' AR parameters;
* ``ma = [1, c₁, …, c_q]`` — the *same* sign as statsmodels' MA parameters.

Estimator
---------
Conditional sum of squares (CSS, the default): with ``h = hold_back`` (default
``p``), ``a_t = 0`` for ``t < h`` and ``a_t = (A y)_t − Σ c_j a_{t−j}`` for
``t ≥ h``; minimise ``S = Σ_{t≥h} a_t²``. Start: Hannan–Rissanen (long AR by
least squares, then a regression on lagged ``y`` and lagged long-AR residuals);
start roots outside the unit circle are reflected inside. Refinement:
Levenberg–Marquardt (Nielsen damping) on ``S`` for all rows at once, with the
exact derivatives

    ∂a_t/∂α_i = (1/C) [y_{t−i} 1(t ≥ h)],     ∂a_t/∂c_j = −(1/C) a_{t−j},

per-row damping, acceptance and convergence, compiled and batched across rows
(:mod:`cpa_stream.models.arma_css`; :func:`refine` on :func:`css_objective` is the same
iteration in numpy, kept as its reference and for the exact likelihood). The iteration runs on ``u = artanh κ``, ``κ`` the reflection
coefficients of ``A`` and of ``C`` (bounded by :data:`AR_KAPPA_LIMIT`,
:data:`MA_KAPPA_LIMIT`), so every
iterate is stationary and invertible and a boundary optimum — the MA unit root
of integral action — is approached smoothly rather than by rejected steps.

``method="ml"`` continues from the CSS fit with the exact Gaussian likelihood
(:mod:`cpa_stream.models.arma_ml`), equal to statsmodels ``ARIMA.fit()``. CSS matches the
ML reference from N ≈ 200 up; below, CSS pays nothing for near-unit AR roots and
ξ̂ gets a heavy right tail, so use ``"ml"`` below N ≈ 200
(docs/performance-notes.md#arma-css-and-ml-accuracy).

Examples
--------
>>> import numpy as np
>>> from scipy.signal import lfilter
>>> rng = np.random.default_rng(1)
>>> y = lfilter([1, 0.4], [1, -0.6], rng.standard_normal((4, 2000)), axis=1)
>>> fit = fit_arma(y, 1, 1)
>>> fit.ar.shape, fit.ma.shape, bool(fit.converged.all())
((4, 2), (4, 2), True)
>>> bool(np.allclose(fit.ar[:, 1], -0.6, atol=0.08) and np.allclose(fit.ma[:, 1], 0.4, atol=0.08))
True
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from scipy.signal import lfilter

from cpa_stream.models.ar import check_series, fit_ar
from cpa_stream.models.arma_css import _LAMBDA0, _LAMBDA_MAX, _U_STEP, refine_css  # one set of iteration constants
from cpa_stream.models.arma_ml import exact_loglike, ml_objective
from cpa_stream.checks import check_int
from cpa_stream.errors import InvalidParameterError
from cpa_stream.models.lagpoly import step_down, step_up

__all__ = ["ARMAFit", "fit_arma", "arma_min_length", "refine", "css_objective",
           "MA_KAPPA_LIMIT", "AR_KAPPA_LIMIT"]

#: Bounds on the reflection coefficients of ``C`` and ``A``: every fit is invertible and
#: stationary. The MA bound lets a fit approach the unit-circle zero of integral action;
#: the AR bound keeps it away from a unit AR root, which no windowed stationary loop has
#: and which CSS (no start-up penalty) would otherwise reach on short windows (ξ̂ → ∞).
MA_KAPPA_LIMIT = 1 - 1e-7
AR_KAPPA_LIMIT = 0.999


@dataclass(frozen=True)
class ARMAFit:
    """ARMA models fitted to a batch of series (mirrors :class:`cpa_stream.models.ar.ARFit`).

    Attributes
    ----------
    ar : ndarray, shape (B, p+1)
        Monic AR lag polynomials ``[1, α₁, …, α_p]`` (``A y = C a``).
    ma : ndarray, shape (B, q+1)
        Monic MA lag polynomials ``[1, c₁, …, c_q]``.
    sigma2 : ndarray, shape (B,)
        Innovation variance estimate ``S / nobs``.
    resid : ndarray, shape (B, nobs)
        One-step CSS residuals ``a_t``, ``t = hold_back … N−1``.
    order : tuple of int
        ``(p, q)``.
    nobs : int
        Residuals per series, ``N − hold_back``.
    mean : ndarray, shape (B,)
        The mean removed from each series (zeros when ``demean=False``).
    aic : ndarray, shape (B,)
        ``nobs (ln(2π σ̂²) + 1) + 2 (p + q + 1)`` — ``−2 llf + 2k`` with the
        Gaussian conditional likelihood, ``k`` counting the innovation variance
        (the convention of :mod:`cpa_stream.models.ar_select` and statsmodels) — on this
        fit's own sample; compare models of different classes and orders with
        :func:`cpa_stream.models.model_select.select_model`, which uses a common sample.
    converged : ndarray of bool, shape (B,)
        True where the refinement stopped before ``max_iter``: the relative
        decrease of ``S`` fell below ``tol``, or no admissible step lowers ``S``.
    n_iter : int
        Refinement iterations run (the largest over rows).
    method : str
        ``"css"``.
    """

    ar: np.ndarray
    ma: np.ndarray
    sigma2: np.ndarray
    resid: np.ndarray
    order: tuple[int, int]
    nobs: int
    mean: np.ndarray
    aic: np.ndarray
    converged: np.ndarray
    n_iter: int
    method: str


def _long_ar_min(p: int, q: int) -> int:
    return max(2 * max(p, q), 1)


def arma_min_length(p: int, q: int, hold_back: int | None = None) -> int:
    """Shortest series :func:`fit_arma` accepts for ARMA(p, q).

    The Hannan–Rissanen start needs a long AR of order ``m ≥ 2 max(p, q)``
    (``2m + 2`` samples) and then ``2 (p + q) + 1`` regression rows after
    ``m + q`` samples; the refinement needs ``p + q + 1`` residuals after the hold-back.
    """
    m = _long_ar_min(p, q)
    hb = p if hold_back is None else hold_back
    return max(2 * m + 2, m + q + 2 * (p + q) + 1, hb + p + q + 1)


def _long_ar_order(n: int, p: int, q: int) -> int:
    """Long-AR order of the Hannan–Rissanen start: ``max(2 max(p,q), ⌊ln² N / 2⌋)``, kept feasible."""
    m = max(_long_ar_min(p, q), int(np.floor(np.log(n) ** 2 / 2)))
    feasible = min(n - q - 2 * (p + q) - 1, (n - 2) // 2)
    return max(_long_ar_min(p, q), min(m, feasible))


def _lagged(x: np.ndarray, start: int, lags: int) -> np.ndarray:
    """``(B, lags, N − start)`` block whose channel ``i`` is ``x_{t−i−1}``, ``t ≥ start``."""
    n = x.shape[1]
    out = np.empty((x.shape[0], lags, n - start))
    for i in range(1, lags + 1):
        out[:, i - 1] = x[:, start - i : n - i]
    return out


def _solve_ls(design: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Batched least squares, ``design`` (B, k, n), ``target`` (B, n) → (B, k)."""
    gram = design @ design.transpose(0, 2, 1)
    rhs = design @ target[..., None]
    # a tiny ridge keeps exactly collinear regressors (common AR/MA factors) solvable
    ridge = 1e-10 * np.trace(gram, axis1=1, axis2=2)[:, None, None] * np.eye(gram.shape[1])
    return np.linalg.solve(gram + ridge, rhs)[..., 0]


def _hannan_rissanen(x: np.ndarray, p: int, q: int) -> tuple[np.ndarray, np.ndarray]:
    """Hannan–Rissanen start: ``(ar (B, p+1), ma (B, q+1))`` in the sign of ``A y = C a``."""
    bsz, n = x.shape
    if q == 0:
        return fit_ar(x, p, demean=False).ar, np.ones((bsz, 1))
    m = _long_ar_order(n, p, q)
    ehat = np.zeros_like(x)
    ehat[:, m:] = fit_ar(x, m, demean=False).resid
    start = m + q
    blocks = [_lagged(x, start, p)] if p else []
    blocks.append(_lagged(ehat, start, q))
    beta = _solve_ls(np.concatenate(blocks, axis=1), x[:, start:])
    ar = np.concatenate([np.ones((bsz, 1)), -beta[:, :p]], axis=1)
    ma = np.concatenate([np.ones((bsz, 1)), beta[:, p:]], axis=1)
    return ar, ma


def _roots(poly: np.ndarray) -> np.ndarray:
    """Roots ``(B, k)`` of ``z^k P(z⁻¹)`` for monic lag polynomials ``(B, k+1)``."""
    k = poly.shape[1] - 1
    comp = np.zeros((poly.shape[0], k, k))
    comp[:, 0, :] = -poly[:, 1:]
    comp[:, np.arange(1, k), np.arange(k - 1)] = 1.0
    return np.linalg.eigvals(comp)


def _reflect_inside(poly: np.ndarray, limit: float) -> np.ndarray:
    """Replace roots of modulus ``≥ limit`` by their reflection ``1/r̄`` (capped at ``limit``).

    Reflection keeps the spectral shape of the factor: the natural repair of a
    non-invertible MA or explosive AR start.
    """
    if poly.shape[1] == 1:
        return poly
    roots = _roots(poly)
    mod = np.abs(roots)
    outside = mod >= limit
    if not outside.any():
        return poly
    safe = np.where(mod > 0, mod, 1.0)
    roots = np.where(outside, roots / safe * np.minimum(1.0 / safe, limit), roots)
    out = np.ones((poly.shape[0], 1), dtype=complex)
    for k in range(roots.shape[1]):  # multiply by (1 − r_k z⁻¹), batched over rows
        out = np.concatenate([out, np.zeros((out.shape[0], 1))], axis=1)
        out[:, 1:] -= roots[:, k, None] * out[:, :-1]
    return np.where(outside.any(axis=1)[:, None], out.real, poly)


def _css_pass(x: np.ndarray, work: np.ndarray, rows: np.ndarray, ar: np.ndarray, ma: np.ndarray):
    """CSS residuals ``(b, n)`` and normal equations ``J Jᵀ`` ``(b, k, k)``, ``J r`` ``(b, k)``.

    ``J`` is the Jacobian ``(b, p+q, n)`` of the residuals w.r.t. ``[α, c]`` for the
    series ``x[rows]`` with polynomials ``ar, ma`` (one per selected row).
    ``work`` is ``(B, p+1, n)``: channels ``1..p`` hold ``y_{t−i}`` (fixed),
    channel 0 is scratch for ``(A y)_t``. Rows have different ``C``, so the
    recursive filters run per row through ``scipy.signal.lfilter`` over the
    ``(p+1, n)`` block (faster than a Python loop over time vectorised across
    rows: see ``benchmarks/arma_speed.py``).
    """
    p, q, n = work.shape[1] - 1, ma.shape[1] - 1, work.shape[2]
    h = x.shape[1] - n
    jac = np.empty((rows.size, p + q, n))
    resid = np.empty((rows.size, n))
    v = np.empty((rows.size, n))
    for i, b in enumerate(rows):
        blk = work[b]
        np.add(x[b, h:], ar[i, 1:] @ blk[1:], out=blk[0])
        if q == 0:
            resid[i], jac[i] = blk[0], blk[1:]
            continue
        out = lfilter([1.0], ma[i], blk, axis=-1)
        resid[i], jac[i, :p] = out[0], out[1:]
        v[i] = lfilter([1.0], ma[i], out[0])
    for j in range(1, q + 1):
        jac[:, p + j - 1, :j] = 0.0
        np.negative(v[:, : n - j], out=jac[:, p + j - 1, j:])
    return resid, jac @ jac.transpose(0, 2, 1), (jac @ resid[..., None])[..., 0]


def _split(theta: np.ndarray, p: int) -> tuple[np.ndarray, np.ndarray]:
    one = np.ones((theta.shape[0], 1))
    return np.concatenate([one, theta[:, :p]], axis=1), np.concatenate([one, theta[:, p:]], axis=1)


def _lm_step(gram: np.ndarray, grad: np.ndarray, lam: np.ndarray) -> np.ndarray:
    """Levenberg–Marquardt steps ``(B, k)``: ``(G + λ diag G) δ = −g``, batched."""
    diag = np.diagonal(gram, axis1=1, axis2=2)
    floor = 1e-12 * diag.max(axis=1, keepdims=True) + 1e-300
    damped = gram.copy()
    idx = np.arange(gram.shape[1])
    damped[:, idx, idx] += lam[:, None] * np.maximum(diag, floor)
    return -np.linalg.solve(damped, grad[..., None])[..., 0]


def _damping(lam, nu, rho, accepted):
    """Nielsen's update of the LM damping (smoother than ×10 / ÷10, fewer iterations)."""
    shrink = np.maximum(1.0 / 3.0, 1.0 - (2.0 * np.clip(rho, 0.0, 1.0) - 1.0) ** 3)
    lam = np.where(accepted, np.maximum(lam * shrink, 1e-12), lam * nu)
    nu = np.where(accepted, 2.0, nu * 2.0)
    return lam, nu


def css_objective(x: np.ndarray, h: int, p: int):
    """``pass_fn(rows, ar, ma) -> (resid, JJᵀ, Jr)`` of the CSS for :func:`refine`."""
    work = np.empty((x.shape[0], p + 1, x.shape[1] - h))
    work[:, 1:] = _lagged(x, h, p)
    return lambda rows, ar, ma: _css_pass(x, work, rows, ar, ma)


def _to_theta(u: np.ndarray, p: int) -> np.ndarray:
    """Unconstrained ``u`` → ``[α, c]``: ``κ = tanh u`` per polynomial, then step-up.

    Every ``u`` maps to a stationary ``A`` and an invertible ``C`` (|κ| < 1), so the
    refinement needs no projection and approaches a boundary optimum (an MA unit
    root) smoothly, as statsmodels' transform does.
    """
    kap = np.tanh(u)
    return np.concatenate([step_up(kap[:, :p])[:, 1:], step_up(kap[:, p:])[:, 1:]], axis=1)


def _to_u(theta: np.ndarray, p: int) -> np.ndarray:
    ar, ma = _split(theta, p)
    kap = np.concatenate([step_down(ar), step_down(ma)], axis=1)
    bound = _kappa_bound(p, kap.shape[1])
    return np.arctanh(np.clip(kap, -bound, bound))


def _kappa_bound(p: int, k: int) -> np.ndarray:
    return np.r_[np.full(p, AR_KAPPA_LIMIT), np.full(k - p, MA_KAPPA_LIMIT)]


def _dtheta_du(u: np.ndarray, p: int) -> np.ndarray:
    """Forward-difference ``∂θ/∂u`` ``(B, k, k)``; exactness is not needed: ``Dᵀg = 0 ⇔ g = 0``."""
    base = _to_theta(u, p)
    k = u.shape[1]
    pts = np.repeat(u[:, None, :], k, axis=1)
    pts[:, np.arange(k), np.arange(k)] += _U_STEP
    cols = _to_theta(pts.reshape(-1, k), p).reshape(u.shape[0], k, k)
    return ((cols - base[:, None, :]) / _U_STEP).transpose(0, 2, 1)


def _in_u(pass_fn, p: int):
    """Wrap a θ-space ``pass_fn`` into u-space: ``G_u = Dᵀ G D``, ``g_u = Dᵀ g``."""

    def wrapped(rows, u):
        theta = _to_theta(u, p)
        resid, gram, grad = pass_fn(rows, *_split(theta, p))
        dmat = _dtheta_du(u, p)
        gram_u = dmat.transpose(0, 2, 1) @ gram @ dmat
        return resid, gram_u, (dmat.transpose(0, 2, 1) @ grad[..., None])[..., 0]

    return wrapped


def refine(pass_fn, theta: np.ndarray, p: int, max_iter: int, tol: float):
    """Levenberg–Marquardt on a sum of squares ``Σ r²``, all rows at once.

    ``pass_fn(rows, ar, ma)`` returns the residual vectors ``r`` of the selected
    rows with ``J Jᵀ`` and ``J r`` (θ-space); the iteration runs on the
    unconstrained reflection-coefficient parameters ``u`` (:func:`_to_theta`).
    Returns ``theta, r, converged, n_iter``.
    """
    fn = _in_u(pass_fn, p)
    u = _to_u(theta, p)
    u_max = np.arctanh(_kappa_bound(p, u.shape[1]))
    resid, gram, grad = fn(np.arange(u.shape[0]), u)
    ssr = np.sum(resid**2, axis=1)
    lam, nu = np.full(u.shape[0], _LAMBDA0), np.full(u.shape[0], 2.0)
    active = np.ones(u.shape[0], dtype=bool)
    n_iter = 0
    while active.any() and n_iter < max_iter:
        n_iter += 1
        rows = np.flatnonzero(active)
        step = _lm_step(gram[rows], grad[rows], lam[rows])
        # predicted decrease of S = Σr² from its quadratic model: −(2 δ·g + δᵀGδ)
        pred = -(2 * np.einsum("bk,bk->b", step, grad[rows]) + np.einsum("bk,bkl,bl->b", step, gram[rows], step))
        cand = np.clip(u[rows] + step, -u_max, u_max)
        r_new, g_new, d_new = fn(rows, cand)
        s_new = np.sum(r_new**2, axis=1)
        # a non-finite objective (exact likelihood at a numerically singular start-up) is a rejection
        gain = np.where(np.isfinite(s_new) & np.isfinite(g_new).all(axis=(1, 2)), ssr[rows] - s_new, -np.inf)
        imp = gain > 0
        acc = rows[imp]
        u[acc], resid[acc], ssr[acc] = cand[imp], r_new[imp], s_new[imp]
        gram[acc], grad[acc] = g_new[imp], d_new[imp]
        better = imp
        rel = np.where(better, gain, 0.0) / (ssr[rows] + np.where(better, gain, 0.0))
        lam[rows], nu[rows] = _damping(lam[rows], nu[rows], gain / np.maximum(pred, 1e-300), better)
        done = (better & (rel < tol)) | (lam[rows] > _LAMBDA_MAX)
        active[rows[done]] = False
    return _to_theta(u, p), resid, ~active, n_iter


def _start_params(x, p, q, start) -> np.ndarray:
    bsz = x.shape[0]
    if start is None:
        ar, ma = _hannan_rissanen(x, p, q)
    else:
        ar, ma = (start.ar, start.ma) if isinstance(start, ARMAFit) else start
        ar, ma = np.atleast_2d(np.asarray(ar, float)), np.atleast_2d(np.asarray(ma, float))
        if ar.shape[1] != p + 1 or ma.shape[1] != q + 1 or ar.shape[0] not in (1, bsz) or ma.shape[0] not in (1, bsz):
            raise InvalidParameterError(
                f"start: expected (ar, ma) of shapes ({bsz} or 1, {p + 1}) and ({bsz} or 1, {q + 1}), "
                f"got {ar.shape} and {ma.shape}"
            )
    # reflect before broadcasting: one shared start (a bootstrap warm start) needs one root computation
    ar = np.broadcast_to(_reflect_inside(ar, 0.99), (bsz, p + 1))
    ma = np.broadcast_to(_reflect_inside(ma, 0.99), (bsz, q + 1))
    return np.concatenate([ar[:, 1:], ma[:, 1:]], axis=1)


def fit_arma(
    y,
    p: int,
    q: int,
    *,
    demean: bool = True,
    method: Literal["css", "ml"] = "css",
    max_iter: int = 50,
    tol: float = 1e-8,
    start: ARMAFit | tuple[np.ndarray, np.ndarray] | None = None,
    hold_back: int | None = None,
) -> ARMAFit:
    """Fit ARMA(p, q) to every row of ``y`` by conditional least squares (or exact ML).

    Parameters
    ----------
    y : array_like, shape (N,) or (B, N)
        Series, one per row.
    p, q : int
        AR and MA orders (``p + q ≥ 1``).
    demean : bool
        Remove each row's mean first (the model has no constant).
    method : {"css", "ml"}
        ``"css"``: conditional sum of squares (fast; the default). ``"ml"``:
        exact Gaussian maximum likelihood (:mod:`cpa_stream.models.arma_ml`), started
        from the CSS fit — several times slower, recommended for short windows
        (N ≲ 300) where CSS lets AR roots drift to the unit circle. ``resid``
        are then the one-step innovations of all N samples, ``sigma2`` the ML
        variance ``Σ v²/f / N`` and ``aic`` uses the exact likelihood.
    max_iter : int
        Levenberg–Marquardt iterations at most.
    tol : float
        Stop a row when an accepted step lowers ``S`` by less than ``tol·S``.
    start : ARMAFit or (ar, ma), optional
        Starting polynomials (e.g. the fit to the original window when refitting
        bootstrap replicates); default Hannan–Rissanen.
    hold_back : int, optional
        First residual index ``h ≥ p`` (default ``p``); a common ``h`` makes
        fits of different orders comparable on the same sample. CSS only.

    Returns
    -------
    ARMAFit

    Examples
    --------
    >>> import numpy as np
    >>> rng = np.random.default_rng(0)
    >>> fit = fit_arma(rng.standard_normal((3, 300)), 2, 1)
    >>> fit.ar.shape, fit.ma.shape, fit.resid.shape
    ((3, 3), (3, 2), (3, 298))
    """
    p, q, h = _check_options(p, q, method, max_iter, tol, hold_back)
    arr, _ = check_series(y, min_length=arma_min_length(p, q, h))
    mean = arr.mean(axis=1) if demean else np.zeros(arr.shape[0])
    x = arr - mean[:, None]
    theta = _start_params(x, p, q, start)
    theta, resid, converged, n_iter = refine_css(x, h, p, q, theta, int(max_iter), float(tol), _kappa_bound(p, p + q))
    nobs = x.shape[1] - h if method == "css" else x.shape[1]
    if method == "css":
        sigma2 = np.sum(resid**2, axis=1) / nobs
        llf = -0.5 * nobs * (np.log(2 * np.pi * sigma2) + 1)
    else:
        theta, _, converged, n_ml = refine(ml_objective(x, p), theta, p, int(max_iter), float(tol))
        n_iter += n_ml
        llf, sigma2, resid = exact_loglike(x, *_split(theta, p))
    ar, ma = _split(theta, p)
    return ARMAFit(
        ar=ar,
        ma=ma,
        sigma2=sigma2,
        resid=resid,
        order=(p, q),
        nobs=nobs,
        mean=mean,
        aic=-2 * llf + 2 * (p + q + 1),
        converged=converged,
        n_iter=n_iter,
        method=method,
    )


def _check_options(p, q, method, max_iter, tol, hold_back) -> tuple[int, int, int]:
    p, q = check_int(p, "p", 0), check_int(q, "q", 0)
    if p + q == 0:
        raise InvalidParameterError("p + q must be >= 1 (ARMA(0, 0) has no parameters to fit), got p = q = 0")
    if method not in ("css", "ml"):
        raise InvalidParameterError(f"method must be 'css' or 'ml', got {method!r}")
    if isinstance(max_iter, bool) or not isinstance(max_iter, (int, np.integer)) or max_iter < 1:
        raise InvalidParameterError(f"max_iter must be an integer >= 1, got {max_iter!r}")
    if not tol > 0:
        raise InvalidParameterError(f"tol must be > 0, got {tol!r}")
    if method == "ml" and hold_back is not None:
        raise InvalidParameterError(
            f"hold_back applies to method='css' only (the exact likelihood uses every sample), got {hold_back!r}"
        )
    h = p if hold_back is None else check_int(hold_back, "hold_back", 0)
    if h < p:
        raise InvalidParameterError(f"hold_back ({h}) must be >= p ({p})")
    return p, q, h
