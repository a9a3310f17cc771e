"""The oracle explorer (**privileged**): greedy next-best views scored on the scene's true observable surface.

It is an upper bound and a teacher, never a method: it reads ground truth that no honest policy gets (the target
voxels the task's 3D coverage counts, which of them the episode has seen, and the real collision map). Every
table and document labels it *privileged*, and it is never ranked against the methods.

What it knows, and what it does not:

* **Its candidates** are the viewpoints of a lattice over the scene's true navigable space
  (:mod:`gleam_ms.policies.oracle_views`), each with the target voxels its four cameras see at heading 0.
* **A candidate's gain** is the number of observable target voxels it would add: the sparse product of its row with
  the voxels the episode has not seen yet. Rendering there adds exactly that many (a test counts them).
* **It flies like every policy.** A goal is a ``goal_se2`` action (the move and a turn to heading 0) that the task
  plans on the agent's own map, with the same planner, path limit, collision check and navigation fence. It only
  picks goals that the task's planner accepts now, replaying each with :meth:`gleam_ms.explorer.planner.Planner.candidate_paths`,
  and drops any whose path the real collision map would stop (privileged, so it never collides).

**Choice: observable voxels newly seen per keyframe** (the budget counts keyframes, not metres). A viewpoint the
planner reaches now, within the action range, costs one keyframe; one it reaches only farther away costs
``ceil(path / reach_m)`` keyframes (at least two). The best near viewpoint wins unless a farther one has a better
rate; then it flies to the near viewpoint that is geodesically closest to that target on its own map (keeping the
target while it stays within ``commitment`` of the best rate). Where no viewpoint with a gain is reachable on the
map (what is left lies behind unseen space), it flies as FBE does, never along a path the real geometry blocks.

**Lookahead.** ``lookahead=2`` (``--policy oracle_lookahead``) values a near candidate by its own gain plus the best
gain of a second viewpoint within one move of it, on what the first leaves unseen (for the ``lookahead_width`` best
near candidates). On 25 scenes of the 131-scene set it tied plain greedy (docs/results.md, "The oracle's
lookahead"), so the default is greedy, the cheaper of the two.
"""

from __future__ import annotations

import math
from typing import Any, Optional

import numpy as np
import torch
import torch.nn.functional as F

from gleam_ms.core.constants import FREE, OCCUPIED
from gleam_ms.ops.masks import flat_nonzero
from gleam_ms.ops.navigation import decode_goal_cell, decode_goal_se2, first_collision, planner_cells_of
from gleam_ms.ops.planning import geodesic_distance
from gleam_ms.explorer.view import ExplorerView
from gleam_ms.policies.base import ExplorationPolicy, world_goal_to_action
from gleam_ms.policies.fbe import FrontierPolicy
from gleam_ms.policies.oracle_views import ViewSet, build_view_sets

__all__ = ["OraclePolicy", "require_ground_truth"]


def require_ground_truth(view: ExplorerView, teaches_goal_cell: bool = False) -> None:
    """Refuse, in one line, a view that cannot give the oracle its privileged inputs: one with the ground-truth
    handle and a non-empty observable 3D target in every env, acting in ``goal_se2`` (or in ``goal_cell``, as the
    teacher of a ``goal_cell`` student)."""
    if not view.grants_privileged:
        raise ValueError("--policy oracle is privileged: it reads the scene's ground truth, which this view does "
                         "not give; use an honest policy here")
    inputs = view.privileged_inputs()
    totals = inputs.surface.surface.flatten(1).sum(1)
    empty = [name for name, n in zip(inputs.scene_names, totals.tolist()) if n == 0]
    if empty:
        raise ValueError(f"--policy oracle needs the scene's observable 3D surface, and {', '.join(empty)} has none "
                         f"(0 target voxels); check the scene with python -m gleam_ms.tools.scene_check")
    if view.control_mode != "goal_se2" and not (teaches_goal_cell and view.control_mode == "goal_cell"):
        raise ValueError(f"--policy oracle acts in goal_se2 (it turns to the heading its views were rendered at), "
                         f"not {view.control_mode}; drop --control-mode")


class OraclePolicy(ExplorationPolicy):
    """Privileged greedy next-best-view explorer (module doc)."""

    name = "oracle"
    privileged = True

    def __init__(self, lookahead: int = 1, lookahead_width: int = 8, spacing_m: float = 0.5, max_views: int = 1500,
                 reach_m: float = 6.0, candidates_checked: int = 12, commitment: float = 0.8,
                 cache_dir: Optional[str] = None, teaches_goal_cell: bool = False, seed: Optional[int] = None) -> None:
        super().__init__(seed)
        self.teaches_goal_cell = bool(teaches_goal_cell)
        """Also act in ``goal_cell``: a ``goal_cell`` student's label is the cell of the oracle's goal (that control
        mode keeps the heading, so the turn to the views' heading is dropped)."""
        if lookahead not in (1, 2):
            raise ValueError(f"lookahead must be 1 (greedy) or 2 (two goals deep), got {lookahead}")
        self.lookahead = int(lookahead)
        self.name = "oracle" if self.lookahead == 1 else "oracle_lookahead"
        self.lookahead_width = int(lookahead_width)
        self.spacing_m, self.max_views = float(spacing_m), int(max_views)
        self.reach_m = float(reach_m)
        self.candidates_checked = int(candidates_checked)
        self.commitment = float(commitment)
        self.cache_dir = cache_dir
        self.fallback = FrontierPolicy(seed=seed)
        self.views: list[ViewSet] = []
        self._targets: list[torch.Tensor] = []
        self._memo: dict[tuple, ViewSet] = {}
        self.travel_target: list[int] = []
        """Per env, the viewpoint it is travelling to (-1 when none)."""
        self.last_gain: Optional[np.ndarray] = None
        """(B,) the predicted gain (voxels) of the last chosen goals; -1 where FBE chose (for tests and logs)."""

    # ------------------------------------------------------------------ episodes
    def _reset(self, view: ExplorerView, env_idx=None, seed: Optional[int] = None) -> None:
        require_ground_truth(view, self.teaches_goal_cell)
        inputs = view.privileged_inputs()
        self.fallback.reset(view, env_idx, seed)
        surface = inputs.surface.surface.reshape(view.num_envs, -1)
        targets = [flat_nonzero(surface[b]) for b in range(view.num_envs)]
        keys = [(name, int(t.numel())) for name, t in zip(inputs.scene_names, targets)]
        if any(k not in self._memo for k in keys):
            self._memo.update(zip(keys, build_view_sets(view, targets, self.spacing_m, self.max_views,
                                                        self.cache_dir)))
        self.views = [self._memo[k] for k in keys]
        self._targets = targets
        self.travel_target = [-1] * view.num_envs

    # ------------------------------------------------------------------ acting
    def _act(self, obs: Any, view: ExplorerView) -> torch.Tensor:
        if len(self.views) != view.num_envs:
            self._reset(view, None, None)
        cfg, device = view.cfg, view.device
        state = view.map_state()
        b, h, w = state.shape
        start = view.believed_cells()
        reach_now = self._planner_distance(view, state, start)
        ranked: list[list[int]] = []
        gains_of: list[np.ndarray] = []
        for e in range(b):
            order, gains = self._rank(view, e, self.unseen_targets(view, e), reach_now[e], state[e])
            ranked.append(order)
            gains_of.append(gains)

        plan = view.planner().candidate_paths()
        goal_cells, chosen = self._first_safe(view, ranked, start, plan)
        goal_xy = view.frame.origin_xy + (goal_cells.float() + 0.5) * cfg.map_cell_size_m
        turn = -view.believed_yaw  # the views were rendered at heading 0
        action = world_goal_to_action(view, goal_xy, turn)
        self.last_gain = np.array([gains_of[e][chosen[e]] if chosen[e] >= 0 else -1.0 for e in range(b)])
        needs_fallback = torch.as_tensor([c < 0 for c in chosen], device=device)
        if bool(needs_fallback.any()):
            fbe = self._without_collision(view, self.fallback.act(obs, view), plan)
            action = torch.where(_rows(needs_fallback, action), fbe, action)
        else:
            self.fallback.target_cell[:] = -1  # FBE's rejection bookkeeping concerns its own goals only
        return action

    def unseen_targets(self, view: ExplorerView, e: int) -> np.ndarray:
        """(M,) float32 1 where env ``e``'s target voxel (lexicographic order) has not been seen yet, else 0."""
        hits = view.privileged_inputs().surface.hit[e].reshape(-1)
        return (~hits.index_select(0, self._targets[e])).cpu().numpy().astype(np.float32)

    def view_gains(self, view: ExplorerView, e: int, views: Optional[np.ndarray] = None) -> np.ndarray:
        """(K,) float64 target voxels each viewpoint of env ``e`` would add now (only ``views``, when given; the
        others 0): the product of the view set with :meth:`unseen_targets`."""
        view_set = self.views[e]
        rows = np.arange(view_set.num_views) if views is None else np.asarray(views, np.int64)
        return _gains(view_set, self.unseen_targets(view, e), rows)

    def _planner_distance(self, view: ExplorerView, state: torch.Tensor, start: torch.Tensor) -> torch.Tensor:
        """(B, H, W) geodesic cells from the agents to each cell as a goal, by the planner's two searches (a known-free
        goal that the unseen-space rule closes is reached from its nearest open neighbour, as the planner opens it).
        """
        cfg = view.cfg
        best = None
        for narrow in (False, True):
            cells = view.planner().traversable(narrow)
            d = geodesic_distance(cells, start, connectivity=cfg.path_connectivity)
            via = _via_nearest_neighbour(d)
            opened = torch.where((state == FREE) & ~cells, via, torch.full_like(d, math.inf))
            d = torch.minimum(d, opened)
            best = d if best is None else torch.minimum(best, d)
        return best

    def _rank(self, view: ExplorerView, e: int, unseen: np.ndarray, distance: torch.Tensor,
              state: torch.Tensor) -> tuple[list[int], np.ndarray]:
        """Env ``e``'s candidate viewpoints, best first, and every viewpoint's gain (module doc)."""
        cfg = view.cfg
        views = self.views[e]
        cells = torch.as_tensor(views.cells, device=distance.device)
        d = distance[cells[:, 0], cells[:, 1]].cpu().numpy().astype(np.float64)
        # A viewpoint the map does not reach yet cannot be chosen: its gain is not needed.
        gains = _gains(views, unseen, np.flatnonzero(np.isfinite(d)))
        blocked = (state[cells[:, 0], cells[:, 1]] == OCCUPIED).cpu().numpy()
        xy = view.believed_xy[e].cpu().numpy().astype(np.float64)
        yaw = float(view.believed_yaw[e])
        delta = views.xy.astype(np.float64) - xy
        forward = math.cos(yaw) * delta[:, 0] + math.sin(yaw) * delta[:, 1]
        left = -math.sin(yaw) * delta[:, 0] + math.cos(yaw) * delta[:, 1]
        limit = cfg.translation_range_m - 0.5 * cfg.map_cell_size_m
        max_cells = cfg.max_path_length_m / cfg.map_cell_size_m - 1.0
        reachable = np.isfinite(d) & ~blocked
        near = reachable & (np.abs(forward) <= limit) & (np.abs(left) <= limit) & (d <= max_cells)
        far = reachable & ~near
        keyframes = np.maximum(2.0, np.ceil(d * cfg.map_cell_size_m / self.reach_m))
        far_rate = np.where(far, gains / np.where(far, keyframes, 1.0), 0.0)

        near_ix = np.flatnonzero(near)
        value = gains[near_ix].astype(np.float64)
        if self.lookahead == 2 and len(near_ix):
            value = self._two_deep(views, unseen, near_ix, gains, cfg)
        best_near = float(gains[near_ix].max()) if len(near_ix) else 0.0
        best_far = float(far_rate.max()) if far.any() else 0.0
        target = self.travel_target[e]
        if target >= 0 and not (far[target] and far_rate[target] >= self.commitment * best_far and
                                far_rate[target] > best_near):
            target = -1
        if target < 0 and best_far > best_near and best_far > 0:
            target = int(far_rate.argmax())
        self.travel_target[e] = target
        if target >= 0:  # travel: the near viewpoints closest to the target on the agent's own map
            toward = self._distance_from(view, state, views.cells[target], views.cells[near_ix])
            order = near_ix[np.lexsort((-gains[near_ix], toward))]
            return [int(k) for k in order if np.isfinite(toward[np.searchsorted(near_ix, k)])], gains
        if best_near <= 0:
            return [], gains
        order = near_ix[np.lexsort((d[near_ix], -value))]
        return [int(k) for k in order if gains[k] > 0], gains

    def _two_deep(self, views: ViewSet, unseen: np.ndarray, near_ix: np.ndarray, gains: np.ndarray,
                  cfg: Any) -> np.ndarray:
        """Values of the near candidates: their gain, plus, for the ``lookahead_width`` best, the best gain of a
        second viewpoint within one move of them (heading 0 there: an axis-aligned box) on what they leave unseen."""
        value = gains[near_ix].astype(np.float64)
        top = near_ix[np.argsort(-gains[near_ix], kind="stable")[: self.lookahead_width]]
        top = top[gains[top] > 0]
        if not len(top):
            return value
        limit = cfg.translation_range_m - 0.5 * cfg.map_cell_size_m
        offset = np.abs(views.xy[:, None, :] - views.xy[None, top, :]).max(-1)  # (K, m) Chebyshev metres
        within = (offset <= limit) & (offset > 0)
        second_ix = np.flatnonzero(within.any(1) & (gains > 0))  # only these can add anything
        if not len(second_ix):
            return value
        left_unseen = unseen[None, :] * (1.0 - views.visible[top].toarray())  # (m, M)
        second = np.asarray(views.visible[second_ix] @ left_unseen.T)  # (K', m)
        second = np.where(within[second_ix], second, 0.0)
        bonus = dict(zip(top.tolist(), second.max(0).tolist()))
        return value + np.array([bonus.get(int(k), 0.0) for k in near_ix])

    @staticmethod
    def _distance_from(view: ExplorerView, state: torch.Tensor, source: np.ndarray, cells: np.ndarray) -> np.ndarray:
        """Geodesic cells from ``source`` (2,) to ``cells`` (N, 2) over the planner's narrow cells of one map."""
        start = torch.as_tensor(np.asarray(source), dtype=torch.long, device=state.device)[None]
        traversable = planner_cells_of(state[None], start, view.cfg, narrow=True)
        traversable[0, start[0, 0], start[0, 1]] = True
        d = geodesic_distance(traversable, start, connectivity=view.cfg.path_connectivity)
        out = torch.minimum(d, _via_nearest_neighbour(d))[0]
        return out[torch.as_tensor(cells[:, 0]), torch.as_tensor(cells[:, 1])].cpu().numpy().astype(np.float64)

    @staticmethod
    def _without_collision(view: ExplorerView, action: torch.Tensor, plan) -> torch.Tensor:
        """``action`` (of ``view.control_mode``), where the task's path to its goal would touch the real geometry
        replaced by staying (privileged: FBE, which the oracle falls back on, cannot see what its path grazes).
        ``plan`` is this step's :meth:`~gleam_ms.explorer.planner.Planner.candidate_paths`."""
        cfg = view.cfg
        if view.control_mode == "goal_se2":
            goal_xy, _ = decode_goal_se2(action, view.believed_xy, view.believed_yaw, cfg.translation_range_m,
                                         cfg.rotation_range_rad)
        else:
            goal_xy, _ = decode_goal_cell(action, view.believed_xy, view.believed_yaw, cfg.ego_map_size,
                                          cfg.ego_cell_size_m)
        h, w = view.frame.shape
        cells = torch.floor((goal_xy - view.frame.origin_xy) / cfg.map_cell_size_m).long()
        cells = torch.stack([cells[:, 0].clamp(0, h - 1), cells[:, 1].clamp(0, w - 1)], -1)
        paths, lengths, accepted = plan(cells)
        unsafe = accepted & (first_collision(paths, lengths, view.privileged_inputs().ground_truth.collision) >= 0)
        stay = world_goal_to_action(view, view.believed_xy.clone())
        return torch.where(_rows(unsafe, action), stay, action)

    def _first_safe(self, view: ExplorerView, ranked: list[list[int]], start: torch.Tensor,
                    plan) -> tuple[torch.Tensor, list[int]]:
        """Per env the first ranked viewpoint that the task's planner (``plan``: this step's
        :meth:`~gleam_ms.explorer.planner.Planner.candidate_paths`) accepts and whose path the real collision map
        does not stop: its cell (the agent's own where none) and its index (-1 where none)."""
        b = len(ranked)
        chosen = [-1] * b
        goal = start.clone()
        walls = view.privileged_inputs().ground_truth.collision  # privileged: the real geometry
        for r in range(self.candidates_checked):
            todo = [e for e in range(b) if chosen[e] < 0 and r < len(ranked[e])]
            if not todo:
                break
            trial = start.clone()
            for e in todo:
                trial[e] = torch.as_tensor(self.views[e].cells[ranked[e][r]], device=start.device)
            paths, lengths, accepted = plan(trial)
            clear = first_collision(paths, lengths, walls) < 0
            for e in todo:
                if bool(accepted[e]) and bool(clear[e]):
                    chosen[e] = ranked[e][r]
                    goal[e] = trial[e]
        return goal, chosen


def _rows(flags: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
    """(B,) ``flags`` shaped to select whole rows of ``action`` ((B, 3) ``goal_se2`` or (B,) ``goal_cell``)."""
    return flags.reshape((-1,) + (1,) * (action.dim() - 1))


def _gains(views: ViewSet, unseen: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """(K,) float64 target voxels the viewpoints ``rows`` would add (the others 0): their rows of the view set
    times the unseen voxels (M,)."""
    gains = np.zeros(views.num_views, np.float64)
    gains[rows] = views.visible[rows] @ unseen
    return gains


def _via_nearest_neighbour(distance: torch.Tensor) -> torch.Tensor:
    """(B, H, W) the distance of each cell reached from its nearest 8-neighbour, one diagonal step more (inf where
    no neighbour is reached): how the planner reaches a goal cell that its own rules close."""
    finite = torch.where(torch.isinf(distance), torch.full_like(distance, 1e9), distance)
    via = -F.max_pool2d(-finite[:, None], 3, stride=1, padding=1)[:, 0] + math.sqrt(2.0)
    return torch.where(via >= 1e8, torch.full_like(via, math.inf), via)
