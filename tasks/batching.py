"""Batching rules of GLEAM-Explore-v0 that must hold for any number of envs: actions in, rig poses out.

Pure tensor functions, so that the B > 1 behaviour of the ``physx_cuda`` path is testable on a CPU-only
machine (ManiSkill's CPU backend runs one env).
"""

from __future__ import annotations

from typing import Optional

import gymnasium as gym
import numpy as np
import torch

from gleam_ms.registration import ENV_ID


CONTROL_MODES = ("goal_se2", "goal_cell")


def check_task_arguments(control_mode: Optional[str], obs_mode: Optional[str], robot_uids: Optional[str]) -> str:
    """The task's control mode (the paper's ``goal_se2`` by default), after one clear error for any argument the
    task does not take."""
    from gleam_ms.tasks.obs_modes import OBS_MODES

    control_mode = control_mode or CONTROL_MODES[0]
    if control_mode not in CONTROL_MODES:
        raise ValueError(f"unknown control_mode {control_mode!r}; choose one of {CONTROL_MODES}")
    if obs_mode is not None and obs_mode not in OBS_MODES:
        raise ValueError(f"unknown obs_mode {obs_mode!r} for {ENV_ID}; choose one of {OBS_MODES}")
    if robot_uids not in (None, "none"):
        raise ValueError(f"{ENV_ID} has its own camera agent; robot_uids must be 'none', got {robot_uids!r}")
    return control_mode


def action_space(control_mode: str, ego_map_size: int) -> gym.Space:
    """One env's action space: ``goal_se2`` Box(-1, 1, (3,)), ``goal_cell`` one cell of the egocentric map."""
    if control_mode == "goal_se2":
        return gym.spaces.Box(-1.0, 1.0, (3,), np.float32)
    return gym.spaces.Discrete(ego_map_size ** 2)


def check_budget(elapsed_steps: torch.Tensor, episode_budget: Optional[int]) -> None:
    """Refuse a move past the episode budget: it would count keyframes the protocol does not have."""
    if episode_budget is None:
        return
    spent = torch.nonzero(elapsed_steps >= episode_budget)[:, 0].tolist()
    if spent:
        raise RuntimeError(f"envs {spent} have used their budget of {episode_budget} moves (the episode was "
                           "truncated): reset them before stepping again")


def batch_action(action, control_mode: str, num_envs: int, num_cells: int,
                 device: torch.device | str = "cpu") -> torch.Tensor:
    """Check one step's action and give it one row per env.

    Args:
        action: ``goal_se2``: shape (3,) or (1, 3) (the same goal for every env) or (B, 3).
            ``goal_cell``: one integer (shape () or (1,), the same cell for every env) or B integers
            (shape (B,) or (B, 1)); floats are rounded.
        control_mode: ``"goal_se2"`` or ``"goal_cell"``.
        num_envs: B.
        num_cells: size of the ``goal_cell`` space (ego-map cells).
        device: where the result lives.

    Returns:
        ``goal_se2``: (B, 3) float32 clipped to [-1, 1]; ``goal_cell``: (B,) long clipped to the cells.

    Raises:
        ValueError: no action, a shape that fits neither form, NaN or inf.
    """
    if action is None:
        raise ValueError(f"{ENV_ID} needs an action every step")
    action = torch.as_tensor(action if isinstance(action, torch.Tensor) else np.asarray(action), device=device)
    shape = tuple(action.shape)
    if control_mode == "goal_se2":
        if shape not in ((3,), (1, 3), (num_envs, 3)):
            raise ValueError(f"goal_se2 actions must have shape (3,) for all {num_envs} env(s) or ({num_envs}, 3), "
                             f"got {shape}")
        action = action.float().reshape(-1, 3).expand(num_envs, 3)
        if not torch.isfinite(action).all():
            raise ValueError("action contains NaN or inf; goal_se2 actions must be finite numbers in [-1, 1]")
        return action.clamp(-1.0, 1.0)  # documented: out-of-range actions are clipped
    if control_mode != "goal_cell":
        raise ValueError(f"unknown control_mode {control_mode!r}; choose 'goal_se2' or 'goal_cell'")
    if shape not in ((), (1,), (num_envs,), (num_envs, 1)):
        raise ValueError(f"goal_cell actions must be one integer for all {num_envs} env(s) or {num_envs} integers "
                         f"(shape ({num_envs},)), got shape {shape}")
    if action.is_floating_point():
        if not torch.isfinite(action).all():
            raise ValueError("action contains NaN or inf; goal_cell actions are integer cell indices")
        action = action.round()
    return action.long().reshape(-1).expand(num_envs).clamp(0, num_cells - 1)


def rig_pose_rows(xy: torch.Tensor, yaw: torch.Tensor, height_m: float,
                  env_idx: Optional[torch.Tensor] = None) -> tuple[torch.Tensor, torch.Tensor]:
    """Rig poses laid out the way ManiSkill writes them: one row per reset env, in ascending env order.

    ManiSkill's GPU pose setter assigns the rows to ``body_index[reset_mask]``, i.e. to the reset envs in
    ascending order whatever order ``env_idx`` came in (and once per env), so the rows must follow
    the sorted, de-duplicated indices.

    Args:
        xy: (B, 2) agent positions of all envs.
        yaw: (B,) headings.
        height_m: flight height.
        env_idx: the envs to pose (any order, repeats allowed); None for all.

    Returns:
        ``(p, q)``: (N, 3) positions and (N, 4) wxyz quaternions of the envs ``torch.unique(env_idx)``.
    """
    if env_idx is not None:
        env_idx = torch.unique(torch.as_tensor(env_idx, device=xy.device).long())  # sorted
        xy, yaw = xy[env_idx], yaw[env_idx]
    half = yaw / 2
    zeros = torch.zeros_like(half)
    p = torch.cat([xy, torch.full_like(yaw, height_m)[:, None]], -1)
    return p, torch.stack([torch.cos(half), zeros, zeros, torch.sin(half)], -1)
