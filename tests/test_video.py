"""Videos and pictures: composed frames, RecordEpisode output, camera geometry, no effect on the task.

One CPU env (render_mode="rgb_array", a small bird's-eye camera) is shared by the module.
"""

from __future__ import annotations


import gymnasium as gym
import numpy as np
import pytest
import torch

import gleam_ms
from gleam_ms.presentation import drawing as vis
from gleam_ms.core.constants import FREE, FRONTIER, OCCUPIED, UNKNOWN

pytestmark = pytest.mark.render

RENDER_SIZE = 256
DRONE_SCALE = 8.0
ACTIONS = np.array([[0.3, 0.2, 0.25], [0.25, -0.3, -0.5], [0.4, 0.1, 0.9], [-0.2, 0.35, 0.0]], np.float32)


# ----------------------------------------------------------------------------------------------- pure image ops
def test_top_down_view_round_trip_and_orientation():
    view = vis.TopDownView(torch.tensor([[1.0, -2.0]]), torch.tensor([5.0]), 200, 100)
    xy = torch.tensor([[[1.0, -2.0], [3.5, 0.0], [-4.0, -7.0]]])
    uv = view.world_to_pixel(xy)
    assert torch.allclose(uv[0, 0], torch.tensor([100.0, 50.0]))       # centre -> image centre
    assert uv[0, 1, 0] > 100 and uv[0, 1, 1] < 50                         # +x right, +y up
    assert torch.allclose(view.pixel_to_world(uv), xy, atol=1e-5)
    assert torch.allclose(view.metres_per_pixel, torch.tensor([0.1]))


def test_map_in_view_is_cell_exact():
    codes = torch.zeros(1, 4, 3, dtype=torch.uint8)
    codes[0, 3, 0] = OCCUPIED    # cell i=3 (largest x), j=0 (smallest y): bottom-right of the image
    codes[0, 0, 2] = FREE        # top-left
    origin = torch.tensor([[0.0, 0.0]])
    view = vis.TopDownView.fit(origin, torch.tensor([[0.4, 0.3]]), 40, 30, margin=0.0)
    img = vis.map_in_view(codes, origin, 0.1, view, outside=7)
    assert img.shape == (1, 30, 40)
    assert (img[0, 20:, 30:] == OCCUPIED).all() and (img[0, :10, :10] == FREE).all()
    assert vis.map_in_view(codes, origin - 10, 0.1, view, outside=7).eq(7).all()  # map far away


def test_polylines_and_markers_draw_where_asked():
    img = torch.zeros(2, 20, 30, 3, dtype=torch.uint8)
    pts = torch.tensor([[[2.5, 10.5], [27.5, 10.5]], [[0.0, 0.0], [0.0, 0.0]]])
    vis.draw_polylines(img, pts, torch.tensor([2, 0]), (255, 0, 0), thickness=1.0)
    assert (img[0, 10, 2:28, 0] == 255).all() and img[0, :9].sum() == 0 and img[1].sum() == 0
    vis.draw_markers(img, torch.tensor([[15.0, 5.0], [5.0, 5.0]]), (0, 255, 0), 2.0, mask=torch.tensor([False, True]))
    assert img[1, 5, 5, 1] == 255 and img[0, 5, 15, 1] == 0


def test_colours_and_layout_shapes():
    rgb = vis.map_codes_to_rgb(torch.tensor([UNKNOWN, FREE, OCCUPIED, FRONTIER], dtype=torch.uint8))
    assert len({tuple(c) for c in rgb.tolist()}) == 4
    depth = torch.tensor([[[0, 500], [4000, 30000]]], dtype=torch.int16)
    d = vis.depth_to_rgb(depth, max_depth_m=8.0)
    assert d[0, 0, 0].sum() == 0 and d[0, 1, 1].tolist() == vis.depth_to_rgb(torch.tensor([[[8000]]]))[0, 0, 0].tolist()
    s = 64
    frame = vis.compose_frame(torch.zeros(2, s, s, 3, dtype=torch.uint8), torch.zeros(2, 100, 80, 3, dtype=torch.uint8),
                              torch.zeros(2, 128, 128, 3, dtype=torch.uint8),
                              [torch.zeros(2, 16, 16, 3, dtype=torch.uint8)] * 4,
                              torch.zeros(2, 8, 160, 3, dtype=torch.uint8))
    assert frame.shape == (2, 8 + s, 2 * s + s // 2, 3)


def test_ceiling_clip_height_cuts_the_slab_not_the_walls():
    boxes = np.array([[0, 0, 1.3, 2, 0.05, 1.3], [0, 0, 2.625, 3, 3, 0.025]], np.float32)  # wall to 2.6, slab 2.6-2.65
    clip = vis.ceiling_clip_height(boxes, ["wall", "ceiling"], np.array([[-3, -3, 0], [3, 3, 2.65]]))
    assert 2.6 < clip < 2.65
    assert vis.ceiling_clip_height(boxes[:1], ["wall"], np.array([[-3, -3, 0], [3, 3, 2.6]])) > 2.6


# ----------------------------------------------------------------------------------------------- env
@pytest.fixture(scope="module")
def env():
    env = gym.make(gleam_ms.ENV_ID, render_backend="cpu", render_mode="rgb_array", drone_visual_scale=DRONE_SCALE,
                   camera_width=96, camera_height=96, max_episode_steps=20,
                   human_render_camera_configs=dict(width=RENDER_SIZE, height=RENDER_SIZE))
    yield env
    env.close()


class _KeepOpen(gym.Wrapper):
    """RecordEpisode.close() closes the env below it; keep the shared one open."""

    def close(self):
        pass


def _run(env, steps: int, seed: int = 3, flythrough: int = 0):
    obs, _ = env.reset(seed=seed)
    out = [obs]
    rewards = []
    for t in range(steps):
        obs, reward, *_ = env.step(ACTIONS[t % len(ACTIONS)])
        if flythrough:
            env.unwrapped.renderer.render_flythrough(flythrough)
        out.append(obs)
        rewards.append(reward)
    return out, torch.stack([torch.as_tensor(r).reshape(-1) for r in rewards])


def _frame_regions(frame: np.ndarray, s: int):
    header = frame.shape[0] - s
    return frame[header:, :s], frame[header:, s:2 * s], header


def test_render_returns_composed_frame(env):
    env.reset(seed=0)
    frame = env.render()
    s = RENDER_SIZE
    assert isinstance(frame, torch.Tensor) and frame.dtype == torch.uint8
    assert frame.shape == (1, s + s // 16, 2 * s + s // 2, 3)


def test_recorded_episode_mp4_and_no_effect_on_task(env, tmp_path):
    from mani_skill.utils.wrappers.record import RecordEpisode
    import imageio.v3 as iio

    steps = 6
    plain_obs, plain_rewards = _run(env, steps)
    rec = RecordEpisode(_KeepOpen(env), str(tmp_path), save_trajectory=True, trajectory_name="traj", save_video=True,
                        info_on_video=False, video_fps=4)
    rec_obs, rec_rewards = _run(rec, steps, flythrough=1)
    frame_shape = tuple(env.unwrapped.render().shape[1:])
    rec.close()

    # rendering and recording did not change what the agent sees or earns
    assert (plain_rewards > 0).any(), "the replayed actions should explore (else the comparison is empty)"
    assert torch.equal(plain_rewards, rec_rewards)
    for a, b in zip(plain_obs, rec_obs):
        assert torch.equal(a["extra"]["ego_map"], b["extra"]["ego_map"])
        assert torch.equal(a["agent"]["pose_history"], b["agent"]["pose_history"])

    videos = sorted(tmp_path.glob("*.mp4"))
    assert [v.name for v in videos] == ["0.mp4"]
    assert (tmp_path / "traj.h5").exists() and (tmp_path / "traj.json").exists()
    frames = iio.imread(videos[0])  # (T, H, W, 3)
    assert frames.shape == (steps + 1, *frame_shape)
    bev, map_panel, _ = _frame_regions(frames[-1], RENDER_SIZE)
    assert bev.std() > 10 and map_panel.std() > 10, "video frames look blank"


def test_map_panel_shows_trajectory_and_frame_not_blank(env):
    _run(env, 3, seed=5)
    base = env.unwrapped
    frame = env.render()[0].cpu().numpy()
    s = RENDER_SIZE
    bev, map_panel, header = _frame_regions(frame, s)
    assert bev.reshape(-1, 3).std(0).min() > 5 and map_panel.reshape(-1, 3).std(0).min() > 5
    assert frame[:header].std() > 5  # the text header
    traj = base.renderer._render_trajectories()[0]
    assert len(traj) >= 2
    # sample the polyline between its vertices (away from the agent and start markers)
    seg = np.stack([traj[:-1] * (1 - t) + traj[1:] * t for t in (0.3, 0.5, 0.7)], 1).reshape(-1, 2)
    far = (np.linalg.norm(seg - traj[-1], axis=1) > 0.5) & (np.linalg.norm(seg - traj[0], axis=1) > 0.3)
    assert far.sum() >= 2
    uv = base.renderer.birdseye_view.world_to_pixel(torch.as_tensor(seg[far])[None])[0].floor().long().numpy()
    colour = np.array(vis.COLORS["trajectory"])
    on_map = np.abs(map_panel[uv[:, 1], uv[:, 0]].astype(int) - colour).sum(-1) < 30
    on_bev = np.abs(bev[uv[:, 1], uv[:, 0]].astype(int) - colour).sum(-1) < 30
    assert on_map.mean() >= 0.8 and on_bev.mean() >= 0.8, (on_map, on_bev)
    # the visited cells are mapped as free (the agent flew there)
    cells = torch.floor((torch.as_tensor(traj) - base.gt.origin_xy[0]) / base.cfg.map_cell_size_m).long()
    assert (base.map_state()[0, cells[:, 0], cells[:, 1]] == FREE).float().mean() > 0.8


def _expected_pixel(base, xy: np.ndarray) -> np.ndarray:
    """Pixel (u, v) of world ``xy`` from the SAPIEN camera's own orthographic parameters and pose."""
    cam = base._human_render_cameras["render_camera"].camera._render_cameras[0]
    assert cam.mode == "orthographic"
    m = np.asarray(cam.global_pose.to_transformation_matrix())
    # SAPIEN camera axes: x forward, y left, z up  -> image right = -y, image up = +z
    right, up, eye = -m[:3, 1], m[:3, 2], m[:3, 3]
    w, h = cam.width, cam.height
    mpp = (cam.ortho_top - cam.ortho_bottom) / h
    d = np.array([xy[0], xy[1], base.cfg.flight_height_m]) - eye
    return np.array([w / 2 + d @ right / mpp, h / 2 - d @ up / mpp])


def _drone_pixel(base) -> np.ndarray:
    shown = base.renderer.render_birdseye(show_drone=True)[0].cpu().numpy().astype(int)
    hidden = base.renderer.render_birdseye(show_drone=False)[0].cpu().numpy().astype(int)
    changed = np.abs(shown - hidden).sum(-1) > 30
    assert changed.sum() > 10, "the drone is not visible in the bird's-eye view"
    v, u = np.nonzero(changed)
    return np.array([u.mean() + 0.5, v.mean() + 0.5])


def test_drone_pixel_matches_world_pose(env):
    env.reset(seed=1)
    base = env.unwrapped
    count = int(base.gt.start_counts[0])
    cells = base.gt.start_cells[0, [0, count // 2, count - 1]]
    points = (base.gt.origin_xy[0] + (cells.float() + 0.5) * base.cfg.map_cell_size_m).cpu().numpy()
    try:
        for xy, yaw in zip(points, (0.0, 1.0, -2.0)):
            base.renderer._render_set_drone_pose(torch.as_tensor(xy)[None], torch.tensor([yaw]))
            expected = _expected_pixel(base, xy)
            mapped = base.renderer.birdseye_view.world_to_pixel(torch.as_tensor(xy)[None])[0].numpy()
            assert np.abs(expected - mapped).max() < 0.5
            assert np.abs(_drone_pixel(base) - expected).max() < 2.0, (xy, expected)
    finally:
        base.renderer._render_set_drone_pose(base.agent_xy, base.agent_yaw)
    assert np.ptp(points, axis=0).max() > 1.0  # the poses really differ
    # the ceiling is cut away: inside the house the render shows the floor, not the ceiling's colour
    bev = base.renderer.render_birdseye(show_drone=False)[0].cpu().numpy().astype(int)
    from gleam_ms.tasks.sapien_scene import SURFACE_COLORS

    ceiling = np.array(SURFACE_COLORS["ceiling"]) * 255
    for xy in points:
        px = np.floor(_expected_pixel(base, xy)).astype(int)
        assert np.abs(bev[px[1], px[0]] - ceiling).sum() > 30


def test_flythrough_frames_and_drone_restored(env):
    env.reset(seed=2)
    base = env.unwrapped
    env.render()
    env.step(ACTIONS[0])
    after = env.render()
    frames = base.renderer.render_flythrough(2)
    assert len(frames) == 2 and all(f.shape == after.shape for f in frames)
    pose = base.drone.pose.p[0].cpu().numpy()
    assert np.allclose(pose[:2], base.agent_xy[0].cpu().numpy(), atol=1e-5)
    assert base.renderer.render_flythrough(0) == []


def test_preview_picture(env, tmp_path):
    from gleam_ms.tools.preview import scene_picture

    env.reset(seed=0)
    pic = scene_picture(env.unwrapped)
    assert pic.dtype == np.uint8 and pic.shape[1] == 2 * RENDER_SIZE and pic.std() > 10


def test_render_envs_picks_the_frames_of_those_envs(env):
    base = env.unwrapped
    env.reset(seed=3)
    full = env.render()
    try:
        base.renderer.render_envs = (0, 0)
        picked = env.render()
        assert picked.shape == (2, *full.shape[1:])
        for frame in picked:
            assert torch.equal(frame, full[0])
        base.renderer.render_envs = (1,)
        with pytest.raises(ValueError, match=r"render_envs \(1,\) must be env indices in \[0, 1\)"):
            env.render()
    finally:
        base.renderer.render_envs = None
