"""The protocol presets under their public name (``from gleam_ms.protocol import PROTOCOLS``).

The table itself is :mod:`gleam_ms.core.presets`: the task's configuration resolves ``protocol=`` with it, and
core imports nothing above it. Code inside the package imports it from there.
"""

from gleam_ms.core.presets import (DEFAULT_PROTOCOL, PRESETS, PROTOCOLS, ProtocolName, ProtocolPreset, episode_steps,
                                   get_preset, protocol_env_values, protocol_training_values)

__all__ = ["DEFAULT_PROTOCOL", "PRESETS", "PROTOCOLS", "ProtocolName", "ProtocolPreset", "episode_steps", "get_preset",
           "protocol_env_values", "protocol_training_values"]
