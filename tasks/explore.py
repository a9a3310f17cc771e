"""``GLEAM-Explore-v0``: a Crazyflie with four depth cameras maps a multi-room indoor scene.

The task is ManiSkill's life-cycle around the simulator-free explorer core (:mod:`gleam_ms.explorer`): it loads the
scene and the camera rig, starts episodes, renders four depth images per keyframe and hands them to the core, and
turns the core's state into observations, rewards and ends. Policies see it through
:meth:`GleamExploreEnv.policy_view`; the human-facing frames come from :mod:`gleam_ms.tasks.rendering`, the state
dict from :mod:`gleam_ms.tasks.state_io`.
"""

from __future__ import annotations

import functools
from functools import cached_property
from typing import Optional, Sequence, Union

import gymnasium as gym
import numpy as np
import torch
from gymnasium.vector.utils import batch_space

from mani_skill.envs.sapien_env import BaseEnv
from mani_skill.utils import common, gym_utils
from mani_skill.utils.registration import register_env
from mani_skill.utils.structs.types import SimConfig

from gleam_ms.core.config import ExploreConfig
from gleam_ms.core.scene import Scene
from gleam_ms.explorer import Explorer, ExplorerView, PrivilegedInputs, ViewHost
from gleam_ms.explorer.state import EpisodeState, ExplorerField, expose_episode_fields
from gleam_ms.registration import ENV_ID
from gleam_ms.scene_builders.catalog import SceneSource, resolve_scenes
from gleam_ms.scene_builders.ground_truth import env_ground_truth_config
from gleam_ms.scene_builders.scene_tensors import EnvGroundTruth, stack_ground_truth
from gleam_ms.tasks import batching, depth_rig, obs_modes, state_io, view_sweep
from gleam_ms.tasks.batching import batch_action
from gleam_ms.tasks.rendering import TaskRenderer
from gleam_ms.tasks.sapien_scene import GleamSceneBuilder, pick_scene_idxs

CONTROL_MODES = batching.CONTROL_MODES


@register_env(ENV_ID, max_episode_steps=50)
@expose_episode_fields
class GleamExploreEnv(BaseEnv, ViewHost):
    """**Task Description:**
    A floating Crazyflie 2.1 with four depth cameras (yaw 0/90/180/270 deg, 256 x 256, 90 deg FOV by default)
    explores a multi-room indoor scene at a fixed flight height (1.5 m). Each step the policy picks a long-term
    goal; the agent plans a path through cells its own map knows to be free, flies it, and takes one keyframe of
    four depth images at the goal, fused into a global log-odds occupancy map (the explorer core,
    :mod:`gleam_ms.explorer`).

    **Observation** (``obs_mode="state_dict"``): ``agent/pose_history`` (K, 3) float32 poses of the last K keyframes
    relative to the current one (forward m, left m, yaw rad; zeros before the start) and ``extra/ego_map``
    (128, 128) uint8 heading-aligned map at 0.1 m (codes of :mod:`gleam_ms.core.constants`; the agent in cell
    (64, 64), rows forward, columns left). ``depth`` adds the four int16-millimetre images; ``state``,
    ``sensor_data``, ``pointcloud`` and ``none`` are ManiSkill's (tasks/obs_modes.py).

    **Action** (``control_mode``): ``goal_se2`` (default, the paper's) Box(-1, 1, (3,)) scaled to (forward, left,
    turn) = (6.4 m, 6.4 m, pi); ``goal_cell`` Discrete(128 * 128), a cell of the egocentric map. Out-of-range
    actions are clipped; NaN or inf raise; an unbatched action applies to every env.

    **Reward** (``"dense"``): 100 x coverage gain, -1 on a collision or a rejected goal (the agent stays), +1 when
    the episode ends with coverage > 0.75.

    **Randomizations:** the scene (one of ``scenes`` per env; on CPU a reset draws anew with probability
    ``scene_update_prob``); the start pose, uniform over the eroded navigable area with a uniform heading (fixed
    with ``reset(options={"start_pose": (x, y, yaw)})``).

    **Success Conditions:** coverage (2D layout cells at flight height observed as occupied) >= 0.90.

    **Fail Conditions:** the planned path touches the real geometry (privileged check); optionally stagnation
    (under 1 point of coverage over ``stagnation_keyframes`` keyframes).

    Every field of :class:`~gleam_ms.explorer.state.EpisodeState` is an attribute (``env.agent_xy``, ``env.coverage``).
    """

    SUPPORTED_ROBOTS = ["none"]
    SUPPORTED_OBS_MODES = obs_modes.OBS_MODES  # tasks/obs_modes.py
    SUPPORTED_REWARD_MODES = ("dense", "none")
    metadata = {**BaseEnv.metadata, "render_fps": 4}  # one frame per keyframe, as the videos (docs/video.md)
    CAMERA_NAMES = tuple(f"depth_cam_{i}" for i in range(4))
    explorer: Explorer
    """The explorer core of every env (maps, belief, planner, coverage); rebuilt with the scenes."""
    episode: EpisodeState
    """Every env's episode buffers (``explorer.state``)."""
    gt: EnvGroundTruth
    """The scenes' ground truth, stacked: the real geometry flights are checked against (privileged)."""

    def __init__(self, *args, robot_uids: str = "none", scenes: Union[str, Sequence[str]] = "default",
                 config: Union[ExploreConfig, dict, None] = None, control_mode: Optional[str] = None,
                 drone_visual_scale: float = 1.0, **kwargs):
        self.cfg = ExploreConfig.from_kwargs(config, kwargs)
        control_mode = batching.check_task_arguments(control_mode, kwargs.get("obs_mode"), robot_uids)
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
        self._depth_cache: Optional[dict] = None
        self._views: dict[bool, ExplorerView] = {}
        self.renderer = TaskRenderer(self)
        self._control_mode_name = control_mode
        kwargs.setdefault("reconfiguration_freq", 0)
        super().__init__(*args, robot_uids="none", control_mode=control_mode, **kwargs)
        # robot_uids="none" leaves BaseEnv without an action space; it is ours to set (public attributes). BaseEnv's
        # private _orig_single_action_space is read only by BaseEnv._step_action, which this task replaces.
        self.single_action_space = batching.action_space(control_mode, self.cfg.ego_map_size)
        self.action_space = batch_space(self.single_action_space, self.num_envs)

    # ------------------------------------------------------------------ configuration
    @property
    def _default_sim_config(self):
        # No dynamics are integrated: one physx step per env step, sub-scenes far apart.
        return SimConfig(sim_freq=20, control_freq=20, spacing=60)

    @property
    def _default_sensor_configs(self):
        return depth_rig.camera_configs(self.cfg, self.CAMERA_NAMES, self.rig)

    @property
    def _default_human_render_camera_configs(self):
        return self.renderer.camera_config()

    @property
    def control_mode(self) -> str:
        return self._control_mode_name

    # ------------------------------------------------------------------ scene
    def _scene(self, idx: int) -> Scene:
        if idx not in self._loaded_scenes:
            self._loaded_scenes[idx] = self.scene_sources[idx].load(gt_config=self.gt_config)
        return self._loaded_scenes[idx]

    def _load_scene(self, options: dict):
        self.scene_idxs = pick_scene_idxs(options.get("build_config_idxs"), self.num_envs, len(self.scene_sources),
                                          self._batched_episode_rng)
        used = sorted(set(self.scene_idxs))
        self.scene_builder = GleamSceneBuilder(self, [self._scene(i) for i in used])
        self.scene_builder.build([used.index(i) for i in self.scene_idxs])
        self.rig, self.drone = depth_rig.build_rig(self.scene, self.cfg.flight_height_m, self.drone_visual_scale)
        self._hidden_objects.append(self.drone)  # never the rig: hiding moves actors on GPU

    def _setup_sensors(self, options: dict):
        super()._setup_sensors(options)
        self.renderer.fit_camera()

    def _clear(self):
        # BaseEnv._clear's gc.collect() only frees the old ManiSkillScene (on GPU: its PhysX system
        # and every sub-scene's render buffers) when nothing of ours still points into it.
        self.rig = self.drone = self.scene_builder = None
        self._sensor_configs, self._agent_sensor_configs = {}, {}  # their cameras' mount is the rig
        self.__dict__.pop("segmentation_id_map", None)  # cached_property holding the old actors
        self._depth_cache = None  # on GPU the images may be views of the old render buffers
        super()._clear()

    def _after_reconfigure(self, options: dict):
        """(Re)build the explorer core for the scenes just built."""
        cfg = self.cfg
        scenes = [self._scene(i) for i in self.scene_idxs]
        gts = [s.ground_truth for s in scenes]
        self.gt = stack_ground_truth(gts, coverage_protocol=cfg.coverage_protocol, drone_radius_m=cfg.drone_radius_m,
                                     device=self.device, geometries=[s.geometry for s in scenes],
                                     height_band_m=cfg.height_band_m)
        self._scene_digests = torch.stack([state_io.scene_digest(gt) for gt in gts]).to(self.device)
        self.explorer = Explorer(cfg, self.gt, gts, control_mode=self._control_mode_name)
        self.episode = self.explorer.state
        self._depth_cache, self._views = None, {}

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
        out = super().reset(seed=seed, options=options)
        self.renderer.on_reset(options.get("env_idx"))
        return out

    def _initialize_episode(self, env_idx: torch.Tensor, options: dict):
        with torch.device(self.device):
            start = options.get("start_pose")
            if start is not None:
                xy, yaw = self.explorer.given_starts(env_idx, start, self.gt.collision)
            else:
                # The per-env numpy RNG makes starts independent of num_envs and of CPU vs GPU.
                xy, yaw = self.explorer.sample_starts(env_idx, self.gt.start_cells[env_idx],
                                                      self.gt.start_counts[env_idx],
                                                      self._batched_episode_rng[env_idx.cpu().numpy()])
            self.explorer.reset(env_idx, xy, yaw)
            depth_rig.set_rig_pose(self, self.agent_xy, self.agent_yaw, env_idx)

    def _move_rig(self, xy: Optional[torch.Tensor] = None, yaw: Optional[torch.Tensor] = None) -> None:
        """Put every env's rig and drone at the agent pose (or at ``xy`` (B, 2) / ``yaw`` (B,), for a privileged
        view sweep), pushed to PhysX's buffers on GPU."""
        depth_rig.move_rig(self, self.agent_xy if xy is None else xy, self.agent_yaw if yaw is None else yaw)

    # ------------------------------------------------------------------ step
    def _step_action(self, action):
        if self.rig is None:  # _clear() dropped the scene: close() was called
            raise RuntimeError(f"this {ENV_ID} env is closed: make a new one with gym.make to step again")
        batching.check_budget(self._elapsed_steps, self.episode_budget)
        action = batch_action(action, self._control_mode_name, self.num_envs, self.cfg.ego_map_size ** 2,
                              device=self.device)
        self.explorer.move(action, self.gt.collision)
        self._before_control_step()
        self._move_rig()
        self._after_control_step()
        return action

    def _after_control_step(self):
        super()._after_control_step()
        self.renderer.on_step()

    # ------------------------------------------------------------------ sensing
    def _render_rays(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Render at the rig's poses (caching the images): true depth_m, intrinsic and cam2world, no noise."""
        self._depth_cache, rays = depth_rig.render_rays(self, self.CAMERA_NAMES)
        return rays

    def _fuse_pending_keyframe(self) -> None:
        """Render and fuse the keyframe of every env that moved (or started) since the last one.

        Lazy because a reset or a move only *places* the rig: ManiSkill renders sensors after
        ``_initialize_episode`` / ``_step_action`` return, and then asks ``evaluate()`` (info, reward) before
        ``_get_obs_*`` (observation). Whichever asks first renders; the other finds nothing pending, so one
        keyframe is rendered once per step.
        """
        if self.episode.dirty.any():
            self.explorer.integrate(*self._render_rays())

    def evaluate(self) -> dict:
        self._fuse_pending_keyframe()
        return self.explorer.outcome()

    # ------------------------------------------------------------------ observations
    def _get_obs_agent(self):
        return dict(pose_history=self.explorer.relative_pose_history())

    def _get_obs_extra(self, info: dict):
        self._fuse_pending_keyframe()
        extra = dict(ego_map=self.explorer.ego_map())
        if self.cfg.observe_goal_mask:  # the goals a goal_cell policy may choose, for heads that mask with it
            extra["goal_mask"] = self.explorer.goal_mask().reshape(extra["ego_map"].shape).to(torch.uint8)
        if self.cfg.observe_coarse_map:  # the whole map at a coarse scale, beyond the egocentric crop
            extra["coarse_map"] = self.explorer.coarse_map()
        return extra

    def _get_obs_sensor_data(self, apply_texture_transforms: bool = True) -> dict:
        # The keyframe's images, as fused (_fuse_pending_keyframe); rendered here only if nothing cached them.
        self._fuse_pending_keyframe()
        if self._depth_cache is None:
            self._depth_cache = depth_rig.capture_depth(self, self.CAMERA_NAMES)
        return obs_modes.sensor_data(self._obs_mode, self._sensors, self.CAMERA_NAMES, self._depth_cache)

    def _flatten_raw_obs(self, obs):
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

    # ------------------------------------------------------------------ state
    def get_state_dict(self):
        """The actors' poses and, under ``"task"``, every env's whole episode (tasks/state_io.py)."""
        return state_io.task_state_dict(self)

    def set_state_dict(self, state: dict, env_idx: Optional[torch.Tensor] = None):
        """Restore a :meth:`get_state_dict` (rows ``env_idx``): stepping on is then as if never having left."""
        state_io.restore_task_state_dict(self, state, env_idx, BaseEnv.set_state_dict)

    # ------------------------------------------------------------------ reward
    def compute_dense_reward(self, obs, action: torch.Tensor, info: dict):
        cfg = self.cfg
        # As in the reference code, a colliding step earns no coverage reward for what it saw.
        reward = cfg.coverage_reward_scale * info["coverage_gain"] * (~info["collision"]).float()
        reward = reward + cfg.collision_penalty * (info["collision"] | info["goal_penalty"]).float()
        at_budget = self.elapsed_steps >= self.episode_budget if self.episode_budget is not None else False
        bonus = (info["success"] | info["fail"] | at_budget) & (info["coverage"] > cfg.termination_bonus_coverage)
        return reward + cfg.termination_bonus * bonus.float()

    def compute_normalized_dense_reward(self, obs, action: torch.Tensor, info: dict):
        return self.compute_dense_reward(obs, action, info) / self.cfg.coverage_reward_scale

    # ------------------------------------------------------------------ policies and tools
    def policy_view(self, privileged: bool = False) -> ExplorerView:
        """What a policy may read (:class:`~gleam_ms.explorer.view.ExplorerView`); ``privileged`` adds the
        ground-truth handle, for policies that declare ``privileged = True``."""
        if privileged not in self._views:
            self._views[privileged] = ExplorerView(self.explorer, lambda: self.single_observation_space,
                                                   lambda: self.single_action_space,
                                                   self.privileged_inputs if privileged else None)
        return self._views[privileged]

    def privileged_inputs(self) -> PrivilegedInputs:
        """Privileged: the scenes' ground truth, for the oracle and training rewards (never an honest policy)."""
        return PrivilegedInputs(self.gt, self.explorer.scene_ground_truths,
                                [self.scene_sources[i].name for i in self.scene_idxs], self.surface_coverage,
                                functools.partial(view_sweep.target_voxels_seen_from, self))

    def observe_from(self, xy: torch.Tensor, yaw: torch.Tensor) -> None:
        """Privileged: put every env's rig at world ``xy`` (B, 2) / ``yaw`` (B,) and fuse one keyframe there, with
        no planning, collision check, budget or reward (oracle sweeps and scene checks)."""
        self.explorer.place(xy, yaw)
        self._move_rig()
        self.explorer.integrate(*self._render_rays())

    # The explorer's public state, where ManiSkill users look for it (gleam_ms/explorer/core.py says what each is).
    map_state = ExplorerField("map_state", "() -> (B, H, W) uint8 the policies' map codes.")
    observed_map_state = ExplorerField("observed_map_state", "() -> (B, H, W) uint8 the map without the fence.")
    believed_xy = ExplorerField("believed_xy", "(B, 2) where the agents believe they are.")
    believed_yaw = ExplorerField("believed_yaw", "(B,) the headings they believe.")
    believed_cells = ExplorerField("believed_cells", "() -> (B, 2) the map cells of the believed poses.")
    agent_cells = ExplorerField("agent_cells", "() -> (B, 2) the map cells of the true poses.")
    ego_map = ExplorerField("ego_map", "() -> (B, S, S) uint8 the observation's egocentric map.")
    pose_noise = ExplorerField("belief.noise", "The pose-noise model's state.")
    surface_coverage = ExplorerField("coverage.surface", "Privileged: the scored 3D voxel grid.")
    surface_reconstruction = ExplorerField("coverage.mapped_surface", "The voxels the mapper's own inputs hit.")

    def keyframe_rays(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """The rays of the latest keyframe as the mapper fused them (:data:`gleam_ms.explorer.KeyframeRays`)."""
        return self.policy_view().keyframe_rays()

    def scene_ground_truths(self) -> list:
        """Privileged: each env's own :class:`~gleam_ms.core.scene.SceneGroundTruth` (unpadded, in env order)."""
        return list(self.explorer.scene_ground_truths)

    def render_rgb_array(self, camera_name: str = None):
        frame = self.renderer.frame(camera_name)
        return super().render_rgb_array(camera_name) if frame is None else frame
