"""Resampling indices of the residual bootstrap: ``Generator.integers(0, n, shape, dtype=int32)``, faster.

The nonparametric draw (docs/methods.md#residual-bootstrap) picks every
innovation of every replicate by an index into the centred residuals. numpy
draws bounded 32-bit integers one call of the bit generator's ``next_uint32`` at a
time, then applies Lemire's multiply-and-reject; :func:`resample_indices` pulls
the same bits in bulk (``random_raw``) and applies the same arithmetic in compiled
code. The numbers, and the generator's state afterwards, are numpy's exactly, so a
seed gives the bootstrap the replicates it gave before
(docs/performance-notes.md#bootstrap-innovation-draws).

The bulk route needs to know how the bit generator splits its 64-bit outputs
into 32-bit words (low half first, the high half buffered in the state):
``PCG64`` (``default_rng``'s) and ``PCG64DXSM`` do, on a little-endian machine;
any other generator is simply asked for ``integers``.

Examples
--------
>>> import numpy as np
>>> a, b = np.random.default_rng(3), np.random.default_rng(3)
>>> bool((resample_indices(a, 980, (50, 7)) == b.integers(0, 980, size=(50, 7), dtype=np.int32)).all())
True
>>> bool(a.random() == b.random())                                    # the same state afterwards
True
"""
from __future__ import annotations

import sys

import numba
import numpy as np

__all__ = ["resample_indices", "warm_up"]

#: bit generators whose ``next_uint32`` is the low, then the high half of ``random_raw``'s words
_SPLIT_64 = (np.random.PCG64, np.random.PCG64DXSM)
_MAX_N = 2**31 - 1   # int32 indices
_CHUNK = 4096        # words per vectorised pass; a chunk with a rejected word is redone word by word


@numba.njit(cache=True, nogil=True)
def _bounded_fill(words, n, out, pos):  # pragma: no cover (compiled; tested through the wrapper)
    """numpy's ``random_bounded_uint32_fill`` (Lemire, no mask) over 32-bit ``words`` into ``out[pos:]``.

    A word ``w`` gives ``(w·n) >> 32`` unless the low 32 bits of ``w·n`` fall
    below ``2³² mod n``, when numpy rejects it and takes the next word (the bias
    correction; about one word in 10⁷ at n ≈ 1000). Returns the next position
    and the words used.
    """
    excl = np.uint64(n)
    threshold = np.uint64((2**32 - n) % n)
    low = np.uint64(0xFFFFFFFF)
    shift = np.uint64(32)
    used = 0
    while pos < out.size and used < words.size:
        take = min(_CHUNK, out.size - pos, words.size - used)
        rejected = 0
        src, dst = words[used : used + take], out[pos : pos + take]
        for i in range(take):  # one vectorised pass, as if no word of the chunk were rejected
            m = np.uint64(src[i]) * excl
            dst[i] = np.int32(m >> shift)
            rejected += (m & low) < threshold
        if rejected == 0:
            pos += take
            used += take
            continue
        end = used + take
        while pos < out.size and used < end:  # the chunk again, word by word
            m = np.uint64(words[used]) * excl
            used += 1
            if (m & low) >= threshold:
                out[pos] = np.int32(m >> shift)
                pos += 1
    return pos, used


def resample_indices(rng: np.random.Generator, n: int, shape: tuple[int, ...]) -> np.ndarray:
    """``rng.integers(0, n, size=shape, dtype=np.int32)``: the same array, the same state of ``rng`` afterwards.

    Parameters
    ----------
    rng : numpy.random.Generator
    n : int
        Indices are drawn from ``0..n-1``.
    shape : tuple of int

    Returns
    -------
    ndarray of int32, shape ``shape``
    """
    bitgen = rng.bit_generator
    count = int(np.prod(shape, dtype=np.int64))
    if (not isinstance(bitgen, _SPLIT_64) or sys.byteorder != "little" or not 2 <= n <= _MAX_N
            or count == 0):
        return rng.integers(0, n, size=shape, dtype=np.int32)
    out = np.empty(count, dtype=np.int32)
    state = bitgen.state
    pos, buffered = 0, bool(state["has_uint32"])
    if buffered:  # numpy's next_uint32 first hands out the buffered high half
        pos, _ = _bounded_fill(np.array([state["uinteger"]], dtype=np.uint32), n, out, 0)
        state["has_uint32"] = 0
    while pos < count:
        raw = bitgen.random_raw((count - pos + 1) // 2)
        words = raw.view(np.uint32)  # little-endian: low half, then high half, as next_uint32 hands them out
        pos, used = _bounded_fill(words, n, out, pos)
        state = bitgen.state  # an unused high half stays buffered, as numpy leaves it
        state["has_uint32"], state["uinteger"] = words.size - used, int(words[-1])
    bitgen.state = state
    return out.reshape(shape)


def warm_up() -> None:
    """Compile (or load from numba's on-disk cache) the kernel now, not on the first window."""
    _bounded_fill(np.arange(4, dtype=np.uint32), 3, np.empty(4, dtype=np.int32), 0)
