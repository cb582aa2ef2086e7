"""Sliding windows of ``N`` aligned rows with hop ``H`` over one loop's grid.

Window ``w`` covers grid indices ``[w·H, w·H + N)`` (grid index 0 is the loop's
anchor ``t0``), so window boundaries depend only on the grid, never on how the
samples were batched: live and replay cut the same windows. After a resync (see
:mod:`cpa_stream.stream.alignment`) the first window is the first ``w`` with
``w·H`` at or after the restart; the window that was filling is dropped and
counted in :attr:`SlidingWindows.dropped`.

An :class:`~cpa_stream.models.incremental_ar.IncrementalAR` runs on the
``ar_role`` signal (``"y"``) and gives each window its point AR estimate at
``O(p²)`` cost.

Examples
--------
>>> import numpy as np
>>> from cpa_stream.stream.alignment import AlignedBlock
>>> sw = SlidingWindows("L1", ("y",), window=100, hop=50, max_order=2)
>>> blk = AlignedBlock("L1", ("y",), 0, 0.0, 1.0, np.random.default_rng(0).standard_normal((1, 260)),
...                    np.zeros((1, 260), np.int8))
>>> [(w.index, w.start_index) for w in sw.push(blk)]
[(0, 0), (1, 50), (2, 100), (3, 150)]
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cpa_stream.errors import CpaError, InvalidParameterError
from cpa_stream.stream.alignment import GOOD, STATUS_NAMES, AlignedBlock
from cpa_stream.models.incremental_ar import IncrementalAR, IncrementalARFit

__all__ = ["SlidingWindows", "WindowSnapshot"]


@dataclass(frozen=True)
class WindowSnapshot:
    """The rows of one window, copied out of the stream.

    Attributes
    ----------
    loop : str
    index : int
        Window number ``w``.
    start_index : int
        Grid index of the first row (``w·H``).
    n : int
    start_s, end_s : float
        Plant time of the first row and one past the last.
    ts_s : float
    values : dict[str, ndarray]
        Per role, NaN where invalid.
    invalid : dict[str, dict[str, int]]
        Per role, counts of ``gap`` / ``bad_quality`` / ``non_finite`` rows (only non-zero).
    ar_point : IncrementalARFit or None
        The incremental point estimate (None when the window cannot be fitted).
    ar_note : str or None
        Why ``ar_point`` is None.
    """

    loop: str
    index: int
    start_index: int
    n: int
    start_s: float
    end_s: float
    ts_s: float
    values: dict[str, np.ndarray]
    invalid: dict[str, dict[str, int]]
    ar_point: IncrementalARFit | None = None
    ar_note: str | None = None

    def complete(self, roles) -> bool:
        """True when none of ``roles`` has an invalid row."""
        return not any(self.invalid.get(r) for r in roles)


class SlidingWindows:
    """Cut windows out of a stream of :class:`AlignedBlock` s.

    Parameters
    ----------
    loop : str
    roles : tuple of str
    window, hop : int
        ``N`` and ``H``, ``1 <= H <= N``.
    max_order : int
        Order bound of the incremental AR.
    ar_role : str or None
        Signal the incremental AR follows (None: no AR).
    ar_order : int or "aic"
        What :meth:`IncrementalAR.get` is asked per window.
    """

    def __init__(self, loop: str, roles: tuple[str, ...], *, window: int, hop: int, max_order: int = 20,
                 ar_role: str | None = "y", ar_order: int | str = "aic"):
        if not 1 <= hop <= window:
            raise InvalidParameterError(f"hop: expected 1 <= hop <= window ({window}), got {hop!r}")
        self.loop, self.roles, self.window, self.hop = loop, tuple(roles), int(window), int(hop)
        self.ar_role = ar_role if ar_role in self.roles else None
        self.ar_order = ar_order
        self._ar = IncrementalAR(max_order, window=self.window) if self.ar_role else None
        self.dropped = 0
        self.emitted = 0
        self._reset(None)

    def _reset(self, start: int | None) -> None:
        R = len(self.roles)
        # rows [_lo, _hi) of fixed buffers hold the window being filled: a message is written in place, not
        # concatenated onto a copy of the whole window (O(window) per message); see _append
        self._bv = np.empty((R, self.window + 64))
        self._bs = np.empty((R, self.window + 64), np.int8)
        self._lo = self._hi = 0
        self._buf_start = start             # grid index of column _lo of the buffer
        self._next_window = None if start is None else -(-start // self.hop)
        self._ar_fed = -1 if start is None else start
        if self._ar is not None:
            self._ar.reset()

    @property
    def _vals(self) -> np.ndarray:
        return self._bv[:, self._lo:self._hi]

    @property
    def _stat(self) -> np.ndarray:
        return self._bs[:, self._lo:self._hi]

    @property
    def _expected(self) -> int | None:
        return None if self._buf_start is None else self._buf_start + self._hi - self._lo

    def push(self, block: AlignedBlock) -> list[WindowSnapshot]:
        """Append a block; return the windows it completed, in order."""
        if block.roles != self.roles:
            raise InvalidParameterError(f"block roles {block.roles} differ from the windows' roles {self.roles}")
        expected = self._expected
        if expected is None or block.resync or block.start_index != expected:
            if expected is not None and self._hi > self._lo:
                self.dropped += 1
            self._reset(block.start_index)
        n = block.values.shape[1]
        if block.start_index + n < self._next_window * self.hop + self.window:
            self._append(block, 0, n)        # the usual message: no window ends in it
            return []
        out: list[WindowSnapshot] = []
        pos = 0
        while pos < n:
            w_end = self._next_window * self.hop + self.window       # grid index one past the window
            take = min(n - pos, w_end - (block.start_index + pos))
            self._append(block, pos, take)
            pos += take
            if self._expected == w_end:
                out.append(self._snapshot(block))
                self._advance()
        return out

    def _append(self, block: AlignedBlock, pos: int, take: int) -> None:
        """Rows ``pos : pos + take`` of ``block`` after the buffered ones (``take`` never passes a window end)."""
        if self._hi + take > self._bv.shape[1]:          # move the live rows to the front, or grow
            n = self._hi - self._lo
            cap = max(self._bv.shape[1], 2 * (n + take))
            bv, bs = np.empty((len(self.roles), cap)), np.empty((len(self.roles), cap), np.int8)
            bv[:, :n], bs[:, :n] = self._bv[:, self._lo:self._hi], self._bs[:, self._lo:self._hi]
            self._bv, self._bs, self._lo, self._hi = bv, bs, 0, n
        whole = pos == 0 and take == block.values.shape[1]
        self._bv[:, self._hi:self._hi + take] = block.values if whole else block.values[:, pos : pos + take]
        if block.all_good:
            self._bs[:, self._hi:self._hi + take] = GOOD
        else:
            self._bs[:, self._hi:self._hi + take] = block.status if whole else block.status[:, pos : pos + take]
        self._hi += take

    def _feed_ar(self, upto: int) -> None:
        """Feed the AR the rows up to grid index ``upto`` in grid-determined chunks.

        Chunks run from one window end to the next, whatever the message batching,
        so the running sums (and their rounding) are identical live and in replay.
        """
        lo = max(self._ar_fed, self._buf_start) - self._buf_start
        self._ar.update(self._vals[self.roles.index(self.ar_role), lo : upto - self._buf_start])
        self._ar_fed = upto

    def _advance(self) -> None:
        self._next_window += 1
        drop = self._next_window * self.hop - self._buf_start
        if drop > 0:
            self._lo = min(self._lo + drop, self._hi)
            self._buf_start += drop

    def _snapshot(self, block: AlignedBlock) -> WindowSnapshot:
        start = self._next_window * self.hop
        lo = start - self._buf_start
        vals = self._vals[:, lo : lo + self.window]
        stat = self._stat[:, lo : lo + self.window]
        invalid = {}
        for r, role in enumerate(self.roles):
            bad = stat[r][stat[r] != GOOD]
            if bad.size:
                codes, counts = np.unique(bad, return_counts=True)
                invalid[role] = {STATUS_NAMES[int(c)]: int(n) for c, n in zip(codes, counts)}
        point, note = None, None
        if self._ar is not None:
            self._feed_ar(start + self.window)
            try:
                # AIC on the common hold-back, coefficients kept from it: the bootstrap's own point fit
                point = self._ar.get(self.ar_order, hold_back=self._ar.max_order if self.ar_order == "aic" else None)
            except CpaError as exc:
                note = str(exc)
        self.emitted += 1
        return WindowSnapshot(
            loop=self.loop, index=self._next_window, start_index=start, n=self.window,
            start_s=block.t0_s + start * block.ts_s, end_s=block.t0_s + (start + self.window) * block.ts_s,
            ts_s=block.ts_s, values={role: vals[r].copy() for r, role in enumerate(self.roles)},
            invalid=invalid, ar_point=point, ar_note=note,
        )
