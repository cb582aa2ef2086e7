"""The exception hierarchy: one root, each subclass also the builtin it refines."""
from __future__ import annotations

__all__ = [
    "CpaError",
    "InvalidParameterError",
    "InsufficientDataError",
    "NonFiniteDataError",
    "ConstantDataError",
    "UnstableModelError",
    "ConfigError",
    "PayloadError",
    "DataFileError",
]


class CpaError(Exception):
    """Root of every error cpa-stream raises on purpose."""


class InvalidParameterError(CpaError, ValueError):
    """A parameter has a value outside what the method accepts."""


class InsufficientDataError(CpaError, ValueError):
    """Too few samples for what was asked (window shorter than the model needs)."""


class NonFiniteDataError(CpaError, ValueError):
    """NaN or infinite values where finite samples are required."""


class ConstantDataError(CpaError, ValueError):
    """A series with zero variance: no model can be fitted to it."""


class UnstableModelError(CpaError, ArithmeticError):
    """A fitted or supplied model has roots on or outside the unit circle."""


class ConfigError(CpaError, ValueError):
    """A loop configuration or model file is malformed (unknown key, wrong type)."""


class PayloadError(CpaError, ValueError):
    """A bus / log payload does not follow docs/formats.md#sample-payload."""


class DataFileError(CpaError, ValueError):
    """A data file (CSV, whitespace, Parquet, MCAP) cannot be read as asked."""
