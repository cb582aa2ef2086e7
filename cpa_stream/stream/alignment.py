"""Align the tags of one loop on its sample grid ``t0 + k·ts_s`` (docs/formats.md#alignment-and-gaps), online.

Each signal arrives on its own topic with its own timestamps. A sample at time
``t`` belongs to grid slot ``k = round((t - t0) / ts_s)``, so jitter up to
``ts_s/2`` is absorbed. Rows wait in a bounded pending buffer until they are
*final*, then leave as :class:`AlignedBlock` s of consecutive grid rows.

Decisions
---------
* **Anchor**: ``t0`` is the loop's configured ``t0_s``, else the time of the first
  sample the loop receives (any signal). Live and replay agree when the same
  sample comes first, or when ``t0_s`` is configured.
* **Grid start**: the first row is the slot of the earliest sample received
  before any row is final (never before slot 0, the anchor); slots before it
  are not materialised and are not gaps. Slot numbers stay absolute
  (``round((t - t0) / ts_s)``), so a worker that starts, or restarts, hours
  after ``t0_s`` cuts the same windows with the same indices and seeds as one
  that ran from ``t0_s``, without a block of gap rows in front. A missing slot
  *after* the grid start is a gap as always.
* **Finality**: row ``k`` is final once *every* signal has been seen at least
  ``reorder_samples`` slots past ``k``, or once *any* signal is
  ``max_skew_samples`` past it (the memory bound: a stalled or absent signal
  cannot hold the loop; its missing rows become gaps). The skew is counted from
  before the current batch: one long batch never makes the other signals late.
* **Out of order** samples for a row that is not yet final are put in place.
  **Late** samples (row already final) are counted and dropped — never re-written
  into emitted data.
* **Duplicates** (a second sample for an occupied slot, same batch or later):
  the first to arrive is kept, the rest counted. An error would stop a live
  historian feed over a harmless re-send.
* **Gaps** (no sample for a slot), **bad quality** (``q != 0``) and **non-finite**
  values are marked in :attr:`AlignedBlock.status` and their value is NaN: never
  interpolated.
* **Resync**: a sample more than ``resync_samples`` slots beyond the slot before
  it (everything seen, then the batch's own samples in grid order: a clock
  jump, a long outage) finalises all pending rows and restarts the grid
  at that slot; the skipped slots are counted as gaps of every signal and the
  next block carries ``resync=True``, so no gigantic block of NaN is built.
  A sample more than ``resync_samples`` slots *before* the first non-final row
  (the clock stepped back, or the stream returns after one far-future garbage
  time stamp) restarts the grid there the same way, instead of every later
  sample being dropped as late forever. The anchor ``t0`` never moves, so the
  grid phase (and window boundaries) survive both.
* **Time stamps out of range**: a batch with a sample ``2**53`` or more sample
  times from the anchor (no exact grid slot; typically nanoseconds sent as
  seconds) raises :class:`~cpa_stream.errors.PayloadError` before anything is
  changed; :class:`~cpa_stream.stream.engine.Pipeline` counts it as a bad
  message. A lone garbage *first* time stamp still anchors the grid: configure
  ``t0_s`` where that matters.

Examples
--------
>>> al = LoopAligner("L1", ts_s=1.0, roles=("y", "u"), reorder_samples=0)
>>> _ = al.add("y", [0.0, 1.1, 2.9], [1.0, 2.0, 3.0])
>>> blocks = al.add("u", [0.0, 1.0, 2.0, 3.0], [5.0, 6.0, 7.0, 8.0])
>>> blocks[0].start_index, blocks[0].status[0].tolist()      # y has no sample at k=2
(0, [0, 0, 1, 0])
"""
from __future__ import annotations

import functools
from collections import Counter
from dataclasses import dataclass, field

import numpy as np

from cpa_stream.errors import InvalidParameterError, PayloadError

_MAX_INDEX = 2.0**53  # grid indices beyond this are not exact in float64: no meaningful slot

__all__ = ["LoopAligner", "AlignedBlock", "GOOD", "MISSING", "BAD_QUALITY", "NON_FINITE", "STATUS_NAMES", "grid_slots"]

GOOD, MISSING, BAD_QUALITY, NON_FINITE = 0, 1, 2, 3
STATUS_NAMES = {GOOD: "good", MISSING: "gap", BAD_QUALITY: "bad_quality", NON_FINITE: "non_finite"}


@dataclass(frozen=True)
class AlignedBlock:
    """Consecutive final grid rows of one loop.

    Attributes
    ----------
    loop : str
    roles : tuple of str
        Row order of ``values`` / ``status``.
    start_index : int
        Grid index of the first row (relative to ``t0_s``).
    t0_s, ts_s : float
        The grid: row ``i`` is at ``t0_s + (start_index + i)·ts_s``.
    values : ndarray, shape (R, L)
        Values; NaN where ``status != GOOD``.
    status : ndarray of int8, shape (R, L)
        :data:`GOOD`, :data:`MISSING`, :data:`BAD_QUALITY` or :data:`NON_FINITE`.
    resync : bool
        The grid restarted at this block (rows before it were skipped).
    all_good : bool
        Every row of every signal is GOOD, known when the block was built (False: look at ``status``).
    """

    loop: str
    roles: tuple[str, ...]
    start_index: int
    t0_s: float
    ts_s: float
    values: np.ndarray
    status: np.ndarray
    resync: bool = False
    all_good: bool = False

    def __len__(self) -> int:
        return int(self.values.shape[1])

    @property
    def valid(self) -> np.ndarray:
        return self.status == GOOD

    @property
    def times_s(self) -> np.ndarray:
        return self.t0_s + (self.start_index + np.arange(len(self))) * self.ts_s


@dataclass
class AlignStats:
    """Counters of one aligner (public, mutable; read them through :meth:`LoopAligner.stats`)."""

    samples: Counter = field(default_factory=Counter)
    late: Counter = field(default_factory=Counter)
    duplicates: Counter = field(default_factory=Counter)
    gaps: Counter = field(default_factory=Counter)
    bad_quality: Counter = field(default_factory=Counter)
    non_finite: Counter = field(default_factory=Counter)
    resyncs: int = 0
    rows: int = 0


def _status(v: np.ndarray, q: np.ndarray | None) -> np.ndarray:
    """Per-sample status: GOOD, NON_FINITE, or BAD_QUALITY (``q != 0``, which wins)."""
    status = np.zeros(v.size, dtype=np.int8)
    if not np.isfinite(v).all():
        status[~np.isfinite(v)] = NON_FINITE
    if q is not None:
        status[q != 0] = BAD_QUALITY
    return status


def grid_slots(t: np.ndarray, t0_s, ts_s) -> np.ndarray | None:
    """Grid slots of the rows of ``t`` (shape ``(m, n)``), row ``i`` on the grid ``(t0_s[i], ts_s[i])``.

    What :meth:`LoopAligner.add_samples` computes per message (the same float operations),
    for a burst of messages in one pass; None when a slot is ``2**53`` or more from its
    anchor (then the message takes the per-message path, which names the bad stamp).
    """
    with np.errstate(over="ignore", invalid="ignore"):
        kf = np.rint((t - np.asarray(t0_s, float)[:, None]) / np.asarray(ts_s, float)[:, None])
    if not (np.abs(kf) < _MAX_INDEX).all():
        return None
    return kf.astype(np.int64)


@functools.lru_cache(maxsize=64)
def _all_good(n: int, rows: int = 1) -> np.ndarray:
    """A read-only ``(rows, n)`` status of GOOD (shared by the all-good blocks the aligner builds)."""
    a = np.zeros((rows, n), np.int8)
    a.flags.writeable = False
    return a


_UNKNOWN = -(2**62)    # LoopAligner._good_upto below every row: nothing known
_MIN_CAPACITY = 256   # pending buffer columns: rows advance its start, a compaction every ~capacity rows


class LoopAligner:
    """Online, memory-bounded alignment of one loop's signals.

    Parameters
    ----------
    loop : str
    ts_s : float
    roles : tuple of str
        The loop's signals (``"y"``, ``"u"``, … or group roles ``"y:0"``).
    t0_s : float or None
        Grid anchor (see module notes).
    reorder_samples, max_skew_samples : int
        Finality rule (see module notes).
    resync_samples : int or None
        Jump that restarts the grid; default ``max(max_skew_samples, 1000)``.

    Attributes
    ----------
    notes : list of dict
        Things worth an event (late/duplicate counts per call, resyncs); the
        caller drains it.
    """

    def __init__(self, loop: str, ts_s: float, roles: tuple[str, ...], *, t0_s: float | None = None,
                 reorder_samples: int = 16, max_skew_samples: int = 5000, resync_samples: int | None = None):
        if not ts_s > 0:
            raise InvalidParameterError(f"ts_s: expected a sample time > 0 seconds, got {ts_s!r}")
        if max_skew_samples < reorder_samples:
            raise InvalidParameterError(
                f"max_skew_samples ({max_skew_samples}) must be >= reorder_samples ({reorder_samples})")
        self.loop, self.ts_s, self.roles = loop, float(ts_s), tuple(roles)
        self._row = {r: i for i, r in enumerate(self.roles)}
        self.t0_s = t0_s
        self.reorder_samples, self.max_skew_samples = int(reorder_samples), int(max_skew_samples)
        self.resync_samples = int(resync_samples if resync_samples is not None else max(max_skew_samples, 1000))
        self.stats = AlignStats()
        self.notes: list[dict] = []
        self._next = 0                                   # first non-final grid index
        self._seen = np.full(len(self.roles), -1, dtype=np.int64)  # per-role watermark
        self._vals = np.full((len(self.roles), 0), np.nan)
        self._stat = np.full((len(self.roles), 0), MISSING, dtype=np.int8)
        self._base = 0                                   # buffer column of row ``_next`` (see _reserve)
        self._resync_pending = False
        self._start_open = True                          # the grid start may still move (see _open_grid)
        self._good_upto = _UNKNOWN                       # rows _next … this hold a good sample of every signal

    # ------------------------------------------------------------ ingest
    def add(self, role: str, t, v, q=None) -> list[AlignedBlock]:
        """Ingest samples of one signal; return the blocks that became final."""
        if role not in self._row:
            raise InvalidParameterError(f"role: expected one of {self.roles}, got {role!r}")
        try:
            t = np.atleast_1d(np.asarray(t, dtype=float))
            v = np.atleast_1d(np.asarray(v, dtype=float))
            q = None if q is None else np.atleast_1d(np.asarray(q))
        except (TypeError, ValueError) as exc:  # strings, ragged lists: a bad message, not a crash
            raise PayloadError(f"samples: expected numeric t, v (and q), got {type(exc).__name__}: {exc}") from None
        if q is not None and q.dtype.kind not in "iubf":
            raise PayloadError(f"samples: expected numeric quality q (0 = good), got dtype {q.dtype}")
        if t.shape != v.shape or t.ndim != 1 or (q is not None and q.shape != t.shape):
            raise PayloadError(f"samples: t, v (and q) must be 1-D and equally long, got {t.shape}, {v.shape}"
                               f"{'' if q is None else ', ' + str(q.shape)}")
        if not np.isfinite(t).all():
            raise PayloadError(f"samples: {int((~np.isfinite(t)).sum())} non-finite time stamp(s)")
        return self.add_samples(role, t, v, q)

    def add_samples(self, role: str, t: np.ndarray, v: np.ndarray, q: np.ndarray | None = None) -> list[AlignedBlock]:
        """:meth:`add` for arrays already checked: float64 ``t`` (finite) and ``v``, ``q`` numeric or None,
        1-D and equally long, as :func:`cpa_stream.payload.decode_samples` returns them."""
        if t.size == 0:
            return []
        if role not in self._row:
            raise InvalidParameterError(f"role: expected one of {self.roles}, got {role!r}")
        self._good_upto = _UNKNOWN             # gaps, bad samples, resyncs: add_run looks again when it needs to
        k = self._grid_index(t)
        status = _status(v, q)
        self.stats.samples[role] += t.size
        if self._start_open:
            self._open_grid(k)
        r = self._row[role]
        if self._in_step(k):
            # the common case: one contiguous run just past everything seen (a live batch, in order);
            # what the general path below would do, without its unique/sort and fancy indexing
            before = int(self._seen[r])
            off = int(k[0]) - self._next
            self._reserve(off + k.size)
            off += self._base
            self._stat[r, off:off + k.size] = status
            self._vals[r, off:off + k.size] = v if not status.any() else np.where(status == GOOD, v, np.nan)
            self._seen[r] = int(k[-1])
            return self._emit(self._final_upto(grace=int(self._seen[r]) - before))
        out: list[AlignedBlock] = []
        while k.size:
            ref = max(int(self._seen.max()), self._next - 1)
            ahead, behind = self._leaves_grid(k, ref), k < self._next - self.resync_samples
            jump = ahead | behind
            before = int(self._seen[r])
            self._place(r, k[~jump], v[~jump], status[~jump])
            if not jump.any():
                break
            start = int(k[ahead].min()) if ahead.any() else int(k[behind].min())
            k, v, status = k[jump], v[jump], status[jump]
            out.extend(self._emit(int(self._seen.max())))
            self._resync(start)
        out.extend(self._emit(self._final_upto(grace=int(self._seen[r]) - before)))
        return out

    def add_run(self, k0: int, v: np.ndarray) -> list[AlignedBlock]:
        """Good samples of a one-signal loop at slots ``k0, k0 + 1, …``: :meth:`add_samples`' in-step path.

        For a burst (:meth:`cpa_stream.stream.engine.Pipeline.feed_many`) whose slots are already
        known. The caller guarantees what :meth:`_in_step` checks (``ref < k0 <= ref + resync_samples``,
        the slots contiguous), that the grid is anchored and started, and that ``v`` is finite with no
        quality (all GOOD). The same rows, values and counters as :meth:`add_samples`; when nothing
        is pending and every new row is final at once (``reorder_samples = 0``) the block is ``v``
        itself, without a pass through the pending buffer. Otherwise the rows go into the buffer
        and the final ones leave as one block; while the pending rows are known good
        (``_good_upto``, kept by this method, forgotten by :meth:`add_samples`) without a pass
        over their status.
        """
        n = v.size
        role = self.roles[0]
        self.stats.samples[role] += n
        before = int(self._seen[0])
        end = k0 + n - 1
        nxt = self._next
        if k0 == nxt and before == k0 - 1 and self.reorder_samples == 0:
            self._seen[0] = end
            block = AlignedBlock(self.loop, self.roles, k0, float(self.t0_s), self.ts_s, v.reshape(1, n),
                                 _all_good(n), resync=self._resync_pending, all_good=True)
            self._resync_pending = False
            self._next = end + 1
            self.stats.rows += n
            return [block]
        off = k0 - nxt
        self._reserve(off + n)
        b = self._base
        self._stat[0, b + off:b + off + n] = GOOD
        self._vals[0, b + off:b + off + n] = v
        self._seen[0] = end
        if self._good_upto < before and not self._stat[0, b:b + before - nxt + 1].any():
            self._good_upto = before                     # every pending row good (also when none is pending)
        if self._good_upto == k0 - 1:
            self._good_upto = end
        # _final_upto with one signal: max_skew_samples >= reorder_samples, so the skew rule never finalises more
        upto = end - self.reorder_samples
        count = upto - nxt + 1
        if count <= 0:
            return []
        if self._good_upto < upto:                        # a gap among the rows: _emit counts it
            return self._emit(upto)
        block = AlignedBlock(self.loop, self.roles, nxt, float(self.t0_s), self.ts_s,
                             self._vals[:, b:b + count].copy(), _all_good(count),
                             resync=self._resync_pending, all_good=True)
        self._resync_pending = False
        self._drop(count, rest=end - upto)
        self._next = upto + 1
        self.stats.rows += count
        return [block]

    @property
    def anchored(self) -> bool:
        """The grid is anchored (``t0_s`` known) and started: a batch's slots no longer move it."""
        return self.t0_s is not None and not self._start_open

    def run_step(self, k0: int) -> int:
        """How a contiguous good run starting at slot ``k0`` fits a one-signal loop now.

        0: not in step (late, a duplicate, a clock jump: :meth:`add_samples` decides);
        1: in step past a hole (:meth:`add_run` takes it on its own);
        2: in step, continuing the watermark exactly (the next contiguous runs may join it).
        """
        ref = max(int(self._seen[0]), self._next - 1)
        if not ref < k0 <= ref + self.resync_samples:
            return 0
        return 2 if k0 == ref + 1 else 1

    def pending_good(self) -> bool:
        """Every pending row of every signal, up to its watermark, holds a good sample (no gap, none bad)."""
        seen = self._seen.tolist()
        if self._good_upto >= max(seen):
            return True
        b = self._base
        return all(not self._stat[r, b:b + max(0, s - self._next + 1)].any() for r, s in enumerate(seen))

    def _in_step(self, k: np.ndarray) -> bool:
        """``k`` is ``k0, k0+1, …`` with ``k0`` past every signal's watermark and within ``resync_samples`` of it.

        Then nothing is late, duplicated or a clock jump (:meth:`_leaves_grid` finds no break:
        its only step is the first, ``k0 - ref``, and the holes it opens are ``k0 - ref - 1``).
        """
        k0, n = int(k[0]), k.size
        ref = max(*self._seen.tolist(), self._next - 1)
        if not ref < k0 <= ref + self.resync_samples or int(k[-1]) - k0 != n - 1:
            return False
        if n <= 32:                                      # small batches: Python ints beat numpy calls
            return n == 1 or k.tolist() == list(range(k0, k0 + n))
        return bool((np.diff(k) == 1).all())

    def _leaves_grid(self, k: np.ndarray, ref: int) -> np.ndarray:
        """Samples of a batch that leave the grid: past a hole of more than ``resync_samples`` slots.

        Walking the batch's slots in order from ``ref`` (everything seen), a slot
        more than ``resync_samples`` past the previous one is a clock jump; the
        slots of a contiguous batch, however long, are never one. The gap rows one
        batch may open are also capped at ``resync_samples + len(batch)``, so a
        sparse hostile batch cannot build a giant block of NaN.
        """
        ks = np.unique(k[k > ref])
        if not ks.size:
            return np.zeros(k.shape, bool)
        steps = np.diff(ks, prepend=ref)
        holes = ks - ref - 1 - np.arange(ks.size)          # empty slots opened up to each sample
        broken = (steps > self.resync_samples) | (holes > self.resync_samples + k.size)
        if not broken.any():
            return np.zeros(k.shape, bool)
        return k >= ks[int(np.argmax(broken))]

    def _grid_index(self, t: np.ndarray) -> np.ndarray:
        """Grid slots of ``t``; the anchor is set only from a batch that passes this check."""
        t0 = float(t[0]) if self.t0_s is None else self.t0_s
        lo, hi = (min(tl := t.tolist()), max(tl)) if t.size <= 32 else (float(t.min()), float(t.max()))
        try:
            inside = max(abs(round((lo - t0) / self.ts_s)), abs(round((hi - t0) / self.ts_s))) < _MAX_INDEX
        except (OverflowError, ValueError):     # an infinite difference: the check below names the stamp
            inside = False
        if inside:
            # t is finite (checked), so the extremes bound every slot: no overflow below, no warning to silence
            self.t0_s = t0
            return np.rint((t - t0) / self.ts_s).astype(np.int64)
        with np.errstate(over="ignore", invalid="ignore"):
            kf = np.rint((t - t0) / self.ts_s)
        bad = ~(np.abs(kf) < _MAX_INDEX)       # also catches inf / NaN from an overflowing difference
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise PayloadError(f"samples: time stamp {float(t[i])!r} s is {kf[i]:.3g} sample times from the grid anchor "
                               f"t0_s={t0!r}; expected fewer than 2**53 (wrong unit, or a corrupt clock?)")
        self.t0_s = t0
        return kf.astype(np.int64)

    def _open_grid(self, k: np.ndarray) -> None:
        """Start the grid at the earliest slot seen (>= 0), or move it back while no row is final.

        A first sample far from the anchor is the normal case of a loop with
        ``t0_s`` (a worker started or resumed later): its rows start there.
        Slots more than ``resync_samples`` before the current start are left
        to the resync rule, so this buffer stays bounded.
        """
        fresh = bool((self._seen < 0).all()) and self._next == 0
        floor = 0 if fresh else max(0, self._next - self.resync_samples)
        cand = k[k >= floor]
        if not cand.size:
            return
        start = int(cand.min())
        if fresh:
            self._next, self._seen[:] = start, start - 1
        elif start < self._next:                 # another signal's earlier samples: extend the rows back
            grow, R, b = self._next - start, len(self.roles), self._base
            self._vals = np.concatenate([np.full((R, grow), np.nan), self._vals[:, b:]], axis=1)
            self._stat = np.concatenate([np.full((R, grow), MISSING, np.int8), self._stat[:, b:]], axis=1)
            self._base = 0
            self._seen[self._seen == self._next - 1] = start - 1      # signals not seen yet
            self._next = start

    def _place(self, r: int, k: np.ndarray, v: np.ndarray, status: np.ndarray) -> None:
        late = k < self._next
        if late.any():
            n = int(late.sum())
            self.stats.late[self.roles[r]] += n
            self.notes.append({"kind": "late", "role": self.roles[r], "count": n,
                               "message": f"{n} sample(s) of {self.roles[r]!r} arrived after their row was final"})
            k, v, status = k[~late], v[~late], status[~late]
        if not k.size:
            return
        off = k - self._next
        self._reserve(int(off.max()) + 1)
        off = off + self._base
        if k[0] > self._seen[r] and (k.size == 1 or bool((k[1:] > k[:-1]).all())):
            # the common case, in order and past everything seen of this signal: no duplicate is
            # possible (slots past the watermark were never filled), so skip the unique/lookup
            self._stat[r, off] = status
            self._vals[r, off] = np.where(status == GOOD, v, np.nan)
            self._seen[r] = int(k[-1])
            return
        uniq, first = np.unique(off, return_index=True)
        keep = first[self._stat[r, uniq] == MISSING]      # a placed sample is never MISSING
        ndup = off.size - keep.size
        if ndup:
            self.stats.duplicates[self.roles[r]] += ndup
            self.notes.append({"kind": "duplicate", "role": self.roles[r], "count": ndup,
                               "message": f"{ndup} duplicate sample(s) of {self.roles[r]!r} (first kept)"})
        o = off[keep]
        self._stat[r, o] = status[keep]
        self._vals[r, o] = np.where(status[keep] == GOOD, v[keep], np.nan)
        self._seen[r] = max(int(self._seen[r]), int(k.max()))

    def _reserve(self, length: int) -> None:
        """Make buffer columns ``_base … _base + length - 1`` exist (rows ``_next …``).

        Emitted rows only advance ``_base`` (nothing moves per batch); the columns before it
        are dead. When the end is reached the pending columns move to the front once and the
        dead ones are cleared (every ~capacity rows), or the buffer grows. Invariant: every
        column from ``_base + used`` on (``used``: the rows up to the highest watermark) is
        NaN / MISSING.
        """
        b, have = self._base, self._vals.shape[1]
        if b + length <= have:
            return
        used = max(0, int(self._seen.max()) - self._next + 1)
        if b:
            if used:
                self._vals[:, :used] = self._vals[:, b:b + used]
                self._stat[:, :used] = self._stat[:, b:b + used]
            self._vals[:, used:b + used] = np.nan
            self._stat[:, used:b + used] = MISSING
            self._base = 0
            if length <= have:
                return
        cap = max(length, 2 * have, _MIN_CAPACITY)
        R = len(self.roles)
        self._vals = np.concatenate([self._vals, np.full((R, cap - have), np.nan)], axis=1)
        self._stat = np.concatenate([self._stat, np.full((R, cap - have), MISSING, np.int8)], axis=1)

    # ------------------------------------------------------------ finality
    def _final_upto(self, grace: int = 0) -> int:
        """Last final row; ``grace``: slots the current batch advanced its own signal.

        A batch never ages rows by its own length: a signal that arrives as one
        long message (a file, a 10**6-sample message) does not make the other
        signals' rows late before they had a chance to arrive.
        """
        seen = self._seen.tolist()              # a few roles: Python's min/max beat two numpy reductions
        by_all = min(seen) - self.reorder_samples
        by_skew = max(seen) - max(self.max_skew_samples, grace)
        return max(by_all, by_skew)

    def _emit(self, upto: int) -> list[AlignedBlock]:
        count = upto - self._next + 1
        if count <= 0:
            return []
        self._reserve(count)
        b = self._base
        stat = self._stat[:, b:b + count]
        bad = bool(stat.any())
        vals = self._vals[:, b:b + count].copy()
        stat = stat.copy() if bad else _all_good(count, len(self.roles))
        if bad:                                          # one pass when every row is good (the usual case)
            for r, role in enumerate(self.roles):
                counts = np.bincount(stat[r], minlength=NON_FINITE + 1)
                for code, ctr in ((MISSING, self.stats.gaps), (BAD_QUALITY, self.stats.bad_quality),
                                  (NON_FINITE, self.stats.non_finite)):
                    if counts[code]:
                        ctr[role] += int(counts[code])
        self._start_open = False
        block = AlignedBlock(self.loop, self.roles, self._next, float(self.t0_s), self.ts_s, vals, stat,
                             resync=self._resync_pending, all_good=not bad)
        self._resync_pending = False
        self._drop(count)
        self._next += count
        self.stats.rows += count
        return [block]

    def _drop(self, count: int, rest: int | None = None) -> None:
        """Drop the first ``count`` (emitted) rows of the pending buffer: its start moves, no row does.

        The dead columns are cleared when :meth:`_reserve` next compacts. A buffer a big
        batch grew is given back instead (the pending rows copied into a small one).
        """
        have = self._vals.shape[1]
        b = self._base + count
        if rest is None:                             # columns after these that may hold samples
            rest = max(0, int(self._seen.max()) - self._next - count + 1)
        if have > 4 * max(rest, _MIN_CAPACITY):
            cap = max(2 * rest, _MIN_CAPACITY)
            R = len(self.roles)
            vals, stat = np.full((R, cap), np.nan), np.full((R, cap), MISSING, np.int8)
            vals[:, :rest], stat[:, :rest] = self._vals[:, b:b + rest], self._stat[:, b:b + rest]
            self._vals, self._stat, self._base = vals, stat, 0
            return
        self._base = b

    def _resync(self, start: int) -> None:
        skipped = start - self._next
        if skipped >= 0:
            for role in self.roles:
                self.stats.gaps[role] += skipped
            message = f"grid restarted at index {start}: {skipped} slot(s) without data skipped"
        else:
            message = f"grid restarted at index {start}: the clock stepped back {-skipped} slot(s)"
        self.stats.resyncs += 1
        self._start_open = False
        self.notes.append({"kind": "resync", "count": skipped, "start_index": start, "message": message})
        self._next = start
        self._seen[:] = start - 1
        self._resync_pending = True

    def flush(self) -> list[AlignedBlock]:
        """Finalise every pending row (end of a log, shutdown)."""
        return self._emit(int(self._seen.max()))

    @property
    def pending_rows(self) -> int:
        return max(0, int(self._seen.max()) - self._next + 1)
