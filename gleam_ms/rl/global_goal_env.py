"""Training env of the ANS / OccAnt global policy: G x G map in, one long-term goal cell out.

:class:`GlobalGoalEnv` wraps one CPU ``GLEAM-Explore-v0`` env as :func:`gleam_ms.rl.vec_env.make_single_env`
builds it. Each step the policy picks a cell of the G x G grid (``Discrete(G * G)``); the goal is the
safely reachable map cell of that block nearest its centre, or the one nearest the block where it has none
(:func:`~gleam_ms.rl.global_map.goal_cell_in_block`); :func:`global_goal_action` turns it into the inner
env's action. The task's action reaches ``translation_range_m`` (6.4 m) and its planner
``max_path_length_m``, while a long-term goal may lie anywhere on the map, so a farther goal is approached
along the shortest safe path: the action is the farthest cell of that path within reach whose task path
stays safe. This is the analytic local planner ANS pairs its global policy with, re-planned every keyframe.
Whatever the task rejects, it rejects as for any policy.

Rewards (``reward``):

- ``"area"`` (ANS, default): ``area_reward_scale`` x the gain in known map area (m^2) plus the task's
  penalty for a collision or a rejected goal;
- ``"correct_area"`` (OccAnt): the same on the gain of anticipated area that is correct against the
  ground-truth occupancy (:func:`~gleam_ms.rl.global_map.correct_area_m2`);
- ``"task"``: the task's own reward (100 x layout-coverage gain, penalties, end bonus).

:func:`make_global_goal_vec_env` gives SB3 the same vector env as :func:`gleam_ms.rl.vec_env.make_vec_env`
(forkserver processes, ``VecMonitor`` with the episode metrics) over these wrappers.
"""

from __future__ import annotations

import functools
import os
from typing import Any, Callable, Optional, Sequence, Union

import gymnasium as gym
import numpy as np
import torch

from gleam_ms.ops.planning import shortest_path
from gleam_ms.policies.base import (first_safe_goal, frontier_targets, inflation_cells, safe_reachable_cells,
                                    world_goal_to_action)
from gleam_ms.rl.global_map import (CHANNELS, GlobalGrid, VisitedTrace, correct_area_m2, global_grid,
                                    global_map_observation, goal_cell_in_block, ground_truth_occupancy,
                                    known_area_m2)

__all__ = ["REWARDS", "MapSource", "observed_map", "AnticipatedMap", "global_goal_action", "path_waypoints",
           "GlobalGoalEnv", "make_global_goal_env", "make_global_goal_vec_env"]

REWARDS = ("area", "correct_area", "task")

MapSource = Callable[[Any], torch.Tensor]
"""``env -> (B, H, W) uint8`` map codes the global policy reads."""


def observed_map(env: Any) -> torch.Tensor:
    """ANS's map: the agent's own global map."""
    return env.map_state()


class AnticipatedMap:
    """OccAnt's map: the observed map with unknown cells near the agent filled by an anticipation model.

    Args:
        path: weights file for :func:`gleam_ms.predictors.occupancy_net.load_predictors` (the first model
            of the file is used).
        threshold: occupancy probability above which an anticipated cell is OCCUPIED.
    """

    def __init__(self, path: str, threshold: float = 0.5) -> None:
        from gleam_ms.predictors.occupancy_net import load_predictors

        self.path = str(path)
        self.threshold = float(threshold)
        self.model = load_predictors(self.path)[0]
        self.model.eval()

    def __call__(self, env: Any) -> torch.Tensor:
        from gleam_ms.predictors.occupancy_net import anticipate_global_map

        with torch.no_grad():
            return anticipate_global_map(env, self.model, threshold=self.threshold)


def path_waypoints(env: Any, goal: torch.Tensor, traversable: torch.Tensor, distance: torch.Tensor,
                   count: int = 6) -> tuple[torch.Tensor, torch.Tensor]:
    """Waypoint candidates on the shortest ``traversable`` path to ``goal`` (B, 2), farthest first.

    The first is the farthest path cell within the action's reach (``|forward|, |left| <=
    translation_range_m`` minus half a cell) and the path limit; the others are nearer cells of the same path,
    evenly spaced down to its first step. ``distance``: the geodesic distance from the agents on ``traversable``.

    Returns:
        (B, count, 2) long cells and (B, count) bool which exist (none where ``goal`` is unreachable).
    """
    cfg = env.cfg
    b, h, w = traversable.shape
    start = env.believed_cells()
    env_ix = torch.arange(b, device=goal.device)
    paths, lengths, _ = shortest_path(traversable, start, goal, connectivity=cfg.path_connectivity, distance=distance)
    if paths.shape[1] < 2:
        return start[:, None].expand(b, count, 2), torch.zeros(b, count, dtype=torch.bool, device=goal.device)
    on_path = (torch.arange(paths.shape[1], device=goal.device)[None] < lengths[:, None]) & (paths[..., 0] >= 0)
    cells = paths.clamp(min=0)
    delta = env.gt.origin_xy[:, None] + (cells.float() + 0.5) * cfg.map_cell_size_m - env.believed_xy[:, None]
    c, s = torch.cos(env.believed_yaw)[:, None], torch.sin(env.believed_yaw)[:, None]
    forward, left = c * delta[..., 0] + s * delta[..., 1], -s * delta[..., 0] + c * delta[..., 1]
    along = distance[env_ix[:, None], cells[..., 0], cells[..., 1]]
    limit = cfg.translation_range_m - 0.5 * cfg.map_cell_size_m
    within = on_path & (forward.abs() <= limit) & (left.abs() <= limit) & \
        (along <= cfg.max_path_length_m / cfg.map_cell_size_m - 1.0)
    leaves = on_path & ~within  # the path's prefix up to its first cell out of reach
    last_in = (torch.where(leaves.any(1), leaves.float().argmax(1), lengths) - 1).clamp(min=0)
    fraction = torch.linspace(1.0, 0.0, count, device=goal.device)
    index = (1 + torch.round(fraction[None] * (last_in[:, None] - 1).clamp(min=0).float())).long()
    return cells[env_ix[:, None], index], (last_in[:, None] >= 1).expand(b, count)


def global_goal_action(env: Any, action: torch.Tensor, grid: GlobalGrid, extra_clearance_m: float = 0.1) -> torch.Tensor:
    """The inner env's action for grid cell ``action`` (B,).

    Safety follows FBE's rule: goals and waypoints live on known-free cells kept the planner's clearance
    plus ``extra_clearance_m`` (FBE's 0.1 m) from known obstacles *and* unknown cells (an unknown cell next to free space is often a wall the cameras
    have not seen; the task checks collisions against the real scene), relaxed to the planner's own cells
    where that leaves the agent boxed in, or where the safe cells reach no frontier (a doorway hemmed in by unknown
    cells: then the planner's cells, :func:`~gleam_ms.policies.base.safe_reachable_cells`). The goal is the reachable cell of the chosen block nearest its
    centre, or the reachable cell nearest the block (:func:`~gleam_ms.rl.global_map.goal_cell_in_block`);
    the action is the farthest waypoint towards it whose path, as the task will plan it, stays safe.
    """
    frontiers = frontier_targets(env, inflation_cells(env, extra_clearance_m) + 1)
    safe, distance = safe_reachable_cells(env, extra_clearance_m, fall_back_to_planner=True, targets=frontiers)
    reachable = safe & torch.isfinite(distance)
    goal = goal_cell_in_block(torch.as_tensor(action, device=safe.device), reachable, grid)
    h, w = safe.shape[1:]
    inside = (goal[:, 0] >= 0) & (goal[:, 0] < h) & (goal[:, 1] >= 0) & (goal[:, 1] < w)
    clamped = torch.stack([goal[:, 0].clamp(0, h - 1), goal[:, 1].clamp(0, w - 1)], -1)
    candidates, valid = path_waypoints(env, clamped, safe, distance)
    waypoint, found, _ = first_safe_goal(env, candidates, valid & inside[:, None], safe)
    # No safe waypoint: the farthest candidate if there is one, else the goal, for the task to judge.
    fallback = torch.where((valid[:, 0] & inside)[:, None], candidates[:, 0], goal)
    waypoint = torch.where(found[:, None], waypoint, fallback)
    goal_xy = env.gt.origin_xy + (waypoint.float() + 0.5) * env.cfg.map_cell_size_m
    return world_goal_to_action(env, goal_xy)


class GlobalGoalEnv(gym.Wrapper):
    """Single CPU env with the global policy's observation ``Box(0, 1, (4, G, G))`` and ``Discrete(G * G)``.

    Args:
        env: one ``GLEAM-Explore-v0`` env with numpy, unbatched I/O (``CPUGymWrapper`` outermost).
        size: G.
        map_source: the map the policy reads (:func:`observed_map` for ANS, :class:`AnticipatedMap` for OccAnt).
        reward: one of :data:`REWARDS`.
        area_reward_scale: reward per m^2 of area gained (``"area"`` / ``"correct_area"``).
    """

    def __init__(self, env: gym.Env, size: int = 64, map_source: Optional[MapSource] = None,
                 reward: str = "area", area_reward_scale: float = 0.1) -> None:
        super().__init__(env)
        if reward not in REWARDS:
            raise ValueError(f"unknown reward {reward!r}; choose one of {REWARDS}")
        if env.unwrapped.num_envs != 1:
            raise ValueError(f"GlobalGoalEnv wraps one env (num_envs=1), got {env.unwrapped.num_envs}")
        self.size, self.reward_mode, self.area_reward_scale = int(size), reward, float(area_reward_scale)
        self.map_source: MapSource = map_source or observed_map
        self.observation_space = gym.spaces.Box(0.0, 1.0, (len(CHANNELS), self.size, self.size), np.float32)
        self.action_space = gym.spaces.Discrete(self.size * self.size)
        self.trace = VisitedTrace()
        self._occupancy: Optional[torch.Tensor] = None
        self._area = 0.0

    def reset(self, *, seed: Optional[int] = None, options: Optional[dict] = None):
        _, info = self.env.reset(seed=seed, options=options)
        base = self.env.unwrapped
        self.trace.reset(base)
        self._occupancy = ground_truth_occupancy(base) if self.reward_mode == "correct_area" else None
        state = self.map_source(base)
        self._area = self._area_of(state)
        return self._observation(base, state), info

    def step(self, action):
        base = self.env.unwrapped
        grid = global_grid(base.gt.shape, self.size)
        inner = global_goal_action(base, torch.as_tensor(np.asarray(action)).reshape(1), grid)
        _, reward, terminated, truncated, info = self.env.step(inner[0].cpu().numpy())
        self.trace.update(base)
        state = self.map_source(base)
        if self.reward_mode != "task":
            area = self._area_of(state)
            penalised = bool(np.asarray(info["collision"])) or bool(np.asarray(info["goal_penalty"]))
            reward = self.area_reward_scale * (area - self._area) + base.cfg.collision_penalty * penalised
            self._area = area
        return self._observation(base, state), float(reward), bool(terminated), bool(truncated), info

    def _area_of(self, state: torch.Tensor) -> float:
        cell = self.env.unwrapped.cfg.map_cell_size_m
        if self.reward_mode == "correct_area":
            return float(correct_area_m2(state, self._occupancy, cell)[0])
        return float(known_area_m2(state, cell)[0])

    def _observation(self, base: Any, state: torch.Tensor) -> np.ndarray:
        obs = global_map_observation(state, base.believed_cells(), self.trace.cells, self.size)
        return obs[0].cpu().numpy()


def make_global_goal_env(scenes: Union[str, Sequence[str]] = "procthor:train", env_kwargs: Optional[dict] = None,
                         size: int = 64, anticipation: Optional[str] = None, reward: Optional[str] = None,
                         random_starts: bool = True) -> GlobalGoalEnv:
    """One :class:`GlobalGoalEnv` (ANS; OccAnt when ``anticipation`` names the anticipation weights).

    ``reward`` defaults to ``"area"`` for ANS and ``"correct_area"`` for OccAnt.
    """
    from gleam_ms.rl.vec_env import make_single_env

    source = AnticipatedMap(anticipation) if anticipation else None
    reward = reward or ("correct_area" if anticipation else "area")
    return GlobalGoalEnv(make_single_env(scenes, None, env_kwargs, random_starts=random_starts), size=size,
                         map_source=source, reward=reward)


def make_global_goal_vec_env(num_envs: int = 2, scenes: Union[str, Sequence[str]] = "procthor:train", seed: int = 0,
                             env_kwargs: Optional[dict] = None, size: int = 64, anticipation: Optional[str] = None,
                             reward: Optional[str] = None, random_starts: bool = True,
                             subprocess: Optional[bool] = None):
    """SB3 vector env of :class:`GlobalGoalEnv` (CPU simulation): forkserver processes when ``num_envs > 1``
    (or ``subprocess``), under a ``VecMonitor`` adding the episode metrics to ``info["episode"]``."""
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecMonitor

    from gleam_ms.rl.vec_env import EPISODE_METRICS

    if num_envs < 1:
        raise ValueError(f"num_envs must be >= 1, got {num_envs}")
    scenes = list(scenes) if isinstance(scenes, (list, tuple)) else scenes
    fn = functools.partial(make_global_goal_env, scenes, dict(env_kwargs or {}), size, anticipation, reward,
                           random_starts)
    if subprocess if subprocess is not None else num_envs > 1:
        os.environ.setdefault("OMP_NUM_THREADS", "1")
        venv = SubprocVecEnv([fn] * num_envs, start_method="forkserver")
    else:
        venv = DummyVecEnv([fn] * num_envs)
    venv.seed(seed)
    return VecMonitor(venv, info_keywords=EPISODE_METRICS)
