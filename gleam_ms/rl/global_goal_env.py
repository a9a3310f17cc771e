"""Training env of the ANS / OccAnt global policy: G x G map in, one long-term goal cell out.

:class:`GlobalGoalEnv` wraps one CPU ``GLEAM-Explore-v0`` env as :func:`gleam_ms.rl.vec_env.make_single_env`
builds it. Each step the policy picks a cell of the G x G grid (``Discrete(G * G)``), and
:func:`gleam_ms.policies.global_goal.global_goal_action` turns it into the inner env's action, as it does for
the evaluated policy. Whatever the task rejects, it rejects as for any policy.

Rewards (``reward``):

- ``"area"`` (ANS, default): ``area_reward_scale`` x the gain in known map area (m^2) plus the task's
  penalty for a collision or a rejected goal;
- ``"correct_area"`` (OccAnt): the same on the gain of anticipated area that is correct against the
  ground-truth occupancy (:func:`~gleam_ms.policies.global_map.correct_area_m2`);
- ``"task"``: the task's own reward (100 x layout-coverage gain, penalties, end bonus).

:func:`make_global_goal_vec_env` gives SB3 the same vector env as :func:`gleam_ms.rl.vec_env.make_vec_env`
(forkserver processes, ``VecMonitor`` with the episode metrics) over these wrappers.
"""

from __future__ import annotations

import functools
import os
from typing import Optional, Sequence, Union

import gymnasium as gym
import numpy as np
import torch

from gleam_ms.explorer.view import ExplorerView, PrivilegedInputs
from gleam_ms.policies.global_goal import AnticipatedMap, MapSource, global_goal_action, observed_map
from gleam_ms.policies.global_map import (CHANNELS, VisitedTrace, correct_area_m2, global_grid, global_map_observation,
                                          known_area_m2)

__all__ = ["REWARDS", "GlobalGoalEnv", "ground_truth_occupancy", "make_global_goal_env", "make_global_goal_vec_env"]

REWARDS = ("area", "correct_area", "task")


def ground_truth_occupancy(inputs: PrivilegedInputs) -> torch.Tensor:
    """Privileged: (B, H, W) bool ground-truth occupancy at flight height in the maps' frame (the training reward
    of the learned baselines' ``correct_area`` mode).

    Each scene's :attr:`~gleam_ms.core.scene.SceneGroundTruth.occupancy` padded to the batch's frame as the task
    pads it (outside a smaller scene's footprint counts as occupied, see
    :func:`gleam_ms.scene_builders.scene_tensors.stack_ground_truth`).
    """
    h, w = inputs.ground_truth.shape
    grids = []
    for gt in inputs.scene_ground_truths:
        padded = np.ones((h, w), bool)
        padded[: gt.occupancy.shape[0], : gt.occupancy.shape[1]] = gt.occupancy
        grids.append(padded)
    return torch.as_tensor(np.stack(grids), device=inputs.ground_truth.layout.device)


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
        self._occupancy = ground_truth_occupancy(base.privileged_inputs()) if self.reward_mode == "correct_area" else None
        state = self.map_source(base)
        self._area = self._area_of(state)
        return self._observation(base, state), info

    def step(self, action):
        view = self.env.unwrapped.policy_view()
        grid = global_grid(view.frame.shape, self.size)
        inner = global_goal_action(view, torch.as_tensor(np.asarray(action)).reshape(1), grid)
        _, reward, terminated, truncated, info = self.env.step(inner[0].cpu().numpy())
        self.trace.update(view)
        state = self.map_source(view)
        if self.reward_mode != "task":
            area = self._area_of(state)
            penalised = bool(np.asarray(info["collision"])) or bool(np.asarray(info["goal_penalty"]))
            reward = self.area_reward_scale * (area - self._area) + view.cfg.collision_penalty * penalised
            self._area = area
        return self._observation(view, state), float(reward), bool(terminated), bool(truncated), info

    def _area_of(self, state: torch.Tensor) -> float:
        cell = self.env.unwrapped.cfg.map_cell_size_m
        if self.reward_mode == "correct_area":
            return float(correct_area_m2(state, self._occupancy, cell)[0])
        return float(known_area_m2(state, cell)[0])

    def _observation(self, view: ExplorerView, state: torch.Tensor) -> np.ndarray:
        obs = global_map_observation(state, view.believed_cells(), self.trace.cells, self.size)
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
