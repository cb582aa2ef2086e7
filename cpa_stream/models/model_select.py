"""Information-criterion comparison across model classes: AR(p) and ARMA(p, q) (docs/methods.md#model-class-comparison).

The AR route is biased on loops with integral action (an MA zero on the unit
circle), so AIC must be able to choose between AR and ARMA. Criteria of
different candidates are only comparable on the **same residual sample**, so
every candidate is fitted with a common hold-back ``h = max p`` over the
candidates: AR by least squares (:func:`cpa_stream.models.ar.fit_ar` with
``hold_back=h``), ARMA by conditional least squares
(:func:`cpa_stream.models.arma.fit_arma` with ``hold_back=h``, ``a_t = 0`` for ``t < h``),
each minimising ``Σ_{t≥h} a_t²`` over the same ``n_eff = N − h`` residuals.

Criterion, with ``σ̂² = Σ_{t≥h} â_t² / n_eff`` and ``k = p + q + 1`` (coefficients
plus the innovation variance)::

    AIC = n_eff (ln(2π σ̂²) + 1) + 2 k          BIC: ln(n_eff) k instead of 2 k

i.e. ``n_eff ln σ̂² + 2k`` plus a constant shared by all candidates. This is the
convention of :func:`cpa_stream.models.ar_select.select_ar_order`: for AR candidates
``1..P`` alone the table equals its ``ic_table``. The comparison uses the
*conditional* likelihood (CSS) for every candidate: the exact likelihood of
``fit_arma(method="ml")`` uses all N samples and is not on this common sample.

Examples
--------
>>> import numpy as np
>>> from scipy.signal import lfilter
>>> rng = np.random.default_rng(3)
>>> y = lfilter([1, 0.7], [1, -0.5], rng.standard_normal(3000))
>>> sel = select_model(y, [("ar", 1), ("ar", 4), ("arma", (1, 1))])
>>> sel.candidates[int(sel.best[0])]
('arma', (1, 1))
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, Sequence

import numpy as np

from cpa_stream.models.ar import ARFit, fit_ar
from cpa_stream.models.arma import ARMAFit, fit_arma
from cpa_stream.checks import check_choice
from cpa_stream.errors import InvalidParameterError

__all__ = ["ModelSelectResult", "select_model", "Candidate"]

#: ``("ar", p)`` or ``("arma", (p, q))``.
Candidate = tuple[Literal["ar", "arma"], "int | tuple[int, int]"]
_CRITERIA = ("aic", "bic")


@dataclass(frozen=True)
class ModelSelectResult:
    """Candidates fitted on a common sample and the choice per row.

    Attributes
    ----------
    candidates : tuple
        Normalised candidates, ``("ar", p)`` or ``("arma", (p, q))``.
    fits : tuple of ARFit / ARMAFit
        One batched fit per candidate, all with ``hold_back`` residuals held back.
    criterion : ndarray, shape (B, C)
        The criterion of every candidate on every row.
    best : ndarray of int, shape (B,)
        Index of the minimising candidate per row (ties go to the earlier one).
    ic : str
        ``"aic"`` or ``"bic"``.
    hold_back : int
        The common hold-back ``h = max p``.
    nobs : int
        ``n_eff = N − h``, the residuals every criterion is computed on.
    """

    candidates: tuple
    fits: tuple
    criterion: np.ndarray
    best: np.ndarray
    ic: str
    hold_back: int
    nobs: int

    def _padded(self, attr: str, width: int) -> np.ndarray:
        bsz = self.best.shape[0]
        out = np.zeros((bsz, width))
        out[:, 0] = 1.0
        for i, fit in enumerate(self.fits):
            rows = self.best == i
            poly = getattr(fit, attr, None)
            if poly is not None and rows.any():
                out[rows, : poly.shape[1]] = poly[rows]
        return out

    @property
    def ar(self) -> np.ndarray:
        """``(B, max p + 1)``: each row's selected AR polynomial, zero-padded."""
        return self._padded("ar", 1 + max(f.ar.shape[1] - 1 for f in self.fits))

    @property
    def ma(self) -> np.ndarray:
        """``(B, max q + 1)``: each row's selected MA polynomial (``[1, 0, …]`` for AR)."""
        return self._padded("ma", 1 + max(_q(f) for f in self.fits))

    @property
    def sigma2(self) -> np.ndarray:
        """``(B,)``: innovation variance of each row's selected model."""
        table = np.stack([f.sigma2 for f in self.fits], axis=1)
        return table[np.arange(table.shape[0]), self.best]


def _q(fit) -> int:
    return 0 if getattr(fit, "ma", None) is None else fit.ma.shape[1] - 1


def _is_order(v) -> bool:
    return isinstance(v, (int, np.integer)) and not isinstance(v, bool) and v >= 0


def _normalise(candidates) -> tuple:
    if isinstance(candidates, (str, bytes)) or not isinstance(candidates, Sequence) or len(candidates) == 0:
        raise InvalidParameterError(
            f"candidates: expected a non-empty list of ('ar', p) / ('arma', (p, q)), got {candidates!r}"
        )
    out = []
    for cand in candidates:
        kind, spec = cand if isinstance(cand, tuple) and len(cand) == 2 else (None, None)
        if kind == "ar" and _is_order(spec) and spec >= 1:
            out.append(("ar", int(spec)))
        elif kind == "arma" and isinstance(spec, tuple) and len(spec) == 2 and all(map(_is_order, spec)) \
                and sum(spec) >= 1:
            out.append(("arma", (int(spec[0]), int(spec[1]))))
        else:
            raise InvalidParameterError(
                f"candidates: each entry must be ('ar', p >= 1) or ('arma', (p, q)) with integers "
                f"p, q >= 0 and p + q >= 1, got {cand!r}"
            )
    return tuple(out)


def _pq(cand) -> tuple[int, int]:
    return (cand[1], 0) if cand[0] == "ar" else cand[1]


def select_model(
    y,
    candidates: Sequence[Candidate],
    *,
    ic: Literal["aic", "bic"] = "aic",
    demean: bool = True,
    max_iter: int = 50,
    tol: float = 1e-8,
) -> ModelSelectResult:
    """Fit every candidate to every row of ``y`` on a common sample and pick the best by ``ic``.

    Parameters
    ----------
    y : array_like, shape (N,) or (B, N)
    candidates : sequence
        ``("ar", p)`` (least squares) and ``("arma", (p, q))`` (CSS) entries.
    ic : {"aic", "bic"}
    demean : bool
        Remove each row's mean first (all candidates see the same data).
    max_iter, tol
        Passed to :func:`cpa_stream.models.arma.fit_arma`.

    Returns
    -------
    ModelSelectResult
        ``.ar`` / ``.ma`` / ``.sigma2`` give each row's selected model, ready for
        :func:`cpa_stream.assess.indices.harris_index`.
    """
    cands = _normalise(candidates)
    check_choice(ic, "ic", _CRITERIA)
    h = max(_pq(c)[0] for c in cands)
    fits: list[ARFit | ARMAFit] = []
    for kind, spec in cands:
        if kind == "ar":
            fits.append(fit_ar(y, spec, demean=demean, hold_back=h))
        else:
            fits.append(fit_arma(y, *spec, demean=demean, hold_back=h, max_iter=max_iter, tol=tol))
    nobs = fits[0].nobs
    k = np.array([sum(_pq(c)) + 1 for c in cands], dtype=float)
    sigma2 = np.stack([np.sum(f.resid**2, axis=1) / nobs for f in fits], axis=1)
    penalty = 2.0 if ic == "aic" else np.log(nobs)
    table = nobs * (np.log(2 * np.pi * sigma2) + 1) + penalty * k
    return ModelSelectResult(
        candidates=cands,
        fits=tuple(fits),
        criterion=table,
        best=np.argmin(table, axis=1),
        ic=ic,
        hold_back=h,
        nobs=nobs,
    )
