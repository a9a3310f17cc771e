"""Tell ``GLEAM-Explore-v0`` the step budget ``gym.make`` truncates at (the end-of-episode bonus is paid there).

gymnasium gives ``max_episode_steps`` to its ``TimeLimit`` wrapper only, never to the env. This module adds a
wrapper to the task's registration that reads the budget from that wrapper's public ``spec`` and hands it to
the env, without looking into any library's stack frames.
"""

from __future__ import annotations

import gymnasium as gym
from gymnasium.envs.registration import WrapperSpec

__all__ = ["EpisodeBudgetFromSpec", "register_budget_wrapper"]


class EpisodeBudgetFromSpec(gym.Wrapper):
    """Sets ``env.unwrapped.episode_budget`` from ``env.spec.max_episode_steps`` at construction.

    It must be the first of the registration's additional wrappers: ``gym.make`` applies them right above its
    ``TimeLimit`` (whose spec carries the budget, the registered one or the ``max_episode_steps`` argument).
    ManiSkill's ``TimeLimitWrapper``, applied next, takes over truncation (it removes gymnasium's ``TimeLimit``);
    this wrapper stays below it as a pass-through.
    """

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        spec = env.spec
        budget = None if spec is None else spec.max_episode_steps
        if budget is None:  # the task registers 50: only max_episode_steps=-1 (gymnasium's "no limit") leaves none
            raise ValueError("max_episode_steps must be an integer >= 1 (the moves of an episode; the registered "
                             "budget is 50): -1, gymnasium's 'no time limit', leaves an exploration episode without "
                             "its keyframe budget")
        if budget is not None and (not isinstance(budget, int) or isinstance(budget, bool) or budget < 1):
            raise ValueError(f"max_episode_steps must be an integer >= 1 (the moves of an episode), got {budget!r}")
        env.unwrapped.episode_budget = budget


def register_budget_wrapper(env_id: str) -> None:
    """Put :class:`EpisodeBudgetFromSpec` first among ``env_id``'s additional wrappers (once)."""
    spec = gym.registry[env_id]
    entry = f"{__name__}:EpisodeBudgetFromSpec"
    if any(w.entry_point == entry for w in spec.additional_wrappers):
        return
    spec.additional_wrappers = (WrapperSpec("GleamEpisodeBudget", entry, kwargs={}),) + tuple(spec.additional_wrappers)
