"""ANM: the implicit occupancy field fits a rendered box room, its weight-perturbation uncertainty marks unseen
space, its goals are valid for the task, and a bad settings file is one clear error.

The scene is two box rooms joined by a door (built here, rendered by SAPIEN on the CPU at 64 x 64); the
ground truth of the field's accuracy is a numpy oracle over the same boxes.
"""

from __future__ import annotations

import json
from dataclasses import dataclass

import gymnasium as gym
import numpy as np
import pytest
import torch

from gleam_ms.core.constants import FREE, UNKNOWN
from gleam_ms.implicit import ImplicitOccupancyField, OnlineFieldTrainer, keyframe_samples, perturbed_occupancy
from gleam_ms.policies import load_policy
from gleam_ms.policies.anm import ANMPolicy, ANMSettings, view_gain
from gleam_ms.core.scene import SceneGeometry
from gleam_ms.scene_builders.catalog import SceneSource

HALF_T, HEIGHT = 0.075, 2.6
"""Walls are 0.15 m thick (centred on their lines), rooms 2.6 m high."""
ROOM_A_VIEWS = [(1.2, 1.2, 0.3), (2.8, 2.8, 2.0)]
"""Two keyframes inside room A (x in [0, 4]): together they see all of it."""


def wall_boxes() -> np.ndarray:
    """(K, 4) x0, x1, y0, y1 of the walls: room A x in [0, 4], room B x in [4, 8], y in [0, 4], door in the
    dividing wall at y in [1.5, 2.5] (open at flight height, a lintel above 2.1 m)."""
    t = HALF_T
    return np.array([[-t, t, -t, 4 + t], [8 - t, 8 + t, -t, 4 + t], [-t, 8 + t, -t, t], [-t, 8 + t, 4 - t, 4 + t],
                     [4 - t, 4 + t, t, 1.5], [4 - t, 4 + t, 2.5, 4 - t]], np.float32)


def box_room_geometry() -> SceneGeometry:
    boxes, kinds = [], []

    def add(x0, x1, y0, y1, z0, z1, kind):
        boxes.append([(x0 + x1) / 2, (y0 + y1) / 2, (z0 + z1) / 2, (x1 - x0) / 2, (y1 - y0) / 2, (z1 - z0) / 2])
        kinds.append(kind)

    t = HALF_T
    add(-t, 8 + t, -t, 4 + t, -0.05, 0.0, "floor")
    add(-t, 8 + t, -t, 4 + t, HEIGHT, HEIGHT + 0.05, "ceiling")
    for x0, x1, y0, y1 in wall_boxes():
        add(x0, x1, y0, y1, 0.0, HEIGHT, "wall")
    add(4 - t, 4 + t, 1.5, 2.5, 2.1, HEIGHT, "wall")  # the lintel: above the flight band
    arr = np.asarray(boxes, np.float32)
    bounds = np.stack([(arr[:, :3] - arr[:, 3:]).min(0), (arr[:, :3] + arr[:, 3:]).max(0)]).astype(np.float32)
    return SceneGeometry(name="test-anm-box-rooms-v1", boxes=arr, box_kinds=kinds, bounds=bounds,
                         metadata={"footprint_rects": [[0.0, 0.0, 8.0, 4.0]], "rooms": 2})


@dataclass(frozen=True)
class BoxRoomSource(SceneSource):
    def geometry(self, cache_dir=None) -> SceneGeometry:
        return box_room_geometry()


BOX_ROOMS = BoxRoomSource(name="test-anm-box-rooms-v1", group="test-anm-box-rooms", kind="boxes")


@pytest.fixture(scope="module")
def env():
    import gleam_ms

    env = gym.make(gleam_ms.ENV_ID, obs_mode="state_dict", render_backend="cpu", scenes=[BOX_ROOMS],
                   config=dict(camera_width=64, camera_height=64, scene_update_prob=0.0, success_coverage=1.0))
    env.reset(seed=0, options={"start_pose": ROOM_A_VIEWS[0]})
    yield env
    env.close()


# ---------------------------------------------------------------------------------------------------------------
# the oracle
# ---------------------------------------------------------------------------------------------------------------


def inside_walls(xy: np.ndarray) -> np.ndarray:
    """(N,) bool: the point lies inside a wall box at flight height."""
    b = wall_boxes()
    x, y = xy[:, :1], xy[:, 1:]
    return ((x >= b[:, 0]) & (x <= b[:, 1]) & (y >= b[:, 2]) & (y <= b[:, 3])).any(1)


def distance_to_walls(xy: np.ndarray) -> np.ndarray:
    """(N,) Euclidean distance in the plane from each point to the nearest wall box (0 inside)."""
    b = wall_boxes()
    dx = np.maximum(np.maximum(b[:, 0] - xy[:, :1], xy[:, :1] - b[:, 1]), 0)
    dy = np.maximum(np.maximum(b[:, 2] - xy[:, 1:], xy[:, 1:] - b[:, 3]), 0)
    return np.sqrt(dx ** 2 + dy ** 2).min(1)


def fitted_field(env, views=ROOM_A_VIEWS, steps=60, seed=0) -> ImplicitOccupancyField:
    """A field over the env's map bounds trained on keyframes rendered from ``views``."""
    base = env.unwrapped
    cfg = base.cfg
    h, w = base.gt.shape
    g = torch.Generator().manual_seed(seed)
    field = ImplicitOccupancyField(base.gt.origin_xy[0].tolist(), [h * cfg.map_cell_size_m, w * cfg.map_cell_size_m],
                                   generator=g)
    trainer = OnlineFieldTrainer(field, ANMSettings().trainer, generator=g)
    env.reset(seed=0, options={"start_pose": views[0]})
    for x, y, yaw in views:
        base.observe_from(torch.tensor([[x, y]]), torch.tensor([yaw]))
        depth, intrinsic, cam2world = base.keyframe_rays()
        xy, labels = keyframe_samples(depth[0], intrinsic[0], cam2world[0], cfg.flight_height_m,
                                      cfg.map_height_band_m, cfg.camera_far_m, generator=g)
        for _ in range(max(1, steps // trainer.spec.steps_per_keyframe)):
            trainer.add_keyframe(xy, labels)
    return field


# ---------------------------------------------------------------------------------------------------------------
# the field
# ---------------------------------------------------------------------------------------------------------------


@pytest.mark.render
def test_ray_samples_are_labelled_as_the_geometry_says(env):
    base = env.unwrapped
    cfg = base.cfg
    env.reset(seed=0, options={"start_pose": ROOM_A_VIEWS[0]})
    depth, intrinsic, cam2world = base.keyframe_rays()
    assert depth.shape == (1, 4, 64, 64) and intrinsic.shape == (1, 4, 3, 3) and cam2world.shape == (1, 4, 4, 4)
    xy, labels = keyframe_samples(depth[0], intrinsic[0], cam2world[0], cfg.flight_height_m, cfg.map_height_band_m,
                                  cfg.camera_far_m, generator=torch.Generator().manual_seed(0))
    xy, labels = xy.numpy(), labels.numpy()
    free, occupied = xy[labels == 0], xy[labels == 1]
    assert len(free) > 1000 and len(occupied) > 500
    # Free points lie in open space; occupied ones at most 0.1 m behind a face of these 0.15 m walls, so
    # inside them (bar rays grazing the door jambs, which can leave a jamb through its side).
    assert inside_walls(free).mean() < 0.005
    assert inside_walls(occupied).mean() > 0.97
    assert (distance_to_walls(occupied) <= 0.05).mean() > 0.995


@pytest.mark.render
def test_field_fits_a_rendered_box_room(env):
    field = fitted_field(env)
    rng = np.random.default_rng(0)
    # Room A's interior farther than 0.15 m from a wall (1.5 map cells: the field's finest level is 0.1 m, so
    # within a cell of a face the bilinear read mixes both sides) ...
    interior = rng.uniform([0.0, 0.0], [4.0, 4.0], (4000, 2)).astype(np.float32)
    interior = interior[distance_to_walls(interior) > 0.15]
    # ... and the walls' first 0.1 m behind the faces room A sees (what the rays label occupied).
    faces = [(-0.1, 0.0, 0.0, 4.0), (0.0, 4.0, -0.1, 0.0), (0.0, 4.0, 4.0, 4.1), (4.0, 4.1, 0.0, 1.5),
             (4.0, 4.1, 2.5, 4.0)]
    walls = np.concatenate([rng.uniform([x0, y0], [x1, y1], (400, 2)) for x0, x1, y0, y1 in faces]).astype(np.float32)
    walls = walls[inside_walls(walls)]
    p_free = field.occupancy(torch.from_numpy(interior)).numpy()
    p_wall = field.occupancy(torch.from_numpy(walls)).numpy()
    # Thresholds: a 0.1 m map cell of the task's own mapper is right about as often at these distances; the
    # field must classify nearly all open floor as free and the seen wall band as occupied.
    assert (p_free < 0.5).mean() >= 0.98, f"free accuracy {(p_free < 0.5).mean():.3f}"
    assert (p_wall > 0.5).mean() >= 0.9, f"wall accuracy {(p_wall > 0.5).mean():.3f}"


@pytest.mark.render
def test_perturbation_uncertainty_is_higher_where_nothing_was_seen(env):
    field = fitted_field(env)
    base = env.unwrapped
    state = base.map_state()[0].cpu().numpy()
    ij = np.argwhere(np.ones_like(state, bool))
    centres = (base.gt.origin_xy[0].cpu().numpy() + (ij + 0.5) * base.cfg.map_cell_size_m).astype(np.float32)
    in_house = (centres[:, 0] > 0.3) & (centres[:, 0] < 7.7) & (centres[:, 1] > 0.3) & (centres[:, 1] < 3.7)
    away = distance_to_walls(centres) > 0.3
    seen = in_house & away & (state[ij[:, 0], ij[:, 1]] == FREE)
    unseen = in_house & away & (state[ij[:, 0], ij[:, 1]] == UNKNOWN)
    assert seen.sum() > 200 and unseen.sum() > 50  # room B is mostly hidden behind the dividing wall
    _, variance = perturbed_occupancy(field, torch.from_numpy(centres), 8, 0.1,
                                      generator=torch.Generator().manual_seed(1))
    variance = variance.numpy()
    assert np.median(variance[unseen]) > 10 * np.median(variance[seen]), \
        (np.median(variance[unseen]), np.median(variance[seen]))


def test_view_gain_sums_variance_until_the_field_sees_a_wall():
    cell = 0.2
    mean = torch.zeros(50, 50)
    variance = torch.full((50, 50), 0.01)
    mean[30:, :] = 1.0  # a wall from x = 6.0 m on
    viewpoint = torch.tensor([[5.1, 5.1]])
    gain = view_gain(mean, variance, torch.zeros(2), cell, viewpoint, rays=4, range_m=2.0, step_m=0.2)
    # rays +y, -x, -y: 10 free samples each; ray +x: samples at 5.3 ... 5.9 free, 6.1 is the wall (counted,
    # transmittance 1 up to it), nothing after it.
    assert float(gain[0]) == pytest.approx((3 * 10 + 5) * 0.01 / 4, rel=1e-5)
    off_grid = view_gain(mean, variance, torch.zeros(2), cell, torch.tensor([[0.1, 0.1]]), 4, 2.0, 0.2)
    assert float(off_grid[0]) == pytest.approx((10 + 0 + 0 + 10) * 0.01 / 4, rel=1e-5)  # -x, -y leave the grid


# ---------------------------------------------------------------------------------------------------------------
# the policy
# ---------------------------------------------------------------------------------------------------------------


@pytest.mark.render
def test_anm_goals_are_valid_for_the_task(env):
    base = env.unwrapped
    policy = load_policy("anm", base, seed=0)
    assert isinstance(policy, ANMPolicy)
    obs, info = env.reset(seed=0, options={"start_pose": ROOM_A_VIEWS[0]})
    policy.reset(base, seed=0)
    h, w = base.gt.shape
    coverage = [float(base.coverage[0])]
    for _ in range(8):
        state = base.map_state()[0].clone()
        action = policy.act(obs, base)
        assert base.single_action_space.contains(np.asarray(action[0], np.float32))
        target = policy.target_cell[0]
        if int(target[0]) >= 0:  # a target: inside the map, on a cell this map knew to be free
            assert 0 <= int(target[0]) < h and 0 <= int(target[1]) < w
            assert int(state[target[0], target[1]]) == FREE
        obs, _, terminated, truncated, info = env.step(action)
        if int(base.rejected_goal[0]) != 0:  # rejected as the task rejects: the policy never aims there again
            policy.act(obs, base)
            assert bool(policy.blacklist[0, target[0], target[1]])
        assert not bool(info["collision"][0])
        coverage.append(float(info["coverage"][0]))
        if bool(terminated[0]) or bool(truncated[0]):
            break
    assert coverage[-1] > coverage[0] + 0.2, coverage  # it explores: room B gets mapped
    gt = base.scene_ground_truths()[0]
    layout = np.argwhere(gt.layout)
    in_b = layout[gt.cell_centre(layout)[:, 0] > 5.2]  # room B's walls, seen through the door or from inside
    seen_b = base.covered[0].cpu().numpy()[in_b[:, 0], in_b[:, 1]].mean()
    assert (base.agent_xy[0, 0] > 4.0) or seen_b > 0.5, seen_b


# ---------------------------------------------------------------------------------------------------------------
# settings
# ---------------------------------------------------------------------------------------------------------------


def test_shipped_settings_load_and_bad_files_are_one_clear_error(tmp_path):
    assert ANMSettings.from_json("checkpoints/anm_cpu.json") == ANMSettings()
    good = ANMSettings().to_json()
    cases = {
        "not json {": "not readable JSON",
        json.dumps({"method": "ppo"}): 'must be a JSON object with "method": "anm"',
        json.dumps({**good, "optimiser": {}}): r"unknown section\(s\) \['optimiser'\]",
        json.dumps({**good, "trainer": {"stepz": 3}}): "unknown key trainer.stepz",
        json.dumps({**good, "trainer": {"steps_per_keyframe": -1}}): "trainer.steps_per_keyframe must be > 0",
        json.dumps({**good, "trainer": {"batch_size": 2.5}}): "trainer.batch_size must be an integer",
        json.dumps({**good, "field": {"level_cell_sizes_m": []}}): "non-empty list of positive numbers",
        json.dumps({**good, "goal": {"perturbations": 1}}): "goal.perturbations must be >= 2",
        json.dumps({**good, "goal": {"view_range_m": "far"}}): "goal.view_range_m must be a number",
    }
    for i, (text, message) in enumerate(cases.items()):
        path = tmp_path / f"bad{i}.json"
        path.write_text(text)
        with pytest.raises(ValueError, match=message) as err:
            ANMSettings.from_json(str(path))
        assert "\n" not in str(err.value) and str(path) in str(err.value)
    with pytest.raises(FileNotFoundError, match="not found"):
        load_policy(f"anm:{tmp_path / 'missing.json'}", None)
