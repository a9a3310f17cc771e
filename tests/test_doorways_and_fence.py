"""Real homes: every doorway the drone fits through is passable, and exploration stays inside the building.

The meshes (``tests/doorway_meshes.py``) are built here: four rooms behind doorways of 0.5 to 0.9 m clear width
with 7 cm door frames and open door leaves, straight and turned off the grid; and a ceiling-less house with window
openings and an open side to a yard. FBE runs through the real task and renderer from fixed starts.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

import gymnasium as gym

import gleam_ms  # noqa: F401
from doorway_meshes import DOOR_WIDTHS, ROOM_DEPTH, doorway_row, open_house, write
from gleam_ms.core.constants import FREE, OCCUPIED
from gleam_ms.evaluation.rollout import run_episode_batch
from gleam_ms.evaluation.cli import control_mode_for
from gleam_ms.policies import load_policy

pytestmark = pytest.mark.render
CAMERA = dict(camera_width=64, camera_height=64, render_backend="cpu")


def _scene_shift(mesh) -> np.ndarray:
    """The mesh importer centres xy on the vertex bounding box: mesh frame -> scene frame."""
    return -(mesh.bounds[0][:2] + mesh.bounds[1][:2]) / 2


def _fly(env, policy_name: str, start, keyframes: int, seed: int = 0):
    """Poses (x, y) after each keyframe, and the episode's metrics, from ``start`` (x, y, yaw)."""
    base = env.unwrapped
    policy = load_policy(policy_name, base, seed=seed)
    obs, info = env.reset(seed=seed, options={"start_pose": np.asarray([start], np.float32)})
    policy.reset(base)
    poses = [base.agent_xy[0].tolist()]
    for _ in range(keyframes):
        obs, _, terminated, truncated, info = env.step(policy.act(obs, base))
        poses.append(base.agent_xy[0].tolist())
        if bool(terminated) or bool(truncated):
            break
    return np.asarray(poses), info


@pytest.fixture(scope="module", params=[0.0, 27.0], ids=["straight", "angled"])
def doorway_env(request, tmp_path_factory):
    """The four-doorway house, straight or turned, and its room centres in the scene's frame."""
    mesh, rooms = doorway_row(request.param)
    path = write(mesh, tmp_path_factory.mktemp("doors"), f"doorways_{int(request.param)}")
    env = gym.make("GLEAM-Explore-v0", scenes=path, success_coverage=1.0, success_strictly_above=True, max_episode_steps=100, **CAMERA)
    env.reset(seed=0)
    yield env, np.asarray(rooms) + _scene_shift(mesh), request.param
    env.close()


def test_fbe_passes_every_doorway_the_drone_fits_through(doorway_env):
    env, rooms, angle = doorway_env
    base = env.unwrapped
    gt = base.scene_ground_truths()[0]
    # Start in the corridor at its west end, facing east along it.
    corridor = rooms[0] + np.asarray([0.0, -3.0]) @ _turn(rooms)
    # FBE's safe rule first maps the corridor and what it sees through the doors; the rooms behind the screens
    # come from its close approach, once the safe rule has no frontier left (100 keyframes).
    poses, info = _fly(env, "fbe", (*corridor, float(np.arctan2(*(rooms[-1] - rooms[0])[::-1]))), keyframes=100)
    # House frame: along the row of rooms from room 0's centre, and across it (the door wall lies at -ROOM_DEPTH).
    local = (poses - rooms[0]) @ _turn(rooms).T
    spacing = float(np.linalg.norm(rooms[1] - rooms[0]))
    in_a_room = local[:, 1] > -ROOM_DEPTH + 0.25  # past the wall and its door frame
    visited = set(np.round(local[in_a_room, 0] / spacing).astype(int).tolist())
    # Every room the drone can fly into (the ground truth's navigable set) is entered. That is every room but,
    # turned off the grid, the one behind the 0.5 m doorway: 0.15 m to spare on each side of the drone is finer
    # than 0.1 m cells resolve at an angle, so neither the ground truth nor the planner passes it.
    reachable = {k for k, room in enumerate(rooms) if gt.navigable[tuple(gt.world_to_cell(room))]}
    assert reachable >= {k for k, width in enumerate(DOOR_WIDTHS) if width >= 0.6 or angle == 0}
    assert visited == reachable, (sorted(visited), poses.round(2).tolist())


def test_the_oracle_flies_through_the_doorways_without_a_collision(doorway_env):
    env, rooms, angle = doorway_env
    base = env.unwrapped
    gt = base.scene_ground_truths()[0]
    corridor = rooms[0] + np.asarray([0.0, -3.0]) @ _turn(rooms)
    poses, info = _fly(env, "oracle", (*corridor, 0.0), keyframes=49)
    assert not bool(info["collision"][0])
    cells = gt.world_to_cell(poses)
    assert gt.navigable[cells[:, 0], cells[:, 1]].all(), poses[~gt.navigable[cells[:, 0], cells[:, 1]]]
    local = (poses - rooms[0]) @ _turn(rooms).T
    spacing = float(np.linalg.norm(rooms[1] - rooms[0]))
    visited = set(np.round(local[local[:, 1] > -ROOM_DEPTH + 0.25, 0] / spacing).astype(int).tolist())
    # Behind the screens lies surface only a drone in the room sees: the oracle goes into the rooms for it.
    assert len(visited) >= 2, (sorted(visited), float(info["coverage_3d"][0]))
    assert float(info["coverage_3d"][0]) > 0.8


def _turn(rooms: np.ndarray) -> np.ndarray:
    """Rotation (2, 2) from the house's own axes to the scene's: along the row of rooms, then across it."""
    along = (rooms[-1] - rooms[0]) / np.linalg.norm(rooms[-1] - rooms[0])
    return np.stack([along, [-along[1], along[0]]])


def _true_map(base) -> torch.Tensor:
    """(1, H, W) map codes of the ground truth itself: every obstacle known, everything else free."""
    gt = base.scene_ground_truths()[0]
    state = torch.full((1, *base.gt.shape), OCCUPIED, dtype=torch.uint8)
    state[0, : gt.shape[0], : gt.shape[1]] = torch.where(torch.as_tensor(gt.occupancy), OCCUPIED, FREE)
    return state


@pytest.mark.parametrize("room, narrow_needed", [(0, True), (3, False)], ids=["0.5 m", "0.9 m"])
def test_the_planner_keeps_its_margin_where_it_can_and_the_drone_radius_where_it_must(doorway_env, room,
                                                                                    narrow_needed):
    from gleam_ms.ops.navigation import narrow_inflation_cells, plan_moves, planner_inflation_cells

    env, rooms, angle = doorway_env
    base = env.unwrapped
    gt = base.scene_ground_truths()[0]
    if not gt.navigable[tuple(gt.world_to_cell(rooms[room]))]:
        pytest.skip("the ground truth does not pass this doorway at this angle (see the FBE test)")
    state = _true_map(base)
    cell = base.cfg.map_cell_size_m
    to_cell = lambda xy: torch.floor((torch.as_tensor(xy, dtype=torch.float32)[None] - base.gt.origin_xy) / cell).long()  # noqa: E731
    start, goal = to_cell(rooms[room] + np.asarray([0.0, -3.0]) @ _turn(rooms)), to_cell(rooms[room])
    kwargs = dict(inflate_cells=planner_inflation_cells(base.cfg), max_path_cells=200.0)
    strict = plan_moves(state, start, goal, **kwargs)
    narrow = plan_moves(state, start, goal, narrow_inflate_cells=narrow_inflation_cells(base.cfg), **kwargs)
    assert bool(narrow.accepted[0]) and bool(strict.accepted[0]) != narrow_needed
    path = narrow.paths[0, : int(narrow.lengths[0])]
    assert not bool(base.gt.collision[0, path[:, 0], path[:, 1]].any())  # the drone really fits
    if not narrow_needed:  # a goal the margin reaches is planned exactly as without the fallback
        assert torch.equal(narrow.paths, strict.paths)


REPO = Path(__file__).resolve().parents[1]
POLICIES = ("random", "vacuum", "fbe", "oracle", str(REPO / "checkpoints" / "gleam_ppo_cell_diverse_cpu.zip"))


@pytest.fixture(scope="module")
def open_house_env(tmp_path_factory):
    """Envs over the open house by (fence_to_interior, control_mode), made on first use."""
    path = write(open_house(), tmp_path_factory.mktemp("open"), "open_house")
    envs = {}

    def get(fenced: bool = True, control_mode: str = "goal_se2"):
        if (fenced, control_mode) not in envs:
            envs[fenced, control_mode] = gym.make("GLEAM-Explore-v0", scenes=path, fence_to_interior=fenced,
                                                  control_mode=control_mode, **CAMERA)
        return envs[fenced, control_mode]

    yield get
    for env in envs.values():
        env.close()


OPEN_SIDE_START = (6.5, 0.2, 0.0)
"""In the east room, facing the open side (mesh frame, turned into the scene's by the test)."""


def _inside_fence(env, poses: np.ndarray) -> np.ndarray:
    gt = env.unwrapped.scene_ground_truths()[0]
    ij = gt.world_to_cell(poses)
    ok = (ij >= 0).all(1) & (ij[:, 0] < gt.shape[0]) & (ij[:, 1] < gt.shape[1])
    inside = np.zeros(len(poses), bool)
    inside[ok] = gt.fence[ij[ok, 0], ij[ok, 1]]
    return inside


@pytest.mark.parametrize("policy_name", POLICIES, ids=lambda p: Path(p).stem)
def test_no_policy_leaves_the_fenced_building(open_house_env, policy_name):
    env = open_house_env(True, control_mode_for(policy_name))
    start = np.asarray(OPEN_SIDE_START[:2]) + _scene_shift(open_house())
    for seed in range(2):
        poses, _ = _fly(env, policy_name, (*start, OPEN_SIDE_START[2]), keyframes=25, seed=seed)
        assert _inside_fence(env, poses).all(), poses[~_inside_fence(env, poses)]


def test_without_the_fence_fbe_flies_out_into_the_yard(open_house_env):
    # The same start with fence_to_interior=False: the yard is open to FBE, and it goes there.
    env = open_house_env(False)
    start = np.asarray(OPEN_SIDE_START[:2]) + _scene_shift(open_house())
    poses, _ = _fly(env, "fbe", (*start, OPEN_SIDE_START[2]), keyframes=25)
    assert not _inside_fence(env, poses).all()


def test_fence_outside_cells_are_out_of_bounds_in_the_policies_map(open_house_env):
    env = open_house_env(True)
    base = env.unwrapped
    start = np.asarray(OPEN_SIDE_START[:2]) + _scene_shift(open_house())
    env.reset(seed=0, options={"start_pose": np.asarray([[*start, 0.0]], np.float32)})
    observed, seen_by_policy = base.observed_map_state(), base.map_state()
    outside = ~base.gt.fence
    assert bool(((observed == 1) & outside).any())  # the cameras see the yard through the open side
    assert not bool(((seen_by_policy == 1) & outside).any())  # the policies see it as out of bounds
    assert torch.equal(observed[base.gt.fence], seen_by_policy[base.gt.fence])  # and nothing changes inside


@pytest.mark.parametrize("narrow_passage_fallback", [False, True], ids=["without fallback", "with fallback"])
def test_fbe_parked_behind_a_doorway_it_cannot_plan_through_ends_as_stalled(tmp_path, narrow_passage_fallback):
    # FBE starts in the room behind the 0.5 m doorway. Without the narrow-passage fallback the doorway is closed
    # to the planner, so FBE maps its room and parks, frontiers left beyond the door: "stalled". With it (the
    # default), it leaves the room.
    mesh, rooms = doorway_row(0.0)
    path = write(mesh, tmp_path, "doorways_stall")
    env = gym.make("GLEAM-Explore-v0", scenes=path, narrow_passage_fallback=narrow_passage_fallback,
                   max_episode_steps=50, success_coverage=1.0, success_strictly_above=True, **CAMERA)
    try:
        room = (np.asarray(rooms) + _scene_shift(mesh))[0]
        start = np.asarray([[*room, -np.pi / 2]], np.float32)
        result = run_episode_batch(env, load_policy("fbe", env.unwrapped, seed=0), start, [0], budget=50)[0]
        if narrow_passage_fallback:
            assert result["end_reason"] != "stalled" and result["trajectory_length"] > 4.0
        else:
            assert result["end_reason"] == "stalled", result
    finally:
        env.close()
