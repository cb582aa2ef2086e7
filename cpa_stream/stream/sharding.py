"""Split loops among workers by a stable hash of the loop name (``watch --shard K/N``).

A loop belongs to shard ``blake2b(name) mod N`` (0-based internally, shown 1-based
as ``K/N`` on the command line, so ``1/3``, ``2/3``, ``3/3`` cover every loop
exactly once). The hash is of the name only — not of the configuration file's
order, the host, or Python's per-process ``hash()`` salt — so every worker, on
any machine, computes the same split from the same configuration, and adding a
loop never moves another one.

Why a hash and not "loops 0..k to worker 1": a plant's tag list is edited
(loops added, renamed, retired); an index split would move most loops to
another worker at each edit (every worker would then resume many loops), a
hash split moves none. Balance is statistical: with ``L`` loops per shard on
average, shard sizes deviate by about ``sqrt(L)`` (1 % at 10 000 loops per shard).

Examples
--------
>>> s = parse_shard("2/3")
>>> s.index, s.count, str(s)
(1, 3, '2/3')
>>> shard_of("FIC101", 3) == shard_of("FIC101", 3)
True
>>> sorted(len(Shard(k, 3).select(["L%d" % i for i in range(30)])) for k in range(3))
[8, 9, 13]
"""
from __future__ import annotations

import hashlib
import re
from collections.abc import Iterable
from dataclasses import dataclass, replace

from cpa_stream.config import PipelineConfig
from cpa_stream.errors import InvalidParameterError

__all__ = ["Shard", "shard_of", "parse_shard", "select_config", "ALL", "owner_of", "assign", "moved"]

_SHARD = re.compile(r"^\s*(\d+)\s*/\s*(\d+)\s*$")


def shard_of(name: str, count: int) -> int:
    """0-based shard of ``name`` among ``count`` shards (stable across processes and hosts)."""
    if not isinstance(count, int) or count < 1:
        raise InvalidParameterError(f"count: expected an integer number of shards >= 1, got {count!r}")
    digest = hashlib.blake2b(name.encode("utf-8"), digest_size=8, person=b"cpa-shard").digest()
    return int.from_bytes(digest, "little") % count


@dataclass(frozen=True)
class Shard:
    """Shard ``index`` (0-based) of ``count``; ``str()`` gives the 1-based ``K/N`` form.

    Attributes
    ----------
    index : int
        ``0 <= index < count``.
    count : int
        Number of shards, ``>= 1``.
    """

    index: int = 0
    count: int = 1

    def __post_init__(self) -> None:
        if not isinstance(self.count, int) or self.count < 1:
            raise InvalidParameterError(f"shard count: expected an integer >= 1, got {self.count!r}")
        if not isinstance(self.index, int) or not 0 <= self.index < self.count:
            raise InvalidParameterError(f"shard index: expected 0 <= index < {self.count}, got {self.index!r}")

    def owns(self, name: str) -> bool:
        """True when loop ``name`` belongs to this shard."""
        return self.count == 1 or shard_of(name, self.count) == self.index

    def select(self, names: Iterable[str]) -> list[str]:
        """The names this shard owns, in their given order."""
        return [n for n in names if self.owns(n)]

    def __str__(self) -> str:
        return f"{self.index + 1}/{self.count}"


ALL = Shard(0, 1)


def parse_shard(text: str) -> Shard:
    """``"K/N"`` (1-based, ``1 <= K <= N``) → :class:`Shard`.

    Examples
    --------
    >>> parse_shard("1/1") == ALL
    True
    """
    m = _SHARD.match(str(text))
    if m is None:
        raise InvalidParameterError(f"--shard: expected K/N with integers 1 <= K <= N (e.g. 2/3), got {text!r}")
    k, n = int(m.group(1)), int(m.group(2))
    if not 1 <= k <= n:
        raise InvalidParameterError(f"--shard: expected 1 <= K <= N, got K={k}, N={n}")
    return Shard(k - 1, n)


def _weight(member: str, name: str) -> int:
    digest = hashlib.blake2b(f"{member}\x00{name}".encode("utf-8"), digest_size=8, person=b"cpa-hrw").digest()
    return int.from_bytes(digest, "little")


def owner_of(name: str, members: Iterable[str]) -> str | None:
    """The member that owns loop ``name`` among the live ``members``: rendezvous (highest-random-weight) hashing.

    Each member scores ``blake2b(member, name)``; the highest score owns the loop
    (ties, which need a 64-bit collision, go to the larger member id). A member
    that joins takes exactly the loops it now scores highest on, from whoever had
    them; a member that leaves gives away only its own loops, each to its
    runner-up. Nothing else moves, so a change of N members moves about L/N loops
    (Thaler & Ravishankar, "Using name-based mappings to increase hit rates",
    IEEE/ACM Trans. Networking 6(1), 1998). None when ``members`` is empty.

    Examples
    --------
    >>> owner_of("FIC101", ["w1", "w2", "w3"]) == owner_of("FIC101", ["w3", "w1", "w2"])
    True
    >>> owner_of("FIC101", [])
    """
    best, best_w = None, -1
    for m in members:
        w = _weight(m, name)
        if w > best_w or (w == best_w and best is not None and m > best):
            best, best_w = m, w
    return best


def assign(names: Iterable[str], members: Iterable[str]) -> dict[str, list[str]]:
    """``{member: [loops it owns]}`` (every member present, loops in their given order).

    Examples
    --------
    >>> a = assign([f"L{i}" for i in range(300)], ["w1", "w2", "w3"])
    >>> sum(map(len, a.values())), sorted(a)
    (300, ['w1', 'w2', 'w3'])
    """
    members = sorted(set(members))
    out: dict[str, list[str]] = {m: [] for m in members}
    for n in names:
        owner = owner_of(n, members)
        if owner is not None:
            out[owner].append(n)
    return out


def moved(names: Iterable[str], before: Iterable[str], after: Iterable[str]) -> list[str]:
    """The loops whose owner differs between the member sets ``before`` and ``after``.

    Examples
    --------
    >>> loops = [f"L{i}" for i in range(3000)]
    >>> n = len(moved(loops, ["w1", "w2", "w3"], ["w1", "w2", "w3", "w4"]))
    >>> 600 < n < 900          # about L/4 move to the newcomer, nothing else
    True
    """
    before, after = sorted(set(before)), sorted(set(after))
    return [n for n in names if owner_of(n, before) != owner_of(n, after)]


def select_config(config: PipelineConfig, shard: Shard) -> PipelineConfig:
    """The configuration restricted to the loops and groups ``shard`` owns (may be empty)."""
    return replace(config, loops=[u for u in config.loops if shard.owns(u.name)],
                   groups=[g for g in config.groups if shard.owns(g.name)])
