"""Registers ``GLEAM-Explore-v0`` with ManiSkill (and thereby with gymnasium)."""

from __future__ import annotations

ENV_ID = "GLEAM-Explore-v0"


def register_envs() -> None:
    """Import the task modules; their ``@register_env`` decorators do the registration."""
    import gleam_ms.tasks  # noqa: F401  (import registers)
