"""Vacuum baseline: fly straight while it is safe; when blocked, turn by a random multiple of 9 degrees.

The robot-vacuum heuristic of Chen et al. (the paper's "Vacuum", Sec. 5) on this task's long-term goal
actions. "Safe" is judged on the agent's own map: a straight run is safe while it stays on known-free
cells farther than the task planner's clearance (drone radius + planning margin) plus ``extra_clearance_m``
(0.1 m) from known obstacles and from unknown cells
(unseen space may hide obstacles, and the task's collision check uses the real scene). With
``terminate_on_collision`` a real collision ends the episode, so "blocked" here means: the straight run
ahead is shorter than ``min_forward_m``, or the last goal was rejected or collided.

Per step and env:

1. Not blocked: move forward by the safe run ahead minus ``stop_margin_m`` (at most the action range),
   keeping the heading.
2. Blocked: turn by ``k * 9`` degrees, ``k`` drawn uniformly from the turns whose straight run is at least
   ``min_forward_m`` (equivalently: draw random 9-degree multiples until one is safe), and fly that run in
   the same keyframe. If no heading is safe, turn in place by a random multiple.
3. The task plans its own grid path to the goal, which may leave the straight line; the run is shortened
   (to 70, 45, 25 % or one cell) until that path, replayed with :meth:`gleam_ms.explorer.planner.Planner.candidate_paths`,
   stays on safe cells. If none does, the agent only turns and picks a new direction next step.

With ``goal_cell`` actions (which keep the heading) "straight ahead" is the direction of the last accepted
move.
"""

from __future__ import annotations

import math
from typing import Any, Optional

import numpy as np
import torch

from gleam_ms.explorer.planner import SAFE_EXTRA_CLEARANCE_M
from gleam_ms.explorer.view import ExplorerView
from gleam_ms.policies.base import ExplorationPolicy, as_env_index, world_goal_to_action

__all__ = ["VacuumPolicy", "straight_run_lengths"]


def straight_run_lengths(traversable: torch.Tensor, origin_xy: torch.Tensor, cell_size_m: float,
                         start_xy: torch.Tensor, headings: torch.Tensor, max_length_m: float,
                         step_m: float) -> torch.Tensor:
    """Free run length along rays, batched over envs and headings.

    Args:
        traversable: (B, H, W) bool map.
        origin_xy: (B, 2) world corner of cell (0, 0).
        cell_size_m: map cell edge.
        start_xy: (B, 2) ray origins.
        headings: (B, K) world headings, radians.
        max_length_m: longest run considered.
        step_m: sampling step along the rays (use at most half a cell).

    Returns:
        (B, K) float metres travelled from ``start_xy`` before the first sample on a non-traversable
        cell or off the map (``max_length_m`` when there is none). Samples in the start cell always pass.
    """
    b, h, w = traversable.shape
    device = traversable.device
    distances = torch.arange(1, int(math.floor(max_length_m / step_m)) + 1, device=device, dtype=torch.float32) * step_m
    direction = torch.stack([torch.cos(headings), torch.sin(headings)], -1)  # (B, K, 2)
    points = start_xy[:, None, None, :] + direction[:, :, None, :] * distances[None, None, :, None]  # (B,K,N,2)
    cells = torch.floor((points - origin_xy[:, None, None, :]) / cell_size_m).long()
    start_cell = torch.floor((start_xy - origin_xy) / cell_size_m).long()
    inside = (cells[..., 0] >= 0) & (cells[..., 0] < h) & (cells[..., 1] >= 0) & (cells[..., 1] < w)
    env = torch.arange(b, device=device)[:, None, None]
    ok = traversable[env, cells[..., 0].clamp(0, h - 1), cells[..., 1].clamp(0, w - 1)] & inside
    ok |= (cells == start_cell[:, None, None, :]).all(-1)
    blocked = ~ok
    none_blocked = torch.full_like(blocked[..., 0], len(distances), dtype=torch.long)
    first_blocked = torch.where(blocked.any(-1), blocked.float().argmax(-1), none_blocked)
    # The run ends at the last passing sample before the first blocked one.
    run = torch.where(first_blocked > 0, distances[(first_blocked - 1).clamp(min=0)],
                      torch.zeros_like(first_blocked, dtype=torch.float32))
    return torch.where(first_blocked >= len(distances), torch.full_like(run, max_length_m), run)


class VacuumPolicy(ExplorationPolicy):
    """Straight while safe, random 9-degree-multiple turn when blocked (see module doc)."""

    name = "vacuum"

    def __init__(self, turn_step_deg: float = 9.0, min_forward_m: float = 0.5, stop_margin_m: float = 0.2,
                 extra_clearance_m: float = SAFE_EXTRA_CLEARANCE_M, seed: Optional[int] = None) -> None:
        super().__init__(seed)
        if not 0 < turn_step_deg <= 180:
            raise ValueError(f"turn_step_deg must be in (0, 180], got {turn_step_deg}")
        self.turn_step_rad = math.radians(turn_step_deg)
        self.num_turns = int(round(360.0 / turn_step_deg))
        self.min_forward_m = float(min_forward_m)
        self.stop_margin_m = float(stop_margin_m)
        self.extra_clearance_m = float(extra_clearance_m)
        self._heading: Optional[torch.Tensor] = None
        self._pending_heading: Optional[torch.Tensor] = None
        self._force_turn: Any = False

    def _act(self, obs: Any, view: ExplorerView) -> torch.Tensor:
        cfg, device = view.cfg, view.device
        b = view.num_envs
        # Turn candidates k * step for k = 0 .. n-1, as signed angles in (-pi, pi].
        k = torch.arange(self.num_turns, device=device, dtype=torch.float32)
        turns = torch.remainder(k * self.turn_step_rad + math.pi, 2 * math.pi) - math.pi
        turns = torch.where(turns <= -math.pi + 1e-6, torch.full_like(turns, math.pi), turns)
        heading_now = self._current_heading(view)
        headings = heading_now[:, None] + turns[None]
        planner = view.planner()
        safe_map = planner.own_traversable(self.extra_clearance_m, unknown_is_obstacle=True)
        reach = cfg.translation_range_m  # forward-only moves always fit in the action box
        runs = straight_run_lengths(safe_map, view.frame.origin_xy, cfg.map_cell_size_m, view.believed_xy, headings, reach,
                                    step_m=cfg.map_cell_size_m / 2)
        safe = runs >= self.min_forward_m  # (B, K)

        blocked = (view.rejected_goal != 0) | view.collision | ~safe[:, 0] | self._force_turn
        # Uniform choice among the safe non-zero turns; a random turn (in place) when none is safe.
        safe_np = safe[:, 1:].cpu().numpy()
        pick = np.empty(b, np.int64)
        for i in range(b):
            options = np.flatnonzero(safe_np[i]) + 1
            pick[i] = self.rng.choice(options) if len(options) else self.rng.integers(1, self.num_turns)
        pick_t = torch.as_tensor(pick, device=device)
        choice = torch.where(blocked, pick_t, torch.zeros_like(pick_t))
        env_ix = torch.arange(b, device=device)
        run = runs[env_ix, choice]
        turn = turns[choice]
        distance = torch.where(safe[env_ix, choice], (run - self.stop_margin_m).clamp(min=0.0), torch.zeros_like(run))
        heading = heading_now + turn
        direction = torch.stack([torch.cos(heading), torch.sin(heading)], -1)

        # The task plans its own path to the goal; shorten the run until that path stays on safe cells too.
        fractions = torch.tensor([1.0, 0.7, 0.45, 0.25], device=device)
        lengths = torch.cat([distance[:, None] * fractions[None],
                             torch.full((b, 1), cfg.map_cell_size_m, device=device).minimum(distance[:, None])], 1)
        points = view.believed_xy[:, None] + lengths[..., None] * direction[:, None]
        cells = torch.floor((points - view.frame.origin_xy[:, None]) / cfg.map_cell_size_m).long()
        _, found, index = planner.first_safe_goal(cells, (lengths > 0) & (distance[:, None] > 0), safe_map)
        flown = torch.where(found, lengths[env_ix, index.clamp(min=0)], torch.zeros_like(distance))
        self._force_turn = (distance > 0) & ~found  # no safe way ahead: pick a new direction next time
        goal = view.believed_xy + flown[:, None] * direction
        self._pending_heading = heading
        return world_goal_to_action(view, goal, turn)

    def _reset(self, view: ExplorerView, env_idx=None, seed: Optional[int] = None) -> None:
        if self._heading is None or env_idx is None or self._heading.shape[0] != view.num_envs:
            self._heading = view.believed_yaw.clone()
        else:
            idx = as_env_index(env_idx, view.num_envs, view.device)
            self._heading[idx] = view.believed_yaw[idx]
        self._pending_heading = None
        self._force_turn = False

    def _current_heading(self, view: ExplorerView) -> torch.Tensor:
        """The direction "straight ahead": the agent's heading, or, with ``goal_cell`` actions (which keep the
        heading), the direction of the last accepted move."""
        if view.control_mode == "goal_se2":
            return view.believed_yaw
        if getattr(self, "_heading", None) is None or self._heading.shape[0] != view.num_envs:
            self._heading = view.believed_yaw.clone()
        if self._pending_heading is not None:
            accepted = view.rejected_goal == 0
            self._heading = torch.where(accepted, self._pending_heading, self._heading)
            self._pending_heading = None
        return self._heading
