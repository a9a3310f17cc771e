"""ManiSkill tasks of gleam-ms (installed as ``gleam_ms.tasks``); importing registers them."""

from gleam_ms.registration import ENV_ID
from gleam_ms.tasks import fork_safety
from gleam_ms.tasks.episode_budget import register_budget_wrapper
from gleam_ms.tasks.explore import GleamExploreEnv

fork_safety.install()  # before any env exists: forked vector-env workers must not hang
register_budget_wrapper(ENV_ID)

__all__ = ["GleamExploreEnv"]
