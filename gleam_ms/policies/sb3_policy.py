"""Trained Stable-Baselines3 models as exploration policies.

The env's observation is nested (``{"agent": {"pose_history"}, "extra": {"ego_map"}}``, batched torch);
SB3 models are trained on the flat dict ``{"ego_map", "pose_history"}`` as numpy. The conversion is
:func:`gleam_ms.policies.flat_observation.flatten_observation`, the one the training wrapper applies, so
evaluation and training always agree.
"""

from __future__ import annotations

import os
from typing import Any, Optional

import gymnasium as gym
import numpy as np
import torch

from gleam_ms.explorer.coarse_map import coarse_map_shape
from gleam_ms.explorer.view import ExplorerView, PolicyHost, as_view
from gleam_ms.policies.base import ExplorationPolicy
from gleam_ms.policies.flat_observation import COARSE_KEY, MASK_KEY, OPTIONAL_KEYS, flatten_observation

__all__ = ["SB3Policy", "env_flat_observation_space", "load_sb3_policy"]


def env_flat_observation_space(view: ExplorerView) -> gym.spaces.Dict:
    """The single-env flat observation space ``env``'s observations convert to (its own shapes)."""
    space = view.single_observation_space
    try:
        flat = {"ego_map": space["extra"]["ego_map"], "pose_history": space["agent"]["pose_history"]}
    except KeyError as error:
        raise ValueError("the env's observation space lacks agent/pose_history or extra/ego_map; "
                         "SB3 policies need obs_mode='state_dict' (or 'depth')") from error
    if view.control_mode == "goal_cell":  # the view gives the goal mask whether or not the task observes it
        flat[MASK_KEY] = gym.spaces.Box(0, 1, flat["ego_map"].shape, np.uint8)
    flat[COARSE_KEY] = gym.spaces.Box(0, 1, coarse_map_shape(), np.float32)  # so does the coarse map
    return gym.spaces.Dict(flat)


def _to_numpy(x: Any) -> np.ndarray:
    return x.detach().cpu().numpy() if isinstance(x, torch.Tensor) else np.asarray(x)


class SB3Policy(ExplorationPolicy):
    """Wraps a loaded SB3 model; ``act`` converts the observation and calls ``model.predict``."""

    def __init__(self, model: Any, deterministic: bool = True, name: str = "sb3", seed: Optional[int] = None,
                 goal_mask: bool = False) -> None:
        super().__init__(seed)
        self.model = model
        self.deterministic = deterministic
        self.name = name
        self.observation_space = model.observation_space
        self.goal_mask = goal_mask
        """In ``goal_cell``: choose only among the goals of :func:`gleam_ms.explorer.goal_mask.reachable_goal_mask`
        (the arg-max, or a sample, of the policy's distribution renormalised over them)."""

    def check_compatible(self, view: ExplorerView) -> None:
        """Raise ValueError unless the model's observation and action spaces fit ``env``'s."""
        expected = self.observation_space
        flat = env_flat_observation_space(view)
        if isinstance(expected, gym.spaces.Dict):  # what the view offers but the model does not read is left out
            flat = gym.spaces.Dict({k: v for k, v in flat.spaces.items()
                                    if k not in OPTIONAL_KEYS or k in expected.spaces})
        if not isinstance(expected, gym.spaces.Dict) or set(expected.spaces) != set(flat.spaces):
            raise ValueError(f"checkpoint {self.name!r} was trained for observations {expected}, but this env gives "
                             f"{flat}; it was trained for another observation space")
        for key, space in flat.spaces.items():
            want = expected[key].shape
            if want != space.shape and int(np.prod(want)) != int(np.prod(space.shape)):
                raise ValueError(f"checkpoint {self.name!r} expects {key} of shape {want}, this env gives "
                                 f"{space.shape} (check ego_map_size / pose_history_length of the config it was "
                                 "trained with)")
        act_space = self.model.action_space
        env_space = view.single_action_space
        same = type(act_space) is type(env_space) and getattr(act_space, "shape", None) == getattr(env_space, "shape", None) \
            and getattr(act_space, "n", None) == getattr(env_space, "n", None)
        if not same:
            raise ValueError(f"checkpoint {self.name!r} acts in {act_space}, the env's control mode "
                             f"{view.control_mode!r} needs {env_space}")

    def _act(self, obs: Any, view: ExplorerView) -> torch.Tensor:
        flat = flatten_observation(obs)
        if MASK_KEY in self.observation_space.spaces and MASK_KEY not in flat:
            # The head masks its logits itself: the view gives the mask the task would observe.
            flat[MASK_KEY] = view.goal_mask().reshape(flat["ego_map"].shape).to(torch.uint8)
        if COARSE_KEY in self.observation_space.spaces and COARSE_KEY not in flat:
            flat[COARSE_KEY] = view.coarse_map()
        batch = {}
        for key, space in self.observation_space.spaces.items():
            value = _to_numpy(flat[key])
            batch[key] = value.reshape((value.shape[0],) + tuple(space.shape)).astype(space.dtype, copy=False)
        if self.goal_mask and view.control_mode == "goal_cell":
            action = self._masked_goal_cells(batch, view)
        else:
            action, _ = self.model.predict(batch, deterministic=self.deterministic)
        action = torch.as_tensor(np.asarray(action), device=view.device)
        if view.control_mode == "goal_se2":
            return action.float().reshape(view.num_envs, -1)
        return action.long().reshape(view.num_envs)


    def _masked_goal_cells(self, batch: dict, view: ExplorerView) -> np.ndarray:
        policy = self.model.policy
        policy.set_training_mode(False)
        obs, _ = policy.obs_to_tensor(batch)
        with torch.no_grad():
            logits = policy.get_distribution(obs).distribution.logits
        mask = view.goal_mask().to(logits.device)
        logits = logits.masked_fill(~mask, float("-inf"))
        if self.deterministic:
            return logits.argmax(-1).cpu().numpy()
        return torch.distributions.Categorical(logits=logits).sample().cpu().numpy()


def load_sb3_policy(path: str, env: PolicyHost, deterministic: bool = True, seed: Optional[int] = None,
                    device: Optional[str] = None, goal_mask: bool = False,
                    trust_checkpoint: bool = False) -> SB3Policy:
    """Load an SB3 PPO checkpoint (``.zip``) and check that it fits ``env`` (the task, a wrapper or a view).

    With a policy card beside it (:mod:`gleam_ms.policies.policy_card`; the shipped checkpoints have one) nothing in
    the file is unpickled. Without one, SB3's ``PPO.load`` reads it, which can run code stored in the file: unless
    ``trust_checkpoint``, a warning on stderr says so.
    """
    if not os.path.isfile(path):
        raise FileNotFoundError(f"no checkpoint at {path!r} (expected an SB3 .zip saved by model.save)")
    from gleam_ms.policies.policy_card import load_ppo

    view = as_view(env, privileged=False)
    if device is None:
        device = str(view.device) if str(view.device).startswith("cuda") else "cpu"
    model = load_ppo(path, "a stable-baselines3 PPO model", device=device, trust_checkpoint=trust_checkpoint)
    if goal_mask and not isinstance(model.action_space, gym.spaces.Discrete):
        raise ValueError(f"goal masking needs a goal_cell checkpoint; {path!r} acts in {model.action_space}")
    policy = SB3Policy(model, deterministic=deterministic, name=f"ppo:{os.path.basename(path)}", seed=seed,
                       goal_mask=goal_mask)
    policy.check_compatible(view)
    return policy
