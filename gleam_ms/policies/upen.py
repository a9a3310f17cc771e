"""UPEN (Georgakis et al., ICRA 2022, "Uncertainty-driven Planner for Exploration and Navigation"), as GLEAM
adapted it: ground-truth poses and depth, no RL, long-term goals flown by the task's planner.

Every keyframe, per env:

1. **Uncertainty.** An ensemble of :class:`~gleam_ms.predictors.occupancy_net.OccupancyNet` (4 small UNets
   trained on bootstrap samples, ``checkpoints/upen_ensemble_cpu.pt``) predicts P(occupied) over a world-aligned
   crop of the agent's map (``crop_size`` cells, 12.8 m by default); the variance across members is the epistemic
   uncertainty. Observed cells are certain (the map is built from ground-truth poses and depth), so their
   variance counts as 0.
2. **Candidate paths.** An RRT (:func:`grow_rrt`) grows from the agent's cell over the safe cells of the crop:
   known free, farther than the planner's clearance (+ ``extra_clearance_m``) from known obstacles and from
   unknown cells, as FBE keeps it (the collision check uses the real scene, so ending a move next to unseen space
   ends many episodes). Up to ``candidates`` root-to-leaf paths are drawn from the tree, keeping only leaves
   within the action range.
3. **Score.** A path's gain is the variance summed over the cells within ``gain_radius_m`` (Chebyshev) of its
   nodes (:func:`path_gains`): what flying along it could reveal, each cell counted once. The paper's sensor is a
   forward camera of a few metres; ours sees 360 degrees to 20 m, so a fixed footprint stands in for its range.
4. **Goal.** The end of the best path. The task re-plans every goal with its own planner, so candidates are
   replayed best first through it (:meth:`~gleam_ms.explorer.planner.Planner.first_safe_goal`) and the first whose task
   path stays on safe cells is flown to. With no candidate, a random planner-traversable cell within the action
   range is the goal (the task rejects it if it cannot be reached).
"""

from __future__ import annotations

from typing import Any, Optional, Sequence

import numpy as np
import torch
import torch.nn.functional as F

from gleam_ms.core.constants import UNKNOWN
from gleam_ms.predictors.egocentric_input import crop_grid, crop_window, local_map_input
from gleam_ms.predictors.occupancy_net import OccupancyNet, load_predictors, predict_probabilities
from gleam_ms.explorer.planner import SAFE_EXTRA_CLEARANCE_M
from gleam_ms.explorer.view import ExplorerView
from gleam_ms.policies.base import ExplorationPolicy, world_goal_to_action

__all__ = ["UPENPolicy", "grow_rrt", "leaf_paths", "path_gains", "segment_free"]


def segment_free(free: np.ndarray, a: np.ndarray, b: np.ndarray) -> bool:
    """Whether every cell the straight segment from cell ``a`` to cell ``b`` passes (half-cell steps) is free."""
    steps = int(np.ceil(2 * np.abs(b - a).max())) + 1
    points = np.rint(a[None] + np.linspace(0.0, 1.0, steps)[:, None] * (b - a)[None]).astype(np.int64)
    return bool(free[points[:, 0], points[:, 1]].all())


def grow_rrt(free: np.ndarray, root: Sequence[int], rng: np.random.Generator, samples: int = 300,
             step_cells: float = 5.0) -> tuple[np.ndarray, np.ndarray]:
    """A rapidly-exploring random tree (LaValle 1998) over the ``free`` cells of a grid.

    Each iteration draws a free cell, finds the nearest tree node, and steps at most ``step_cells`` towards the
    draw; the new node is kept when the segment to it crosses only free cells.

    Args:
        free: (S, S) bool cells the tree may use (the root is always allowed).
        root: the root cell (i, j).
        rng: source of the draws.
        samples: iterations.
        step_cells: the longest edge.

    Returns:
        (N, 2) int64 node cells (node 0 = root) and (N,) int64 parent indices (-1 for the root).
    """
    free = free.copy()
    free[root[0], root[1]] = True
    cells = np.argwhere(free)
    nodes = np.zeros((samples + 1, 2), np.float64)
    parents = np.full(samples + 1, -1, np.int64)
    nodes[0], n = root, 1
    for draw in cells[rng.integers(0, len(cells), size=samples)]:
        distance = np.linalg.norm(nodes[:n] - draw, axis=1)
        near = int(distance.argmin())
        if distance[near] < 1.0:
            continue
        new = nodes[near] + (draw - nodes[near]) * min(1.0, step_cells / distance[near])
        new = np.rint(new)
        if not free[int(new[0]), int(new[1])] or not segment_free(free, nodes[near], new):
            continue
        nodes[n], parents[n], n = new, near, n + 1
    return nodes[:n].astype(np.int64), parents[:n]


def leaf_paths(parents: np.ndarray, leaves: np.ndarray) -> list[np.ndarray]:
    """Node indices from the root to each of ``leaves``."""
    paths = []
    for leaf in leaves:
        path = [int(leaf)]
        while parents[path[-1]] >= 0:
            path.append(int(parents[path[-1]]))
        paths.append(np.asarray(path[::-1]))
    return paths


def _box_sum(x: torch.Tensor, radius: int, dim: int) -> torch.Tensor:
    """Sums of ``x`` over windows of ``2 * radius + 1`` along ``dim``, centred, zero outside (cumulative sums:
    the cost does not grow with the radius)."""
    size = x.shape[dim]
    padded = torch.cumsum(F.pad(x, [0, 0] * (x.dim() - 1 - dim) + [radius + 1, radius]), dim)
    return padded.narrow(dim, 2 * radius + 1, size) - padded.narrow(dim, 0, size)


def path_gains(nodes: np.ndarray, paths: Sequence[np.ndarray], uncertainty: torch.Tensor,
               radius_cells: int) -> torch.Tensor:
    """(K,) uncertainty summed over the cells within ``radius_cells`` (Chebyshev) of each path's nodes.

    Args:
        nodes: (N, 2) node cells of the tree.
        paths: K arrays of node indices.
        uncertainty: (S, S) per-cell uncertainty.
        radius_cells: half width of each node's square footprint.
    """
    size = uncertainty.shape[-1]
    marks = torch.zeros(len(paths), 1, size, size)
    for k, path in enumerate(paths):
        marks[k, 0, nodes[path, 0], nodes[path, 1]] = 1.0
    near = _box_sum(_box_sum(marks[:, 0], radius_cells, 1), radius_cells, 2) > 0
    return (near * uncertainty.cpu()[None]).flatten(1).sum(1)


class UPENPolicy(ExplorationPolicy):
    """Go to the end of the RRT path with the most ensemble uncertainty around it (see module doc)."""

    name = "upen"

    def __init__(self, models: Sequence[OccupancyNet], crop_size: int = 128, rrt_samples: int = 300,
                 rrt_step_m: float = 0.5, scored_paths: int = 48, candidates: int = 8, gain_radius_m: float = 1.5,
                 extra_clearance_m: float = SAFE_EXTRA_CLEARANCE_M, seed: Optional[int] = None) -> None:
        super().__init__(seed)
        if len(models) < 2:
            raise ValueError(f"UPEN needs an ensemble of at least 2 predictors for a variance, got {len(models)}")
        self.models = list(models)
        self.crop_size = int(crop_size)
        self.rrt_samples = int(rrt_samples)
        self.rrt_step_m = float(rrt_step_m)
        self.scored_paths = int(scored_paths)
        self.candidates = int(candidates)
        self.gain_radius_m = float(gain_radius_m)
        self.extra_clearance_m = float(extra_clearance_m)
        self.goal_cell: Optional[torch.Tensor] = None
        """(B, 2) long global cell aimed at by the last action (for inspection and tests)."""
        self.uncertainty: Optional[torch.Tensor] = None
        """(B, S, S) the last keyframe's ensemble variance over the crop (observed cells 0)."""

    @classmethod
    def from_checkpoint(cls, path: str, view: ExplorerView, seed: Optional[int] = None, deterministic: bool = True,
                        **kwargs: Any) -> "UPENPolicy":
        """The policy with the ensemble of ``path`` (:func:`~gleam_ms.predictors.occupancy_net.load_predictors`).

        ``deterministic`` has no effect: the RRT's draws come from the policy's seeded generator.
        """
        models = [m.to(view.device) for m in load_predictors(path)]
        if len(models) < 2:
            raise ValueError(f"{path!r} holds {len(models)} predictor; UPEN needs an ensemble "
                             f"(examples/train_predictor.py --members 4)")
        return cls(models, seed=seed, **kwargs)

    def _act(self, obs: Any, view: ExplorerView) -> torch.Tensor:
        cfg = view.cfg
        b, size = view.num_envs, self.crop_size
        top_left = crop_window(view, size)
        self.uncertainty = self._uncertainty(view, top_left)
        # Strict first; the planner's own rule for an agent hemmed in by unseen space; its narrow-passage cells
        # where only a doorway the drone barely fits through leads on.
        planner = view.planner()
        tiers = (planner.own_traversable(self.extra_clearance_m, unknown_is_obstacle=True), planner.own_traversable(),
                 planner.traversable(narrow=True))
        in_range = self._in_action_range(view, top_left)
        candidates = torch.full((b, self.candidates, 2), -1, dtype=torch.long)
        valid = torch.zeros(b, self.candidates, dtype=torch.bool)
        tier_of = torch.zeros(b, dtype=torch.long)
        for e in range(b):
            for k, free in enumerate(tiers):
                free_crop = crop_grid(free[e:e + 1], top_left[e:e + 1], size, fill=False)[0]
                cells, ok = self._ranked_ends(free_crop.cpu().numpy(), in_range[e].cpu().numpy(), self.uncertainty[e],
                                              cfg.map_cell_size_m)
                if ok.any():
                    break
            tier_of[e] = k
            candidates[e, : len(cells)] = torch.as_tensor(cells) + top_left[e].cpu()
            valid[e, : len(cells)] = torch.as_tensor(ok)
        device = view.device
        tier_of = tier_of.to(device)[:, None, None]
        safe = torch.where(tier_of == 0, tiers[0], torch.where(tier_of == 1, tiers[1], tiers[2]))
        goal, found, _ = planner.first_safe_goal(candidates.to(device), valid.to(device), safe)
        goal = torch.where(found[:, None], goal, self._random_goal(view))
        self.goal_cell = goal
        goal_xy = view.frame.origin_xy + (goal.float() + 0.5) * cfg.map_cell_size_m
        return world_goal_to_action(view, goal_xy)

    # ------------------------------------------------------------------ helpers
    def _uncertainty(self, view: ExplorerView, top_left: torch.Tensor) -> torch.Tensor:
        """(B, S, S) ensemble variance of P(occupied), 0 on observed cells and outside the map."""
        inputs = local_map_input(view, self.crop_size)
        variance = predict_probabilities(self.models, inputs).var(0, unbiased=False)
        state = view.map_state()
        unknown_inside = crop_grid(state == UNKNOWN, top_left, self.crop_size, fill=False)
        return variance * unknown_inside

    def _ranked_ends(self, free: np.ndarray, in_range: np.ndarray,
                     uncertainty: torch.Tensor, cell_m: float) -> tuple[np.ndarray, np.ndarray]:
        """Crop cells of the best path ends, best first (``candidates``, 2), and which of them exist."""
        root = (self.crop_size // 2, self.crop_size // 2)
        nodes, parents = grow_rrt(free, root, self.rng, self.rrt_samples, max(self.rrt_step_m / cell_m, 1.0))
        is_leaf = np.ones(len(nodes), bool)
        is_leaf[parents[parents >= 0]] = False
        leaves = np.flatnonzero(is_leaf & in_range[nodes[:, 0], nodes[:, 1]])
        leaves = leaves[leaves > 0]
        out = np.zeros((self.candidates, 2), np.int64)
        ok = np.zeros(self.candidates, bool)
        if len(leaves) == 0:
            return out, ok
        if len(leaves) > self.scored_paths:
            leaves = self.rng.choice(leaves, self.scored_paths, replace=False)
        paths = leaf_paths(parents, leaves)
        gains = path_gains(nodes, paths, uncertainty, int(round(self.gain_radius_m / cell_m))).numpy()
        gains = gains + 1e-6 * np.asarray([len(p) for p in paths])  # no uncertainty left: go farther
        best = leaves[np.argsort(-gains, kind="stable")[: self.candidates]]
        out[: len(best)], ok[: len(best)] = nodes[best], True
        return out, ok

    def _in_action_range(self, view: ExplorerView, top_left: torch.Tensor) -> torch.Tensor:
        """(B, S, S) bool crop cells whose centre an action can reach without clipping."""
        cfg = view.cfg
        if view.control_mode == "goal_se2":
            limit = cfg.translation_range_m
        else:
            limit = (cfg.ego_map_size // 2) * cfg.ego_cell_size_m
        limit -= cfg.map_cell_size_m
        steps = torch.arange(self.crop_size, device=view.device).float()
        origin = view.frame.origin_xy + (top_left.float() + 0.5) * cfg.map_cell_size_m  # centre of crop cell (0, 0)
        dx = origin[:, 0, None, None] + steps[None, :, None] * cfg.map_cell_size_m - view.believed_xy[:, 0, None, None]
        dy = origin[:, 1, None, None] + steps[None, None, :] * cfg.map_cell_size_m - view.believed_xy[:, 1, None, None]
        c, s = torch.cos(view.believed_yaw)[:, None, None], torch.sin(view.believed_yaw)[:, None, None]
        return ((c * dx + s * dy).abs() <= limit) & ((-s * dx + c * dy).abs() <= limit)

    def _random_goal(self, view: ExplorerView) -> torch.Tensor:
        """(B, 2) a random planner-traversable cell within the action range per env (the agent's cell if none)."""
        size = self.crop_size
        top_left = crop_window(view, size)
        reachable = crop_grid(view.planner().traversable(), top_left, size, fill=False) & \
            self._in_action_range(view, top_left)
        goal = view.believed_cells().clone()
        for e in range(view.num_envs):
            cells = torch.nonzero(reachable[e]).cpu().numpy()
            if len(cells):
                goal[e] = torch.as_tensor(cells[self.rng.integers(len(cells))], device=goal.device) + top_left[e]
        return goal
