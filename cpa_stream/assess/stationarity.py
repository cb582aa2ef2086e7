"""Per-window stationarity: ADF and KPSS from statsmodels, one documented decision rule.

Rule (both tests at level ``alpha``, default 5 %; ADF with a constant, KPSS for
level stationarity):

============================  ========================  ================  ===========================
ADF (H0: unit root)           KPSS (H0: level-stat.)    ``verdict``       ``stationary`` / difference
============================  ========================  ================  ===========================
rejects                       does not reject           ``stationary``    True / no
does not reject               rejects                   ``unit_root``     False / yes under ``auto``
rejects                       rejects                   ``conflict``      False / no
does not reject               does not reject           ``inconclusive``  False / no
============================  ========================  ================  ===========================

* ``conflict`` (both reject) is the signature of a level shift, a mild trend or
  changing variance inside the window, not of a unit root: differencing would
  not cure it, so the window is flagged and assessed as it is. (A *steep*
  trend makes ADF-with-constant fail to reject and reads as ``unit_root``;
  differencing removes it as well.)
* ``inconclusive`` (neither rejects) means the tests lack power (short window,
  root near one); over-differencing a stationary series puts a unit root in its
  MA part, so the window is flagged but not differenced.
* Only ``unit_root``, where both tests agree, is differenced (``difference =
  "auto"``).

ADF's lag is fixed at statsmodels' default ``ceil(12·(N/100)^{1/4})`` (Schwert):
the decision needs a consistent test, not the lag that minimises AIC, and the
AIC search costs ten times the test on every window of every loop
(docs/performance-notes.md#stationarity-test-cost).

Examples
--------
>>> import numpy as np
>>> rng = np.random.default_rng(0)
>>> check_stationarity(rng.standard_normal(1000)).verdict
'stationary'
>>> check_stationarity(np.cumsum(rng.standard_normal(1000))).verdict
'unit_root'
"""
from __future__ import annotations

import warnings
from dataclasses import dataclass
from typing import Literal

import numpy as np
from statsmodels.tools.sm_exceptions import InterpolationWarning
from statsmodels.tsa.stattools import adfuller, kpss

from cpa_stream.errors import ConstantDataError, InvalidParameterError
from cpa_stream.assess.validity import frozen_reason

__all__ = ["StationarityResult", "check_stationarity", "Verdict"]

Verdict = Literal["stationary", "unit_root", "conflict", "inconclusive"]


@dataclass(frozen=True)
class StationarityResult:
    """Outcome of :func:`check_stationarity`.

    Attributes
    ----------
    verdict : {"stationary", "unit_root", "conflict", "inconclusive"}
    stationary : bool
        ``verdict == "stationary"``.
    difference : bool
        Whether the rule recommends differencing (``verdict == "unit_root"``).
    adf_stat, adf_pvalue : float
    adf_lags : int
    kpss_stat, kpss_pvalue : float
        KPSS p-values are interpolated in a table and clipped to [0.01, 0.1].
    kpss_lags : int
    alpha : float
    """

    verdict: Verdict
    stationary: bool
    difference: bool
    adf_stat: float
    adf_pvalue: float
    adf_lags: int
    kpss_stat: float
    kpss_pvalue: float
    kpss_lags: int
    alpha: float

    def to_dict(self) -> dict:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


def check_stationarity(y, *, alpha: float = 0.05, maxlag: int | None = None) -> StationarityResult:
    """ADF + KPSS decision for one window (see the module table).

    Parameters
    ----------
    y : array_like, shape (N,)
        Finite samples.
    alpha : float
        Level of both tests; KPSS p-values are only known in [0.01, 0.1], so
        ``alpha`` must lie there.
    maxlag : int or None
        ADF lag (fixed, no autolag); default ``ceil(12·(N/100)^{1/4})`` (statsmodels' maxlag).
    """
    if not 0.01 <= alpha <= 0.1:
        raise InvalidParameterError(f"alpha: expected a level in [0.01, 0.1] (the KPSS table), got {alpha!r}")
    x = np.asarray(y, dtype=float)
    if x.ndim != 1 or x.size < 20 or not np.isfinite(x).all():
        raise InvalidParameterError(f"y: expected >= 20 finite samples in 1-D, got shape {x.shape}"
                                    f"{'' if np.isfinite(x).all() else ' with non-finite values'}")
    dead = frozen_reason(x)
    if dead:                         # statsmodels raises "x is constant" (or worse) on these
        raise ConstantDataError(f"y: {dead}")
    adf_stat, adf_p, adf_lags, *_ = adfuller(x, maxlag=maxlag, regression="c", autolag=None, result_object=False)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", InterpolationWarning)  # p outside the table: clipped, fine for a decision
        kpss_stat, kpss_p, kpss_lags, _ = kpss(x, regression="c", nlags="auto", result_object=False)
    adf_rejects, kpss_rejects = adf_p < alpha, kpss_p < alpha
    verdict: Verdict = {
        (True, False): "stationary", (False, True): "unit_root",
        (True, True): "conflict", (False, False): "inconclusive",
    }[(bool(adf_rejects), bool(kpss_rejects))]
    return StationarityResult(
        verdict=verdict, stationary=verdict == "stationary", difference=verdict == "unit_root",
        adf_stat=float(adf_stat), adf_pvalue=float(adf_p), adf_lags=int(adf_lags),
        kpss_stat=float(kpss_stat), kpss_pvalue=float(kpss_p), kpss_lags=int(kpss_lags), alpha=float(alpha),
    )
