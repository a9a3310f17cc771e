"""ManiSkill tasks of gleam-ms (installed as ``gleam_ms.tasks``); importing registers them."""

from gleam_ms.tasks.explore import GleamExploreEnv

__all__ = ["GleamExploreEnv"]
