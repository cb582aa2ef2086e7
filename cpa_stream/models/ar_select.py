"""AR order selection by information criterion, every order in one pass (docs/methods.md#order-selection).

Every row of a ``(B, N)`` batch gets its own order from ``1..max_order``. All
candidate orders share one **common hold-back of ``max_order``** samples, so
each order is fitted to the same ``nobs = N - d - max_order`` regressands and
the criteria are comparable. One Cholesky factorisation of the augmented
lagged Gram matrix ``[X y]`` (regressors first) gives the residual sum of
squares of every nested order (:func:`nested_ls`); one batched back-substitution
then gives each row's coefficients (:func:`nested_coefficients`). Burg's lattice
recursion (:func:`burg_recursion`) likewise yields every order on the way.

Relation to statsmodels ``ar_select_order(x, maxlag, ic=..., trend="n")`` on
demeaned data:

* it uses the same common hold-back (``maxlag``) and the same criteria,
  ``AIC = -2 llf + 2 (m + 1)``, ``BIC = -2 llf + ln(nobs) (m + 1)`` with
  ``llf = -nobs/2 (ln(2π σ²_m) + 1)``, ``σ²_m = RSS_m / nobs``: our
  ``ic_table[:, m-1]`` equals its ``aic[tuple(range(1, m+1))]``;
* it also considers order 0; we select from ``1..max_order`` (an order-0 model has no dynamics to assess);
* ``sel.model.fit()`` refits the chosen order with its *own* hold-back
  (``m``); our coefficients, ``sigma2`` and residuals are those of the
  common-hold-back fit, i.e. ``AutoReg(x, m, trend="n", hold_back=max_order)``.

For ``"yule_walker"`` and ``"burg"`` the nested variances come from the
method's own recursion over the whole series, and the criteria use ``n = N - d``
(the sample both estimators use); residuals still start at ``max_order``.
"""
from __future__ import annotations

from typing import Literal

import numpy as np

from cpa_stream.models.ar import (
    METHODS,
    ARFit,
    ARMethod,
    LagProducts,
    SeriesBlock,
    _yule_walker_gram,
    block_gram,
    block_residuals,
    prepare_blocks,
)
from cpa_stream.checks import check_choice, check_int
from cpa_stream.models.ar_kernels import burg_recursion, nested_coefficients, nested_ls, nested_ls_products, solve_nested

__all__ = ["select_ar_order", "select_ar_order_products", "information_criterion", "CRITERIA"]

Criterion = Literal["aic", "bic"]
#: Valid values of ``ic``.
CRITERIA: tuple[str, ...] = ("aic", "bic")


def information_criterion(sigma2: np.ndarray, nobs: int, ic: Criterion = "aic") -> np.ndarray:
    """Criterion of orders ``1..P`` from their innovation variances ``sigma2`` of shape ``(B, P)``.

    ``-2 llf + c (m + 1)`` with the Gaussian ``llf = -nobs/2 (ln(2π σ²_m) + 1)``
    and ``c = 2`` (AIC) or ``ln(nobs)`` (BIC); the ``+ 1`` counts the innovation
    variance, as statsmodels does.

    Examples
    --------
    >>> import numpy as np
    >>> information_criterion(np.array([[1.0, 0.9]]), nobs=100).round(3)
    array([[287.788, 279.252]])
    """
    check_choice(ic, "ic", CRITERIA)
    s2 = np.asarray(sigma2, dtype=float)
    k = np.arange(1, s2.shape[-1] + 1) + 1
    penalty = 2.0 if ic == "aic" else np.log(nobs)
    return nobs * (np.log(2 * np.pi * s2) + 1) + penalty * k


def _nested_fits(blocks: list[SeriesBlock], pmax: int, method: str):
    """Innovation variances of orders 1..pmax ``(B, pmax)``, the criterion's n, and a coefficient maker."""
    n = blocks[0].x.shape[1]
    if method == "burg":
        fits = [burg_recursion(b.x, pmax) for b in blocks]
        polys, sigma2 = (np.concatenate([f[i] for f in fits]) for i in (0, 1))
        return sigma2, n, lambda order: polys[np.arange(polys.shape[0]), order - 1]
    if method == "ls":
        chol, rss = nested_ls(block_gram(blocks, pmax, pmax))
        nobs = n - pmax
        return rss[:, 1:] / nobs, nobs, lambda order: nested_coefficients(chol, order)
    chol, rss = nested_ls(_yule_walker_gram(np.concatenate([b.lags for b in blocks]), n))
    return rss[:, 1:], n, lambda order: nested_coefficients(chol, order)


def select_ar_order(
    y,
    max_order: int = 20,
    *,
    ic: Criterion = "aic",
    method: ARMethod = "ls",
    demean: bool = True,
    difference: int = 0,
    residuals: bool = True,
) -> ARFit:
    """Fit AR models of every order ``1..max_order`` and keep, per row, the one minimising ``ic``.

    Parameters
    ----------
    y : array_like, shape (N,) or (B, N)
    max_order : int
        Largest candidate order; also the common hold-back.
    ic : {"aic", "bic"}
    method : {"ls", "yule_walker", "burg"}
    demean : bool
        Remove each row's mean (after differencing) first.
    difference : int
        Apply ``(1 − z⁻¹)^d`` before demeaning.
    residuals : bool
        Compute ``resid`` (else it is ``None``; the FFT filtering is a quarter of the time).

    Returns
    -------
    ARFit
        ``ar`` of shape ``(B, max_order + 1)`` zero-padded beyond each row's
        ``order``; ``sigma2`` of the selected order (LS: ``RSS / nobs``);
        ``resid`` of shape ``(B, N - d - max_order)``; ``ic_table`` of shape
        ``(B, max_order)``; ``hold_back = max_order``.

    Examples
    --------
    >>> import numpy as np
    >>> from scipy.signal import lfilter
    >>> rng = np.random.default_rng(2)
    >>> y = lfilter([1.0], [1.0, -0.6, 0.3], rng.standard_normal((4, 2000)), axis=1)
    >>> fit = select_ar_order(y, max_order=10, ic="bic")
    >>> fit.order.tolist(), fit.ar.shape, fit.ic_table.shape
    ([2, 2, 2, 2], (4, 11), (4, 10))
    """
    pmax = check_int(max_order, "max_order", 1, integral_float=True)
    check_choice(ic, "ic", CRITERIA)
    check_choice(method, "method", METHODS)
    d = check_int(difference, "difference", 0, integral_float=True)
    blocks = prepare_blocks(y, pmax, pmax, demean=demean, difference=d, lags=method != "burg")
    sigma2_all, n_ic, coefficients = _nested_fits(blocks, pmax, method)
    table = information_criterion(sigma2_all, n_ic, ic)
    order = np.argmin(table, axis=1) + 1  # first minimum: ties go to the lower order
    ar = coefficients(order)
    resid = block_residuals(blocks, ar, pmax) if residuals else None
    return ARFit(
        ar=ar,
        sigma2=sigma2_all[np.arange(ar.shape[0]), order - 1],
        resid=resid,
        order=order,
        nobs=blocks[0].x.shape[1] - pmax,
        mean=np.concatenate([b.mean for b in blocks]),
        method=method,
        difference=d,
        hold_back=pmax,
        ic=ic,
        ic_table=table,
    )


def select_ar_order_products(prod: LagProducts, max_order: int, *, ic: Criterion = "aic") -> ARFit:
    """LS order selection over ``1..max_order`` (hold-back ``max_order``) from :class:`~cpa_stream.models.ar.LagProducts`.

    :func:`select_ar_order` without the series (``method="ls"``, no residuals);
    equal to it on the series the products came from, to rounding (tested).
    """
    pmax = check_int(max_order, "max_order", 1, integral_float=True)
    check_choice(ic, "ic", CRITERIA)
    prod.gram_check(pmax, pmax)
    chol, rss = nested_ls_products(prod.lags, prod.head, prod.tail, pmax, pmax)
    nobs = prod.n - pmax
    sigma2_all = rss[:, 1:] / nobs
    table = information_criterion(sigma2_all, nobs, ic)
    order = np.argmin(table, axis=1) + 1  # first minimum: ties go to the lower order
    ar = solve_nested(chol, order)
    return ARFit(ar=ar, sigma2=sigma2_all[np.arange(ar.shape[0]), order - 1], resid=None, order=order, nobs=nobs,
                 mean=prod.mean, method="ls", hold_back=pmax, ic=ic, ic_table=table)
