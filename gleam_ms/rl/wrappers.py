"""Batched-torch wrappers that make ``GLEAM-Explore-v0`` usable by SB3.

- :class:`FlattenGleamObservation` turns the env's nested ``state_dict`` observation into the flat Dict
  SB3 needs, with ``ego_map`` declared as ``Box(0, 3, uint8)`` (not 0..255, so SB3 never treats it as an
  image and never divides it by 255).
- :class:`EpisodeCoverageAUC` adds ``info["auc"]``: the running area under the coverage curve.
- :class:`FixedStartWrapper` replaces the random initial poses by one fixed pose per scene (ablation).
- the flattening itself, :func:`~gleam_ms.policies.flat_observation.flatten_observation`, is shared with
  the evaluation of saved models (``gleam_ms.policies.sb3_policy``).

The three wrappers work on the batched env returned by ``gym.make`` (leading dim = num_envs) and must sit
*below* ``CPUGymWrapper`` / ``ManiSkillVectorEnv``.
"""

from __future__ import annotations

from typing import Optional

import gymnasium as gym
import torch

from gleam_ms.policies.flat_observation import COARSE_KEY, MASK_KEY, flat_observation_space, flatten_observation

__all__ = ["FlattenGleamObservation", "EpisodeCoverageAUC", "FixedStartWrapper", "fixed_start_pose"]


class FlattenGleamObservation(gym.ObservationWrapper):
    """Flat Dict observation ``{"ego_map": (B, H, W) uint8, "pose_history": (B, K, 3) float32}`` (and ``goal_mask``
    (B, H, W) uint8 and ``coarse_map`` (B, 4, 32, 32) float32 when the task observes them).

    Fixes the env's (single and batched) observation spaces through ``base_env.update_obs_space`` and
    then declares ``ego_map`` as ``Box(0, 3, uint8)`` (ManiSkill would infer 0..255 from the dtype).
    Depth images (``obs_mode="depth"``) are dropped.
    """

    def __init__(self, env: gym.Env):
        super().__init__(env)
        base = self.base_env
        base.update_obs_space(self.observation(base._init_raw_obs))
        single = base.single_observation_space
        ego_shape, pose_shape = single["ego_map"].shape, single["pose_history"].shape
        if ego_shape[0] != ego_shape[1]:
            raise ValueError(f"expected a square ego map, got {ego_shape}")
        base.single_observation_space = flat_observation_space(ego_shape[0], pose_shape[0],
                                                               goal_mask=MASK_KEY in single.spaces,
                                                               coarse_map=COARSE_KEY in single.spaces)
        base.observation_space = gym.vector.utils.batch_space(base.single_observation_space, base.num_envs)
        self.observation_space = base.observation_space

    @property
    def base_env(self):
        return self.env.unwrapped

    @property
    def single_observation_space(self) -> gym.spaces.Dict:
        return self.base_env.single_observation_space

    def observation(self, observation):
        return flatten_observation(observation)


class EpisodeCoverageAUC(gym.Wrapper):
    """Adds ``info["auc"]`` (B,): the area under the coverage curve of the episode so far.

    AUC = mean over the ``budget`` keyframes of the coverage after each step; after the episode ends
    early (collision, success) the last coverage counts for the remaining keyframes. At the step an
    episode ends it is the episode's AUC in [0, 1]. ``budget`` defaults to the env's
    ``max_episode_steps``. Training-monitor definition; ``gleam_ms.evaluate`` owns the benchmark one.
    """

    def __init__(self, env: gym.Env, budget: Optional[int] = None):
        super().__init__(env)
        spec = getattr(env, "spec", None)
        self.budget = int(budget or (spec.max_episode_steps if spec is not None and spec.max_episode_steps else 50))
        base = env.unwrapped
        self._coverage_sum = torch.zeros(base.num_envs, device=base.device)

    def reset(self, *, seed=None, options=None):
        obs, info = self.env.reset(seed=seed, options=options)
        env_idx = (options or {}).get("env_idx")
        if env_idx is None:
            self._coverage_sum.zero_()
        else:
            self._coverage_sum[torch.as_tensor(env_idx, device=self._coverage_sum.device)] = 0
        return obs, info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        coverage = torch.as_tensor(info["coverage"], device=self._coverage_sum.device).float().reshape(-1)
        self._coverage_sum += coverage
        elapsed = torch.as_tensor(self.env.unwrapped.elapsed_steps, device=self._coverage_sum.device).float()
        remaining = (self.budget - elapsed).clamp(min=0)
        info["auc"] = ((self._coverage_sum + coverage * remaining) / self.budget).clamp(max=1.0)
        return obs, reward, terminated, truncated, info


def fixed_start_pose(base_env, env_idx=None) -> torch.Tensor:
    """(n, 3) a fixed start (x, y, yaw=0) per env: the valid start cell nearest the centroid of the
    scene's start cells (deterministic per scene)."""
    gt = base_env.gt
    idx = torch.arange(base_env.num_envs, device=gt.start_cells.device) if env_idx is None else \
        torch.as_tensor(env_idx, device=gt.start_cells.device).reshape(-1)
    poses = []
    for i in idx.tolist():
        cells = gt.start_cells[i, : int(gt.start_counts[i])].float()
        centre = cells.mean(0, keepdim=True)
        cell = cells[torch.argmin(((cells - centre) ** 2).sum(-1))]
        xy = gt.origin_xy[i] + (cell + 0.5) * base_env.cfg.map_cell_size_m
        poses.append(torch.cat([xy.float(), torch.zeros(1, device=xy.device)]))
    return torch.stack(poses)


class FixedStartWrapper(gym.Wrapper):
    """Ablation of the paper's random initial poses: every episode of a scene starts at the same pose.

    Stand-in until the task has a start-mode option: it resets as usual (so the scene-update draw
    with probability p still happens), then resets once more at :func:`fixed_start_pose` with scene
    updates paused. Costs one extra keyframe render per episode.
    """

    def reset(self, *, seed=None, options=None):
        options = dict(options or {})
        if "start_pose" in options:
            return self.env.reset(seed=seed, options=options)
        self.env.reset(seed=seed, options=options)
        base = self.env.unwrapped
        second = {k: v for k, v in options.items() if k not in ("reconfigure", "build_config_idxs")}
        second["start_pose"] = fixed_start_pose(base, options.get("env_idx")).cpu().numpy()
        update_prob = base.cfg.scene_update_prob
        base.cfg.scene_update_prob = 0.0
        try:
            return self.env.reset(options=second)
        finally:
            base.cfg.scene_update_prob = update_prob
