"""Exploration policies: the paper's heuristic baselines and wrappers for trained models.

``load_policy(name_or_path, env, seed)`` returns an :class:`ExplorationPolicy` for ``"random"``,
``"vacuum"``, ``"fbe"`` or the path of a stable-baselines3 checkpoint (``.zip``).
"""

from __future__ import annotations

import os
from typing import Any, Optional

from gleam_ms.policies.base import ExplorationPolicy, world_goal_to_action
from gleam_ms.policies.fbe import FrontierPolicy
from gleam_ms.policies.random_policy import RandomPolicy
from gleam_ms.policies.vacuum import VacuumPolicy

__all__ = ["BASELINES", "ExplorationPolicy", "FrontierPolicy", "RandomPolicy", "VacuumPolicy", "load_policy",
           "world_goal_to_action"]

BASELINES = {"random": RandomPolicy, "vacuum": VacuumPolicy, "fbe": FrontierPolicy}


def load_policy(name_or_path: str, env: Any, seed: Optional[int] = None, deterministic: bool = True,
                **kwargs: Any) -> ExplorationPolicy:
    """A policy by baseline name, or an SB3 checkpoint by path.

    Args:
        name_or_path: ``"random"``, ``"vacuum"``, ``"fbe"``, or a ``.zip`` saved by SB3's ``model.save``.
        env: the (unwrapped) GleamExploreEnv the policy will drive; checkpoints are checked against its
            observation and action spaces.
        seed: seed of the policy's random draws.
        deterministic: trained models act greedily (the reference evaluation's ``deterministic=True``).
        kwargs: baseline constructor options (e.g. ``std`` for random).
    """
    env = getattr(env, "unwrapped", env)
    key = str(name_or_path).lower()
    if key in BASELINES:
        return BASELINES[key](seed=seed, **kwargs)
    path = os.path.expanduser(str(name_or_path))
    if path.endswith(".zip") or os.path.exists(path):
        from gleam_ms.policies.sb3_policy import load_sb3_policy

        return load_sb3_policy(path, env, deterministic=deterministic, seed=seed)
    raise ValueError(f"unknown policy {name_or_path!r}: use one of {sorted(BASELINES)} or the path of an SB3 .zip")
