"""The interface every exploration policy implements, plus goal-to-action helpers the baselines share.

A policy drives all ``B`` sub-environments of one (batched) ``GLEAM-Explore-v0`` env at once:

.. code-block:: python

    env = gym.make("GLEAM-Explore-v0", render_backend="cpu")
    policy = load_policy("fbe", env.unwrapped, seed=0)
    obs, info = env.reset(seed=0)
    policy.reset(env.unwrapped)                     # every env starts a new episode
    while True:
        action = policy.act(obs, env.unwrapped)     # (B, 3) for goal_se2, (B,) for goal_cell
        obs, reward, terminated, truncated, info = env.step(action)
        if (terminated | truncated).all():
            break

``act`` and ``reset`` take the env (or a gymnasium wrapper of it) as ManiSkill scripts hold it, but a policy's own
code never sees the env: the base class hands its :meth:`ExplorationPolicy._act` and :meth:`ExplorationPolicy._reset`
an :class:`~gleam_ms.explorer.view.ExplorerView` (the agents' own maps, the pose they believe, the map frame, the
outcome of their last move and the planner's queries). Only a policy that declares ``privileged = True`` gets a view
whose :meth:`~gleam_ms.explorer.view.ExplorerView.privileged_inputs` answers with ground truth. Actions come back as
torch tensors on ``view.device`` and are valid for ``view.control_mode``.
"""

from __future__ import annotations

from typing import Any, Optional, Sequence, Union

import numpy as np
import torch

from gleam_ms.explorer.view import ExplorerView, PolicyHost, as_view
from gleam_ms.ops.frontier import approach_cells, frontier_clusters, frontier_mask
from gleam_ms.ops.navigation import wrap_angle

__all__ = ["ExplorationPolicy", "EnvIndex", "as_env_index", "world_goal_to_action", "policy_rng",
           "approach_cells", "frontier_targets"]

EnvIndex = Union[None, torch.Tensor, np.ndarray, Sequence[int]]
"""Which sub-envs a call concerns; ``None`` means all of them."""


def as_env_index(env_idx: EnvIndex, num_envs: int, device: Union[torch.device, str]) -> torch.Tensor:
    """Normalise ``env_idx`` to a (n,) long tensor on ``device``."""
    if env_idx is None:
        return torch.arange(num_envs, device=device)
    return torch.as_tensor(np.asarray(env_idx.cpu() if isinstance(env_idx, torch.Tensor) else env_idx),
                           dtype=torch.long, device=device).reshape(-1)


def policy_rng(seed: Optional[int]) -> np.random.Generator:
    """The generator a policy draws its random choices from (CPU numpy, so draws don't depend on the device)."""
    return np.random.default_rng(seed)


class ExplorationPolicy:
    """Base class of exploration policies (baselines and trained models).

    Subclasses override :meth:`_act` and, when they keep per-episode memory, :meth:`_reset`; both get an
    :class:`~gleam_ms.explorer.view.ExplorerView`, never the env.

    Attributes:
        name: short identifier written into result files (``"random"``, ``"fbe"``, ``"ppo:model.zip"``).
    """

    name: str = "policy"
    privileged: bool = False
    """Whether the policy reads ground truth (the oracle): only then does its view answer
    :meth:`~gleam_ms.explorer.view.ExplorerView.privileged_inputs`; such rows are labelled privileged and never
    ranked."""

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        # act/reset turn the env into the policy's view; a subclass that replaced them would get the env itself.
        replaced = [name for name in ("act", "reset", "view_of") if name in vars(cls)]
        if replaced:
            raise TypeError(f"{cls.__name__} overrides {', '.join(replaced)}: override _act(obs, view) and "
                            "_reset(view, env_idx, seed) instead (a policy gets an ExplorerView, never the env)")

    def __init__(self, seed: Optional[int] = None) -> None:
        self.seed = seed
        self.rng = policy_rng(seed)

    def view_of(self, host: PolicyHost) -> ExplorerView:
        """The view of ``host`` this policy may have (with the ground-truth handle only if it is privileged)."""
        return as_view(host, self.privileged)

    def reset(self, host: PolicyHost, env_idx: EnvIndex = None, seed: Optional[int] = None) -> None:
        """Forget the memory of the envs ``env_idx`` (all when None): they have just been reset.

        Args:
            host: the env (already reset: its maps and scene sizes are current), a wrapper of it, or a view.
            env_idx: sub-envs that start a new episode.
            seed: optional new seed for the policy's random draws (the evaluator passes one per episode,
                so a resumed evaluation repeats exactly the episodes it would have run).
        """
        if seed is not None:
            self.rng = policy_rng(seed)
        self._reset(self.view_of(host), env_idx, seed)

    def act(self, obs: Any, host: PolicyHost) -> torch.Tensor:
        """Actions for all ``B`` sub-envs given the batched observation ``obs``.

        Returns:
            ``goal_se2``: (B, 3) float32 in [-1, 1]; ``goal_cell``: (B,) long ego-map cell indices.
        """
        return self._act(obs, self.view_of(host))

    def _reset(self, view: ExplorerView, env_idx: EnvIndex, seed: Optional[int]) -> None:
        """The policy's own reset (nothing to forget by default)."""

    def _act(self, obs: Any, view: ExplorerView) -> torch.Tensor:
        raise NotImplementedError

    def __repr__(self) -> str:
        return f"{type(self).__name__}(name={self.name!r}, seed={self.seed!r})"


def world_goal_to_action(view: ExplorerView, goal_xy: torch.Tensor,
                         turn_rad: Optional[torch.Tensor] = None) -> torch.Tensor:
    """Encode world-frame goals as actions of ``view.control_mode`` (the inverse of the task's decoding).

    Args:
        view: the policy's view (reads ``believed_xy``, ``believed_yaw``, ``cfg``, ``control_mode``).
        goal_xy: (B, 2) world goals, metres.
        turn_rad: (B,) heading change at the goal (``goal_se2`` only; zero when None).

    Returns:
        ``goal_se2``: (B, 3) float32 ``(forward, left) / translation_range_m`` and ``turn / rotation_range_rad``,
        clipped to [-1, 1]; ``goal_cell``: (B,) long index of the ego cell holding the goal (rounded, clipped to
        the ego map; the heading is kept by that control mode).
    """
    cfg = view.cfg
    agent_xy = view.believed_xy.to(goal_xy.device)  # actions are relative to the pose the agent believes
    yaw = view.believed_yaw.to(goal_xy.device)
    delta = goal_xy.float() - agent_xy
    c, s = torch.cos(yaw), torch.sin(yaw)
    forward = c * delta[:, 0] + s * delta[:, 1]
    left = -s * delta[:, 0] + c * delta[:, 1]
    if view.control_mode == "goal_se2":
        turn = torch.zeros_like(forward) if turn_rad is None else wrap_angle(turn_rad.to(forward))
        action = torch.stack([forward / cfg.translation_range_m, left / cfg.translation_range_m,
                              turn / cfg.rotation_range_rad], -1)
        return action.clamp(-1.0, 1.0).float()
    size, half = cfg.ego_map_size, cfg.ego_map_size // 2
    rows = torch.round(forward / cfg.ego_cell_size_m).long() + half
    cols = torch.round(left / cfg.ego_cell_size_m).long() + half
    return rows.clamp(0, size - 1) * size + cols.clamp(0, size - 1)


def frontier_targets(view: ExplorerView, radius_cells: int, min_cluster_cells: int = 3) -> torch.Tensor:
    """(B, H, W) bool approach cells of the frontier clusters (at least ``min_cluster_cells``) of the agents' maps,
    by the task's frontier rule: the ``targets`` of :meth:`~gleam_ms.explorer.planner.Planner.safe_reachable` for
    baselines that explore."""
    frontier = frontier_mask(view.map_state(), view.cfg.frontier_variant)
    clusters = frontier_clusters(frontier, connectivity=8, min_size=min_cluster_cells)
    return approach_cells(clusters.labels > 0, radius_cells)
