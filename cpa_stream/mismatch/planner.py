"""Partial-control hold experiments that resolve ambiguous mismatch candidates (Results 3–4; docs/methods.md#hold-experiments).

Indices are 0-based: pair ``(i, j)`` is output ``i`` and input ``j``
(thesis ``G21`` = ``(1, 0)``).

Observation model. With the inputs in ``held`` frozen (their dither zeroed)
and the dithers in ``excited`` active, ``ε = θ_{:,F} u_F + v`` with ``F`` the
free inputs, and the dither reaches ``ε`` only through ``θ`` (the IMC structure
``ε/u_d = (I + θQ)⁻¹ θ``). Generically, pair ``(i, j)``, ``j ∈ excited``, is
correlated iff row ``i`` of ``θ`` has a mismatch among the free inputs *and*
column ``j`` of ``θ`` has a mismatch. This contains Result 3 (holding every
mismatched input of row ``i`` clears row ``i``) and Result 4 (with only ``u_j``
free and ``u_dj`` excited, row ``i`` is flagged iff ``θ_ij ≠ 0``) and reproduces
"candidates = flagged rows × flagged columns" under full control.

A hypothesis is a set of mismatched pairs inside the candidates that explains
every observation so far; the planner chooses the fewest experiments whose
predicted outcomes differ for every remaining hypothesis (exhaustive search,
ties broken by fewer held inputs, then lexicographically: deterministic).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from itertools import chain, combinations

from cpa_stream.errors import InvalidParameterError

__all__ = ["HoldExperiment", "CandidateState", "initial_state", "predict", "plan_experiments", "apply_result"]

Pair = tuple[int, int]
MAX_CANDIDATES = 16


@dataclass(frozen=True, order=True)
class HoldExperiment:
    """Hold the inputs ``held`` constant and excite only the dithers ``excited`` (0-based inputs)."""

    held: frozenset = field(default_factory=frozenset)
    excited: frozenset = field(default_factory=frozenset)

    def describe(self) -> str:
        hold = ", ".join(f"u{j + 1}" for j in sorted(self.held)) or "nothing"
        exc = ", ".join(f"ud{j + 1}" for j in sorted(self.excited))
        return f"hold {hold}; excite {exc}"


@dataclass(frozen=True)
class CandidateState:
    """What is known: the candidates and the hypotheses still consistent with the observations.

    Attributes
    ----------
    n_out, n_in : int
    candidates : frozenset of (int, int)
    hypotheses : frozenset of frozenset
        Each a possible set of mismatched pairs.
    """

    n_out: int
    n_in: int
    candidates: frozenset
    hypotheses: frozenset

    @property
    def mismatched(self) -> frozenset:
        """Pairs mismatched under every remaining hypothesis."""
        return frozenset.intersection(*self.hypotheses) if self.hypotheses else frozenset()

    @property
    def clean(self) -> frozenset:
        """Candidates mismatched under no remaining hypothesis."""
        return self.candidates - frozenset().union(*self.hypotheses)

    @property
    def ambiguous(self) -> frozenset:
        return self.candidates - self.mismatched - self.clean

    @property
    def resolved(self) -> bool:
        return len(self.hypotheses) == 1


def predict(mismatched: frozenset, experiment: HoldExperiment, n_out: int) -> frozenset:
    """Flagged pairs expected in ``experiment`` if exactly ``mismatched`` are mismatched."""
    rows = {i for i, j in mismatched if j not in experiment.held}
    cols = {j for i, j in mismatched if j in experiment.excited}
    return frozenset((i, j) for i in rows for j in cols if i < n_out)


def _subsets(items):
    items = sorted(items)
    return chain.from_iterable(combinations(items, k) for k in range(len(items) + 1))


def initial_state(candidates, n_out: int, n_in: int) -> CandidateState:
    """Hypotheses consistent with a full-control experiment that flagged rows × columns = ``candidates``.

    Examples
    --------
    >>> st = initial_state({(1, 0), (1, 1), (2, 0), (2, 1)}, 3, 3)
    >>> len(st.hypotheses), sorted(st.ambiguous)
    (7, [(1, 0), (1, 1), (2, 0), (2, 1)])
    """
    cand = frozenset((int(i), int(j)) for i, j in candidates)
    if not cand:
        raise InvalidParameterError("candidates: expected at least one (output, input) pair, got none")
    if any(not (0 <= i < n_out and 0 <= j < n_in) for i, j in cand):
        raise InvalidParameterError(f"candidates: pairs must be 0-based within ({n_out}, {n_in}), got {sorted(cand)}")
    if len(cand) > MAX_CANDIDATES:
        raise InvalidParameterError(f"candidates: at most {MAX_CANDIDATES} pairs can be planned for, got {len(cand)}")
    rows = {i for i, _ in cand}
    cols = {j for _, j in cand}
    if cand != frozenset((i, j) for i in rows for j in cols):
        raise InvalidParameterError(f"candidates: expected flagged rows x flagged columns, got {sorted(cand)}")
    full = HoldExperiment(frozenset(), frozenset(range(n_in)))
    hyps = frozenset(frozenset(s) for s in _subsets(cand) if predict(frozenset(s), full, n_out) == cand)
    return CandidateState(n_out, n_in, cand, hyps)


def _experiments(n_in: int):
    """Every experiment: held ⊂ inputs (not all), excited a non-empty subset of the free inputs."""
    inputs = range(n_in)
    for held in _subsets(inputs):
        free = [j for j in inputs if j not in held]
        for exc in _subsets(free):
            if exc:
                yield HoldExperiment(frozenset(held), frozenset(exc))


def _key(plan) -> tuple:
    return (sum(len(e.held) for e in plan), [(sorted(e.held), sorted(e.excited)) for e in plan])


def plan_experiments(state: CandidateState, *, max_experiments: int = 4) -> tuple[HoldExperiment, ...]:
    """The fewest hold experiments whose outcomes identify the mismatched set among ``state.hypotheses``.

    Examples
    --------
    >>> st = initial_state({(1, 0), (1, 1), (2, 0), (2, 1)}, 3, 3)
    >>> [e.describe() for e in plan_experiments(st)]
    ['hold u1; excite ud2', 'hold u2; excite ud1']
    """
    if state.resolved:
        return ()
    exps = list(_experiments(state.n_in))
    for size in range(1, max_experiments + 1):
        best = None
        for plan in combinations(exps, size):
            outcomes = {tuple(predict(h, e, state.n_out) for e in plan) for h in state.hypotheses}
            if len(outcomes) == len(state.hypotheses) and (best is None or _key(plan) < _key(best)):
                best = plan
        if best is not None:
            return best
    raise InvalidParameterError(
        f"max_experiments: {max_experiments} hold experiments cannot separate {len(state.hypotheses)} hypotheses"
    )


def apply_result(state: CandidateState, experiment: HoldExperiment, observed_flags) -> CandidateState:
    """Keep the hypotheses that predict exactly the observed flagged pairs of ``experiment``.

    ``observed_flags`` are 0-based pairs; pairs outside the candidate rows or
    outside the excited inputs are ignored (they carry no information here).
    """
    obs = frozenset((int(i), int(j)) for i, j in observed_flags)
    rows = {i for i, _ in state.candidates}
    obs = frozenset((i, j) for i, j in obs if i in rows and j in experiment.excited)
    keep = frozenset(h for h in state.hypotheses if predict(h, experiment, state.n_out) == obs)
    if not keep:
        raise InvalidParameterError(
            f"observed_flags: {sorted(obs)} in '{experiment.describe()}' fits none of the "
            f"{len(state.hypotheses)} remaining hypotheses; a weak correlation may have been missed"
        )
    return CandidateState(state.n_out, state.n_in, state.candidates, keep)
