"""Incremental least-squares AR over a sliding window (river-style ``update``/``revert``/``get``).

The state is the set of lagged-product sums of the window contents
``C_k = Σ_{s=k}^{n-1} z_s z_{s-k}`` (``k = 0..max_order``) and ``T = Σ z_s``, where
``z = y - c`` is the data shifted by a reference ``c`` (the mean of the window at
the last exact recomputation) so that a large offset does not cancel
catastrophically. Adding or removing ``L`` samples costs ``O(L·p)``; a point
estimate (:meth:`IncrementalAR.get`) costs ``O(p²)`` for the edge corrections plus one
``p × p`` solve — never a refit over the window.

The estimate is *exactly* the batch least-squares fit :func:`cpa_stream.models.ar.fit_ar`
of the window (mean removed with the window mean, ``hold_back`` observations held
back): the sums over the fitting range ``t ∈ [h, n)`` are the full-window sums
minus head/tail edge terms, and the mean correction is applied algebraically:
``Σ (z_{t-i} - m)(z_{t-j} - m) = S_ij - m(A_i + A_j) + (n - h) m²``.

Drift: running sums accumulate rounding error on long streams, so every
``recompute_every`` appended samples the sums are recomputed exactly from the
buffer (``O(n·p)``, i.e. ``O(p)`` amortised per sample) and ``c`` is re-based.

Missing samples (NaN) may enter the window: they count as ``z = 0`` in the sums
(so the sums stay exact for the remaining data) and :meth:`IncrementalAR.get`
refuses to fit while any is inside.

Examples
--------
>>> import numpy as np
>>> from cpa_stream.models.ar import fit_ar
>>> rng = np.random.default_rng(1)
>>> y = rng.standard_normal(600)
>>> est = IncrementalAR(max_order=4, window=400)
>>> est.update(y)                         # keeps the newest 400 samples
>>> fit = est.get(order=2)
>>> bool(np.allclose(fit.ar, fit_ar(y[-400:], 2).ar[0], atol=1e-12))
True
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from cpa_stream.errors import (
    ConstantDataError,
    InsufficientDataError,
    InvalidParameterError,
    NonFiniteDataError,
)
from cpa_stream.models.ar_kernels import nested_ls

__all__ = ["IncrementalAR", "IncrementalARFit"]


@dataclass(frozen=True)
class IncrementalARFit:
    """Point AR estimate of the current window.

    Attributes
    ----------
    ar : ndarray, shape (p+1,)
        Monic lag polynomial ``[1, α₁, …, α_p]`` (sign convention of docs/methods.md#conventions-and-signals, as :func:`fit_ar`).
    sigma2 : float
        ``RSS / nobs``.
    order : int
    nobs : int
        ``n - hold_back``.
    hold_back : int
    mean : float
        The window mean removed before fitting.
    aic : float
        ``-2 llf + 2 (p + 1)`` with the Gaussian conditional likelihood (as ``AutoReg``).
    """

    ar: np.ndarray
    sigma2: float
    order: int
    nobs: int
    hold_back: int
    mean: float
    aic: float


class IncrementalAR:
    """Sliding-window sufficient statistics for AR(1..max_order) least squares.

    Parameters
    ----------
    max_order : int
        Largest order :meth:`get` can fit; also the default hold-back.
    window : int or None
        If given, :meth:`update` reverts the oldest samples so that at most
        ``window`` remain (a sliding window). ``None``: grow until :meth:`revert`.
    recompute_every : int or None
        Exact recomputation period in appended samples (default ``max(window, 1000)``).

    Attributes
    ----------
    n : int
        Samples in the window.
    n_missing : int
        NaN samples in the window.
    lag_sums : ndarray, shape (max_order+1,)
        ``C_k`` of the shifted data.
    shift : float
        The reference ``c``.
    """

    def __init__(self, max_order: int, window: int | None = None, recompute_every: int | None = None):
        if isinstance(max_order, bool) or not isinstance(max_order, int | np.integer) or max_order < 1:
            raise InvalidParameterError(f"max_order must be an integer >= 1, got {max_order!r}")
        if window is not None and window < 2 * max_order + 2:
            raise InvalidParameterError(f"window must be >= 2*max_order + 2 = {2 * max_order + 2}, got {window!r}")
        self.max_order = int(max_order)
        self.window = None if window is None else int(window)
        self.recompute_every = int(recompute_every or max(self.window or 0, 1000))
        self.reset()

    # ------------------------------------------------------------ state
    def reset(self) -> None:
        """Forget everything."""
        self._buf = np.empty(max(64, 2 * (self.window or 0)))
        self._start = self._end = 0
        self.shift = math.nan
        self.lag_sums = np.zeros(self.max_order + 1)
        self.total = 0.0
        self.n_missing = 0
        self._since_recompute = 0

    @property
    def n(self) -> int:
        return self._end - self._start

    def values(self) -> np.ndarray:
        """A copy of the raw window contents (NaN where missing)."""
        return self._buf[self._start : self._end].copy()

    def _z(self, lo: int, hi: int) -> np.ndarray:
        z = self._buf[lo:hi] - self.shift
        z[np.isnan(z)] = 0.0
        return z

    def _reserve(self, extra: int) -> None:
        if self._end + extra <= self._buf.size:
            return
        n = self.n
        cap = max(self._buf.size, 2 * (n + extra))
        new = np.empty(cap) if cap > self._buf.size else self._buf
        new[:n] = self._buf[self._start : self._end]
        self._buf, self._start, self._end = new, 0, n

    # ------------------------------------------------------------ update / revert
    def update(self, x) -> None:
        """Append one value or a 1-D block (NaN = missing); slide if ``window`` is set."""
        x = np.atleast_1d(np.asarray(x, dtype=float))
        if x.ndim != 1:
            raise InvalidParameterError(f"x: expected a scalar or 1-D block, got shape {x.shape}")
        if self.window is not None and x.size > self.window:
            self.update(x[: x.size - self.window])
            x = x[x.size - self.window :]
        if self.window is not None and self.n + x.size > self.window:
            self._revert_n(self.n + x.size - self.window)
        if math.isnan(self.shift):
            good = x[np.isfinite(x)]
            if good.size:
                self.shift = float(good[0])
        x = np.where(np.isfinite(x), x, np.nan)
        self._reserve(x.size)
        old_end = self._end
        self._buf[old_end : old_end + x.size] = x
        self._end += x.size
        if math.isnan(self.shift):  # nothing finite yet: sums stay zero
            self.n_missing += x.size
            return
        self.n_missing += int(np.isnan(x).sum())
        P = self.max_order
        lo = max(self._start, old_end - P)
        seg = self._z(lo, self._end)
        off = old_end - lo
        if off == P:   # usual case: one (L, P+1) lag view, one mat-vec; lags[s, k] = seg[s - k]
            lags = sliding_window_view(seg, P + 1)[:, ::-1]
            self.lag_sums += seg[off:] @ lags
        else:          # start of the stream: fewer than P earlier samples
            for k in range(P + 1):
                a = max(off, k)
                if a < seg.size:
                    self.lag_sums[k] += seg[a:] @ seg[a - k : seg.size - k]
        self.total += seg[off:].sum()
        self._since_recompute += x.size
        if self._since_recompute >= self.recompute_every:
            self.recompute()

    def revert(self, x) -> None:
        """Remove the oldest ``len(x)`` samples, which must equal ``x`` (NaN matches NaN)."""
        x = np.atleast_1d(np.asarray(x, dtype=float))
        if x.size > self.n:
            raise InvalidParameterError(f"revert: {x.size} value(s) asked, but the window holds {self.n}")
        old = self._buf[self._start : self._start + x.size]
        if not np.array_equal(np.where(np.isfinite(x), x, np.nan), old, equal_nan=True):
            raise InvalidParameterError("revert: x must equal the oldest values of the window (in order)")
        self._revert_n(x.size)

    def _revert_n(self, count: int) -> None:
        if count <= 0:
            return
        s = self._start
        if not math.isnan(self.shift):
            P = self.max_order
            seg = self._z(s, min(self._end, s + count + P))
            if seg.size == count + P:     # lags[m, k] = seg[m + k]
                self.lag_sums -= seg[:count] @ sliding_window_view(seg, P + 1)[:count]
            else:
                for k in range(P + 1):
                    m = min(count, seg.size - k)
                    if m > 0:
                        self.lag_sums[k] -= seg[k : k + m] @ seg[:m]
            self.total -= seg[:count].sum()
        self.n_missing -= int(np.isnan(self._buf[s : s + count]).sum())
        self._start += count
        if self.n == 0:
            self._start = self._end = 0
            self.lag_sums[:] = 0.0
            self.total = 0.0

    def recompute(self) -> None:
        """Re-base the shift on the window mean and recompute the sums exactly."""
        raw = self._buf[self._start : self._end]
        good = raw[np.isfinite(raw)]
        if good.size:
            self.shift = float(good.mean())
        z = self._z(self._start, self._end)
        n = z.size
        self.lag_sums = np.array([z[k:] @ z[: n - k] if k < n else 0.0 for k in range(self.max_order + 1)])
        self.total = float(z.sum())
        self._since_recompute = 0

    # ------------------------------------------------------------ estimates
    def _centred_moments(self, p: int, h: int) -> tuple[np.ndarray, float]:
        """``Σ_{t=h}^{n-1} (z_{t-i} - m)(z_{t-j} - m)`` for ``i, j = 0..p`` and the mean ``m``."""
        n, s = self.n, self._start
        head = self._z(s, s + h)
        tail_rev = self._z(self._end - p, self._end)[::-1] if p else np.empty(0)
        head_rev = head[::-1][:p]
        head_lag = np.correlate(head, head, "full")[h - 1 : h + p] if h else np.zeros(p + 1)
        head_lag = np.concatenate([head_lag, np.zeros(p + 1 - head_lag.size)])   # lags >= h: no head terms
        first_row = self.lag_sums[: p + 1] - head_lag
        e = np.outer(head_rev, head_rev) - np.outer(tail_rev, tail_rev)
        S = np.empty((p + 1, p + 1))
        S[0] = first_row
        for i in range(1, p + 1):
            S[i, i:] = S[i - 1, i - 1 : p] + e[i - 1, i - 1 : p]
        S = np.triu(S) + np.triu(S, 1).T
        ch = np.concatenate([[0.0], np.cumsum(head)])           # ch[k] = Σ_{s<k} z_s
        ct = np.concatenate([[0.0], np.cumsum(tail_rev)])        # ct[i] = Σ of the last i samples
        idx = np.arange(p + 1)
        a = self.total - ch[h - idx] - ct[idx]
        m = self.total / n
        return S - m * (a[:, None] + a[None, :]) + (n - h) * m * m, m

    def get(self, order: int | Literal["aic"] | None = None, hold_back: int | None = None) -> IncrementalARFit:
        """Least-squares AR fit of the window, equal to ``fit_ar(window, order, hold_back=hold_back)``.

        Parameters
        ----------
        order : int, "aic" or None
            ``None``: ``max_order``; ``"aic"``: the order in ``1..max_order`` with
            the smallest AIC on the common hold-back ``max_order`` (as
            ``statsmodels.ar_select_order``), refitted with hold-back equal to
            that order unless ``hold_back`` is given.
        hold_back : int or None
            Observations held back; default the order (as :func:`fit_ar`).
        """
        if order == "aic":   # one moment matrix serves every order on the common hold-back
            h = self.max_order if hold_back is None else int(hold_back)
            if h != self.max_order:
                raise InvalidParameterError(f"hold_back: order='aic' compares orders on hold_back = max_order "
                                            f"({self.max_order}), got {hold_back!r}")
            mom, m = self._moments_checked(self.max_order, h)
            best = self._solve(mom, m, self._aic_order(mom, h), h)
            return best if hold_back is not None else self.get(best.order)
        p = self.max_order if order is None else order
        if isinstance(p, bool) or not isinstance(p, int | np.integer) or not 1 <= p <= self.max_order:
            raise InvalidParameterError(f"order must be 'aic' or an integer in 1..{self.max_order}, got {order!r}")
        h = int(p) if hold_back is None else int(hold_back)
        if not p <= h <= self.max_order:
            raise InvalidParameterError(f"hold_back must be in {p}..{self.max_order}, got {hold_back!r}")
        mom, m = self._moments_checked(int(p), h)
        return self._solve(mom, m, int(p), h)

    def _moments_checked(self, p: int, h: int) -> tuple[np.ndarray, float]:
        if self.n < h + p + 2:
            raise InsufficientDataError(f"window: {self.n} samples, but at least {h + p + 2} are needed "
                                        f"(hold_back {h} + order {p} + 2)")
        if self.n_missing:
            raise NonFiniteDataError(f"window: {self.n_missing} missing/non-finite sample(s); no fit until they leave")
        mom, m = self._centred_moments(p, h)
        if mom[0, 0] <= 0.0:
            raise ConstantDataError("window: constant (zero variance); no model can be fitted")
        return mom, m

    def _aic_order(self, mom: np.ndarray, h: int) -> int:
        """The order in ``1..max_order`` of least AIC on hold-back ``h``: what comparing :meth:`_solve`'s fits gives.

        Every order's residual from one Cholesky factor of the moments
        (:func:`~cpa_stream.models.ar_kernels.nested_ls`) instead of one solve per order, then
        each order's AIC computed as :meth:`_solve` computes it, from that residual. Where the
        factor finds the lags near-singular, the fits are compared one by one as before.
        """
        P, nobs = self.max_order, self.n - h
        try:
            _, rss = nested_ls(mom[None])
        except ConstantDataError:
            return min((self._solve(mom, 0.0, p, h) for p in range(1, P + 1)), key=lambda f: f.aic).order
        best, best_aic = 0, math.inf
        for p, r in enumerate(rss[0, 1:].tolist(), start=1):
            sigma2 = max(r, 0.0) / nobs
            llf = -0.5 * nobs * (math.log(2 * math.pi) + math.log(sigma2) + 1.0) if sigma2 > 0 else math.inf
            aic = -2.0 * llf + 2.0 * (p + 1)
            if best == 0 or aic < best_aic:
                best, best_aic = p, aic
        return best

    def _solve(self, mom: np.ndarray, m: float, p: int, h: int) -> IncrementalARFit:
        """Fit of order ``p`` from the leading ``(p+1)²`` block of the moments (hold-back ``h``)."""
        nobs = self.n - h
        try:
            phi = np.linalg.solve(mom[1 : p + 1, 1 : p + 1], mom[1 : p + 1, 0])
        except np.linalg.LinAlgError:
            raise ConstantDataError("window: singular lag matrix (constant or degenerate data)") from None
        sigma2 = max(float(mom[0, 0] - phi @ mom[1 : p + 1, 0]), 0.0) / nobs
        llf = -0.5 * nobs * (math.log(2 * math.pi) + math.log(sigma2) + 1.0) if sigma2 > 0 else math.inf
        return IncrementalARFit(
            ar=np.concatenate([[1.0], -phi]), sigma2=sigma2, order=p, nobs=nobs, hold_back=h,
            mean=self.shift + m, aic=-2.0 * llf + 2.0 * (p + 1),
        )
