"""MIMO discrete LTI systems as matrices of SISO transfer functions, and disturbances.

``G[i][j]`` maps input ``j`` to output ``i`` (docs/methods.md#conventions-and-signals); ``None`` is a zero element.
Signals are arrays whose last two axes are ``(channel, time)``: ``(n, N)`` or
``(reps, n, N)``.

Examples
--------
>>> from cpa_stream.sim.transfer import fopdt
>>> g = TFMatrix.from_continuous([[fopdt(2.0, 10.0, 3.0), None]], ts_s=1.0)
>>> g.shape, g.delay_samples()
((1, 2), array([[ 4, -1]]))
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy import linalg

from cpa_stream.errors import InvalidParameterError
from cpa_stream.sim.transfer import ContinuousTF, DiscreteTF, discretise

__all__ = ["TFMatrix", "DisturbanceModel", "StateSpace"]


@dataclass(frozen=True)
class StateSpace:
    """``x⁺ = A x + B u``, ``y = C x + D u`` (one realisation of a :class:`TFMatrix`)."""

    a: np.ndarray
    b: np.ndarray
    c: np.ndarray
    d: np.ndarray

    @property
    def n_states(self) -> int:
        return self.a.shape[0]


def _names(names, n: int, stem: str, what: str) -> tuple[str, ...]:
    if names is None:
        return tuple(f"{stem}{k + 1}" for k in range(n))
    names = tuple(str(x) for x in names)
    if len(names) != n or len(set(names)) != n:
        raise InvalidParameterError(f"{what}: expected {n} distinct names, got {names!r}")
    return names


@dataclass(frozen=True)
class TFMatrix:
    """A ``(n_out, n_in)`` matrix of :class:`DiscreteTF` (``None`` = 0) at one sample time.

    Attributes
    ----------
    elements : tuple of tuple of DiscreteTF or None
    ts_s : float
    output_names, input_names : tuple of str
        Default ``y1..`` / ``u1..``.
    """

    elements: tuple[tuple[DiscreteTF | None, ...], ...]
    ts_s: float
    output_names: tuple[str, ...] = field(default=None)
    input_names: tuple[str, ...] = field(default=None)

    def __post_init__(self):
        rows = tuple(tuple(row) for row in self.elements)
        if not rows or not rows[0] or any(len(r) != len(rows[0]) for r in rows):
            raise InvalidParameterError(f"elements: expected a non-empty rectangular matrix, got row lengths {[len(r) for r in rows]}")
        for i, row in enumerate(rows):
            for j, g in enumerate(row):
                if g is not None and not isinstance(g, DiscreteTF):
                    raise InvalidParameterError(f"elements[{i}][{j}]: expected DiscreteTF or None, got {type(g).__name__}")
                if g is not None and g.is_zero:
                    rows = tuple(tuple(None if (a, b) == (i, j) else h for b, h in enumerate(r)) for a, r in enumerate(rows))
        object.__setattr__(self, "elements", rows)
        object.__setattr__(self, "output_names", _names(self.output_names, len(rows), "y", "output_names"))
        object.__setattr__(self, "input_names", _names(self.input_names, len(rows[0]), "u", "input_names"))

    @classmethod
    def from_continuous(cls, elements, ts_s: float, output_names=None, input_names=None) -> TFMatrix:
        """ZOH-discretise a matrix of :class:`ContinuousTF` (``None`` = 0) with exact dead time."""
        rows = tuple(
            tuple(None if g is None else (g if isinstance(g, DiscreteTF) else discretise(g, ts_s)) for g in row)
            for row in elements
        )
        return cls(rows, float(ts_s), output_names, input_names)

    @classmethod
    def siso(cls, g: DiscreteTF, ts_s: float, output_name="y", input_name="u") -> TFMatrix:
        return cls(((g,),), float(ts_s), (output_name,), (input_name,))

    @property
    def shape(self) -> tuple[int, int]:
        return len(self.elements), len(self.elements[0])

    def __getitem__(self, ij: tuple[int, int]) -> DiscreteTF | None:
        i, j = ij
        return self.elements[i][j]

    def replace(self, i: int, j: int, g: DiscreteTF | None) -> TFMatrix:
        """A copy with element ``(i, j)`` replaced."""
        rows = [list(r) for r in self.elements]
        rows[i][j] = g
        return TFMatrix(tuple(tuple(r) for r in rows), self.ts_s, self.output_names, self.input_names)

    def delay_samples(self) -> np.ndarray:
        """``b_ij`` per element (−1 for zero elements)."""
        return np.array([[-1 if g is None else g.delay_samples for g in row] for row in self.elements])

    def gain(self) -> np.ndarray:
        """Steady-state gain matrix."""
        return np.array([[0.0 if g is None else g.gain for g in row] for row in self.elements])

    def is_strictly_proper(self) -> bool:
        return all(g is None or g.delay_samples >= 1 for row in self.elements for g in row)

    def apply(self, x: np.ndarray) -> np.ndarray:
        """Filter an input block ``(..., n_in, N)`` from rest into ``(..., n_out, N)``."""
        x = np.asarray(x, dtype=float)
        ny, nu = self.shape
        if x.ndim < 2 or x.shape[-2] != nu:
            raise InvalidParameterError(f"x: expected shape (..., {nu}, N), got {x.shape}")
        out = np.zeros(x.shape[:-2] + (ny, x.shape[-1]))
        for i, row in enumerate(self.elements):
            for j, g in enumerate(row):
                if g is not None:
                    out[..., i, :] += g.filter(x[..., j, :], axis=-1)
        return out

    def step_response(self, n: int) -> np.ndarray:
        """Step-response coefficients ``S[k, i, j]``, ``k = 0..n-1``."""
        out = np.zeros((n,) + self.shape)
        for i, row in enumerate(self.elements):
            for j, g in enumerate(row):
                if g is not None:
                    out[:, i, j] = g.step_response(n)
        return out

    def to_ss(self) -> StateSpace:
        """Block-diagonal realisation: one minimal controllable-form block per non-zero element."""
        ny, nu = self.shape
        blocks, bcols, crows, d = [], [], [], np.zeros((ny, nu))
        for i, row in enumerate(self.elements):
            for j, g in enumerate(row):
                if g is None:
                    continue
                a, b, c, dd = g.to_ss()
                d[i, j] = dd[0, 0]
                if a.shape[0]:
                    blocks.append(a)
                    bcols.append((j, b[:, 0]))
                    crows.append((i, c[0]))
        nx = sum(a.shape[0] for a in blocks)
        a_full = linalg.block_diag(*blocks) if blocks else np.zeros((0, 0))
        b_full, c_full = np.zeros((nx, nu)), np.zeros((ny, nx))
        k = 0
        for a, (j, bcol), (i, crow) in zip(blocks, bcols, crows):
            m = a.shape[0]
            b_full[k : k + m, j] = bcol
            c_full[i, k : k + m] = crow
            k += m
        return StateSpace(a_full, b_full, c_full, d)


@dataclass(frozen=True)
class DisturbanceModel:
    """``v = G_d a`` with white ``a ~ N(0, covariance)``.

    Attributes
    ----------
    filters : TFMatrix, shape (n_outputs, n_noise)
    covariance : ndarray, shape (n_noise, n_noise)
    """

    filters: TFMatrix
    covariance: np.ndarray

    def __post_init__(self):
        cov = np.atleast_2d(np.asarray(self.covariance, dtype=float))
        na = self.filters.shape[1]
        if cov.shape != (na, na) or not np.allclose(cov, cov.T):
            raise InvalidParameterError(f"covariance: expected a symmetric ({na}, {na}) matrix, got shape {cov.shape}")
        if np.any(np.linalg.eigvalsh(cov) < -1e-12):
            raise InvalidParameterError("covariance: must be positive semi-definite")
        object.__setattr__(self, "covariance", cov)

    @classmethod
    def diagonal(cls, filters, variance, ts_s: float, output_names=None) -> DisturbanceModel:
        """One filter per output, independent innovations with the given variances."""
        n = len(filters)
        var = np.broadcast_to(np.asarray(variance, dtype=float), (n,))
        rows = tuple(tuple(filters[i] if j == i else None for j in range(n)) for i in range(n))
        names = tuple(f"a{k + 1}" for k in range(n))
        return cls(TFMatrix.from_continuous(rows, ts_s, output_names, names), np.diag(var))

    def innovations(self, rng: np.random.Generator, lead: tuple[int, ...], n: int) -> np.ndarray:
        """Draw ``a`` of shape ``lead + (n_noise, n)``."""
        na = self.filters.shape[1]
        z = rng.standard_normal(lead + (na, n))
        w, vecs = np.linalg.eigh(self.covariance)
        root = vecs * np.sqrt(np.clip(w, 0.0, None))
        return np.einsum("ij,...jt->...it", root, z)

    def apply(self, a: np.ndarray) -> np.ndarray:
        return self.filters.apply(a)
