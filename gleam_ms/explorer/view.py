"""What a policy may read: the typed :class:`ExplorerView`, and the explicit handle to ground truth.

A policy never gets the env. It gets an :class:`ExplorerView`: the pose the agents believe, their own maps and map
frame, the outcome of their last move (what a real agent knows of it), the latest keyframe's rays and the
planner's queries. Ground truth (the scenes' layout and collision map, the 3D target voxels and which are seen,
renders from arbitrary places) sits behind :meth:`ExplorerView.privileged_inputs`, which answers only views made
for a policy that declares ``privileged = True`` (the oracle) and raises :class:`PrivilegedAccessError` for every
other. Tables mark rows privileged from the same declaration (:func:`gleam_ms.policies.is_privileged`).

Hosts (the task) implement :class:`ViewHost`; :func:`as_view` turns a host, a gymnasium wrapper of one, or a view
into the view a policy of a given privilege may have.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass
from typing import TYPE_CHECKING, Callable, Optional, Sequence, Union

import gymnasium as gym
import torch

from gleam_ms.core.config import ExploreConfig
from gleam_ms.explorer.core import Explorer, KeyframeRays
from gleam_ms.explorer.frame import EnvMapFrame
from gleam_ms.explorer.planner import Planner

if TYPE_CHECKING:
    from gleam_ms.ops.metrics import SurfaceCoverage3D
    from gleam_ms.scene_builders.scene_tensors import EnvGroundTruth

__all__ = ["ExplorerView", "PrivilegedInputs", "PrivilegedAccessError", "ViewHost", "as_view"]


class PrivilegedAccessError(PermissionError):
    """A policy that does not declare ``privileged = True`` asked for ground truth."""


@dataclass(frozen=True)
class PrivilegedInputs:
    """Ground truth, for the privileged set only (the oracle, and the training rewards of learned baselines)."""

    ground_truth: "EnvGroundTruth"
    """The scenes' stacked ground truth in the maps' frame: ``layout``, ``collision`` (the real geometry the task
    checks flights against), ``fence``, the start cells."""
    scene_ground_truths: Sequence
    """Each env's own :class:`~gleam_ms.core.scene.SceneGroundTruth` (unpadded, in env order)."""
    scene_names: Sequence[str]
    """Each env's scene name (keys of per-scene caches)."""
    surface: "SurfaceCoverage3D"
    """The scored 3D grid: the observable target voxels (``surface``) and which the episode has hit (``hit``)."""
    target_voxels_seen_from: Callable[[torch.Tensor, torch.Tensor], list[torch.Tensor]]
    """``(xy (B, 2), yaw (B,)) -> per env the sorted flat target voxels the cameras there would hit`` (renders;
    the episode is left as it was)."""


class ExplorerView:
    """What a policy may read of ``B`` running explorers (module doc).

    Args:
        explorer: the explorer core it reads.
        observation_space: ``() -> `` the single-env observation space (checkpoints are checked against it).
        action_space: ``() -> `` the single-env action space.
        privileged_inputs: ``() -> PrivilegedInputs``, given only to views for privileged policies.
    """

    def __init__(self, explorer: Explorer, observation_space: Callable[[], gym.Space],
                 action_space: Callable[[], gym.Space],
                 privileged_inputs: Optional[Callable[[], PrivilegedInputs]] = None) -> None:
        self._explorer = explorer
        self._observation_space, self._action_space = observation_space, action_space
        self._privileged_inputs = privileged_inputs

    # ------------------------------------------------------------------ the setting
    @property
    def num_envs(self) -> int:
        return self._explorer.num_envs

    @property
    def device(self) -> torch.device:
        return self._explorer.device

    @property
    def control_mode(self) -> str:
        """``"goal_se2"`` or ``"goal_cell"``: what actions the policy returns."""
        return self._explorer.control_mode

    @property
    def cfg(self) -> ExploreConfig:
        """The task configuration (sensor, map, planner and action settings: no ground truth)."""
        return self._explorer.cfg

    @property
    def frame(self) -> EnvMapFrame:
        """The global maps' frame (origin, shape, cell size)."""
        return self._explorer.frame

    @property
    def single_observation_space(self) -> gym.Space:
        return self._observation_space()

    @property
    def single_action_space(self) -> gym.Space:
        return self._action_space()

    # ------------------------------------------------------------------ what the agent knows
    def map_state(self) -> torch.Tensor:
        """(B, H, W) uint8 the agents' own global map codes (UNKNOWN/FREE/OCCUPIED), as the planner sees them."""
        return self._explorer.map_state()

    @property
    def believed_xy(self) -> torch.Tensor:
        """(B, 2) where the agents believe they are (the true pose unless pose noise moves the belief)."""
        return self._explorer.believed_xy

    @property
    def believed_yaw(self) -> torch.Tensor:
        """(B,) the headings the agents believe."""
        return self._explorer.believed_yaw

    def believed_cells(self) -> torch.Tensor:
        """(B, 2) long global-map cells of :attr:`believed_xy`."""
        return self._explorer.believed_cells()

    @property
    def rejected_goal(self) -> torch.Tensor:
        """(B,) long the planner's reason for rejecting the latest goal (0: accepted)."""
        return self._explorer.state.rejected_goal

    @property
    def collision(self) -> torch.Tensor:
        """(B,) bool the latest move was stopped by an obstacle (the agent feels the bump)."""
        return self._explorer.state.collision

    @property
    def last_path(self) -> torch.Tensor:
        """(B, L, 2) long map cells of the latest planned paths (-1 padded)."""
        return self._explorer.state.last_path

    @property
    def last_path_lengths(self) -> torch.Tensor:
        """(B,) long cells of each path in :attr:`last_path`."""
        return self._explorer.state.last_path_lengths

    @property
    def keyframes(self) -> torch.Tensor:
        """(B,) long moves made this episode."""
        return self._explorer.state.keyframes

    def keyframe_rays(self) -> KeyframeRays:
        """The rays of the latest keyframe as the mapper fused them (for policies with maps of their own)."""
        if self._explorer.keyframe_rays is None:
            raise RuntimeError("no keyframe fused yet: reset the env before asking for keyframe_rays()")
        return self._explorer.keyframe_rays

    def planner(self) -> Planner:
        """The task's planner on the agents' maps from their believed cells: paths, reachable cells, goals."""
        return self._explorer.planner()

    def goal_mask(self) -> torch.Tensor:
        """(B, S * S) bool the egocentric cells a ``goal_cell`` policy may choose (safe goals the planner reaches)."""
        return self._explorer.goal_mask()

    def coarse_map(self) -> torch.Tensor:
        """(B, 4, 32, 32) float32 the agent's own map at 1.6 m cells around it (gleam_ms.explorer.coarse_map)."""
        return self._explorer.coarse_map()

    # ------------------------------------------------------------------ ground truth
    @property
    def grants_privileged(self) -> bool:
        """Whether :meth:`privileged_inputs` answers (the view was made for a privileged policy)."""
        return self._privileged_inputs is not None

    def privileged_inputs(self) -> PrivilegedInputs:
        """Ground truth, for policies that declare ``privileged = True``; raises :class:`PrivilegedAccessError`
        for any other."""
        if self._privileged_inputs is None:
            raise PrivilegedAccessError("this policy reads ground truth but does not declare privileged = True: "
                                        "only privileged policies (gleam_ms.policies.PRIVILEGED) may, and their "
                                        "rows are labelled privileged")
        return self._privileged_inputs()

    def honest(self) -> "ExplorerView":
        """The same view without the privileged handle."""
        return ExplorerView(self._explorer, self._observation_space, self._action_space)


class ViewHost(abc.ABC):
    """Something that runs explorers and can show them to policies (the task)."""

    @abc.abstractmethod
    def policy_view(self, privileged: bool = False) -> ExplorerView:
        """The view a policy gets; ``privileged`` adds the ground-truth handle."""


PolicyHost = Union[ExplorerView, ViewHost, gym.Env]
"""What a policy's ``act``/``reset`` accept: a view, the task, or a gymnasium wrapper of the task."""


def as_view(host: PolicyHost, privileged: bool) -> ExplorerView:
    """The view of ``host`` a policy of the given privilege may have (a privileged view loses its handle for an
    honest policy)."""
    if isinstance(host, ExplorerView):
        return host if privileged or not host.grants_privileged else host.honest()
    base = host.unwrapped if isinstance(host, gym.Env) else host
    if not isinstance(base, ViewHost):
        raise TypeError(f"a policy acts on an ExplorerView or a GLEAM-Explore-v0 env, not {type(host).__name__}")
    return base.policy_view(privileged)
