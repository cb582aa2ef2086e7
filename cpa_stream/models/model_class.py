"""The model class of one window: AR or ARMA, chosen by BIC on a common sample (``model = "auto"``).

Why: the AR route is consistent when the closed-loop ``ψ = C/A`` has no zero near
the unit circle (a PI loop with an integrated disturbance, any AR loop), and it
is the cheap, well-validated route. With integral action acting on a
non-integrated disturbance, ``C`` has a zero on the unit circle, no finite AR
approximates ``y`` and the AR-route Harris index converges to the wrong value
(thesis example: AR(10) → 1.30 instead of 1.516, AR(20) → 1.39). There the
ARMA route (thesis: ARMA(5, 5)) is needed.

Rule (documented in ``docs/methods-model-class.md``)
----------------------------------------------------
1. ``p̂``: the AR order that AIC selects over ``1..max_order``
   (:func:`cpa_stream.models.ar_select.select_ar_order`), or the configured fixed order.
2. AR(``p̂``) and ARMA(``arma_order``) are fitted on the **same residual sample**,
   hold-back ``h = max(p̂, p_ARMA)`` (:func:`cpa_stream.models.model_select.select_model`:
   least squares and conditional least squares both minimise ``Σ_{t≥h} a_t²``).
3. ARMA is chosen iff ``BIC(ARMA) < BIC(AR)``, with
   ``BIC = n_eff ln(2π σ̂²) + n_eff + ln(n_eff) k`` and ``k`` the coefficients plus
   the innovation variance.

BIC rather than AIC for the class: with the over-parameterised ARMA(5, 5) AIC
prefers it in about half the windows of a PI loop where AR is consistent (its
spare parameters fit noise), at some twenty times the bootstrap cost; BIC is
consistent (Schwarz 1978; Hannan & Quinn 1979) and still picks ARMA in every
thesis-example window at N = 1000 (50 of 50), where AIC pushes the AR order to
its ceiling and the spare AR coefficients cost ``ln n_eff`` each. Counts and
costs: ``benchmarks/model_class_speed.py``.

Examples
--------
>>> import numpy as np
>>> from scipy.signal import lfilter
>>> y = lfilter([1.0], [1.0, -0.8], np.random.default_rng(0).standard_normal(1000))
>>> choose_model_class(y, max_order=10, arma_order=(2, 2)).model
'ar'
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cpa_stream.models.ar_select import select_ar_order
from cpa_stream.models.arma import arma_min_length
from cpa_stream.errors import InvalidParameterError
from cpa_stream.models.model_select import select_model

__all__ = ["ModelClassChoice", "choose_model_class"]


@dataclass(frozen=True)
class ModelClassChoice:
    """The class chosen for one window and the criteria behind it.

    Attributes
    ----------
    model : {"ar", "arma"}
    ar_order : int
        ``p̂`` of the AR candidate.
    arma_order : (int, int)
        ``(p, q)`` of the ARMA candidate.
    bic_ar, bic_arma : float
        Both criteria on the common sample (NaN for ARMA when its fit failed).
    hold_back : int
        The common hold-back ``h``.
    nobs : int
        ``n_eff = N − h``.
    """

    model: str
    ar_order: int
    arma_order: tuple[int, int]
    bic_ar: float
    bic_arma: float
    hold_back: int
    nobs: int

    @property
    def name(self) -> str:
        """``"ar(p)"`` or ``"arma(p,q)"``, as the window record's ``model``."""
        if self.model == "ar":
            return f"ar({self.ar_order})"
        return f"arma({self.arma_order[0]},{self.arma_order[1]})"


def choose_model_class(y, *, max_order: int = 20, arma_order: tuple[int, int] = (5, 5),
                       order: int | str = "aic") -> ModelClassChoice:
    """Choose AR or ARMA for one window by BIC on a common sample (module docstring).

    Parameters
    ----------
    y : array_like, shape (N,)
        The window (already differenced if the assessment differences it).
    max_order : int
        Largest AR order of the AIC search.
    arma_order : (int, int)
        The ARMA candidate (the ARMA route's order).
    order : "aic" or int
        The AR candidate's order: AIC-selected, or fixed.

    Returns
    -------
    ModelClassChoice
    """
    arr = np.asarray(y, dtype=float)
    if arr.ndim != 1:
        raise InvalidParameterError(f"y: expected one window of shape (N,), got shape {arr.shape}")
    if order == "aic":
        p_ar = int(np.atleast_1d(select_ar_order(arr, max_order, ic="aic", residuals=False).order)[0])
    else:
        p_ar = int(order)
    pq = (int(arma_order[0]), int(arma_order[1]))
    if arr.size < arma_min_length(*pq, hold_back=max(p_ar, pq[0])):  # too short for the ARMA candidate
        return ModelClassChoice("ar", p_ar, pq, float("nan"), float("nan"), p_ar, arr.size - p_ar)
    sel = select_model(arr, [("ar", p_ar), ("arma", pq)], ic="bic")
    bic_ar, bic_arma = (float(v) for v in sel.criterion[0])
    # a non-finite ARMA criterion (failed fit) leaves the AR route
    model = "arma" if np.isfinite(bic_arma) and bic_arma < bic_ar else "ar"
    return ModelClassChoice(model=model, ar_order=p_ar, arma_order=pq, bic_ar=bic_ar, bic_arma=bic_arma,
                            hold_back=sel.hold_back, nobs=sel.nobs)
