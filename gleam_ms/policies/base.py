"""The interface every exploration policy implements, plus goal-to-action helpers the baselines share.

A policy drives all ``B`` sub-environments of one (batched) ``GLEAM-Explore-v0`` env at once:

.. code-block:: python

    env = gym.make("GLEAM-Explore-v0", render_backend="cpu")
    policy = load_policy("fbe", env.unwrapped, seed=0)
    obs, info = env.reset(seed=0)
    policy.reset(env.unwrapped)                     # every env starts a new episode
    while True:
        action = policy.act(obs, env.unwrapped)     # (B, 3) for goal_se2, (B,) for goal_cell
        obs, reward, terminated, truncated, info = env.step(action)
        if (terminated | truncated).all():
            break

``env`` is always the *unwrapped* :class:`~gleam_ms.tasks.explore.GleamExploreEnv`. Heuristic baselines
read its public state (``map_state()``, ``believed_xy``, ``believed_yaw``, ``believed_cells()``: the pose the agent
believes, the true one unless pose noise under the "observation" model moves it; ``gt.origin_xy``, ``cfg``,
``rejected_goal``); learned policies read only ``obs``. Actions come back as torch tensors on
``env.device`` and are valid for ``env.control_mode``.
"""

from __future__ import annotations

from typing import Any, Optional, Sequence, Union

import numpy as np
import torch

from gleam_ms.ops.navigation import wrap_angle

__all__ = ["ExplorationPolicy", "EnvIndex", "as_env_index", "world_goal_to_action", "policy_rng",
           "safe_reachable_cells", "approach_cells", "frontier_targets"]

EnvIndex = Union[None, torch.Tensor, np.ndarray, Sequence[int]]
"""Which sub-envs a call concerns; ``None`` means all of them."""


def as_env_index(env_idx: EnvIndex, num_envs: int, device: Union[torch.device, str]) -> torch.Tensor:
    """Normalise ``env_idx`` to a (n,) long tensor on ``device``."""
    if env_idx is None:
        return torch.arange(num_envs, device=device)
    return torch.as_tensor(np.asarray(env_idx.cpu() if isinstance(env_idx, torch.Tensor) else env_idx),
                           dtype=torch.long, device=device).reshape(-1)


def policy_rng(seed: Optional[int]) -> np.random.Generator:
    """The generator a policy draws its random choices from (CPU numpy, so draws don't depend on the device)."""
    return np.random.default_rng(seed)


class ExplorationPolicy:
    """Base class of exploration policies (baselines and trained models).

    Subclasses override :meth:`act` and, when they keep per-episode memory, :meth:`reset`.

    Attributes:
        name: short identifier written into result files (``"random"``, ``"fbe"``, ``"ppo:model.zip"``).
    """

    name: str = "policy"
    privileged: bool = False
    """Whether the policy reads ground truth (the oracle): such rows are labelled privileged and never ranked."""

    def __init__(self, seed: Optional[int] = None) -> None:
        self.seed = seed
        self.rng = policy_rng(seed)

    def reset(self, env: Any, env_idx: EnvIndex = None, seed: Optional[int] = None) -> None:
        """Forget the memory of the envs ``env_idx`` (all when None): they have just been reset.

        Args:
            env: the unwrapped GleamExploreEnv, already reset (its maps and scene sizes are current).
            env_idx: sub-envs that start a new episode.
            seed: optional new seed for the policy's random draws (the evaluator passes one per episode,
                so a resumed evaluation repeats exactly the episodes it would have run).
        """
        if seed is not None:
            self.rng = policy_rng(seed)

    def act(self, obs: Any, env: Any) -> torch.Tensor:
        """Actions for all ``env.num_envs`` sub-envs given the batched observation ``obs``.

        Returns:
            ``goal_se2``: (B, 3) float32 in [-1, 1]; ``goal_cell``: (B,) long ego-map cell indices.
        """
        raise NotImplementedError

    def __repr__(self) -> str:
        return f"{type(self).__name__}(name={self.name!r}, seed={self.seed!r})"


def world_goal_to_action(env: Any, goal_xy: torch.Tensor, turn_rad: Optional[torch.Tensor] = None) -> torch.Tensor:
    """Encode world-frame goals as actions of ``env.control_mode`` (the inverse of the env's decoding).

    Args:
        env: the unwrapped GleamExploreEnv (reads ``believed_xy``, ``believed_yaw``, ``cfg``, ``control_mode``).
        goal_xy: (B, 2) world goals, metres.
        turn_rad: (B,) heading change at the goal (``goal_se2`` only; zero when None).

    Returns:
        ``goal_se2``: (B, 3) float32 ``(forward, left) / translation_range_m`` and ``turn / rotation_range_rad``,
        clipped to [-1, 1]; ``goal_cell``: (B,) long index of the ego cell holding the goal (rounded, clipped to
        the ego map; the heading is kept by that control mode).
    """
    cfg = env.cfg
    agent_xy = env.believed_xy.to(goal_xy.device)  # actions are relative to the pose the agent believes
    yaw = env.believed_yaw.to(goal_xy.device)
    delta = goal_xy.float() - agent_xy
    c, s = torch.cos(yaw), torch.sin(yaw)
    forward = c * delta[:, 0] + s * delta[:, 1]
    left = -s * delta[:, 0] + c * delta[:, 1]
    if env.control_mode == "goal_se2":
        turn = torch.zeros_like(forward) if turn_rad is None else wrap_angle(turn_rad.to(forward))
        action = torch.stack([forward / cfg.translation_range_m, left / cfg.translation_range_m,
                              turn / cfg.rotation_range_rad], -1)
        return action.clamp(-1.0, 1.0).float()
    size, half = cfg.ego_map_size, cfg.ego_map_size // 2
    rows = torch.round(forward / cfg.ego_cell_size_m).long() + half
    cols = torch.round(left / cfg.ego_cell_size_m).long() + half
    return rows.clamp(0, size - 1) * size + cols.clamp(0, size - 1)


SAFE_EXTRA_CLEARANCE_M = 0.1
"""How much farther than the planner the heuristic baselines (and the goal mask) keep from obstacles and unknown
cells when they pick a goal (:func:`safe_reachable_cells`)."""


def own_traversable(env: Any, extra_clearance_m: float = 0.0, unknown_is_obstacle: bool = False) -> torch.Tensor:
    """(B, H, W) bool cells of the agents' *own* maps a baseline considers safe to fly through.

    With the defaults these are the task planner's cells (known-free cells farther than the planner's clearance,
    drone radius + ``planning_margin_m``, from known obstacles) without the planner's way out for a trapped agent
    (:func:`gleam_ms.ops.navigation.traversable_cells`; :func:`planner_cells` has it).
    ``extra_clearance_m`` keeps that much more distance; ``unknown_is_obstacle`` keeps the same clearance
    from unknown cells too (an unknown cell next to free space is often an obstacle the cameras have not
    seen, and the task's collision check uses the real scene). Each agent's own cell always counts as
    traversable.
    """
    from gleam_ms.core.constants import OCCUPIED, UNKNOWN
    from gleam_ms.ops.navigation import free_cells_clear_of

    state = env.map_state()
    hazard = state == OCCUPIED
    if unknown_is_obstacle:
        hazard = hazard | (state == UNKNOWN)
    traversable = free_cells_clear_of(state, hazard, inflation_cells(env, extra_clearance_m))
    cells = env.believed_cells()
    traversable[torch.arange(state.shape[0], device=state.device), cells[:, 0], cells[:, 1]] = True
    return traversable


def safe_reachable_cells(env: Any, extra_clearance_m: float, fall_back_to_planner: bool = False,
                         targets: Optional[torch.Tensor] = None) -> tuple[torch.Tensor, torch.Tensor]:
    """The cells a baseline aims through, and the geodesic distance (cells) to them from each agent.

    The safe set keeps ``extra_clearance_m`` more than the planner from known obstacles *and* from unknown cells
    (:func:`own_traversable`). Where that leaves an agent boxed in (hemmed in by unseen space, e.g. right at a
    wall: no cell but its own is reachable), that env falls back to the planner's own rule: ``own_traversable``
    with its defaults, or with ``fall_back_to_planner`` the task's ``planner_traversable()`` (which also lets a
    trapped agent out).

    The extra clearance is a preference, never a wall: with ``targets`` (B, H, W) bool (the cells the policy
    wants to reach, e.g. where its frontiers can be approached), an env whose safe set reaches none of them
    takes the task planner's cells instead (:func:`planner_cells`), and where those reach none either, the
    planner's narrow-passage cells (the drone radius alone). So a doorway the drone fits through, seen at
    grazing angles and hemmed in by unknown cells, never hides what lies behind it.

    Returns:
        (B, H, W) bool safe cells and (B, H, W) float distance (inf where unreachable).
    """
    from gleam_ms.ops.planning import geodesic_distance

    start = env.believed_cells()
    connectivity = env.cfg.path_connectivity
    safe = own_traversable(env, extra_clearance_m, unknown_is_obstacle=True)
    distance = geodesic_distance(safe, start, connectivity=connectivity)
    boxed = torch.isfinite(distance).flatten(1).sum(1) <= 1
    if bool(boxed.any()):
        loose = env.planner_traversable() if fall_back_to_planner else own_traversable(env)
        safe = torch.where(boxed[:, None, None], loose, safe)
        distance = geodesic_distance(safe, start, connectivity=connectivity)
    if targets is None:
        return safe, distance
    for narrow in (False, True):
        missed = _reaches_none(distance, targets)
        if not bool(missed.any()):
            break
        which = torch.nonzero(missed)[:, 0]
        loose = planner_cells(env, narrow)[which]
        safe[which] = loose
        distance[which] = geodesic_distance(loose, start[which], connectivity=connectivity)
    return safe, distance


def approach_cells(frontier: torch.Tensor, radius_cells: int) -> torch.Tensor:
    """(B, H, W) bool cells within ``radius_cells`` (Chebyshev) of a cell of ``frontier`` (B, H, W) bool: where
    a frontier can be approached from (its cells border unknown space, so they are never safe themselves)."""
    grown = torch.nn.functional.max_pool2d(frontier[:, None].float(), kernel_size=2 * radius_cells + 1, stride=1,
                                           padding=radius_cells)
    return grown[:, 0] > 0.5


def frontier_targets(env: Any, radius_cells: int, min_cluster_cells: int = 3) -> torch.Tensor:
    """(B, H, W) bool approach cells of the frontier clusters (at least ``min_cluster_cells``) of the agents' maps,
    by the task's frontier rule: the ``targets`` of :func:`safe_reachable_cells` for baselines that explore."""
    from gleam_ms.ops.frontier import frontier_clusters, frontier_mask

    frontier = frontier_mask(env.map_state(), env.cfg.frontier_variant)
    clusters = frontier_clusters(frontier, connectivity=8, min_size=min_cluster_cells)
    return approach_cells(clusters.labels > 0, radius_cells)


def _reaches_none(distance: torch.Tensor, targets: torch.Tensor) -> torch.Tensor:
    """(B,) bool: no cell of ``targets`` (B, H, W) has a finite ``distance``, while some target exists."""
    reached = (torch.isfinite(distance) & targets).flatten(1).any(1)
    return targets.flatten(1).any(1) & ~reached


def planner_inflation_cells(env: Any) -> int:
    """Obstacle inflation (cells) of the task's planner: drone radius + planning margin, rounded up."""
    from gleam_ms.ops.navigation import planner_inflation_cells as of_config

    return of_config(env.cfg)


def narrow_inflation_cells(env: Any) -> Optional[int]:
    """Obstacle inflation (cells) of the planner's second search (the drone radius alone), or None when off."""
    from gleam_ms.ops.navigation import narrow_inflation_cells as of_config

    return of_config(env.cfg)


def planner_cells(env: Any, narrow: bool = False) -> torch.Tensor:
    """(B, H, W) bool the task planner's traversable cells on the agents' maps (with ``narrow``, those of its
    second search; the first's when that is off), for any host of the policy interface."""
    from gleam_ms.ops.navigation import planner_cells_of

    return planner_cells_of(env.map_state(), env.believed_cells(), env.cfg, narrow)


def inflation_cells(env: Any, extra_clearance_m: float = 0.0) -> int:
    """The planner's inflation plus ``extra_clearance_m`` rounded up to cells."""
    return planner_inflation_cells(env) + int(np.ceil(max(float(extra_clearance_m), 0.0) / env.cfg.map_cell_size_m
                                                      - 1e-9))


def task_paths(env: Any):
    """A function ``goal (B, 2) -> (paths, lengths, accepted)`` giving the task planner's path to a goal.

    It mirrors :func:`gleam_ms.ops.navigation.plan_moves` (same traversable cells, distance field and path
    extraction, so the same tie-breaking, and the same second search at the drone radius for goals the first
    does not reach within the limit), but computes the distance fields from the agents once, so many candidate
    goals can be checked cheaply. A goal next to unknown cells, which the first search's unknown-cell rule spares,
    gets that search's field again with the goal open (rare: safe-set goals keep off unknown cells).
    ``tests/test_policies.py`` checks that both agree.
    """
    from gleam_ms.core.constants import FREE, OCCUPIED
    from gleam_ms.ops.navigation import pad_path_steps, traversable_cells, unknown_clearance_cells
    from gleam_ms.ops.planning import geodesic_distance, shortest_path

    cfg = env.cfg
    state = env.map_state()
    start = env.believed_cells()
    max_cells = cfg.max_path_length_m / cfg.map_cell_size_m
    tiers = [(planner_inflation_cells(env), False, unknown_clearance_cells(cfg))]
    narrow = narrow_inflation_cells(env)
    if narrow is not None and narrow < tiers[0][0]:
        tiers.append((narrow, True, 0))
    fields = []
    for inflate, narrow_rule, unknown_clearance in tiers:
        traversable = traversable_cells(state, start, inflate, narrow=narrow_rule,
                                        unknown_clearance_cells=unknown_clearance)
        fields.append((traversable, geodesic_distance(traversable, start, connectivity=cfg.path_connectivity),
                       inflate, unknown_clearance))
    b, h, w = state.shape
    env_ix = torch.arange(b, device=state.device)

    def with_goal_open(field: tuple, goal: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        traversable, distance, inflate, unknown_clearance = field
        # Only a known-free goal outside the cells can be one the unseen-space rule closed.
        closed = (state[env_ix, goal[:, 0], goal[:, 1]] == FREE) & ~traversable[env_ix, goal[:, 0], goal[:, 1]]
        if unknown_clearance == 0 or not bool(closed.any()):
            return traversable, distance
        which = torch.nonzero(closed)[:, 0]
        reopened = traversable_cells(state[which], start[which], inflate, unknown_clearance_cells=unknown_clearance,
                                     open_cells=goal[which])
        which_open = torch.arange(len(which), device=state.device)
        opened = reopened[which_open, goal[which, 0], goal[which, 1]]  # elsewhere nothing changed
        if not bool(opened.any()):
            return traversable, distance
        which, reopened = which[opened], reopened[opened]
        traversable, distance = traversable.clone(), distance.clone()
        traversable[which] = reopened
        distance[which] = geodesic_distance(reopened, start[which], connectivity=cfg.path_connectivity)
        return traversable, distance

    def plan(goal: torch.Tensor):
        inside = (goal[:, 0] >= 0) & (goal[:, 0] < h) & (goal[:, 1] >= 0) & (goal[:, 1] < w)
        goal = torch.stack([goal[:, 0].clamp(0, h - 1), goal[:, 1].clamp(0, w - 1)], -1)
        free_goal = inside & (state[env_ix, goal[:, 0], goal[:, 1]] != OCCUPIED)
        paths, lengths, accepted = None, None, torch.zeros(b, dtype=torch.bool, device=state.device)
        for field in fields:
            traversable, distance = with_goal_open(field, goal)
            d = distance[env_ix, goal[:, 0], goal[:, 1]]
            ok = free_goal & ~accepted & torch.isfinite(d) & (d <= max_cells)
            tier_paths, tier_lengths, _ = shortest_path(traversable, start, goal, connectivity=cfg.path_connectivity,
                                                        distance=distance)
            if paths is None:
                paths, lengths = tier_paths, torch.where(ok, tier_lengths, torch.zeros_like(tier_lengths))
            elif bool(ok.any()):
                steps = max(paths.shape[1], tier_paths.shape[1])
                paths = torch.where(ok[:, None, None], pad_path_steps(tier_paths, steps), pad_path_steps(paths, steps))
                lengths = torch.where(ok, tier_lengths, lengths)
            accepted |= ok
        return paths, lengths, accepted

    return plan


def first_safe_goal(env: Any, candidates: torch.Tensor, valid: torch.Tensor,
                    safe: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The first candidate goal per env whose path, *as the task will plan it*, stays inside ``safe``.

    The task re-plans every goal on the current map with its own tie-breaking, so its path to a goal on a
    safe route may still hug unseen space. Each candidate's task path is replayed with :func:`task_paths`,
    in order, until one per env qualifies.

    Args:
        candidates: (B, K, 2) long goal cells, most preferred first.
        valid: (B, K) bool which candidates exist.
        safe: (B, H, W) bool cells the path may use (the start cell is always allowed).

    Returns:
        (B, 2) long chosen cell (the agent's cell where none qualifies), (B,) bool found and (B,) long index
        of the chosen candidate (-1 where none).
    """
    start = env.believed_cells()
    b, h, w = safe.shape
    device = safe.device
    env_ix = torch.arange(b, device=device)
    chosen, found = start.clone(), torch.zeros(b, dtype=torch.bool, device=device)
    index = torch.full((b,), -1, dtype=torch.long, device=device)
    plan = None
    for k in range(candidates.shape[1]):
        todo = valid[:, k] & ~found
        if not bool(todo.any()):
            continue
        plan = plan or task_paths(env)
        goal = torch.where(todo[:, None], candidates[:, k], start)
        paths, lengths, accepted = plan(goal)
        steps = paths.shape[1]
        if steps:
            on_path = torch.arange(steps, device=device)[None] < lengths[:, None]
            ok = safe[env_ix[:, None].expand(b, steps), paths[..., 0].clamp(0, h - 1), paths[..., 1].clamp(0, w - 1)]
            ok = ok | ~on_path
            ok[:, 0] = True  # the start cell
            path_safe = ok.all(1)
        else:
            path_safe = torch.ones(b, dtype=torch.bool, device=device)
        good = todo & accepted & path_safe
        chosen = torch.where(good[:, None], goal, chosen)
        index = torch.where(good, torch.full_like(index, k), index)
        found |= good
        if bool(found.all()):
            break
    return chosen, found, index
