"""Loop configuration and model files: the TOML a user writes, checked once at load.

* :mod:`.loops` — loops, groups, defaults and the pipeline settings (``loops.toml``);
* :mod:`.model_file` — the process model a mismatch study starts from (``model.toml``).
"""
from __future__ import annotations

from cpa_stream.config.loops import (
    Defaults,
    LoopConfig,
    GroupConfig,
    PipelineConfig,
    load_config,
    config_from_dict,
    config_from_prefix,
    LOOP_SIGNALS,
    MODE_MANUAL,
    MODE_AUTO,
    MODE_CASCADE,
    INTERVAL_METHODS,
)

__all__ = ['Defaults', 'LoopConfig', 'GroupConfig', 'PipelineConfig', 'load_config', 'config_from_dict', 'config_from_prefix', 'LOOP_SIGNALS', 'MODE_MANUAL', 'MODE_AUTO', 'MODE_CASCADE', 'INTERVAL_METHODS']
