"""Baselines (Random, Vacuum, FBE), the policy interface and checkpoint loading.

The first half drives the policies with a stand-in env (hand-made maps, no simulator); the second half
runs them in GLEAM-Explore-v0 on a two-room scene built from boxes (one env for the whole module).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from types import SimpleNamespace

import gymnasium as gym
import numpy as np
import pytest
import torch

from gleam_ms.core.config import ExploreConfig
from gleam_ms.core.constants import FREE, OCCUPIED, UNKNOWN
from gleam_ms.explorer import EnvMapFrame, ExplorerView, Planner, ViewHost
from gleam_ms.ops.navigation import decode_goal_cell, decode_goal_se2
from gleam_ms.policies import FrontierPolicy, RandomPolicy, VacuumPolicy, load_policy, world_goal_to_action
from gleam_ms.policies.vacuum import straight_run_lengths
from gleam_ms.core.scene import SceneGeometry
from gleam_ms.scene_builders.catalog import SceneSource

# ---------------------------------------------------------------------------------------------------------------
# a stand-in env: just the public state the baselines read
# ---------------------------------------------------------------------------------------------------------------


class FakeEnv(ViewHost):
    """A policy host over a hand-made map, without a simulator: its views read a stand-in explorer whose maps,
    pose and last outcome are this object's attributes (what heuristic policies use)."""

    def __init__(self, state: np.ndarray, agent_xy, agent_yaw=0.0, control_mode="goal_se2", **cfg):
        self.cfg = ExploreConfig(**cfg)
        self.state = torch.as_tensor(np.asarray(state, np.uint8))[None]
        self.device = torch.device("cpu")
        self.num_envs = 1
        self.control_mode = control_mode
        self.frame = EnvMapFrame(torch.zeros(1, 2), tuple(self.state.shape[1:]), self.cfg.map_cell_size_m)
        self.agent_xy = torch.tensor([agent_xy], dtype=torch.float32)
        self.agent_yaw = torch.tensor([agent_yaw], dtype=torch.float32)
        self.rejected_goal = torch.zeros(1, dtype=torch.long)
        self.collision = torch.zeros(1, dtype=torch.bool)

    def policy_view(self, privileged: bool = False) -> ExplorerView:
        return ExplorerView(_StandInExplorer(self), lambda: None, lambda: None)

    def map_state(self):
        return self.state

    def agent_cells(self):
        return torch.floor(self.agent_xy / self.cfg.map_cell_size_m).long()

    def planner(self) -> Planner:
        return self.policy_view().planner()

    def apply(self, action):
        """Move to the decoded goal (no planning): enough to follow a policy's intent."""
        xy, yaw = decode_goal_se2(torch.as_tensor(action).reshape(1, 3), self.agent_xy, self.agent_yaw,
                                  self.cfg.translation_range_m, self.cfg.rotation_range_rad)
        self.agent_xy, self.agent_yaw = xy, yaw


class _StandInExplorer:
    """What an ExplorerView reads of an Explorer, from a FakeEnv (no pose noise: the believed pose is the true
    one)."""

    keyframe_rays = None

    def __init__(self, host: FakeEnv) -> None:
        self.host = host
        self.cfg, self.num_envs, self.device = host.cfg, host.num_envs, host.device
        self.control_mode, self.frame = host.control_mode, host.frame
        self.state = SimpleNamespace(rejected_goal=host.rejected_goal, collision=host.collision,
                                     last_path=torch.full((1, 0, 2), -1), last_path_lengths=torch.zeros(1, dtype=torch.long),
                                     keyframes=torch.zeros(1, dtype=torch.long))

    def map_state(self):
        return self.host.state

    @property
    def believed_xy(self):
        return self.host.agent_xy

    @property
    def believed_yaw(self):
        return self.host.agent_yaw

    def believed_cells(self):
        return self.host.agent_cells()

    def planner(self) -> Planner:
        return Planner(self.cfg, self.map_state(), self.believed_cells())


def room_map(h=60, w=60, wall=2):
    """A known-free room of h x w cells with occupied walls ``wall`` cells thick."""
    state = np.full((h, w), FREE, np.uint8)
    state[:wall], state[-wall:], state[:, :wall], state[:, -wall:] = OCCUPIED, OCCUPIED, OCCUPIED, OCCUPIED
    return state


def test_world_goal_to_action_inverts_the_env_decoding():
    env = FakeEnv(room_map(), agent_xy=(3.0, 2.0), agent_yaw=0.7)
    goal = torch.tensor([[4.2, 3.1]])
    action = world_goal_to_action(env.policy_view(), goal, torch.tensor([0.5]))
    xy, yaw = decode_goal_se2(action, env.agent_xy, env.agent_yaw, env.cfg.translation_range_m,
                              env.cfg.rotation_range_rad)
    assert torch.allclose(xy, goal, atol=1e-5) and math.isclose(float(yaw), 1.2, abs_tol=1e-5)
    far = world_goal_to_action(env.policy_view(), torch.tensor([[30.0, 2.0]]))
    assert float(far.abs().max()) <= 1.0  # clipped to the action space

    env.control_mode = "goal_cell"
    cell = world_goal_to_action(env.policy_view(), goal)
    xy, _ = decode_goal_cell(cell, env.agent_xy, env.agent_yaw, env.cfg.ego_map_size, env.cfg.ego_cell_size_m)
    assert torch.allclose(xy, goal, atol=0.08)  # rounded to the nearest ego cell (0.1 m)


def test_random_policy_gaussian_clipped_and_seeded():
    env = FakeEnv(room_map(), agent_xy=(3.0, 3.0))
    a = torch.stack([RandomPolicy(seed=1).act(None, env) for _ in range(1)])
    policy = RandomPolicy(seed=1)
    draws = torch.cat([policy.act(None, env) for _ in range(400)])
    assert draws.shape == (400, 3) and float(draws.abs().max()) <= 1.0
    assert abs(float(draws.mean())) < 0.1 and 0.35 < float(draws.std()) < 0.55
    assert torch.equal(a[0], RandomPolicy(seed=1).act(None, env))  # same seed, same draws
    policy.reset(env, seed=1)
    assert torch.equal(policy.act(None, env), a[0])  # reset(seed) restarts the stream
    env.control_mode = "goal_cell"
    cells = torch.cat([policy.act(None, env) for _ in range(50)])
    assert cells.dtype == torch.long and int(cells.min()) >= 0 and int(cells.max()) < 128 * 128


def test_straight_run_lengths_stop_at_obstacles_and_unknown():
    trav = torch.ones(1, 40, 40, dtype=torch.bool)
    trav[0, 30:, :] = False  # blocked from x = 3.0 m on
    trav[0, :, 5] = False  # blocked at y in [0.5, 0.6)
    runs = straight_run_lengths(trav, torch.zeros(1, 2), 0.1, torch.tensor([[1.05, 2.05]]),
                                torch.tensor([[0.0, math.pi / 2, -math.pi / 2]]), max_length_m=6.4, step_m=0.05)
    assert runs[0, 0] == pytest.approx(1.9, abs=0.06)  # up to the cell before x = 3.0
    assert runs[0, 1] == pytest.approx(1.9, abs=0.06)  # +y: off the 4 m map edge (exits at y = 4.0)
    assert runs[0, 2] == pytest.approx(1.4, abs=0.06)  # -y: blocked at y = 0.6


def test_vacuum_goes_straight_when_safe_and_turns_by_9_degree_multiples_when_blocked():
    env = FakeEnv(room_map(60, 60), agent_xy=(1.0, 3.0), agent_yaw=0.0)
    policy = VacuumPolicy(seed=0)
    policy.reset(env)
    action = policy.act(None, env)
    assert float(action[0, 1]) == pytest.approx(0.0, abs=1e-6) and float(action[0, 2]) == 0.0
    assert float(action[0, 0]) * env.cfg.translation_range_m > 3.5  # most of the 6 m room
    env.apply(action)
    turns = []
    for _ in range(12):  # now at the far wall: every step must turn by k * 9 degrees and stay safe
        env.agent_xy = torch.tensor([[5.5, 3.0]])
        env.agent_yaw = torch.zeros(1)
        a = policy.act(None, env)
        turn_deg = math.degrees(float(a[0, 2]) * env.cfg.rotation_range_rad)
        assert abs(turn_deg / 9 - round(turn_deg / 9)) < 1e-3 and round(turn_deg) != 0
        turns.append(round(turn_deg))
        goal = decode_goal_se2(a, env.agent_xy, env.agent_yaw, 6.4, math.pi)[0][0]
        assert 0.25 < float(goal[0]) < 5.7 and 0.25 < float(goal[1]) < 5.7  # inside the room, off the walls
    assert len(set(turns)) > 3  # random
    # a rejected goal counts as blocked even with free space ahead
    env.agent_xy, env.agent_yaw = torch.tensor([[1.0, 3.0]]), torch.zeros(1)
    env.rejected_goal = torch.ones(1, dtype=torch.long)
    assert float(policy.act(None, env)[0, 2]) != 0.0


def test_first_safe_goal_replays_the_task_planner():
    state = room_map(60, 30)
    state[30:33, 2:8] = UNKNOWN  # an unseen pocket off one wall, x in [3.0, 3.3) m
    env = FakeEnv(state, agent_xy=(1.05, 0.55))
    planner = env.planner()
    loose, safe = planner.own_traversable(), planner.own_traversable(0.1, unknown_is_obstacle=True)
    assert loose[0, 31, 9] and not safe[0, 31, 9]  # next to the pocket: plannable, but not safe
    candidates = torch.tensor([[[50, 5], [20, 5]]])  # far (past the pocket, along the wall), then nearer
    cell, found, index = planner.first_safe_goal(candidates, torch.ones(1, 2, dtype=torch.bool), safe)
    # the task's shortest path to (50, 5) hugs the wall and the pocket: rejected; (20, 5) is fine
    assert bool(found[0]) and int(index[0]) == 1 and cell[0].tolist() == [20, 5]


@pytest.mark.parametrize("narrow_passage_fallback", [True, False])
def test_candidate_paths_mirror_the_task_planner(narrow_passage_fallback):
    from gleam_ms.ops.navigation import plan_moves, planner_options

    rng = np.random.default_rng(0)
    state = room_map(50, 40)
    state[rng.random(state.shape) < 0.01] = OCCUPIED
    state[rng.random(state.shape) < 0.03] = UNKNOWN
    state[12, :] = OCCUPIED  # a wall with a 4-cell door: passable only at the drone radius alone
    state[8:17, 18:26] = FREE
    state[12, 18:20] = state[12, 24:26] = OCCUPIED
    state[27:30, 28:31] = FREE
    state[28, 28] = UNKNOWN  # goal [28, 29] borders it: the first search spares the goal, not the way there
    env = FakeEnv(state, agent_xy=(2.55, 2.05), narrow_passage_fallback=narrow_passage_fallback)
    plan = env.planner().candidate_paths()
    accepted_any = 0
    behind_door = 0
    for goal in ([40, 30], [10, 35], [45, 5], [30, 22], [5, 5], [48, 38], [20, 10], [6, 21], [35, 12], [44, 20],
                 [28, 29]):
        goal = torch.tensor([goal])
        paths, lengths, accepted = plan(goal)
        ref = plan_moves(env.map_state(), env.agent_cells(), goal, **planner_options(env.cfg))
        assert bool(accepted[0]) == bool(ref.accepted[0])
        n = int(ref.lengths[0])
        assert int(lengths[0]) == n and torch.equal(paths[0, :n], ref.paths[0, :n])
        accepted_any += int(n > 5)
        behind_door += int(bool(accepted[0]) and int(goal[0, 0]) < 12)
        if goal.tolist() == [[28, 29]]:
            assert bool(accepted[0])
    assert accepted_any >= 3  # the comparison covers real paths, not only rejections
    assert (behind_door > 0) == narrow_passage_fallback


def corridor_map():
    """Two frontiers along a corridor of known-free cells: near one at x = 1.5 m, far one at x = 9.0 m."""
    state = np.full((120, 30), OCCUPIED, np.uint8)
    state[15:90, 10:20] = FREE  # corridor x in [1.5, 9.0) m, y in [1.0, 2.0) m
    state[90:, 10:20] = UNKNOWN
    state[5:15, 10:20] = UNKNOWN
    return state


def test_fbe_picks_the_nearest_reachable_frontier_and_waypoints_within_range():
    env = FakeEnv(corridor_map(), agent_xy=(2.55, 1.55), agent_yaw=0.0)
    policy = FrontierPolicy(seed=0)
    policy.reset(env)
    action = policy.act(None, env)
    target = policy.target_cell[0].tolist()
    assert target[0] == 15  # the near frontier row (x = 1.5 m), not the far one
    assert float(action[0, 0]) < 0  # behind the agent
    # Blacklist it as if the task had rejected the goal: the far frontier is next, 6.4 m range -> waypoint.
    env.rejected_goal = torch.ones(1, dtype=torch.long)
    action = policy.act(None, env)
    assert policy.target_cell[0, 0].item() == 89
    forward_m = float(action[0, 0]) * env.cfg.translation_range_m
    assert 5.5 < forward_m <= 6.4  # the farthest path cell still inside the action range
    assert policy.blacklist[0, 15].any()


def test_fbe_stays_when_nothing_is_left_to_explore():
    env = FakeEnv(room_map(), agent_xy=(3.0, 3.0))
    policy = FrontierPolicy()
    policy.reset(env)
    assert torch.allclose(policy.act(None, env), torch.zeros(1, 3))


def test_load_policy_names_and_errors(tmp_path):
    env = FakeEnv(room_map(), agent_xy=(3.0, 3.0))
    assert isinstance(load_policy("FBE", env), FrontierPolicy)
    assert isinstance(load_policy("vacuum", env, seed=3), VacuumPolicy)
    assert load_policy("random", env, seed=3, std=0.3).std == 0.3
    with pytest.raises(ValueError, match="unknown policy"):
        load_policy("greedy", env)
    with pytest.raises(FileNotFoundError, match="no checkpoint"):
        load_policy(str(tmp_path / "missing.zip"), env)


# ---------------------------------------------------------------------------------------------------------------
# in the simulator: a two-room scene made of boxes
# ---------------------------------------------------------------------------------------------------------------


def two_room_geometry() -> SceneGeometry:
    """Rooms A (x in [0, 5]) and B (x in [5, 10]), y in [0, 5], joined by a 1 m door at y in [2, 3].

    A partition in B (x = 7.5, y in [0, 3.5]) hides B's south-east corner from the door.
    """
    t, height = 0.06, 2.6
    boxes, kinds = [], []

    def add(x0, x1, y0, y1, z0, z1, kind):
        boxes.append([(x0 + x1) / 2, (y0 + y1) / 2, (z0 + z1) / 2, (x1 - x0) / 2, (y1 - y0) / 2, (z1 - z0) / 2])
        kinds.append(kind)

    add(-t, 10 + t, -t, 5 + t, -0.05, 0.0, "floor")
    add(-t, 10 + t, -t, 5 + t, height, height + 0.05, "ceiling")
    add(-t, t, -t, 5 + t, 0, height, "wall")
    add(10 - t, 10 + t, -t, 5 + t, 0, height, "wall")
    add(-t, 10 + t, -t, t, 0, height, "wall")
    add(-t, 10 + t, 5 - t, 5 + t, 0, height, "wall")
    add(5 - t, 5 + t, t, 2.0, 0, height, "wall")  # the dividing wall, door at y in [2, 3] ...
    add(5 - t, 5 + t, 3.0, 5 - t, 0, height, "wall")
    add(5 - t, 5 + t, 2.0, 3.0, 2.1, height, "wall")  # ... under a lintel
    add(7.44, 7.56, t, 3.5, 0, height, "wall")  # a partition in room B: its east end hides behind it
    add(1.5, 2.3, 3.6, 4.4, 0, 0.75, "furniture")  # a low table in room A
    arr = np.asarray(boxes, np.float32)
    bounds = np.stack([(arr[:, :3] - arr[:, 3:]).min(0), (arr[:, :3] + arr[:, 3:]).max(0)]).astype(np.float32)
    return SceneGeometry(name="test-two-room-v2", boxes=arr, box_kinds=kinds, bounds=bounds,
                         metadata={"footprint_rects": [[0.0, 0.0, 10.0, 5.0]], "rooms": 2})


@dataclass(frozen=True)
class TwoRoomSource(SceneSource):
    """A catalog entry for the in-memory two-room scene (the env takes SceneSource objects as scene specs)."""

    def geometry(self, cache_dir=None) -> SceneGeometry:
        return two_room_geometry()


TWO_ROOMS = TwoRoomSource(name="test-two-room-v2", group="test-two-room", kind="boxes")
SMALL_CAMERAS = dict(camera_width=64, camera_height=64)
"""Test renders: 64 x 64 pixels per camera map the rooms as well and render much faster."""


def make_test_env(**kwargs):
    import gleam_ms

    kwargs.setdefault("render_backend", "cpu")
    kwargs.setdefault("scenes", [TWO_ROOMS])
    config = dict(SMALL_CAMERAS, scene_update_prob=0.0, success_coverage=1.0)  # episodes run their budget
    config.update(kwargs.pop("config", {}))
    return gym.make(gleam_ms.ENV_ID, obs_mode="state_dict", config=config, **kwargs)


@pytest.fixture(scope="module")
def env():
    env = make_test_env()
    yield env
    env.close()


START_A = (1.0, 1.0, 0.0)
"""In room A's far corner, facing the dividing wall."""


def run_episode(env, policy, start=START_A, budget=50, seed=0):
    obs, info = env.reset(seed=seed, options={"start_pose": start})
    base = env.unwrapped
    policy.reset(base, seed=seed)
    xys, steps = [base.agent_xy[0].tolist()], 0
    for steps in range(1, budget + 1):
        action = policy.act(obs, base)
        assert base.single_action_space.contains(np.asarray(action.cpu()[0], np.float32))
        obs, _, terminated, truncated, info = env.step(action)
        xys.append(base.agent_xy[0].tolist())
        if bool(terminated[0]) or bool(truncated[0]):
            break
    return np.asarray(xys), info, steps


@pytest.mark.render
def test_fbe_reaches_the_far_room(env):
    xys, info, steps = run_episode(env, FrontierPolicy(), budget=20)
    # It crossed the door into room B and went up to the partition (x = 7.5) or past it ...
    up_to_partition = xys[:, 0] > 7.0
    assert up_to_partition.any(), f"FBE never reached room B's partition: positions {xys.round(2).tolist()}"
    # ... and saw behind it: the layout cells of the corner it hides are covered.
    base = env.unwrapped
    gt = base.scene_ground_truths()[0]
    centres = gt.cell_centre(np.argwhere(gt.layout))
    hidden = np.argwhere(gt.layout)[(centres[:, 0] > 7.6) & (centres[:, 1] < 3.4)]
    assert len(hidden) > 20 and base.covered[0].cpu().numpy()[hidden[:, 0], hidden[:, 1]].all()
    assert not bool(info["collision"][0])
    assert float(info["coverage"][0]) > 0.9


@pytest.mark.render
@pytest.mark.parametrize("name", ["random", "vacuum", "fbe"])
def test_baselines_run_a_full_episode(env, name):
    budget = 25
    policy = load_policy(name, env.unwrapped, seed=0)
    xys, info, steps = run_episode(env, policy, budget=budget)
    assert steps == budget or bool(info["fail"][0]) or bool(info["success"][0])
    assert 0.0 < float(info["coverage"][0]) <= 1.0
    if name != "random":  # the heuristics judge safety on their own map: no crash in this plain scene
        assert not bool(info["collision"][0]) and np.ptp(xys[:, 0]) > 1.0


@pytest.mark.render
def test_sb3_checkpoints_are_loaded_and_checked(env, tmp_path):
    from stable_baselines3 import PPO

    from gleam_ms.policies.sb3_policy import env_flat_observation_space

    base = env.unwrapped

    class FlatSpaces(gym.Env):
        def __init__(self, observation_space, action_space):
            self.observation_space, self.action_space = observation_space, action_space

    good = PPO("MultiInputPolicy", FlatSpaces(env_flat_observation_space(base), base.single_action_space),
               n_steps=8, batch_size=8, policy_kwargs=dict(net_arch=[8]), device="cpu")
    good.save(tmp_path / "good.zip")
    policy = load_policy(str(tmp_path / "good.zip"), base)
    obs, _ = env.reset(seed=0, options={"start_pose": START_A})
    action = policy.act(obs, base)
    assert action.shape == (1, 3) and base.single_action_space.contains(np.asarray(action[0], np.float32).clip(-1, 1))
    obs_space = gym.spaces.Dict({"ego_map": gym.spaces.Box(0, 3, (64, 64), np.uint8),
                                 "pose_history": gym.spaces.Box(-np.inf, np.inf, (30, 3), np.float32)})
    other = PPO("MultiInputPolicy", FlatSpaces(obs_space, base.single_action_space), n_steps=8, batch_size=8,
                policy_kwargs=dict(net_arch=[8]), device="cpu")
    other.save(tmp_path / "other.zip")
    with pytest.raises(ValueError, match="ego_map"):
        load_policy(str(tmp_path / "other.zip"), base)
