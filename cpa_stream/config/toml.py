"""The one TOML loader of loop configurations and model files: tomllib, and every way it fails as a ConfigError.

Examples
--------
>>> parse_toml('a = 1', "config <text>")
{'a': 1}
>>> parse_toml('a = ', "model m.toml")
Traceback (most recent call last):
...
cpa_stream.errors.ConfigError: model m.toml: not valid TOML: Invalid value (at end of document)
"""
from __future__ import annotations

import tomllib
from typing import Any

from cpa_stream.errors import ConfigError

__all__ = ["parse_toml"]


def parse_toml(text: str, where: str) -> dict[str, Any]:
    """``tomllib.loads(text)``; a malformed, too deeply nested or oversized document is a :class:`ConfigError`
    naming ``where``."""
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{where}: not valid TOML: {exc}") from None
    except RecursionError:  # tomllib recurses per nesting level of arrays / inline tables
        raise ConfigError(f"{where}: not valid TOML: arrays or inline tables nested too deeply") from None
    except ValueError as exc:  # an integer beyond sys.get_int_max_str_digits()
        raise ConfigError(f"{where}: not valid TOML: {exc}") from None
