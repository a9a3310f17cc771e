"""Human-facing rendering of GLEAM-Explore-v0 (bird's-eye view and map panels), composed into the task.

``env.render()`` (``render_mode="rgb_array"``) returns one composed frame per env, ``(B, H, W, 3)`` uint8
torch (layout: :func:`gleam_ms.presentation.drawing.compose_frame`):

* an **orthographic bird's-eye render** of the env's own scene (image right = +x, image up = +y), the
  ceiling cut away by the near plane (it lies inside the ceiling slab: the slab's top face is clipped
  and its underside is back-facing, so walls keep their tops), the Crazyflie model at its pose, the
  trajectory flown so far and the current goal drawn over it;
* the **global map** (unknown / free / occupied / frontier) resampled to the same view, pixel-aligned
  with the render, with the trajectory, the last planned path, the agent and its goal;
* the **egocentric map** of the observation (forward up) and the **four depth images**;
* a header with the scene, keyframe count, coverage and path length.

``env.renderer.render_envs`` narrows the frames to a subset of envs (videos of 64 envs). ``RecordEpisode`` and
``env.render()`` pick this up automatically. The render camera's size and shader
come from ManiSkill's overrides, e.g. ``gym.make(..., human_render_camera_configs=dict(width=384,
height=384, shader_pack="minimal"))``.

The task owns one :class:`TaskRenderer` (``env.renderer``). It keeps its own per-env trajectory (the flown
paths) when a render mode is set, updated from the task's ``reset`` and ``_after_control_step`` hooks. Nothing it
does changes observations, rewards or the simulator state seen by the depth cameras.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Optional

import numpy as np
import torch
from mani_skill.envs.sapien_env import BaseEnv
from mani_skill.sensors.camera import CameraConfig
from mani_skill.utils import sapien_utils
from mani_skill.utils.structs.pose import Pose

from gleam_ms.presentation import drawing as vis
from gleam_ms.tasks.batching import rig_pose_rows

if TYPE_CHECKING:
    from gleam_ms.tasks.explore import GleamExploreEnv

RENDER_CAMERA = "render_camera"
_EYE_CLEARANCE_M = 2.0


class TaskRenderer:
    """The bird's-eye render camera, the composed ``render_rgb_array`` frames and fly-through frames of a task.

    ``env`` is the :class:`~gleam_ms.tasks.explore.GleamExploreEnv` it draws; it reads the task's public state
    (poses, maps, counters, the latest depth images) and its scene, and writes nothing the task's cameras,
    observations or rewards see. The task calls :meth:`camera_config`, :meth:`fit_camera`, :meth:`on_reset`,
    :meth:`on_step` and :meth:`frame` from ManiSkill's hooks.
    """

    def __init__(self, env: "GleamExploreEnv") -> None:
        self.env = env
        self._init_state()

    force_tracking: bool = False
    """Keep the trajectory even without a render mode (video recorders that render on demand)."""

    def _init_state(self) -> None:
        """The renderer's own state, made before ``BaseEnv.__init__`` (which builds the scenes and the cameras)."""
        self._render_traces: list[list[np.ndarray]] = []
        """Per env: the chunks of the drawn trajectory, one per step (the start point first)."""
        self._render_last_flight: list[Optional[np.ndarray]] = []
        """Per env: the points of the last step's flight (fly-through frames), None after a reset."""
        self._render_side_cache: dict = {}
        """The side panels of the current and the previous step (:meth:`_render_side_for_keyframe`)."""
        self._render_map_index_cache: Optional[tuple] = None
        """(key, pixel -> map cell index) of the map panel (:meth:`_render_map_index`)."""
        self._birdseye_view: Optional[vis.TopDownView] = None
        """World <-> pixel mapping of the bird's-eye camera; None until the cameras are set up."""

    RENDER_CAMERA = RENDER_CAMERA
    render_size: int = 512
    """Default edge of the square bird's-eye render in pixels (the frame is (S + S/16) x 2.5 S)."""
    render_view_margin: float = 0.04
    """Relative margin around a scene's footprint in the bird's-eye view."""
    render_depth_max_m: float = 8.0
    """Depth mapped to the brightest colour of the depth panels."""
    render_shader_pack: str = "minimal"
    """Shader of the bird's-eye camera. Looking straight down, the lit ``default`` shader looks almost the same
    as the unlit ``minimal`` one and its camera costs about 2.5x as much on CPU (see docs/video.md)."""
    render_background = None
    """An RGB colour to replace the empty (pure black with the ``minimal`` shader) background of the bird's-eye
    render, or None to keep it (saves a pass over the image)."""
    render_envs: Optional[tuple[int, ...]] = None
    """The envs whose frames ``render()`` composes, in this order (None: all). Videos of many envs record a
    few (:func:`gleam_ms.tools.video_layout.video_envs`); the simulator and the maps still run for every env."""

    # ------------------------------------------------------------------ camera
    def _render_scene_geometries(self) -> list:
        """The SceneGeometry of every env (env order)."""
        return [self.env._scene(i).geometry for i in self.env.scene_idxs]

    def _birdseye_layout(self) -> tuple[torch.Tensor, torch.Tensor, float, torch.Tensor]:
        """Per env: footprint min/max xy (B, 2) each, the eye height, and the clip-plane heights (B,)."""
        geoms = self._render_scene_geometries()
        bounds = np.stack([np.asarray(g.bounds, np.float64) for g in geoms])  # (B, 2, 3)
        clip = np.array([vis.ceiling_clip_height(g.boxes, g.box_kinds, g.bounds, g.metadata) for g in geoms])
        eye = float(max(bounds[:, 1, 2].max(), clip.max()) + _EYE_CLEARANCE_M)
        return (torch.as_tensor(bounds[:, 0, :2], dtype=torch.float32),
                torch.as_tensor(bounds[:, 1, :2], dtype=torch.float32), eye,
                torch.as_tensor(clip, dtype=torch.float32))

    def camera_config(self) -> CameraConfig:
        """The bird's-eye camera (the task's ``_default_human_render_camera_configs``)."""
        lo, hi, eye, _ = self._birdseye_layout()
        centre = (lo + hi) / 2
        if centre.shape[0] > 1 and not torch.allclose(centre, centre[:1].expand_as(centre)):
            eye_xyz = torch.cat([centre, torch.full((len(centre), 1), eye)], 1)
            target = torch.cat([centre, torch.zeros(len(centre), 1)], 1)
            up = torch.tensor([[0.0, 1.0, 0.0]]).expand(len(centre), 3).contiguous()
            pose = sapien_utils.look_at(eye_xyz, target, up=up)  # one pose per sub-scene
        else:
            c = centre[0].tolist()
            pose = sapien_utils.look_at([c[0], c[1], eye], [c[0], c[1], 0.0], up=[0, 1, 0])
        # fov only matters until _setup_sensors switches the cameras to orthographic projection.
        extent = float((hi - lo).max())
        s = self.render_size
        return CameraConfig(RENDER_CAMERA, pose, s, s, fov=2 * math.atan(0.55 * extent / eye), near=0.1,
                            far=eye + 1.0, shader_pack=self.render_shader_pack)

    def fit_camera(self) -> None:
        """Switch the bird's-eye camera to an orthographic view of the scenes (after ManiSkill set up sensors)."""
        camera = self.env._human_render_cameras.get(RENDER_CAMERA)
        if camera is None:
            return
        lo, hi, eye, clip = self._birdseye_layout()
        cams = camera.camera._render_cameras
        width, height = int(cams[0].width), int(cams[0].height)
        view = vis.TopDownView.fit(lo, hi, width, height, margin=self.render_view_margin)
        if len(cams) != view.half_height_m.shape[0]:  # one camera shared by all envs
            view = vis.TopDownView.fit(lo.min(0, keepdim=True), hi.max(0, keepdim=True), width, height,
                                       margin=self.render_view_margin)
        for k, cam in enumerate(cams):
            near = max(eye - float(clip[min(k, len(clip) - 1)]), 1e-3)
            cam.set_orthographic_parameters(near, eye + 1.0, float(view.half_height_m[min(k, len(view.half_height_m) - 1)]))
        self._birdseye_view = vis.TopDownView(view.centre_xy.to(self.env.device), view.half_height_m.to(self.env.device),
                                              width, height)
        self._birdseye_eye_height_m = eye

    @property
    def birdseye_view(self) -> vis.TopDownView:
        """World <-> pixel mapping of the bird's-eye render (and of the global-map panel)."""
        view = self._birdseye_view
        if view.centre_xy.shape[0] == 1 and self.env.num_envs > 1:
            view = vis.TopDownView(view.centre_xy.expand(self.env.num_envs, 2), view.half_height_m.expand(self.env.num_envs),
                                   view.width, view.height)
        return view

    # ------------------------------------------------------------------ trajectory kept for rendering
    @property
    def _render_tracking(self) -> bool:
        return self.env.render_mode is not None or self.force_tracking

    def _render_trace_reset(self, env_idx: Optional[torch.Tensor] = None) -> None:
        """Start the drawn trajectory of ``env_idx`` (all when None) at the current poses."""
        b = self.env.num_envs
        if len(self._render_traces) != b:
            self._render_traces = [[] for _ in range(b)]
            self._render_last_flight = [None] * b
        idx = range(b) if env_idx is None else [int(i) for i in torch.as_tensor(env_idx).reshape(-1).tolist()]
        xy = self.env.agent_xy.detach().cpu().numpy()
        for k in idx:
            self._render_traces[k] = [xy[k:k + 1].astype(np.float32)]
            self._render_last_flight[k] = None
        self._render_side_cache = {}

    def _render_trace_step(self) -> None:
        """Append each env's flight of this step (path cells from the previous to the new pose)."""
        if len(self._render_traces) != self.env.num_envs:
            self._render_trace_reset()
        cell = self.env.cfg.map_cell_size_m
        prev = self.env.pose_history[:, 0, :2].detach().cpu().numpy()
        new = self.env.agent_xy.detach().cpu().numpy()
        origin = self.env.gt.origin_xy.detach().cpu().numpy()
        lengths = self.env.last_path_lengths.detach().cpu().numpy()
        paths = self.env.last_path.detach().cpu().numpy() if self.env.last_path.shape[1] else None
        for k in range(self.env.num_envs):
            if np.abs(new[k] - prev[k]).max() < 1e-6 and (paths is None or lengths[k] <= 1):
                # stayed (goal rejected): one chunk per step all the same, so fly-throughs replace the right one
                self._render_traces[k].append(new[k:k + 1].astype(np.float32))
                self._render_last_flight[k] = np.stack([prev[k], new[k]]).astype(np.float32)
                continue
            pts = [prev[k:k + 1]]
            if paths is not None and lengths[k] > 1:
                cells = paths[k, :lengths[k]]
                centres = origin[k] + (cells + 0.5) * cell
                new_cell = np.floor((new[k] - origin[k]) / cell).astype(np.int64)
                hit = np.nonzero((cells == new_cell).all(-1))[0]
                end = int(hit[0]) if len(hit) else len(cells) - 1
                pts.append(centres[1:end])
            pts.append(new[k:k + 1])
            flight = np.concatenate(pts).astype(np.float32)
            self._render_traces[k].append(flight[1:])
            self._render_last_flight[k] = flight

    def on_reset(self, env_idx=None) -> None:
        """The task reset envs ``env_idx`` (all when None): start their drawn trajectories."""
        if self._render_tracking and self.env.episode is not None:
            full = env_idx is None or len(env_idx) == self.env.num_envs
            self._render_trace_reset(None if full else env_idx)

    def on_step(self) -> None:
        """The task moved every env: add the flights to the drawn trajectories."""
        if self._render_tracking and self.env.episode is not None:
            self._render_trace_step()

    def _render_trajectories(self, upto: Optional[list] = None) -> list:
        """Per env (N, 2) world points of the trajectory so far (``upto[k]`` replaces the last flight)."""
        if len(self._render_traces) != self.env.num_envs:
            self._render_trace_reset()
        out = []
        for k, chunks in enumerate(self._render_traces):
            if upto is not None and upto[k] is not None and len(chunks) > 1:
                chunks = chunks[:-1] + [upto[k]]
            out.append(np.concatenate(chunks) if chunks else None)
        return out

    # ------------------------------------------------------------------ composition
    def _render_world_polylines(self, img: torch.Tensor, view: vis.TopDownView, lines: list, color,
                                thickness: float) -> None:
        pts, lengths = vis.pad_polylines(lines, device=img.device)
        vis.draw_polylines(img, view.world_to_pixel(pts), lengths, color, thickness)

    def _render_overlay_birdseye(self, bev: torch.Tensor, trajectories: list, agent_xy: torch.Tensor) -> torch.Tensor:
        view = self.birdseye_view
        s = view.height
        thick = max(2.0, s / 220)
        self._render_world_polylines(bev, view, trajectories, vis.COLORS["trajectory"], thick)
        starts = [t[:1] if t is not None and len(t) else None for t in trajectories]
        start_pts, n = vis.pad_polylines(starts, device=bev.device)
        away = (start_pts[:, 0] - agent_xy.to(bev.device).float()).norm(dim=-1) > 0.3  # don't cover the drone
        vis.draw_markers(bev, view.world_to_pixel(start_pts[:, 0]), vis.COLORS["start"], thick + 1, mask=(n > 0) & away)
        goal_uv = view.world_to_pixel(self.env.goal_xy.to(bev.device).float())
        moving = (self.env.goal_xy - agent_xy.to(self.env.goal_xy.device)).norm(dim=-1) > 1e-3
        vis.draw_markers(bev, goal_uv, vis.COLORS["goal"], max(6.0, s / 60), kind="ring", mask=moving.to(bev.device))
        return bev

    def _render_side_panels(self) -> dict:
        """Map, ego-map, depth and header images of the current keyframe (no bird's-eye)."""
        from gleam_ms.ops.frontier import frontier_mask
        from gleam_ms.core.constants import FRONTIER

        view = self.birdseye_view
        device = self.env.agent_xy.device
        cfg = self.env.cfg
        s = view.height
        state = self.env.map_state()
        codes = torch.where(frontier_mask(state, cfg.frontier_variant), torch.full_like(state, FRONTIER), state)
        panel_codes = vis.map_in_view(codes, self.env.gt.origin_xy, cfg.map_cell_size_m, view, index=self._render_map_index(view))
        map_rgb = vis.map_codes_to_rgb(panel_codes)
        thick = max(2.0, s / 220)
        # last planned path (cell centres), the trajectory, the agent and its goal
        path_lines = []
        if self.env.last_path.shape[1]:
            paths = self.env.last_path.detach().cpu().numpy()
            lengths = self.env.last_path_lengths.detach().cpu().numpy()
            origin = self.env.gt.origin_xy.detach().cpu().numpy()
            for k in range(self.env.num_envs):
                path_lines.append(origin[k] + (paths[k, :lengths[k]] + 0.5) * cfg.map_cell_size_m
                                  if lengths[k] > 1 else None)
        else:
            path_lines = [None] * self.env.num_envs
        self._render_world_polylines(map_rgb, view, path_lines, vis.COLORS["path"], thick + 1)
        self._render_world_polylines(map_rgb, view, self._render_trajectories(), vis.COLORS["trajectory"], thick)
        agent_uv = view.world_to_pixel(self.env.agent_xy.float())
        vis.draw_markers(map_rgb, agent_uv, vis.COLORS["agent"], max(4.0, s / 80), heading=self.env.agent_yaw)
        moving = (self.env.goal_xy - self.env.agent_xy).norm(dim=-1) > 1e-3
        vis.draw_markers(map_rgb, view.world_to_pixel(self.env.goal_xy.float()), vis.COLORS["goal"], max(6.0, s / 60),
                         kind="ring", mask=moving)
        vis.label_panel(map_rgb, "global map", font_size=max(10, s // 32))

        ego_rgb = vis.fit_image(vis.map_codes_to_rgb(vis.ego_map_image(self.env.ego_map())), s // 2, s // 2)
        half = torch.full((self.env.num_envs, 2), s / 4.0, device=device)
        vis.draw_markers(ego_rgb, half, vis.COLORS["agent"], max(3.0, s / 100),
                         heading=torch.full((self.env.num_envs,), math.pi / 2, device=device))
        vis.label_panel(ego_rgb, "ego map", font_size=max(9, s // 40))

        depth = []
        cache = self.env._depth_cache or {}
        for name in self.env.CAMERA_NAMES:
            if name in cache:
                d = cache[name]["depth"]
                stride = max(1, d.shape[1] // max(1, s // 4))
                depth.append(vis.depth_to_rgb(d, max_depth_m=min(self.render_depth_max_m, cfg.camera_far_m),
                                              stride=stride))
            else:
                depth.append(torch.zeros((self.env.num_envs, s // 4, s // 4, 3), dtype=torch.uint8, device=device))
        return dict(map=map_rgb, ego=ego_rgb, depth=depth, header=self._render_header(s // 16 + (s // 16) % 2,
                                                                                      s * 2 + s // 2))

    def _render_map_index(self, view: vis.TopDownView) -> torch.Tensor:
        """Cached pixel -> global-map cell index of the map panel (changes only with the scene or the view)."""
        origin = self.env.gt.origin_xy
        key = (tuple(self.env.gt.shape), origin.detach().cpu().numpy().tobytes(), view.centre_xy.detach().cpu().numpy().tobytes(),
               view.half_height_m.detach().cpu().numpy().tobytes(), view.width, view.height)
        cached = self._render_map_index_cache
        if cached is None or cached[0] != key:
            cached = (key, vis.map_view_index(self.env.gt.shape, origin, self.env.cfg.map_cell_size_m, view))
            self._render_map_index_cache = cached
        return cached[1]

    def _render_header(self, height: int, width: int) -> torch.Tensor:
        names = [g.name for g in self._render_scene_geometries()] or ["scene"] * self.env.num_envs
        cov = self.env.coverage.detach().cpu().numpy()
        kf = self.env.keyframes.detach().cpu().numpy()
        length = self.env.trajectory_length.detach().cpu().numpy()
        collided = self.env.collision.detach().cpu().numpy()
        rejected = (self.env.rejected_goal != 0).detach().cpu().numpy()
        texts = []
        for k in range(self.env.num_envs):
            runs = [(names[k], vis.COLORS["text_dim"]), (f"keyframe {int(kf[k])}", vis.COLORS["text"]),
                    (f"coverage {100 * float(cov[k]):5.1f}%", (120, 220, 120)),
                    (f"path {float(length[k]):5.1f} m", vis.COLORS["text"])]
            if collided[k]:
                runs.append(("COLLISION", (255, 80, 80)))
            elif rejected[k]:
                runs.append(("goal rejected", (255, 180, 60)))
            texts.append(runs)
        return vis.text_image(texts, height, width, device=self.env.agent_xy.device)

    def _render_side_for_keyframe(self) -> dict:
        """Side panels of the current step, cached; the previous step's are kept for :meth:`render_flythrough`."""
        cache = self._render_side_cache
        step = int(self.env.elapsed_steps.max())
        panels = self._render_side_panels()
        current = cache.get("current")
        if current is not None and current[0] != step:
            cache["previous"] = current
        cache["current"] = (step, panels)
        return panels

    def _render_compose(self, bev: torch.Tensor, side: dict) -> torch.Tensor:
        if self.render_envs is not None:
            ids = list(self.render_envs)
            if not all(0 <= i < bev.shape[0] for i in ids):
                raise ValueError(f"render_envs {self.render_envs} must be env indices in [0, {bev.shape[0]})")
            bev = bev[ids]
            side = {k: [p[ids] for p in v] if k == "depth" else v[ids] for k, v in side.items()}
        vis.label_panel(bev, "bird's-eye", font_size=max(10, bev.shape[1] // 32))
        return vis.compose_frame(bev, side["map"], side["ego"], side["depth"], side["header"])

    def _render_birdseye_image(self) -> torch.Tensor:
        """The raw bird's-eye render (B, S, S, 3) uint8 (drone shown), empty background recoloured."""
        bev = BaseEnv.render_rgb_array(self.env, RENDER_CAMERA)
        bev = bev.clone() if isinstance(bev, torch.Tensor) else torch.as_tensor(np.asarray(bev))
        if bev.dim() == 3:
            bev = bev[None]
        bev = bev.to(self.env.agent_xy.device)
        return self._render_recolor_background(bev)

    def _render_recolor_background(self, bev: torch.Tensor) -> torch.Tensor:
        if self.render_background is not None:
            bev[bev.amax(-1) == 0] = torch.tensor(self.render_background, dtype=torch.uint8, device=bev.device)
        return bev

    def render_birdseye(self, show_drone: bool = True) -> torch.Tensor:
        """The bird's-eye camera image alone (B, S, S, 3) uint8: no overlays, the drone shown or not.

        Pixel geometry: :attr:`birdseye_view`. Used by ``gleam_ms.tools.preview`` and the tests.
        """
        if show_drone:
            return self._render_birdseye_image()
        for obj in self.env._hidden_objects:
            obj.hide_visual()
        self.env.scene.update_render(update_sensors=False, update_human_render_cameras=True)
        bev = self._render_recolor_background(
            self.env.scene.get_human_render_camera_images(RENDER_CAMERA)[RENDER_CAMERA].clone())
        return bev.to(self.env.device)

    def frame(self, camera_name: Optional[str] = None) -> Optional[torch.Tensor]:
        """The composed frame (B', H, W, 3) uint8 of ``render_envs`` for ``render()``; None where ManiSkill's own
        camera image is asked for (another camera, or before the scenes exist)."""
        if camera_name not in (None, RENDER_CAMERA) or self.env.episode is None or self._birdseye_view is None:
            return None
        bev = self._render_birdseye_image()
        bev = self._render_overlay_birdseye(bev, self._render_trajectories(), self.env.agent_xy)
        return self._render_compose(bev, self._render_side_for_keyframe())

    # ------------------------------------------------------------------ fly-through
    def render_flythrough(self, num_frames: int) -> list[torch.Tensor]:
        """Frames of the drone flying the last step's path, for smoother videos (not part of the task).

        Returns ``num_frames`` composed frames (B, H, W, 3) at evenly spaced arc-length fractions of each
        env's last flight (exclusive of both ends), the heading interpolated from the previous keyframe's to
        the current one. The side panels show the previous keyframe (what the agent knew while flying).
        Call it right after ``env.step`` (and its render); the drone is put back at its pose afterwards.
        """
        if num_frames <= 0 or not self._render_last_flight:
            return []
        cache = self._render_side_cache
        entry = cache.get("previous") or cache.get("current")
        side = entry[1] if entry is not None else self._render_side_panels()
        b = self.env.num_envs
        prev_yaw = self.env.pose_history[:, 0, 2].detach().cpu().numpy()
        new_yaw = self.env.agent_yaw.detach().cpu().numpy()
        frames = []
        try:
            for f in range(1, num_frames + 1):
                frac = f / (num_frames + 1)
                xy = np.zeros((b, 2), np.float32)
                yaw = np.zeros(b, np.float32)
                partial = []
                for k in range(b):
                    flight = self._render_last_flight[k]
                    if flight is None or len(flight) < 2:
                        xy[k] = self.env.agent_xy[k].detach().cpu().numpy()
                        yaw[k] = new_yaw[k]
                        partial.append(None)
                        continue
                    seg = np.linalg.norm(np.diff(flight, axis=0), axis=1)
                    cum = np.concatenate([[0.0], np.cumsum(seg)])
                    target = frac * cum[-1]
                    i = int(np.clip(np.searchsorted(cum, target, side="right") - 1, 0, len(seg) - 1))
                    t = 0.0 if seg[i] < 1e-9 else (target - cum[i]) / seg[i]
                    xy[k] = flight[i] + t * (flight[i + 1] - flight[i])
                    dyaw = (new_yaw[k] - prev_yaw[k] + math.pi) % (2 * math.pi) - math.pi
                    yaw[k] = prev_yaw[k] + frac * dyaw
                    partial.append(np.concatenate([flight[1:i + 1], xy[k:k + 1]]))
                xy_t = torch.as_tensor(xy, device=self.env.device)
                self._render_set_drone_pose(xy_t, torch.as_tensor(yaw, device=self.env.device))
                bev = self._render_birdseye_image()
                bev = self._render_overlay_birdseye(bev, self._render_trajectories(upto=partial), xy_t)
                frames.append(self._render_compose(bev, side))
        finally:
            self._render_set_drone_pose(self.env.agent_xy, self.env.agent_yaw)
        return frames

    def _render_set_drone_pose(self, xy: torch.Tensor, yaw: torch.Tensor) -> None:
        self.env.drone.set_pose(Pose.create_from_pq(*rig_pose_rows(xy, yaw, self.env.cfg.flight_height_m)))
        if self.env.gpu_sim_enabled and not self.env.drone.hidden:
            self.env.scene.px.gpu_apply_rigid_dynamic_data()
            self.env.scene.px.gpu_fetch_rigid_dynamic_data()
