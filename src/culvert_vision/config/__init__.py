"""Typed, validated configuration loaded from YAML (pydantic models).

Every error names the file, the key and what is allowed: see :class:`ConfigError`.
"""

from culvert_vision.config.loader import ConfigError, load_model, packaged_config_path
from culvert_vision.config.rig import RigConfig, default_rig_path, load_rig

__all__ = [
    "ConfigError",
    "RigConfig",
    "default_rig_path",
    "load_model",
    "load_rig",
    "packaged_config_path",
]
