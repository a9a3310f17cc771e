"""``GLEAM-Explore-v0``: a Crazyflie with four depth cameras maps a multi-room indoor scene."""

from __future__ import annotations

import math
from functools import cached_property
from typing import Any, Optional, Sequence, Union

import gymnasium as gym
import numpy as np
import sapien
import torch
from gymnasium.vector.utils import batch_space
from transforms3d.euler import euler2quat

from mani_skill.envs.sapien_env import BaseEnv
from mani_skill.sensors.camera import CameraConfig
from mani_skill.utils import common, gym_utils
from mani_skill.utils.registration import register_env
from mani_skill.utils.structs.pose import Pose
from mani_skill.utils.structs.types import SimConfig

from gleam_ms.core.config import ExploreConfig
from gleam_ms.core.constants import OCCUPIED, UNKNOWN
from gleam_ms.ops.depth import PoseNoise, add_depth_noise, depth_to_points
from gleam_ms.ops.egocentric import egocentric_map
from gleam_ms.ops.mapping import OccupancyGrid
from gleam_ms.ops.masks import and_per_env, code_equals, code_not_equals, set_codes_where
from gleam_ms.ops.metrics import SurfaceCoverage3D, layout_coverage, near_cells
from gleam_ms.ops.navigation import (
    REJECT_OBSTACLE,
    decode_goal_cell,
    decode_goal_se2,
    first_collision,
    plan_moves,
    planner_cells_of,
    planner_options,
    wrap_angle,
)
from gleam_ms.registration import ENV_ID
from gleam_ms.core.scene import Scene
from gleam_ms.scene_builders.catalog import SceneSource, resolve_scenes
from gleam_ms.scene_builders.ground_truth import env_ground_truth_config
from gleam_ms.tasks.sapien_scene import GleamSceneBuilder
from gleam_ms.scene_builders.scene_tensors import EnvGroundTruth, stack_ground_truth
from gleam_ms.tasks.batching import batch_action, rig_pose_rows
from gleam_ms.tasks.crazyflie import build_crazyflie
from gleam_ms.tasks.depth_shader import depth_only_shader_config
from gleam_ms.tasks import obs_modes, state_io
from gleam_ms.tasks.episode_state import EpisodeField, EpisodeState
from gleam_ms.tasks.rendering import ExploreRenderingMixin

CONTROL_MODES = ("goal_se2", "goal_cell")


@register_env(ENV_ID, max_episode_steps=50)
class GleamExploreEnv(ExploreRenderingMixin, BaseEnv):
    """**Task Description:**
    A floating Crazyflie 2.1 carrying four depth cameras (yaw 0/90/180/270 deg, 256 x 256, 90 deg
    FOV by default) explores a multi-room indoor scene at a fixed flight height (1.5 m). Each step
    the policy picks a long-term goal; the agent plans a path through cells its own map knows to be
    free (obstacles inflated by the drone radius), flies it, and takes one keyframe of four depth
    images at the goal. The images are fused into a global log-odds occupancy map (2D Bresenham
    ray casting in a height band around the flight height).

    **Observation** (``obs_mode="state_dict"``): ``agent/pose_history`` (K, 3) float32 poses of the
    last K keyframes relative to the current one (forward m, left m, yaw rad; zeros before the
    episode start) and ``extra/ego_map`` (128, 128) uint8 egocentric map at 0.1 m aligned with the
    heading (codes ``UNKNOWN=0 FREE=1 OCCUPIED=2 FRONTIER=3`` from :mod:`gleam_ms.core.constants`; row
    index grows along the agent's forward axis, column index along its left axis, the agent sits in
    cell (64, 64)). ``obs_mode="depth"`` adds the four int16-millimetre depth images; ``state`` (one flat
    float32 vector), ``sensor_data``, ``pointcloud`` and ``none`` are ManiSkill's (tasks/obs_modes.py).

    **Action** (``control_mode``): ``goal_se2`` (default, the paper's) is Box(-1, 1, (3,)) scaled to
    (forward, left, turn) = (6.4 m, 6.4 m, pi); ``goal_cell`` is Discrete(128 * 128): a cell of the
    egocentric map, heading kept. Out-of-range actions are clipped to the space; NaN or inf raise. One
    unbatched action ((3,) or one cell) applies to every env.

    **Reward** (``reward_mode="dense"``): 100 x coverage gain (coverage as a fraction), -1 on a
    collision or a rejected goal (known obstacle, unreachable, path longer than 20 m: the agent
    stays and the keyframe is used), +1 when the episode ends with coverage > 0.75.

    **Randomizations:**
    - the scene: one from the ``scenes`` pool per env; on CPU a reset draws a new one with
      probability ``scene_update_prob`` (the paper's p, default 1)
    - the start pose: uniform over the scene's navigable area eroded by ``start_margin_m``, and a
      uniform heading; fixed starts via ``reset(options={"start_pose": (x, y, yaw)})``

    **Success Conditions:**
    - coverage (2D layout cells at flight height observed as occupied) >= 0.90

    **Fail Conditions:**
    - the planned path touches the real geometry (privileged check; ends the episode by default)
    - optional stagnation: coverage gain below 1 point over ``stagnation_keyframes`` keyframes
    """

    SUPPORTED_ROBOTS = ["none"]
    SUPPORTED_OBS_MODES = obs_modes.OBS_MODES  # tasks/obs_modes.py
    SUPPORTED_REWARD_MODES = ("dense", "none")
    metadata = {**BaseEnv.metadata, "render_fps": 4}  # one frame per keyframe, as the videos (docs/video.md)
    CAMERA_NAMES = tuple(f"depth_cam_{i}" for i in range(4))

    # The episode buffers (tasks/episode_state.py), readable and writable as attributes of the task.
    agent_xy = EpisodeField()
    agent_yaw = EpisodeField()
    goal_xy = EpisodeField()
    pose_history = EpisodeField()
    history_filled = EpisodeField()
    covered = EpisodeField()
    coverage = EpisodeField()
    coverage_3d = EpisodeField()
    coverage_gain = EpisodeField()
    coverage_window = EpisodeField()
    keyframes = EpisodeField()
    trajectory_length = EpisodeField()
    collision = EpisodeField()
    rejected_goal = EpisodeField()
    last_path = EpisodeField()
    last_path_lengths = EpisodeField()
    episode: EpisodeState
    """Every env's episode buffers; allocated when the scenes are built."""

    def __init__(self, *args, robot_uids: str = "none", scenes: Union[str, Sequence[str]] = "default",
                 config: Union[ExploreConfig, dict, None] = None, control_mode: Optional[str] = None,
                 drone_visual_scale: float = 1.0, **kwargs):
        self.cfg = ExploreConfig.from_kwargs(config, kwargs)
        control_mode = control_mode or CONTROL_MODES[0]
        if control_mode not in CONTROL_MODES:
            raise ValueError(f"unknown control_mode {control_mode!r}; choose one of {CONTROL_MODES}")
        obs_mode = kwargs.get("obs_mode")
        if obs_mode is not None and obs_mode not in self.SUPPORTED_OBS_MODES:
            raise ValueError(f"unknown obs_mode {obs_mode!r} for {ENV_ID}; choose one of {self.SUPPORTED_OBS_MODES}")
        if robot_uids not in (None, "none"):
            raise ValueError(f"{ENV_ID} has its own camera agent; robot_uids must be 'none', got {robot_uids!r}")
        self.scene_sources: list[SceneSource] = resolve_scenes(scenes)
        if not self.scene_sources:
            raise ValueError(f"scene spec {scenes!r} resolved to no scenes")
        self.gt_config = env_ground_truth_config(self.cfg)
        self.drone_visual_scale = drone_visual_scale
        self.episode_budget: Optional[int] = None
        """Steps after which the episode is truncated: the end-of-episode bonus is also paid there. ``gym.make``
        sets it (tasks/episode_budget.py); set it yourself when building the class directly."""
        self._loaded_scenes: dict[int, Scene] = {}
        self._scene_rng = np.random.RandomState(0)
        self.episode = None  # allocated with the scenes (_after_reconfigure)
        self._ego_cache: Optional[tuple] = None
        self._depth_cache: Optional[dict] = None
        self._render_init()
        self._control_mode_name = control_mode
        kwargs.setdefault("reconfiguration_freq", 0)
        super().__init__(*args, robot_uids="none", control_mode=control_mode, **kwargs)
        # robot_uids="none" leaves BaseEnv without an action space; it is ours to set (public attributes). BaseEnv's
        # private _orig_single_action_space is read only by BaseEnv._step_action, which this task replaces.
        self.single_action_space = self._make_action_space()
        self.action_space = batch_space(self.single_action_space, self.num_envs)

    # ------------------------------------------------------------------ configuration
    @property
    def _default_sim_config(self):
        # No dynamics are integrated: one physx step per env step, sub-scenes far apart.
        return SimConfig(sim_freq=20, control_freq=20, spacing=60)

    @property
    def _default_sensor_configs(self):
        cfg = self.cfg
        shader = depth_only_shader_config()  # the task reads depth only; same depth as the "minimal" pack
        return [
            CameraConfig(name, sapien.Pose(q=euler2quat(0, 0, i * math.pi / 2)), cfg.camera_width, cfg.camera_height,
                         fov=cfg.camera_vfov_rad, near=cfg.camera_near_m, far=cfg.camera_far_m, mount=self.rig,
                         shader_config=shader)
            for i, name in enumerate(self.CAMERA_NAMES)
        ]

    @property
    def control_mode(self) -> str:
        return self._control_mode_name

    def _make_action_space(self) -> gym.Space:
        if self._control_mode_name == "goal_se2":
            return gym.spaces.Box(-1.0, 1.0, (3,), np.float32)
        return gym.spaces.Discrete(self.cfg.ego_map_size ** 2)

    # ------------------------------------------------------------------ scene
    def _scene(self, idx: int) -> Scene:
        if idx not in self._loaded_scenes:
            self._loaded_scenes[idx] = self.scene_sources[idx].load(gt_config=self.gt_config)
        return self._loaded_scenes[idx]

    def _pick_scene_idxs(self, options: dict) -> list[int]:
        requested = options.get("build_config_idxs")
        if requested is not None:
            idxs = [int(i) for i in np.atleast_1d(requested)]
            if len(idxs) == 1 and self.num_envs > 1:
                idxs = idxs * self.num_envs
            bad = [i for i in idxs if not 0 <= i < len(self.scene_sources)]
            if len(idxs) != self.num_envs or bad:
                raise ValueError(f"build_config_idxs must give {self.num_envs} indices in [0, {len(self.scene_sources)}), "
                                 f"got {requested!r}")
            return idxs
        n = len(self.scene_sources)
        return [int(i) for i in self._batched_episode_rng.randint(0, n)]

    def _load_scene(self, options: dict):
        self.scene_idxs = self._pick_scene_idxs(options)
        used = sorted(set(self.scene_idxs))
        scenes = [self._scene(i) for i in used]
        self.scene_builder = GleamSceneBuilder(self, scenes)
        self.scene_builder.build([used.index(i) for i in self.scene_idxs])

        height = self.cfg.flight_height_m
        rig_builder = self.scene.create_actor_builder()
        rig_builder.initial_pose = sapien.Pose(p=[0, 0, height])
        self.rig = rig_builder.build_kinematic(name="camera_rig")  # shape-less: cameras mount here
        self.drone = build_crazyflie(self.scene, name="crazyflie", scale=self.drone_visual_scale, initial_z=height)
        self._hidden_objects.append(self.drone)  # never the rig: hiding moves actors on GPU

    def _clear(self):
        # BaseEnv._clear's gc.collect() only frees the old ManiSkillScene (on GPU: its PhysX system
        # and every sub-scene's render buffers) when nothing of ours still points into it.
        self.rig = self.drone = self.scene_builder = None
        self._sensor_configs, self._agent_sensor_configs = {}, {}  # their cameras' mount is the rig
        self.__dict__.pop("segmentation_id_map", None)  # cached_property holding the old actors
        self._depth_cache = None  # on GPU the images may be views of the old render buffers
        super()._clear()

    def _after_reconfigure(self, options: dict):
        """(Re)allocate the per-env maps for the scenes just built."""
        cfg, device = self.cfg, self.device
        self.gt: EnvGroundTruth = stack_ground_truth([self._scene(i).ground_truth for i in self.scene_idxs],
                                                     coverage_protocol=cfg.coverage_protocol,
                                                     drone_radius_m=cfg.drone_radius_m, device=device,
                                                     geometries=[self._scene(i).geometry for i in self.scene_idxs],
                                                     height_band_m=cfg.height_band_m)
        b = self.num_envs
        self.map = OccupancyGrid(b, self.gt.shape, cell_size_m=cfg.map_cell_size_m, device=device)
        gts = [self._scene(i).ground_truth for i in self.scene_idxs]
        self._env_ground_truths = gts
        self._scene_digests = torch.stack([state_io.scene_digest(gt) for gt in gts]).to(device)
        self.surface_coverage = SurfaceCoverage3D(b, SurfaceCoverage3D.grid_shape_for(gts), device=device)
        # Under the "observation" noise model the noisy inputs build the policy's maps and the true ones are scored:
        # a second map and 3D grid keep the two apart (None otherwise: one map is both).
        self.truth_map: Optional[OccupancyGrid] = None
        self.reconstruction_3d: Optional[SurfaceCoverage3D] = None
        if self.scores_true_sensor:
            self.truth_map = OccupancyGrid(b, self.gt.shape, cell_size_m=cfg.map_cell_size_m, device=device)
            self.reconstruction_3d = SurfaceCoverage3D(b, SurfaceCoverage3D.grid_shape_for(gts), device=device)
        self.pose_noise = PoseNoise(b, std_xy_m=cfg.pose_noise_std_m, mode=cfg.pose_noise_mode, device=device,
                                    model=cfg.pose_noise_model)
        self.episode = EpisodeState.allocate(b, self.gt.shape, cfg.pose_history_length, cfg.stagnation_keyframes,
                                             device)
        self._refresh_map_codes()
        self._depth_cache: Optional[dict] = None
        self._keyframe_rays: Optional[tuple[torch.Tensor, torch.Tensor, torch.Tensor]] = None

    # ------------------------------------------------------------------ episodes
    def reset(self, seed=None, options=None):
        if seed is not None:
            # gymnasium's own RNG (`np_random`, read by env checkers and wrappers), seeded like ManiSkill's
            # main RNG from the first env's seed. The episode itself draws only from ManiSkill's episode
            # RNG (seeded in BaseEnv.reset), so episodes are unchanged.
            gym.Env.reset(self, seed=int(np.atleast_1d(seed)[0]))
        options = dict(options or {})
        partial = "env_idx" in options and len(options["env_idx"]) != self.num_envs
        if (not partial and not options.get("reconfigure") and self.num_envs == 1 and len(self.scene_sources) > 1
                and self.episode is not None):
            rng = np.random.RandomState(seed) if seed is not None else self._scene_rng
            if rng.rand() < self.cfg.scene_update_prob:
                options["reconfigure"] = True
        return super().reset(seed=seed, options=options)

    def _initialize_episode(self, env_idx: torch.Tensor, options: dict):
        with torch.device(self.device):
            n = len(env_idx)
            start = options.get("start_pose")
            if start is not None:
                start = torch.as_tensor(np.asarray(start, np.float32), device=self.device).reshape(-1, 3)
                if start.shape[0] == 1 and n > 1:
                    start = start.expand(n, 3)
                if start.shape[0] != n or not torch.isfinite(start).all():
                    raise ValueError(f"start_pose must be finite (x, y, yaw) for each of the {n} envs reset, got {start.shape}")
                xy, yaw = start[:, :2], start[:, 2]
                self._check_start(env_idx, xy)
            else:
                xy, yaw = self._sample_starts(env_idx)
            self.episode.reset(env_idx, xy, wrap_angle(yaw))
            env_gts = [self._env_ground_truths[i] for i in env_idx.tolist()]
            for grid in self._occupancy_grids():
                grid.reset(env_idx, self.gt.origin_xy[env_idx])
            for surface in self._surface_grids():
                surface.reset_from_ground_truth(env_idx, env_gts, target=self.cfg.coverage_3d_voxels)
            self.pose_noise.reset(env_idx)
            self._set_rig_pose(env_idx)

    def _sample_starts(self, env_idx: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        # The per-env numpy RNG makes starts independent of num_envs and of CPU vs GPU.
        idx_np = env_idx.cpu().numpy()
        u = torch.as_tensor(self._batched_episode_rng[idx_np].rand(), dtype=torch.float32, device=self.device).reshape(-1)
        jitter = torch.as_tensor(self._batched_episode_rng[idx_np].rand(2), dtype=torch.float32,
                                 device=self.device).reshape(-1, 2)
        yaw_u = torch.as_tensor(self._batched_episode_rng[idx_np].rand(), dtype=torch.float32, device=self.device).reshape(-1)
        counts = self.gt.start_counts[env_idx]
        pick = torch.minimum((u * counts).long(), counts - 1)
        cells = self.gt.start_cells[env_idx, pick]
        xy = self.gt.origin_xy[env_idx] + (cells.float() + 0.25 + 0.5 * jitter) * self.cfg.map_cell_size_m
        return xy, (yaw_u * 2 - 1) * math.pi

    def _check_start(self, env_idx: torch.Tensor, xy: torch.Tensor) -> None:
        cells = torch.floor((xy - self.gt.origin_xy[env_idx]) / self.cfg.map_cell_size_m).long()
        h, w = self.gt.shape
        inside = (cells[:, 0] >= 0) & (cells[:, 0] < h) & (cells[:, 1] >= 0) & (cells[:, 1] < w)
        if not inside.all():
            raise ValueError(f"start_pose {xy.tolist()} lies outside the scene's map")
        hits = self.gt.collision[env_idx, cells[:, 0], cells[:, 1]]
        if hits.any():
            raise ValueError(f"start_pose {xy[hits].tolist()} is inside or too close to an obstacle")

    def _set_rig_pose(self, env_idx: Optional[torch.Tensor] = None, xy: Optional[torch.Tensor] = None,
                      yaw: Optional[torch.Tensor] = None) -> None:
        # ManiSkill writes pose rows to the reset envs in ascending order: rig_pose_rows sorts env_idx.
        p, q = rig_pose_rows(self.agent_xy if xy is None else xy, self.agent_yaw if yaw is None else yaw,
                             self.cfg.flight_height_m, env_idx)
        pose = Pose.create_from_pq(p, q)
        self.rig.set_pose(pose)
        self.drone.set_pose(pose)

    def _move_rig(self, xy: Optional[torch.Tensor] = None, yaw: Optional[torch.Tensor] = None) -> None:
        """Put every env's rig and drone at the agent pose (or at ``xy`` (B, 2) / ``yaw`` (B,), for a privileged
        view sweep); on GPU, push the poses to PhysX's buffers now."""
        self._set_rig_pose(xy=xy, yaw=yaw)
        if self.gpu_sim_enabled:
            self.scene.px.gpu_apply_rigid_dynamic_data()
            self.scene.px.gpu_fetch_rigid_dynamic_data()

    # ------------------------------------------------------------------ step
    def _validate_action(self, action) -> torch.Tensor:
        if self.rig is None:  # _clear() dropped the scene: close() was called
            raise RuntimeError(f"this {ENV_ID} env is closed: make a new one with gym.make to step again")
        if self.episode_budget is not None:
            spent = torch.nonzero(self._elapsed_steps >= self.episode_budget)[:, 0].tolist()
            if spent:  # a move past the budget would count keyframes the protocol does not have
                raise RuntimeError(f"envs {spent} have used their budget of {self.episode_budget} moves (the episode "
                                   "was truncated): reset them before stepping again")
        return batch_action(action, self._control_mode_name, self.num_envs, self.cfg.ego_map_size ** 2,
                            device=self.device)

    def _step_action(self, action):
        action = self._validate_action(action)
        cfg = self.cfg
        # The agent decodes and plans from the pose it believes, on its own map (the true pose without noise,
        # or under models that keep the belief out of planning).
        plan_xy, plan_yaw = self.believed_xy, self.believed_yaw
        if self._control_mode_name == "goal_se2":
            goal_xy, goal_yaw = decode_goal_se2(action, plan_xy, plan_yaw, cfg.translation_range_m,
                                                cfg.rotation_range_rad)
        else:
            goal_xy, goal_yaw = decode_goal_cell(action, plan_xy, plan_yaw, cfg.ego_map_size, cfg.ego_cell_size_m)
        state = self.map_state()
        start_cell = self._cell_of(plan_xy)
        plan = plan_moves(state, start_cell, self._cell_of(goal_xy, clip=False), **planner_options(cfg))
        flown_paths = plan.paths
        if self.plans_in_belief:
            # The drone flies the planned displacement from where it truly is.
            shift = self.agent_xy - plan_xy
            goal_xy, goal_yaw = goal_xy + shift, goal_yaw + (self.agent_yaw - plan_yaw)
            flown_paths = self._shift_cells(plan.paths, shift)
        self.goal_xy = goal_xy
        hit_at = first_collision(flown_paths, plan.lengths, self.gt.collision)
        collided = plan.accepted & (hit_at >= 0)
        moved = plan.accepted & ~collided

        # A colliding flight ends at the last safe cell before the obstacle.
        env = torch.arange(self.num_envs, device=self.device)
        safe_idx = (hit_at - 1).clamp(min=0)
        crash_cell = flown_paths[env, safe_idx.clamp(max=max(flown_paths.shape[1] - 1, 0))] if flown_paths.shape[1] \
            else self._cell_of(self.agent_xy)
        crash_xy = self.gt.origin_xy + (crash_cell.float() + 0.5) * cfg.map_cell_size_m
        new_xy = torch.where(moved[:, None], goal_xy, torch.where(collided[:, None], crash_xy, self.agent_xy))
        new_yaw = torch.where(moved, goal_yaw, self.agent_yaw)
        flown_cells = torch.where(collided, safe_idx.float(), plan.path_cost_cells)
        flown_m = torch.where(plan.accepted, flown_cells * cfg.map_cell_size_m, torch.zeros_like(flown_cells))
        if cfg.pose_noise_std_m > 0 and cfg.pose_noise_model == "actuation":
            new_xy, drift_hit, drift_m = self._actuation_arrival(new_xy, moved)
            collided, flown_m = collided | drift_hit, flown_m + drift_m
        if cfg.trajectory_length_mode == "straight":  # the reference code: keyframe to keyframe, as a teleport
            flown_m = torch.linalg.vector_norm(new_xy - self.agent_xy, dim=-1)
        self.trajectory_length += flown_m

        self._push_pose_history()
        self.agent_xy, self.agent_yaw = new_xy, new_yaw
        self.collision = collided
        self.rejected_goal = plan.reason
        self.last_path, self.last_path_lengths = plan.paths, plan.lengths
        self.keyframes += 1

        self._before_control_step()
        self._move_rig()
        self.episode.dirty[:] = True
        self._after_control_step()
        return action

    def _shift_cells(self, paths: torch.Tensor, shift_xy: torch.Tensor) -> torch.Tensor:
        """(B, L, 2) map cells moved by ``shift_xy`` (B, 2) metres (cell centres shifted, then floored); -1 padding kept."""
        cell = self.cfg.map_cell_size_m
        centres = self.gt.origin_xy[:, None] + (paths.float() + 0.5) * cell + shift_xy[:, None]
        shifted = torch.floor((centres - self.gt.origin_xy[:, None]) / cell).long()
        return torch.where(paths >= 0, shifted, paths)

    def _actuation_arrival(self, goal_xy: torch.Tensor, moved: torch.Tensor
                           ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Actuation noise: envs that flew to ``goal_xy`` (B, 2) (``moved`` (B,) bool) arrive off it by the pose
        error. The extra straight flight is checked against the real geometry (half-cell samples) and ends at
        the last safe sample before an obstacle, as a collision.

        Returns the arrival xy (B, 2), whether that flight collided (B,) and its length in metres (B,).
        """
        cell = self.cfg.map_cell_size_m
        target = self.pose_noise.arrive(goal_xy, moved)
        size = torch.tensor(self.gt.shape, device=self.device, dtype=torch.float32)
        target = torch.minimum(torch.maximum(target, self.gt.origin_xy + 0.5 * cell),
                               self.gt.origin_xy + (size - 0.5) * cell)
        delta = target - goal_xy
        samples = int(math.ceil(float(torch.linalg.vector_norm(delta, dim=-1).max()) / (0.5 * cell))) + 2
        t = torch.linspace(0.0, 1.0, samples, device=self.device)
        points = goal_xy[:, None] + t[None, :, None] * delta[:, None]
        cells = torch.floor((points - self.gt.origin_xy[:, None]) / cell).long()
        lengths = torch.where(moved, samples, 0)
        hit_at = first_collision(cells, lengths, self.gt.collision)
        collided = hit_at >= 0
        env = torch.arange(self.num_envs, device=self.device)
        stop = torch.where(collided[:, None], points[env, (hit_at - 1).clamp(min=0)], target)
        stop = torch.where(moved[:, None], stop, goal_xy)
        return stop, collided, torch.linalg.vector_norm(stop - goal_xy, dim=-1)

    def _cell_of(self, xy: torch.Tensor, clip: bool = True) -> torch.Tensor:
        cells = torch.floor((xy - self.gt.origin_xy) / self.cfg.map_cell_size_m).long()
        if clip:
            h, w = self.gt.shape
            cells = torch.stack([cells[:, 0].clamp(0, h - 1), cells[:, 1].clamp(0, w - 1)], -1)
        return cells

    def _push_pose_history(self) -> None:
        current = torch.cat([self.agent_xy, self.agent_yaw[:, None]], -1)
        self.pose_history = torch.cat([current[:, None], self.pose_history[:, :-1]], 1)
        self.history_filled = (self.history_filled + 1).clamp(max=self.cfg.pose_history_length)

    # ------------------------------------------------------------------ sensing and mapping
    def _capture_depth(self) -> dict[str, dict[str, torch.Tensor]]:
        """Render the four depth cameras once (the drone model hidden) and cache the images."""
        for obj in self._hidden_objects:
            obj.hide_visual()
        self.scene.update_render(update_sensors=True, update_human_render_cameras=False)
        data = {}
        for name in self.CAMERA_NAMES:
            self._sensors[name].capture()
        for name in self.CAMERA_NAMES:
            data[name] = self._sensors[name].get_obs(rgb=False, depth=True, position=False, segmentation=False)
        self._depth_cache = data
        return data

    def _render_rays(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Render at the rig's poses: true depth_m (B, 4, H, W) metres, intrinsic and cam2world (no noise)."""
        data = self._capture_depth()
        # int16 millimetres divided straight to float32 metres (the same floats as .float() / 1000, one plane less).
        depth_m = torch.div(torch.stack([data[n]["depth"][..., 0] for n in self.CAMERA_NAMES], 1), 1000.0)
        # The camera's own getters, not get_params(), which also builds the unused extrinsic matrix.
        cameras = [self._sensors[n].camera for n in self.CAMERA_NAMES]
        intrinsic = torch.stack([c.get_intrinsic_matrix() for c in cameras], 1).to(self.device)
        cam2world = torch.stack([c.get_model_matrix() for c in cameras], 1).to(self.device)
        # On GPU ManiSkill already expresses mounted-camera poses in each sub-scene's own frame.
        return depth_m, intrinsic, cam2world

    @property
    def scores_true_sensor(self) -> bool:
        """Whether coverage is scored from the true images at the true pose while the policy's maps are fused
        from noisy ones (the "observation" noise model with some noise on)."""
        cfg = self.cfg
        return cfg.pose_noise_model == "observation" and (cfg.pose_noise_std_m > 0 or cfg.depth_noise_std_m > 0)

    def _occupancy_grids(self) -> list[OccupancyGrid]:
        return [self.map] if self.truth_map is None else [self.map, self.truth_map]

    def _surface_grids(self) -> list[SurfaceCoverage3D]:
        return [self.surface_coverage] if self.reconstruction_3d is None else [self.surface_coverage,
                                                                               self.reconstruction_3d]

    @property
    def surface_reconstruction(self) -> SurfaceCoverage3D:
        """The 3D voxels the mapper's inputs hit (its 3D reconstruction, what the 3D Chamfer distance measures):
        :attr:`surface_coverage` itself unless the noisy inputs and the scored ones differ."""
        return self.surface_coverage if self.reconstruction_3d is None else self.reconstruction_3d

    def _corrupt_for_mapper(self, depth_m: torch.Tensor, cam2world: torch.Tensor,
                            dirty: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """The images as the mapper receives them: (depth_m, cam2world, sensor_xy), with depth noise and at the
        believed pose; the inputs themselves (and the true sensor position) when the noise is off."""
        cfg = self.cfg
        if cfg.depth_noise_std_m > 0:
            depth_m = add_depth_noise(depth_m, cfg.depth_noise_std_m, model=cfg.depth_noise_model)
        sensor_xy = self.agent_xy
        if cfg.pose_noise_std_m > 0:
            # The mapper fuses the images at the pose it believes, not the true one.
            self.pose_noise.step(dirty)
            cam2world = self.pose_noise.apply_to_cam2world(cam2world, self.agent_xy)
            sensor_xy, _ = self.pose_noise.apply_to_pose(self.agent_xy, self.agent_yaw)
            # A drifted belief can leave the map near its border; rays then start from the nearest
            # border cell (points beyond the grid are handled by the mapper).
            cell = cfg.map_cell_size_m
            low = self.map.origin_xy + 0.5 * cell
            high = self.map.origin_xy + (torch.tensor(self.map.shape, device=self.device) - 0.5) * cell
            sensor_xy = torch.minimum(torch.maximum(sensor_xy, low), high)
        return depth_m, cam2world, sensor_xy

    def _fuse(self, grid: OccupancyGrid, surface: SurfaceCoverage3D, depth_m: torch.Tensor, intrinsic: torch.Tensor,
              cam2world: torch.Tensor, sensor_xy: torch.Tensor, dirty: torch.Tensor) -> None:
        """Fuse one keyframe's images into a 2D map and a 3D voxel grid."""
        cfg = self.cfg
        grid.integrate_depth(depth_m, intrinsic, cam2world, sensor_xy, cfg.flight_height_m,
                             band_m=cfg.map_height_band_m, env_mask=dirty, far_m=cfg.camera_far_m)
        # 3D coverage needs world points, but only of every stride-th pixel.
        points, valid = depth_to_points(depth_m, intrinsic, cam2world, far_m=cfg.camera_far_m,
                                        stride=cfg.coverage_3d_pixel_stride)
        surface.update(points, valid, env_mask=dirty)

    def _integrate_keyframe(self) -> None:
        """Render at the current poses and fuse the images into the maps of the dirty envs."""
        dirty = self.episode.dirty.clone()
        true_depth_m, intrinsic, true_cam2world = self._render_rays()
        depth_m, cam2world, sensor_xy = self._corrupt_for_mapper(true_depth_m, true_cam2world, dirty)
        self._keyframe_rays = (depth_m, intrinsic, cam2world)  # what the mapper fuses (keyframe_rays())
        if self.truth_map is None:
            self._fuse(self.map, self.surface_coverage, depth_m, intrinsic, cam2world, sensor_xy, dirty)
        else:
            self._fuse(self.map, self.reconstruction_3d, depth_m, intrinsic, cam2world, sensor_xy, dirty)
            self._fuse(self.truth_map, self.surface_coverage, true_depth_m, intrinsic, true_cam2world,
                       self.agent_xy, dirty)
        self._refresh_map_codes()  # the maps only change here and on reset: cache the codes
        # Tolerant matching: a wall face off the cell grid is often mapped into the neighbouring cell.
        occupied = code_equals(self._scored_state, OCCUPIED)
        covered_now = near_cells(occupied, self.cfg.coverage_tolerance_cells) & self.gt.layout
        self.covered |= and_per_env(covered_now, dirty)
        previous = self.coverage.clone()
        coverage = layout_coverage(self.covered, self.gt.layout)
        first = self.episode.first_keyframe & dirty
        self.coverage_gain = torch.where(dirty & ~first, coverage - previous, torch.zeros_like(coverage))
        self.coverage = torch.where(dirty, coverage, self.coverage)
        window = torch.cat([self.coverage_window[:, 1:], self.coverage[:, None]], 1)
        self.coverage_window = torch.where(dirty[:, None], window, self.coverage_window)
        self.coverage_3d = torch.where(dirty, self.surface_coverage.coverage(), self.coverage_3d)
        if self.cfg.coverage_target == "surface":
            self._use_surface_coverage(dirty, first, previous)
        self.episode.first_keyframe &= ~dirty
        self.episode.dirty[:] = False

    def _fuse_pending_keyframe(self) -> None:
        """Render and fuse the keyframe of every env that moved (or started) since the last one.

        Lazy because a reset or a move only *places* the rig: ManiSkill renders sensors after
        ``_initialize_episode`` / ``_step_action`` return, and then asks ``evaluate()`` (info, reward) before
        ``_get_obs_*`` (observation). Whichever asks first renders; the other finds nothing pending, so one
        keyframe is rendered once per step.
        """
        if self.episode.dirty.any():
            self._integrate_keyframe()

    def evaluate(self) -> dict:
        cfg = self.cfg
        self._fuse_pending_keyframe()
        if cfg.success_strictly_above:
            success = self.coverage > cfg.success_coverage
        else:
            success = self.coverage >= cfg.success_coverage
        fail = self.collision & cfg.terminate_on_collision
        stagnated = torch.zeros_like(success)
        if cfg.stagnation_keyframes:
            window_full = self.keyframes >= (cfg.stagnation_min_keyframes or cfg.stagnation_keyframes)
            gain = self.coverage_window[:, -1] - self.coverage_window[:, 0]
            stagnated = window_full & (gain < cfg.stagnation_min_gain)
            fail = fail | stagnated
        rejected = self.rejected_goal != 0
        goal_penalty, unviable_goal = self._goal_viability(rejected)
        fail = fail | unviable_goal
        return dict(
            success=success,
            fail=fail,
            coverage=self.coverage.clone(),
            coverage_3d=self.coverage_3d.clone(),
            coverage_2d=layout_coverage(self.covered, self.gt.layout),  # the layout's, whatever the target
            coverage_gain=self.coverage_gain.clone(),
            collision=self.collision.clone(),
            rejected_goal=rejected,
            goal_penalty=goal_penalty,
            unviable_goal=unviable_goal,
            stagnated=stagnated,
            keyframes=self.keyframes + int(cfg.count_start_keyframe),
            trajectory_length=self.trajectory_length.clone(),
        )

    def _goal_viability(self, rejected: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(B,) bool pair for this step's rejected goals: (earns the penalty, ends the episode), per ``goal_viability``."""
        mode = self.cfg.goal_viability
        if mode == "reference":  # a known-obstacle target is a silent stay; an unreachable one a collision
            unviable = rejected & (self.rejected_goal != REJECT_OBSTACLE)
            return unviable, unviable
        return rejected, rejected if mode == "terminate" else torch.zeros_like(rejected)

    def _use_surface_coverage(self, dirty: torch.Tensor, first: torch.Tensor, previous: torch.Tensor) -> None:
        """``coverage_target="surface"``: the keyframe just fused (envs ``dirty``, ``first`` = their start
        keyframe) counts 3D surface coverage, not layout coverage, as the task's coverage, gain and stagnation
        window (``previous`` = the task's coverage before it)."""
        self.coverage = torch.where(dirty, self.coverage_3d, self.coverage)
        self.coverage_gain = torch.where(dirty & ~first, self.coverage - previous, torch.zeros_like(self.coverage))
        self.coverage_window[:, -1] = torch.where(dirty, self.coverage, self.coverage_window[:, -1])

    # ------------------------------------------------------------------ observations
    def _get_obs_agent(self):
        return dict(pose_history=self._relative_pose_history())

    def _relative_pose_history(self) -> torch.Tensor:
        """(B, K, 3) previous keyframe poses in the current agent frame; zeros where unfilled."""
        delta_xy = self.pose_history[..., :2] - self.agent_xy[:, None]
        c, s = torch.cos(self.agent_yaw)[:, None], torch.sin(self.agent_yaw)[:, None]
        forward = c * delta_xy[..., 0] + s * delta_xy[..., 1]
        left = -s * delta_xy[..., 0] + c * delta_xy[..., 1]
        dyaw = wrap_angle(self.pose_history[..., 2] - self.agent_yaw[:, None])
        rel = torch.stack([forward, left, dyaw], -1)
        filled = torch.arange(self.cfg.pose_history_length, device=self.device)[None] < self.history_filled[:, None]
        return torch.where(filled[..., None], rel, torch.zeros_like(rel)).float()

    def _get_obs_extra(self, info: dict):
        self._fuse_pending_keyframe()
        return dict(ego_map=self.ego_map())

    def ego_map(self) -> torch.Tensor:
        """(B, S, S) uint8 egocentric map of the current maps and poses: the observation's ``extra/ego_map``.

        Computed once per keyframe and pose (the observation and the rendered frame share it).
        """
        key = (self._state, self.agent_xy, self.agent_yaw, self.pose_noise.offset_xy)
        if self._ego_cache is None or any(a is not b for a, b in zip(self._ego_cache[0], key)):
            ego = egocentric_map(self.map_state(), self.gt.origin_xy, self.cfg.map_cell_size_m, self.believed_xy,
                                 self.believed_yaw, size=self.cfg.ego_map_size, ego_cell_size_m=self.cfg.ego_cell_size_m,
                                 frontier_variant=self.cfg.frontier_variant)
            self._ego_cache = (key, ego)
        return self._ego_cache[1]

    def _get_obs_sensor_data(self, apply_texture_transforms: bool = True) -> dict:
        # The keyframe's images, as fused (_fuse_pending_keyframe); rendered here only if nothing cached them.
        self._fuse_pending_keyframe()
        if self._depth_cache is None:
            self._capture_depth()
        if self._obs_mode in ("sensor_data", "pointcloud"):  # more of the captured texture than the depth
            flags = obs_modes.sensor_textures(self._obs_mode)
            images = {name: self._sensors[name].get_obs(**flags) for name in self.CAMERA_NAMES}
            if self._obs_mode == "pointcloud":
                images = {name: obs_modes.pointcloud_images(data) for name, data in images.items()}
            return images
        return {name: dict(depth=d["depth"]) for name, d in self._depth_cache.items()}

    def _flatten_raw_obs(self, obs: Any):
        if self._obs_mode == "state":  # ManiSkill's flattening needs leaves of at most 2 dims
            return obs_modes.flatten_state(obs, self.num_envs)
        return super()._flatten_raw_obs(obs)

    @cached_property
    def single_observation_space(self) -> gym.Space:
        """ManiSkill's inferred space with the task's true bounds (tasks/obs_modes.py)."""
        cfg = self.cfg
        inferred = gym_utils.convert_observation_to_space(common.to_numpy(self._init_raw_obs), unbatched=True)
        return obs_modes.declare_bounds(inferred, self._obs_mode, cfg.camera_far_m, cfg.pose_history_length,
                                        cfg.ego_map_size)

    def get_state_dict(self):
        """The actors' poses and, under ``"task"``, every env's whole episode (tasks/state_io.py)."""
        state = self.scene.get_sim_state()
        state.setdefault("actors", {})
        state.setdefault("articulations", {})  # BaseEnv.set_state indexes both keys
        if self.episode is not None:  # None only inside BaseEnv.__init__, before the first scenes
            state[state_io.TASK_KEY] = state_io.capture(self._task_state_parts())
        return state

    def set_state_dict(self, state: dict, env_idx: Optional[torch.Tensor] = None):
        """Restore a :meth:`get_state_dict` (rows ``env_idx``): stepping on is then as if never having left.

        A state without ``"task"`` (an older trajectory) restores the actors' poses only.
        """
        if state_io.TASK_KEY not in state:
            super().set_state_dict(state, env_idx)
            return
        # Check the whole task entry before writing anything, the actors' poses included.
        writes = state_io.prepare(self._task_state_parts(), state[state_io.TASK_KEY], env_idx)
        super().set_state_dict(state, env_idx)
        for write in writes:
            write()
        # What the task derives from the episode: the map codes, the egocentric map, the keyframe's images and rays.
        self._refresh_map_codes()
        self._ego_cache = None
        depth_m, intrinsic, cam2world = self._render_rays()  # the restored poses' images (no depth noise)
        if self.cfg.pose_noise_std_m > 0:
            cam2world = self.pose_noise.apply_to_cam2world(cam2world, self.agent_xy)
        self._keyframe_rays = (depth_m, intrinsic, cam2world)

    def _task_state_parts(self) -> state_io.TaskStateParts:
        return state_io.TaskStateParts(
            episode=self.episode, grid=self.map, surface=self.surface_coverage, pose_noise=self.pose_noise,
            truth_grid=self.truth_map, reconstruction=self.reconstruction_3d,
            elapsed_steps=self._elapsed_steps, scene_idxs=self.scene_idxs, scene_digests=self._scene_digests,
            path_capacity=state_io.path_capacity(self.cfg.max_path_length_m, self.cfg.map_cell_size_m))

    # ------------------------------------------------------------------ reward
    def compute_dense_reward(self, obs: Any, action: torch.Tensor, info: dict):
        cfg = self.cfg
        # As in the reference code, a colliding step earns no coverage reward for what it saw.
        reward = cfg.coverage_reward_scale * info["coverage_gain"] * (~info["collision"]).float()
        penalised = info["collision"] | info["goal_penalty"]
        reward = reward + cfg.collision_penalty * penalised.float()
        ends = info["success"] | info["fail"] | self._at_budget()
        bonus = ends & (info["coverage"] > cfg.termination_bonus_coverage)
        return reward + cfg.termination_bonus * bonus.float()

    def compute_normalized_dense_reward(self, obs: Any, action: torch.Tensor, info: dict):
        return self.compute_dense_reward(obs, action, info) / self.cfg.coverage_reward_scale

    def _at_budget(self) -> torch.Tensor:
        if self.episode_budget is None:
            return torch.zeros(self.num_envs, dtype=torch.bool, device=self.device)
        return self.elapsed_steps >= self.episode_budget

    # ------------------------------------------------------------------ public helpers
    def map_state(self) -> torch.Tensor:
        """(B, H, W) uint8 global map codes (UNKNOWN/FREE/OCCUPIED) after the latest keyframe, as every policy
        and the planner see them: with ``fence_to_interior``, cells outside the building's fence that the map has
        seen are OCCUPIED (out of bounds); unseen ones stay UNKNOWN."""
        return self._policy_state

    def observed_map_state(self) -> torch.Tensor:
        """(B, H, W) uint8 codes of the map as the mapper built it, without the fence (the reconstruction that
        the Chamfer distance measures; coverage scores the same map unless :attr:`scores_true_sensor`)."""
        return self._state

    def _refresh_map_codes(self) -> None:
        """Cache the map's codes (raw, and fenced for the policies); the maps change only at keyframes and resets."""
        self._state = self.map.state()
        self._scored_state = self._state if self.truth_map is None else self.truth_map.state()
        self._policy_state = self._state
        if self.cfg.fence_to_interior:
            out_of_bounds = ~self.gt.fence & code_not_equals(self._state, UNKNOWN)
            self._policy_state = set_codes_where(out_of_bounds, OCCUPIED, self._state)

    def planner_traversable(self, narrow: bool = False) -> torch.Tensor:
        """(B, H, W) bool: the cells the planner may route through (what policies should plan on); with
        ``narrow``, those of its second search at the drone radius alone (the first's when that is off)."""
        return planner_cells_of(self.map_state(), self.believed_cells(), self.cfg, narrow)

    def observe_from(self, xy: torch.Tensor, yaw: torch.Tensor) -> None:
        """Privileged: put every env's rig at world ``xy`` (B, 2) / ``yaw`` (B,) and fuse one keyframe there.

        No planning, collision check, budget or reward: this is for oracle sweeps and scene checks
        (:mod:`gleam_ms.tools.scene_check`), which ask what the maps hold after seeing from given places.
        """
        self.agent_xy = torch.as_tensor(xy, dtype=torch.float32, device=self.device).reshape(self.num_envs, 2)
        self.agent_yaw = torch.as_tensor(yaw, dtype=torch.float32, device=self.device).reshape(self.num_envs)
        self._move_rig()
        self.episode.dirty[:] = True
        self._integrate_keyframe()

    def target_voxels_seen_from(self, xy: torch.Tensor, yaw: torch.Tensor) -> list[torch.Tensor]:
        """Privileged: per env, the 3D target voxels (sorted flat indices into the env's voxel block) that the
        cameras at world ``xy`` (B, 2) / ``yaw`` (B,) would hit; the episode is left as it was
        (:mod:`gleam_ms.tasks.view_sweep`). For the oracle explorer's view sets, never for honest policies."""
        from gleam_ms.tasks.view_sweep import target_voxels_seen_from

        return target_voxels_seen_from(self, xy, yaw)

    def keyframe_rays(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """The rays of the latest keyframe, as the mapper fused them (for policies with their own maps).

        Returns:
            depth_m (B, 4, H, W) float32 metres (0 = no return), intrinsic (B, 4, 3, 3) OpenCV matrices and
            cam2world (B, 4, 4, 4) OpenGL camera-to-world poses (the believed ones under pose noise): the
            arguments of :func:`gleam_ms.ops.depth.depth_to_points`.
        """
        if self._keyframe_rays is None:
            raise RuntimeError("no keyframe fused yet: call env.reset() before keyframe_rays()")
        return self._keyframe_rays

    def scene_ground_truths(self) -> list:
        """Privileged: each env's own :class:`~gleam_ms.core.scene.SceneGroundTruth` (unpadded, in env order), as
        ``env.gt`` stacks them; for supervision targets and oracle checks, never for policies at test time."""
        return list(self._env_ground_truths)

    def agent_cells(self) -> torch.Tensor:
        """(B, 2) long global-map cells of the agents (their true poses)."""
        return self._cell_of(self.agent_xy)

    @property
    def plans_in_belief(self) -> bool:
        """Whether the agent acts from a believed pose that differs from its true one: the "observation" noise
        model with pose noise on. Its map was fused at believed poses, so it decodes goals, plans and crops its
        egocentric map there, and the drone flies the planned displacement from its true pose."""
        return self.cfg.pose_noise_model == "observation" and self.cfg.pose_noise_std_m > 0

    @property
    def believed_xy(self) -> torch.Tensor:
        """(B, 2) where the agents believe they are: what policies plan from (:attr:`agent_xy` unless
        :attr:`plans_in_belief`)."""
        if not self.plans_in_belief:
            return self.agent_xy
        return self.pose_noise.apply_to_pose(self.agent_xy, self.agent_yaw)[0]

    @property
    def believed_yaw(self) -> torch.Tensor:
        """(B,) the headings the agents believe (:attr:`agent_yaw` unless :attr:`plans_in_belief`)."""
        if not self.plans_in_belief:
            return self.agent_yaw
        return self.pose_noise.apply_to_pose(self.agent_xy, self.agent_yaw)[1]

    def believed_cells(self) -> torch.Tensor:
        """(B, 2) long global-map cells of :attr:`believed_xy`, the cells policies plan from."""
        return self._cell_of(self.believed_xy)
