"""The pose belief: where the agents are, where they believe they are, and the noise between the two."""

from __future__ import annotations

from typing import Union

import torch

from gleam_ms.core.config import ExploreConfig
from gleam_ms.ops.depth import PoseNoise

__all__ = ["PoseBelief"]


class PoseBelief:
    """The true poses' believed counterparts under the configured pose-noise model (the true ones without noise).

    The true pose lives in the shared :class:`~gleam_ms.explorer.state.EpisodeState` (``agent_xy``,
    ``agent_yaw``); the belief adds the drift of :class:`~gleam_ms.ops.depth.PoseNoise` on top of it.
    """

    def __init__(self, cfg: ExploreConfig, num_envs: int, device: Union[str, torch.device]) -> None:
        self.cfg = cfg
        self.noise = PoseNoise(num_envs, std_xy_m=cfg.pose_noise_std_m, mode=cfg.pose_noise_mode, device=device,
                               model=cfg.pose_noise_model)

    @property
    def noisy(self) -> bool:
        """Whether any pose noise is on."""
        return self.cfg.pose_noise_std_m > 0

    @property
    def plans_in_belief(self) -> bool:
        """Whether the agent acts from a believed pose that differs from its true one: the "observation" noise
        model with pose noise on. Its map was fused at believed poses, so it decodes goals, plans and crops its
        egocentric map there, and the drone flies the planned displacement from its true pose."""
        return self.cfg.pose_noise_model == "observation" and self.noisy

    @property
    def drifts_on_arrival(self) -> bool:
        """Whether the "actuation" model moves the drone off its goal when it arrives."""
        return self.noisy and self.cfg.pose_noise_model == "actuation"

    def believed(self, agent_xy: torch.Tensor, agent_yaw: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(B, 2) xy and (B,) yaw the agents believe at true poses ``agent_xy`` / ``agent_yaw`` (the true ones
        unless :attr:`plans_in_belief`)."""
        if not self.plans_in_belief:
            return agent_xy, agent_yaw
        return self.noise.apply_to_pose(agent_xy, agent_yaw)

    def sensor_pose(self, cam2world: torch.Tensor, agent_xy: torch.Tensor, agent_yaw: torch.Tensor,
                    dirty: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Draw this keyframe's error (envs ``dirty``) and return the believed (cam2world, sensor xy) the mapper
        fuses the images at (the inputs themselves when the noise is off)."""
        if not self.noisy:
            return cam2world, agent_xy
        self.noise.step(dirty)
        believed_cam2world = self.noise.apply_to_cam2world(cam2world, agent_xy)
        sensor_xy, _ = self.noise.apply_to_pose(agent_xy, agent_yaw)
        return believed_cam2world, sensor_xy
