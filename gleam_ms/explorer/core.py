"""The simulator-free explorer: one object that maps, believes, plans, moves and counts coverage on torch tensors.

:class:`Explorer` composes the map (:class:`~gleam_ms.explorer.mapper.Mapper`), the pose belief
(:class:`~gleam_ms.explorer.belief.PoseBelief`), the planner (:class:`~gleam_ms.explorer.planner.Planner`) and the
coverage (:class:`~gleam_ms.explorer.coverage.Coverage`) over one shared
:class:`~gleam_ms.explorer.state.EpisodeState`. It never touches a simulator: the task
(:class:`gleam_ms.tasks.explore.GleamExploreEnv`) renders four depth images per keyframe and hands them to
:meth:`Explorer.integrate`; anything else that yields depth images, intrinsics and camera poses (a log, a real drone)
can drive it the same way (``tests/test_explorer_core.py`` does, from a file, with SAPIEN and ManiSkill blocked).

One step::

    move = explorer.move(action, collision_map)   # decode the goal, plan it on the agent's map, fly it
    ...                                            # the host puts its cameras at explorer.state.agent_xy / _yaw
    explorer.integrate(depth_m, intrinsic, cam2world)   # fuse the keyframe, count coverage
"""

from __future__ import annotations

import math
from typing import Optional, Sequence

import numpy as np
import torch

from gleam_ms.core.config import ExploreConfig
from gleam_ms.explorer.belief import PoseBelief
from gleam_ms.explorer.coverage import Coverage
from gleam_ms.explorer.frame import EnvMapFrame
from gleam_ms.explorer.coarse_map import coarse_map
from gleam_ms.explorer.goal_mask import reachable_goal_mask, revisits
from gleam_ms.explorer.mapper import Mapper
from gleam_ms.explorer.planner import Planner
from gleam_ms.explorer.state import EpisodeState
from gleam_ms.ops.depth import add_depth_noise
from gleam_ms.ops.egocentric import egocentric_map
from gleam_ms.ops.navigation import REJECT_OBSTACLE, decode_goal_cell, decode_goal_se2, first_collision, wrap_angle

__all__ = ["Explorer", "KeyframeRays"]

KeyframeRays = tuple[torch.Tensor, torch.Tensor, torch.Tensor]
"""(depth_m (B, 4, H, W) float32 metres (0 = no return), intrinsic (B, 4, 3, 3) OpenCV matrices, cam2world
(B, 4, 4, 4) OpenGL camera-to-world poses): the arguments of :func:`gleam_ms.ops.depth.depth_to_points`."""


class Explorer:
    """Maps, pose belief, planner and coverage of ``B`` envs over one :class:`EpisodeState`.

    Args:
        cfg: the task configuration.
        ground_truth: the scenes' stacked :class:`~gleam_ms.scene_builders.scene_tensors.EnvGroundTruth`: the map
            frame, the navigation fence and the 2D coverage target come from it.
        scene_ground_truths: each env's own :class:`~gleam_ms.core.scene.SceneGroundTruth` (the 3D targets).
        control_mode: ``"goal_se2"`` or ``"goal_cell"``, how actions decode to goals.
    """

    def __init__(self, cfg: ExploreConfig, ground_truth, scene_ground_truths: Sequence,
                 control_mode: str = "goal_se2") -> None:
        self.cfg, self.control_mode = cfg, control_mode
        self.frame = EnvMapFrame(ground_truth.origin_xy, ground_truth.shape, cfg.map_cell_size_m)
        self.num_envs = int(ground_truth.origin_xy.shape[0])
        self.device = ground_truth.origin_xy.device
        self.scene_ground_truths = list(scene_ground_truths)
        self.state = EpisodeState.allocate(self.num_envs, self.frame.shape, cfg.pose_history_length,
                                           cfg.stagnation_keyframes, self.device)
        self.belief = PoseBelief(cfg, self.num_envs, self.device)
        self.mapper = Mapper(cfg, self.frame, ground_truth.fence, keeps_truth_map=self.scores_true_sensor)
        self.coverage = Coverage(cfg, ground_truth.layout, self.scene_ground_truths,
                                 keeps_reconstruction=self.scores_true_sensor)
        self.keyframe_rays: Optional[KeyframeRays] = None
        """The latest keyframe's rays as the mapper fused them (the believed poses under pose noise)."""
        self._ego_cache: Optional[tuple] = None

    @property
    def scores_true_sensor(self) -> bool:
        """Whether coverage is scored from the true images at the true pose while the policy's maps are fused
        from noisy ones (the "observation" noise model with some noise on)."""
        cfg = self.cfg
        return cfg.pose_noise_model == "observation" and (cfg.pose_noise_std_m > 0 or cfg.depth_noise_std_m > 0)

    # ------------------------------------------------------------------ episodes
    def reset(self, env_idx: torch.Tensor, xy: torch.Tensor, yaw: torch.Tensor) -> None:
        """Start new episodes in envs ``env_idx`` at world ``xy`` (n, 2) / ``yaw`` (n,); their start keyframe is
        pending (:meth:`integrate`)."""
        self.state.reset(env_idx, xy, wrap_angle(yaw))
        self.mapper.reset(env_idx)
        self.coverage.reset(env_idx, [self.scene_ground_truths[i] for i in env_idx.tolist()])
        self.belief.noise.reset(env_idx)

    def sample_starts(self, env_idx: torch.Tensor, start_cells: torch.Tensor, start_counts: torch.Tensor,
                      rng) -> tuple[torch.Tensor, torch.Tensor]:
        """Start poses of envs ``env_idx``: one of each env's ``start_counts`` candidate ``start_cells`` (n, N, 2),
        a place inside the cell's central half and a heading, drawn from ``rng`` (one generator per env, numpy's
        ``rand`` interface: ManiSkill's batched episode RNG)."""
        u, jitter, yaw_u = (torch.as_tensor(d, dtype=torch.float32, device=self.device)
                            for d in (rng.rand(), rng.rand(2), rng.rand()))
        u, jitter, yaw_u = u.reshape(-1), jitter.reshape(-1, 2), yaw_u.reshape(-1)
        pick = torch.minimum((u * start_counts).long(), start_counts - 1)
        cells = start_cells[torch.arange(len(env_idx), device=u.device), pick]
        xy = self.frame.origin_xy[env_idx] + (cells.float() + 0.25 + 0.5 * jitter) * self.cfg.map_cell_size_m
        return xy, (yaw_u * 2 - 1) * math.pi

    def given_starts(self, env_idx: torch.Tensor, start, collision_map: torch.Tensor
                     ) -> tuple[torch.Tensor, torch.Tensor]:
        """Start poses (x, y, yaw) given for envs ``env_idx`` (one for all, or one each), checked: finite, on the
        map, and not inside the real geometry's ``collision_map`` (B, H, W)."""
        n = len(env_idx)
        start = torch.as_tensor(np.asarray(start, np.float32), device=self.device).reshape(-1, 3)
        if start.shape[0] == 1 and n > 1:
            start = start.expand(n, 3)
        if start.shape[0] != n or not torch.isfinite(start).all():
            raise ValueError(f"start_pose must be finite (x, y, yaw) for each of the {n} envs reset, got {start.shape}")
        cells = torch.floor((start[:, :2] - self.frame.origin_xy[env_idx]) / self.cfg.map_cell_size_m).long()
        h, w = self.frame.shape
        if not ((cells[:, 0] >= 0) & (cells[:, 0] < h) & (cells[:, 1] >= 0) & (cells[:, 1] < w)).all():
            raise ValueError(f"start_pose {start[:, :2].tolist()} lies outside the scene's map")
        hits = collision_map[env_idx, cells[:, 0], cells[:, 1]]
        if hits.any():
            raise ValueError(f"start_pose {start[hits, :2].tolist()} is inside or too close to an obstacle")
        return start[:, :2], start[:, 2]

    def place(self, xy: torch.Tensor, yaw: torch.Tensor) -> None:
        """Put every env's agent at world ``xy`` (B, 2) / ``yaw`` (B,) with a keyframe pending there (no
        planning, collision check or budget: for privileged view sweeps and scene checks)."""
        self.state.agent_xy = torch.as_tensor(xy, dtype=torch.float32, device=self.device).reshape(self.num_envs, 2)
        self.state.agent_yaw = torch.as_tensor(yaw, dtype=torch.float32, device=self.device).reshape(self.num_envs)
        self.state.dirty[:] = True

    # ------------------------------------------------------------------ pose
    @property
    def believed_xy(self) -> torch.Tensor:
        """(B, 2) where the agents believe they are: what policies plan from."""
        return self.belief.believed(self.state.agent_xy, self.state.agent_yaw)[0]

    @property
    def believed_yaw(self) -> torch.Tensor:
        """(B,) the headings the agents believe."""
        return self.belief.believed(self.state.agent_xy, self.state.agent_yaw)[1]

    def believed_cells(self) -> torch.Tensor:
        """(B, 2) long global-map cells of :attr:`believed_xy`, the cells policies plan from."""
        return self.frame.cell_of(self.believed_xy)

    def agent_cells(self) -> torch.Tensor:
        """(B, 2) long global-map cells of the true poses."""
        return self.frame.cell_of(self.state.agent_xy)

    def relative_pose_history(self) -> torch.Tensor:
        """(B, K, 3) previous keyframe poses in the current agent frame (forward m, left m, yaw rad); zeros
        where unfilled."""
        s = self.state
        delta_xy = s.pose_history[..., :2] - s.agent_xy[:, None]
        c, sin = torch.cos(s.agent_yaw)[:, None], torch.sin(s.agent_yaw)[:, None]
        forward = c * delta_xy[..., 0] + sin * delta_xy[..., 1]
        left = -sin * delta_xy[..., 0] + c * delta_xy[..., 1]
        dyaw = wrap_angle(s.pose_history[..., 2] - s.agent_yaw[:, None])
        rel = torch.stack([forward, left, dyaw], -1)
        filled = torch.arange(self.cfg.pose_history_length, device=self.device)[None] < s.history_filled[:, None]
        return torch.where(filled[..., None], rel, torch.zeros_like(rel)).float()

    # ------------------------------------------------------------------ maps
    def map_state(self) -> torch.Tensor:
        """(B, H, W) uint8 global map codes (UNKNOWN/FREE/OCCUPIED) after the latest keyframe, as every policy and
        the planner see them (fenced: seen cells outside the building's fence are OCCUPIED)."""
        return self.mapper.policy_codes

    def observed_map_state(self) -> torch.Tensor:
        """(B, H, W) uint8 the map's codes as the mapper built them, without the fence (the reconstruction the 2D
        Chamfer distance measures)."""
        return self.mapper.codes

    def planner(self) -> Planner:
        """The planner on the current maps, from the believed cells."""
        return Planner(self.cfg, self.map_state(), self.believed_cells())

    def goal_mask(self) -> torch.Tensor:
        """(B, S * S) bool the egocentric cells a ``goal_cell`` policy may choose: safe goals the planner reaches
        (:func:`gleam_ms.explorer.goal_mask.reachable_goal_mask`), and of those the ones that revisit no pose of
        the agent's history (:func:`~gleam_ms.explorer.goal_mask.revisits`)."""
        revisited = revisits(self.cfg, self.relative_pose_history(), self.state.history_filled)
        return reachable_goal_mask(self.planner(), self.frame, self.believed_xy, self.believed_yaw,
                                   revisited=revisited)

    def coarse_map(self) -> torch.Tensor:
        """(B, 4, 32, 32) float32 the whole map around the believed pose at 1.6 m cells (the observation's
        ``extra/coarse_map``; :func:`gleam_ms.explorer.coarse_map.coarse_map`)."""
        cfg = self.cfg
        return coarse_map(self.map_state(), self.frame.origin_xy, cfg.map_cell_size_m, self.believed_xy,
                          self.believed_yaw, frontier_variant=cfg.frontier_variant)

    def ego_map(self) -> torch.Tensor:
        """(B, S, S) uint8 egocentric map of the current maps and poses (the observation's ``extra/ego_map``),
        computed once per keyframe and pose."""
        s = self.state
        key = (self.mapper.codes, s.agent_xy, s.agent_yaw, self.belief.noise.offset_xy)
        if self._ego_cache is None or any(a is not b for a, b in zip(self._ego_cache[0], key)):
            cfg = self.cfg
            ego = egocentric_map(self.map_state(), self.frame.origin_xy, cfg.map_cell_size_m, self.believed_xy,
                                 self.believed_yaw, size=cfg.ego_map_size, ego_cell_size_m=cfg.ego_cell_size_m,
                                 frontier_variant=cfg.frontier_variant)
            self._ego_cache = (key, ego)
        return self._ego_cache[1]

    def forget_derived(self) -> None:
        """Recompute what derives from the maps and poses (after they were written from outside, e.g. a restored
        state)."""
        self.mapper.refresh_codes()
        self._ego_cache = None

    # ------------------------------------------------------------------ a move
    def move(self, action: torch.Tensor, collision_map: torch.Tensor) -> None:
        """Decode ``action`` (valid, batched) to goals from the believed poses, plan them on the agents' maps and
        fly them; ``collision_map`` (B, H, W) bool is the real geometry the flight is checked against.

        A colliding flight ends at the last safe cell before the obstacle; a rejected goal is a stay. The move's
        outcome lands in :attr:`state` (pose, collision, rejection reason, path, counters) with a keyframe pending.
        """
        cfg, s = self.cfg, self.state
        # The agent decodes and plans from the pose it believes, on its own map.
        plan_xy, plan_yaw = self.believed_xy, self.believed_yaw
        if self.control_mode == "goal_se2":
            goal_xy, goal_yaw = decode_goal_se2(action, plan_xy, plan_yaw, cfg.translation_range_m,
                                                cfg.rotation_range_rad)
        else:
            goal_xy, goal_yaw = decode_goal_cell(action, plan_xy, plan_yaw, cfg.ego_map_size, cfg.ego_cell_size_m)
        plan = self.planner().plan(self.frame.cell_of(goal_xy, clip=False))
        flown_paths = plan.paths
        if self.belief.plans_in_belief:
            # The drone flies the planned displacement from where it truly is.
            shift = s.agent_xy - plan_xy
            goal_xy, goal_yaw = goal_xy + shift, goal_yaw + (s.agent_yaw - plan_yaw)
            flown_paths = self.frame.shift_cells(plan.paths, shift)
        s.goal_xy = goal_xy
        hit_at = first_collision(flown_paths, plan.lengths, collision_map)
        collided = plan.accepted & (hit_at >= 0)
        moved = plan.accepted & ~collided

        env = torch.arange(self.num_envs, device=self.device)
        safe_idx = (hit_at - 1).clamp(min=0)
        crash_cell = flown_paths[env, safe_idx.clamp(max=max(flown_paths.shape[1] - 1, 0))] if flown_paths.shape[1] \
            else self.frame.cell_of(s.agent_xy)
        crash_xy = self.frame.cell_centres(crash_cell)
        new_xy = torch.where(moved[:, None], goal_xy, torch.where(collided[:, None], crash_xy, s.agent_xy))
        new_yaw = torch.where(moved, goal_yaw, s.agent_yaw)
        flown_cells = torch.where(collided, safe_idx.float(), plan.path_cost_cells)
        flown_m = torch.where(plan.accepted, flown_cells * cfg.map_cell_size_m, torch.zeros_like(flown_cells))
        if self.belief.drifts_on_arrival:
            new_xy, drift_hit, drift_m = self._actuation_arrival(new_xy, moved, collision_map)
            collided, flown_m = collided | drift_hit, flown_m + drift_m
        if cfg.trajectory_length_mode == "straight":  # the reference code: keyframe to keyframe, as a teleport
            flown_m = torch.linalg.vector_norm(new_xy - s.agent_xy, dim=-1)
        s.trajectory_length += flown_m

        self._push_pose_history()
        s.agent_xy, s.agent_yaw = new_xy, new_yaw
        s.collision = collided
        s.rejected_goal = plan.reason
        s.last_path, s.last_path_lengths = plan.paths, plan.lengths
        s.keyframes += 1
        s.dirty[:] = True

    def _actuation_arrival(self, goal_xy: torch.Tensor, moved: torch.Tensor, collision_map: torch.Tensor
                           ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Actuation noise: envs that flew to ``goal_xy`` (B, 2) (``moved`` (B,) bool) arrive off it by the pose
        error. The extra straight flight is checked against ``collision_map`` (half-cell samples) and ends at the
        last safe sample before an obstacle, as a collision.

        Returns the arrival xy (B, 2), whether that flight collided (B,) and its length in metres (B,).
        """
        frame = self.frame
        cell = frame.cell_size_m
        target = self.belief.noise.arrive(goal_xy, moved)
        size = torch.tensor(frame.shape, device=self.device, dtype=torch.float32)
        target = torch.minimum(torch.maximum(target, frame.origin_xy + 0.5 * cell),
                               frame.origin_xy + (size - 0.5) * cell)
        delta = target - goal_xy
        samples = int(math.ceil(float(torch.linalg.vector_norm(delta, dim=-1).max()) / (0.5 * cell))) + 2
        t = torch.linspace(0.0, 1.0, samples, device=self.device)
        points = goal_xy[:, None] + t[None, :, None] * delta[:, None]
        cells = torch.floor((points - frame.origin_xy[:, None]) / cell).long()
        lengths = torch.where(moved, samples, 0)
        hit_at = first_collision(cells, lengths, collision_map)
        collided = hit_at >= 0
        env = torch.arange(self.num_envs, device=self.device)
        stop = torch.where(collided[:, None], points[env, (hit_at - 1).clamp(min=0)], target)
        stop = torch.where(moved[:, None], stop, goal_xy)
        return stop, collided, torch.linalg.vector_norm(stop - goal_xy, dim=-1)

    def _push_pose_history(self) -> None:
        s = self.state
        current = torch.cat([s.agent_xy, s.agent_yaw[:, None]], -1)
        s.pose_history = torch.cat([current[:, None], s.pose_history[:, :-1]], 1)
        s.history_filled = (s.history_filled + 1).clamp(max=self.cfg.pose_history_length)

    # ------------------------------------------------------------------ a keyframe
    def integrate(self, depth_m: torch.Tensor, intrinsic: torch.Tensor, cam2world: torch.Tensor) -> None:
        """Fuse one keyframe's true images (at the true poses) into the maps of the envs with a keyframe pending,
        and count their coverage.

        The mapper receives them as the sensor would give them: with depth noise, at the believed pose. Under the
        "observation" noise model the true images also build the scored map and 3D grid.
        """
        cfg = self.cfg
        dirty = self.state.dirty.clone()
        noisy_depth_m = depth_m
        if cfg.depth_noise_std_m > 0:
            noisy_depth_m = add_depth_noise(depth_m, cfg.depth_noise_std_m, model=cfg.depth_noise_model)
        believed_cam2world, sensor_xy = self.belief.sensor_pose(cam2world, self.state.agent_xy,
                                                                self.state.agent_yaw, dirty)
        if self.belief.noisy:
            sensor_xy = self.mapper.clamp_sensor_xy(sensor_xy)
        self.keyframe_rays = (noisy_depth_m, intrinsic, believed_cam2world)
        mapper, coverage = self.mapper, self.coverage
        mapper.integrate(mapper.grid, noisy_depth_m, intrinsic, believed_cam2world, sensor_xy, dirty)
        coverage.hit_voxels(coverage.mapped_surface, noisy_depth_m, intrinsic, believed_cam2world, dirty)
        if mapper.truth_grid is not None:
            mapper.integrate(mapper.truth_grid, depth_m, intrinsic, cam2world, self.state.agent_xy, dirty)
            coverage.hit_voxels(coverage.surface, depth_m, intrinsic, cam2world, dirty)
        mapper.refresh_codes()
        coverage.update(self.state, mapper.scored_codes, dirty)
        self.state.first_keyframe &= ~dirty
        self.state.dirty[:] = False

    # ------------------------------------------------------------------ outcomes
    def outcome(self) -> dict[str, torch.Tensor]:
        """The latest keyframe's outcome per env (the task's ``info``): success, fail (collision when it ends the
        episode, stagnation, an unviable goal), the coverages and the counters."""
        cfg, s = self.cfg, self.state
        success = self.coverage.success(s)
        stagnated = self.coverage.stagnated(s)
        rejected, goal_penalty, unviable_goal = self.goal_viability()
        fail = (s.collision & cfg.terminate_on_collision) | stagnated | unviable_goal
        return dict(success=success, fail=fail, coverage=s.coverage.clone(), coverage_3d=s.coverage_3d.clone(),
                    coverage_2d=self.coverage.layout_coverage(s),  # the layout's, whatever the target
                    coverage_gain=s.coverage_gain.clone(), collision=s.collision.clone(), rejected_goal=rejected,
                    goal_penalty=goal_penalty, unviable_goal=unviable_goal, stagnated=stagnated,
                    keyframes=s.keyframes + int(cfg.count_start_keyframe), trajectory_length=s.trajectory_length.clone())

    def goal_viability(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(B,) bool triple for the latest goals: (rejected, earns the penalty, ends the episode), per
        ``goal_viability``."""
        rejected = self.state.rejected_goal != 0
        mode = self.cfg.goal_viability
        if mode == "reference":  # a known-obstacle target is a silent stay; an unreachable one a collision
            unviable = rejected & (self.state.rejected_goal != REJECT_OBSTACLE)
            return rejected, unviable, unviable
        return rejected, rejected, rejected if mode == "terminate" else torch.zeros_like(rejected)
