"""gleam-ms: GLEAM active-mapping exploration on SAPIEN / ManiSkill3.

``import gleam_ms`` registers ``GLEAM-Explore-v0`` so that ``gym.make("GLEAM-Explore-v0")`` works.
The mapping, frontier, planning and metrics modules are plain torch and import no simulator code
themselves.
"""

from gleam_ms.constants import FREE, FRONTIER, OCCUPIED, UNKNOWN
from gleam_ms.registration import ENV_ID, register_envs

__version__ = "0.1.0"
__all__ = ["ENV_ID", "FREE", "FRONTIER", "OCCUPIED", "UNKNOWN", "register_envs", "__version__"]

register_envs()
