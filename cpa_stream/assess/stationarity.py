"""Per-window stationarity: ADF and two KPSS variants, one documented decision rule.

Rule (calibrated on the validation panel, ``docs/validation.md#stationarity-test-calibrated-on-the-panel``):

===============================  ===============================  ================  ======================
ADF (H0: unit root; AIC lag)     KPSS                             ``verdict``       ``stationary`` / diff.
===============================  ===============================  ================  ======================
rejects                          AR-prewhitened: does not reject  ``stationary``    True / no
rejects                          AR-prewhitened: rejects          ``conflict``      False / no
does not reject                  Bartlett (auto lag): rejects     ``unit_root``     False / yes (``auto``)
does not reject                  Bartlett (auto lag): no          ``inconclusive``  False / no
===============================  ===============================  ================  ======================

* **ADF** with a constant, lag chosen by AIC over ``0..maxlag`` (default
  ``ceil(12·(N/100)^{1/4})``). The fixed maximal lag used before (22 at N = 1000)
  cost the test its power on persistent but stationary loops: it failed to reject
  on 43 % of AR(3) windows at N = 200 and 56 % of a pole-0.97 loop at N = 500.
* **Once ADF rejects**, the question left is a shift or drift of the level, and
  KPSS answers it. The Bartlett long-run variance with the automatic bandwidth
  (Hobijn et al. 1998) is too small for persistent loops and KPSS then
  over-rejects (AR(1) φ = 0.8: 12.5 % at 5 %, N = 1000; pole 0.97: 44 %). The
  long-run variance here is the AR-prewhitened one, ``σ̂²/Â(1)²`` of an AIC AR
  fit (order ≤ 20), capped at ``N·var(y)`` (Sul, Phillips & Choi 2005), and the
  test is at ``alpha/2`` so that the two steps together keep false flags near
  ``alpha``.
* **When ADF does not reject**, the prewhitened KPSS has no power against a unit
  root (the AR fit absorbs it), so the classic Bartlett KPSS decides between
  ``unit_root`` (both agree: differenced under ``difference = "auto"``) and
  ``inconclusive`` (a short window or a root near one; not differenced, since
  over-differencing puts a unit root in the MA part).

Cost (N = 1000, one BLAS thread): ADF with AIC lag ≈ 10 ms, the prewhitened KPSS
≈ 2 ms, the Bartlett KPSS ≈ 0.05 ms.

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

from cpa_stream.assess.validity import frozen_reason
from cpa_stream.errors import ConstantDataError, InvalidParameterError
from cpa_stream.models.ar_select import select_ar_order

__all__ = ["StationarityResult", "check_stationarity", "prewhitened_kpss", "Verdict"]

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
        The lag AIC chose.
    kpss_stat, kpss_pvalue : float
        Of the KPSS variant the rule used (prewhitened after an ADF rejection,
        Bartlett otherwise); p-values are interpolated in a table and clipped to [0.01, 0.1].
    kpss_lags : int
        The prewhitening AR order, or the Bartlett bandwidth.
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


#: KPSS level-stationarity critical values (Kwiatkowski et al. 1992, Table 1), upper tail
_KPSS_CRIT = ((0.10, 0.347), (0.05, 0.463), (0.025, 0.574), (0.01, 0.739))


def _kpss_pvalue(stat: float) -> float:
    """p-value by linear interpolation in the KPSS table, clipped to [0.01, 0.1] (as statsmodels does)."""
    ps, cs = zip(*_KPSS_CRIT)
    return float(np.interp(stat, cs, ps, left=0.1, right=0.01))


def _kpss_critical(level: float) -> float:
    """Critical value at ``level`` in [0.01, 0.1], interpolated in the table."""
    ps, cs = zip(*_KPSS_CRIT[::-1])
    return float(np.interp(level, ps, cs))


def prewhitened_kpss(y, max_order: int = 20) -> tuple[float, float, int]:
    """KPSS level statistic with the AR-prewhitened long-run variance; ``(stat, pvalue, ar_order)``.

    ``LRV = σ̂²/Â(1)²`` of an AIC AR fit, capped at ``N·var(y)`` (Sul, Phillips & Choi 2005).
    """
    x = np.asarray(y, dtype=float) - float(np.mean(y))
    n = x.size
    fit = select_ar_order(x, min(max_order, n // 4), ic="aic", demean=False, residuals=False)
    p = int(np.ravel(fit.order)[0])
    a = np.ravel(np.asarray(fit.ar, dtype=float))[: p + 1]
    lrv = min(float(np.ravel(fit.sigma2)[0]) / float(a.sum()) ** 2, n * float(x.var()))
    s = np.cumsum(x)
    stat = float(s @ s) / (n * n * lrv)
    return stat, _kpss_pvalue(stat), p


def _bartlett_kpss(x: np.ndarray) -> tuple[float, float, int]:
    """statsmodels' KPSS level test (Bartlett kernel, automatic bandwidth); ``(stat, pvalue, lags)``."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", InterpolationWarning)  # p outside the table: clipped, fine for a decision
        stat, p, lags, _ = kpss(x, regression="c", nlags="auto", result_object=False)
    return float(stat), float(p), int(lags)


def adf_aic_lag(x: np.ndarray, maxlag: int | None = None) -> int | None:
    """The ADF lag statsmodels' ``adfuller(x, maxlag, regression="c", autolag="AIC")`` chooses, from one QR.

    The same search (docs/performance-notes.md#stationarity-test-cost): the
    regressions of ``Δx_t`` on a constant, ``x_{t-1}`` and ``Δx_{t-1..k}`` for
    ``k = 0..maxlag``, all on the common sample of the longest, AIC
    ``-2·llf + 2·(k + 2)``, smallest first (ties to the shorter). statsmodels fits
    each by a pseudo-inverse (24 SVDs at N = 1000, the window's largest stage);
    the designs are nested, so one QR of the longest gives every residual sum of
    squares. ``adfuller(x, maxlag=lag, autolag=None)`` then runs exactly the final
    regression statsmodels would. None when the design is not of full column rank
    (statsmodels' pseudo-inverse then decides).

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> x = np.cumsum(rng.standard_normal(500)) * 0.1 + rng.standard_normal(500)
    >>> adf_aic_lag(x) == adfuller(x, regression="c", autolag="AIC", result_object=False)[2]
    True
    """
    from statsmodels.tsa.tsatools import add_trend, lagmat

    nobs = x.shape[0]
    if maxlag is None:
        maxlag = min(nobs // 2 - 2, int(np.ceil(12.0 * np.power(nobs / 100.0, 1 / 4.0))))
    if maxlag < 0:
        return None
    xdiff = np.diff(x)
    xdall = lagmat(xdiff[:, None], maxlag, trim="both", original="in")
    n = xdall.shape[0]
    xdall[:, 0] = x[-n - 1:-1]
    y = xdiff[-n:]
    design = add_trend(xdall, "c", prepend=True)          # constant, x_{t-1}, Δx_{t-1..maxlag}
    q, r = np.linalg.qr(design)
    d = np.abs(np.diag(r))
    if d.size == 0 or d.min() <= 1e-10 * d.max():
        return None
    z = q.T @ y
    ssr_full = float(np.sum((y - q @ z) ** 2))
    tail = np.concatenate([np.cumsum((z ** 2)[::-1])[::-1], [0.0]])   # tail[k] = Σ_{i >= k} z_i²
    cols = np.arange(2, design.shape[1] + 1)                           # constant + level + k lags
    ssr = ssr_full + tail[cols]
    aic = n * (np.log(2 * np.pi) + np.log(ssr / n) + 1.0) + 2.0 * cols
    return int(np.argmin(aic))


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
        Largest ADF lag of the AIC search; default ``ceil(12·(N/100)^{1/4})`` (statsmodels' maxlag).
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
    # both tests (regression "c") are invariant to y -> a + b·y; standardising keeps their designs well
    # conditioned on a level far from zero (a totaliser at 1e9 with unit noise read as a unit root)
    x = (x - x.mean()) / x.std()
    lag = adf_aic_lag(x, maxlag)
    if lag is None:                  # a collinear design: statsmodels' own search (pseudo-inverse fits)
        with warnings.catch_warnings():  # its rank-deficiency warning per lag says what lag None already says
            warnings.simplefilter("ignore")
            adf_stat, adf_p, adf_lags, *_ = adfuller(x, maxlag=maxlag, regression="c", autolag="AIC",
                                                     result_object=False)
    else:
        adf_stat, adf_p, adf_lags, *_ = adfuller(x, maxlag=lag, regression="c", autolag=None, result_object=False)
    if adf_p < alpha:
        try:
            kpss_stat, kpss_p, kpss_lags = prewhitened_kpss(x)
        except ConstantDataError:    # an exact recursion: no AR prewhitening; the Bartlett-kernel KPSS instead
            kpss_stat, kpss_p, kpss_lags = _bartlett_kpss(x)
        verdict: Verdict = "conflict" if kpss_stat > _kpss_critical(max(alpha / 2, 0.01)) else "stationary"
    else:
        kpss_stat, kpss_p, kpss_lags = _bartlett_kpss(x)
        verdict = "unit_root" if kpss_p < alpha else "inconclusive"
    return StationarityResult(
        verdict=verdict, stationary=verdict == "stationary", difference=verdict == "unit_root",
        adf_stat=float(adf_stat), adf_pvalue=float(adf_p), adf_lags=int(adf_lags),
        kpss_stat=float(kpss_stat), kpss_pvalue=float(kpss_p), kpss_lags=int(kpss_lags), alpha=float(alpha),
    )
