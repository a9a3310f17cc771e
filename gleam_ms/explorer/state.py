"""The per-env buffers of the running episodes, in one place: what a reset clears and what a step updates.

:class:`EpisodeState` holds one row per env of everything the explorer tracks over an episode (pose, coverage,
counters, the last plan): the one state object the map, the belief, the planner and the coverage share
(:class:`gleam_ms.explorer.core.Explorer` allocates it for its maps' shape and resets rows of it when episodes
start). Its fields are also attributes of the task (``env.agent_xy`` is ``env.episode.agent_xy``), added by
:func:`expose_episode_fields`, since wrappers and tests read them there.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import torch

__all__ = ["EpisodeField", "EpisodeState", "ExplorerField", "expose_episode_fields"]


@dataclass
class EpisodeState:
    """One row per env of the episode buffers (B = number of envs, (H, W) = the map's shape)."""

    agent_xy: torch.Tensor
    """(B, 2) float world xy of the agent, metres."""
    agent_yaw: torch.Tensor
    """(B,) float heading, radians."""
    goal_xy: torch.Tensor
    """(B, 2) float the latest goal (the start pose after a reset)."""
    pose_history: torch.Tensor
    """(B, K, 3) world (x, y, yaw) of the last K keyframes, newest first."""
    history_filled: torch.Tensor
    """(B,) long how many rows of ``pose_history`` hold real keyframes."""
    covered: torch.Tensor
    """(B, H, W) bool layout cells observed so far."""
    coverage: torch.Tensor
    """(B,) float the task's coverage (layout, or surface with ``coverage_target="surface"``)."""
    coverage_3d: torch.Tensor
    """(B,) float surface coverage."""
    coverage_gain: torch.Tensor
    """(B,) float coverage gained by the latest keyframe (0 for the start keyframe)."""
    coverage_window: torch.Tensor
    """(B, S + 1) float coverage of the last S + 1 keyframes (S = stagnation window)."""
    keyframes: torch.Tensor
    """(B,) long moves made this episode."""
    trajectory_length: torch.Tensor
    """(B,) float metres flown."""
    collision: torch.Tensor
    """(B,) bool the latest move touched the real geometry."""
    rejected_goal: torch.Tensor
    """(B,) long the planner's reason for rejecting the latest goal (0: accepted)."""
    last_path: torch.Tensor
    """(B, L, 2) long map cells of the latest planned paths (-1 padded)."""
    last_path_lengths: torch.Tensor
    """(B,) long cells of each path in ``last_path``."""
    dirty: torch.Tensor
    """(B,) bool the agent has moved (or started) and its keyframe is not fused yet."""
    first_keyframe: torch.Tensor
    """(B,) bool the pending keyframe is the episode's start keyframe (it earns no gain)."""

    @classmethod
    def allocate(cls, num_envs: int, map_shape: tuple[int, int], pose_history_length: int,
                 stagnation_keyframes: int, device: Any) -> "EpisodeState":
        """Zeroed buffers for ``num_envs`` envs on maps of ``map_shape``."""
        b = num_envs

        def zeros(*shape: int, dtype: torch.dtype = torch.float32) -> torch.Tensor:
            return torch.zeros(*shape, dtype=dtype, device=device)

        return cls(
            agent_xy=zeros(b, 2), agent_yaw=zeros(b), goal_xy=zeros(b, 2),
            pose_history=zeros(b, pose_history_length, 3), history_filled=zeros(b, dtype=torch.long),
            covered=zeros(b, *map_shape, dtype=torch.bool), coverage=zeros(b), coverage_3d=zeros(b),
            coverage_gain=zeros(b), coverage_window=zeros(b, (stagnation_keyframes or 1) + 1),
            keyframes=zeros(b, dtype=torch.long), trajectory_length=zeros(b),
            collision=zeros(b, dtype=torch.bool), rejected_goal=zeros(b, dtype=torch.long),
            last_path=torch.full((b, 0, 2), -1, dtype=torch.long, device=device),
            last_path_lengths=zeros(b, dtype=torch.long),
            dirty=zeros(b, dtype=torch.bool), first_keyframe=zeros(b, dtype=torch.bool),
        )

    def reset(self, env_idx: torch.Tensor, xy: torch.Tensor, yaw: torch.Tensor) -> None:
        """Start new episodes in envs ``env_idx`` at poses ``xy`` (n, 2), ``yaw`` (n,) (already wrapped).

        Everything else of those rows returns to its allocated value, except ``coverage_3d`` (the first
        keyframe sets it) and ``last_path`` (its rows are read only up to ``last_path_lengths``, now 0). The
        start keyframe is pending.
        """
        self.agent_xy[env_idx] = xy
        self.agent_yaw[env_idx] = yaw
        self.goal_xy[env_idx] = xy
        for buf in (self.pose_history, self.covered, self.coverage, self.coverage_gain, self.coverage_window,
                    self.trajectory_length, self.history_filled, self.keyframes, self.rejected_goal,
                    self.last_path_lengths):
            buf[env_idx] = 0
        self.collision[env_idx] = False
        self.dirty[env_idx] = True
        self.first_keyframe[env_idx] = True

    @classmethod
    def field_names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in dataclasses.fields(cls))


class EpisodeField:
    """A task attribute that lives in the task's :class:`EpisodeState` (``env.<name>`` is ``env.episode.<name>``)."""

    def __set_name__(self, owner: type, name: str) -> None:
        self.name = name

    def __get__(self, host: Any, owner: type = None) -> Any:
        if host is None:
            return self
        return getattr(host.episode, self.name)

    def __set__(self, host: Any, value: Any) -> None:
        setattr(host.episode, self.name, value)


class ExplorerField:
    """A read-only task attribute that is an attribute of the task's explorer core (``env.<name>`` is
    ``env.explorer.<path>``, e.g. ``ExplorerField("belief.noise")``)."""

    def __init__(self, path: str, doc: str) -> None:
        self.path, self.__doc__ = path.split("."), doc

    def __get__(self, host: Any, owner: type = None) -> Any:
        if host is None:
            return self
        value = host.explorer
        for name in self.path:
            value = getattr(value, name)
        return value


def expose_episode_fields(cls: type) -> type:
    """Class decorator: every :class:`EpisodeState` field becomes an :class:`EpisodeField` of ``cls`` (its
    instances keep the state in ``self.episode``)."""
    for name in EpisodeState.field_names():
        field = EpisodeField()
        field.__set_name__(cls, name)
        setattr(cls, name, field)
    return cls
