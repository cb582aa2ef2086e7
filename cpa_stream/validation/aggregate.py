"""Monte Carlo summaries: the true sampling distribution and per-method coverage.

Pure functions on arrays of per-window results; no simulation, no I/O. The
shapes follow the coverage document (docs/formats.md#coverage-document): a :class:`SamplingDistribution`
is the ``truth`` block of one ``N``, a :class:`MethodCoverage` one entry of
``methods``.

Conventions
-----------
* An interval covers a target when ``lo ≤ target ≤ hi`` (closed: a discrete
  ``τ_s`` interval ``[6, 6]`` covers 6).
* A window whose interval is not finite (an unstable fit, an analytic method
  that did not converge) is *not* silently dropped: it is counted in
  ``n_failed`` and left out of ``coverage``, whose denominator ``n`` is the
  number of finite intervals.
* Monte Carlo standard error of a coverage ``c`` over ``n`` windows:
  ``sqrt(c (1 − c) / n)``.

Examples
--------
>>> import numpy as np
>>> c = method_coverage([0.0, 1.0, 2.0, np.nan], [2.0, 3.0, 2.5, np.nan], 1.5)
>>> c.coverage, c.n, c.n_failed, c.mean_width
(0.6666666666666666, 3, 1, 1.5)
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from cpa_stream.errors import InsufficientDataError, InvalidParameterError

__all__ = ["SamplingDistribution", "MethodCoverage", "sampling_distribution", "method_coverage", "QUANTILES"]

#: quantiles of the true sampling distribution (keys of docs/formats.md#coverage-document)
QUANTILES: tuple[float, ...] = (0.025, 0.5, 0.975)


def _opt(x: float) -> float | None:
    return None if x is None or not math.isfinite(x) else float(x)


@dataclass(frozen=True)
class SamplingDistribution:
    """The Monte Carlo ("true") sampling distribution of an estimator at one ``N``.

    Attributes
    ----------
    n : int
        Finite estimates used.
    n_invalid : int
        Windows whose estimate was not finite (left out, counted).
    mean, var : float
        Sample mean and variance (``ddof=1``) of the estimates.
    quantiles : dict[str, float]
        ``"0.025"``, ``"0.5"``, ``"0.975"`` (linear interpolation, numpy default).
    bias : float or None
        ``mean − true`` when a true value was given.
    """

    n: int
    n_invalid: int
    mean: float
    var: float
    quantiles: dict[str, float]
    bias: float | None = None

    def to_dict(self) -> dict:
        return {"mean": _opt(self.mean), "var": _opt(self.var), "quantiles": {k: _opt(v) for k, v in self.quantiles.items()},
                "n": self.n, "n_invalid": self.n_invalid, "bias": _opt(self.bias), "se": _opt(math.sqrt(self.var))}


@dataclass(frozen=True)
class MethodCoverage:
    """Actual coverage of one interval method over the Monte Carlo windows.

    Attributes
    ----------
    coverage, coverage_se : float
        Fraction of finite intervals containing the target, and its MC error.
    mean_width : float
        Mean ``hi − lo`` of the finite intervals.
    mean_bias_estimate, mean_se_estimate : float or None
        Mean of the per-window bias and standard-error estimates (None for a
        method that has none, e.g. the profile likelihood). Compare them with
        the ``bias`` and ``se`` of the :class:`SamplingDistribution`.
    n, n_failed : int
        Finite intervals, and windows whose interval was not finite.
    coverage_pseudo_true, coverage_pseudo_true_se : float or None
        The same against a second target (the AR route's pseudo-true value).
    """

    coverage: float
    coverage_se: float
    mean_width: float
    mean_bias_estimate: float | None
    mean_se_estimate: float | None
    n: int
    n_failed: int
    coverage_pseudo_true: float | None = None
    coverage_pseudo_true_se: float | None = None

    def to_dict(self) -> dict:
        """JSON-ready: non-finite numbers (a method that failed everywhere) become ``None``."""
        return {k: (_opt(v) if isinstance(v, float) else v) for k, v in asdict(self).items()}


def sampling_distribution(estimates, true_value: float | None = None, *, strict: bool = True) -> SamplingDistribution:
    """Mean, variance and quantiles of the finite ``estimates``.

    With fewer than 2 finite estimates: raise (``strict``) or return an all-NaN
    distribution that still counts them (a study keeps going and reports it).

    Examples
    --------
    >>> d = sampling_distribution([1.0, 2.0, 3.0, float("inf")], true_value=1.5)
    >>> d.mean, d.var, d.n_invalid, d.bias
    (2.0, 1.0, 1, 0.5)
    """
    arr = np.asarray(estimates, dtype=float).ravel()
    ok = np.isfinite(arr)
    if ok.sum() < 2:
        if not strict:
            nan = math.nan
            return SamplingDistribution(int(ok.sum()), int(arr.size - ok.sum()), nan, nan, {str(p): nan for p in QUANTILES})
        raise InsufficientDataError(f"estimates: need at least 2 finite estimates, got {int(ok.sum())} of {arr.size}")
    x = arr[ok]
    q = np.quantile(x, QUANTILES)
    mean = float(x.mean())
    return SamplingDistribution(
        n=int(x.size), n_invalid=int(arr.size - x.size), mean=mean, var=float(x.var(ddof=1)),
        quantiles={str(p): float(v) for p, v in zip(QUANTILES, q)},
        bias=None if true_value is None else mean - float(true_value),
    )


def _covered(lo: np.ndarray, hi: np.ndarray, target) -> tuple[float, float]:
    t = np.broadcast_to(np.asarray(target, dtype=float), lo.shape)
    ok = np.isfinite(t)
    if not ok.any():
        return math.nan, math.nan
    c = float(np.mean((lo[ok] <= t[ok]) & (t[ok] <= hi[ok])))
    return c, math.sqrt(c * (1.0 - c) / int(ok.sum()))


def _mean_or_none(values, mask: np.ndarray) -> float | None:
    if values is None:
        return None
    v = np.asarray(values, dtype=float).ravel()
    if v.shape != mask.shape:
        raise InvalidParameterError(f"bias/se: expected one value per window ({mask.size}), got shape {v.shape}")
    v = v[mask & np.isfinite(v)]
    return float(v.mean()) if v.size else None


def method_coverage(lo, hi, target, *, bias=None, se=None, pseudo_target=None) -> MethodCoverage:
    """Coverage of ``target`` by the intervals ``[lo_k, hi_k]``, their widths and estimates.

    Parameters
    ----------
    lo, hi : array_like, shape (M,)
        Interval limits per window (NaN: the method failed on that window).
    target : float or array_like, shape (M,)
        The value the intervals should contain (per window allowed).
    bias, se : array_like, shape (M,), optional
        The method's per-window bias and standard-error estimates.
    pseudo_target : float or array_like, optional
        A second target (e.g. the AR(p̂) pseudo-true value of each window).
    """
    lo = np.asarray(lo, dtype=float).ravel()
    hi = np.asarray(hi, dtype=float).ravel()
    if lo.shape != hi.shape:
        raise InvalidParameterError(f"lo, hi: expected equal shapes, got {lo.shape} and {hi.shape}")
    if lo.size and np.any(hi < lo):
        raise InvalidParameterError("lo, hi: expected lo <= hi in every window, got an interval with hi < lo")
    ok = np.isfinite(lo) & np.isfinite(hi)
    if not ok.any():
        nan = math.nan
        return MethodCoverage(nan, nan, nan, None, None, 0, int(lo.size))
    sel = lambda t: None if t is None else np.broadcast_to(np.asarray(t, dtype=float), lo.shape)[ok]  # noqa: E731
    cov, cov_se = _covered(lo[ok], hi[ok], sel(target))
    pcov, pcov_se = (None, None) if pseudo_target is None else _covered(lo[ok], hi[ok], sel(pseudo_target))
    return MethodCoverage(
        coverage=cov, coverage_se=cov_se, mean_width=float(np.mean(hi[ok] - lo[ok])),
        mean_bias_estimate=_mean_or_none(bias, ok), mean_se_estimate=_mean_or_none(se, ok),
        n=int(ok.sum()), n_failed=int(lo.size - ok.sum()),
        coverage_pseudo_true=_opt(pcov) if pcov is not None else None,
        coverage_pseudo_true_se=_opt(pcov_se) if pcov_se is not None else None,
    )
