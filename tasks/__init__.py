"""ManiSkill tasks of gleam-ms (installed as ``gleam_ms.tasks``)."""

try:  # DEVTEMP
    from gleam_ms.tasks.explore import GleamExploreEnv
except ModuleNotFoundError as _err:  # pragma: no cover
    if "gleam_ms" not in str(_err):
        raise
    GleamExploreEnv = None

__all__ = ["GleamExploreEnv"]
