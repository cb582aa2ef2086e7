"""The one integer and choice validators of the library: messages name the parameter, the rule and the value.

Examples
--------
>>> check_int(3, "order", 1), check_choice("ls", "method", ("ls", "burg"))
(3, 'ls')
>>> check_int(0, "order", 1)
Traceback (most recent call last):
...
cpa_stream.errors.InvalidParameterError: order: expected an integer >= 1, got 0
"""
from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from cpa_stream.errors import InvalidParameterError

__all__ = ["check_int", "check_choice"]


def check_int(value, name: str, minimum: int, *, integral_float: bool = False) -> int:
    """``value`` as an int ``>= minimum``, else :class:`InvalidParameterError`.

    Booleans are refused; floats only when ``integral_float`` and they hold a whole number.
    """
    kinds = (int, np.integer, float, np.floating) if integral_float else (int, np.integer)
    if isinstance(value, bool) or not isinstance(value, kinds) or int(value) != value or value < minimum:
        raise InvalidParameterError(f"{name}: expected an integer >= {minimum}, got {value!r}")
    return int(value)


def check_choice(value, name: str, options: Iterable[str]):
    """``value`` if it is one of ``options``, else :class:`InvalidParameterError` listing them."""
    options = tuple(options)
    if value not in options:
        raise InvalidParameterError(f"{name}: expected one of {list(options)}, got {value!r}")
    return value
