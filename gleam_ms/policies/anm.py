"""ANM (Yan et al., ICCV 2023, "Active Neural Mapping"), as the GLEAM paper adapted it: ground-truth poses,
depth, an A*-style planner instead of ANM's local policy.

Per env and per episode:

1. **Neural map.** An :class:`~gleam_ms.implicit.field.ImplicitOccupancyField` (dense multi-resolution 2D
   feature grids + MLP) over the scene's map bounds at flight height, trained online: each keyframe's depth
   rays (``view.keyframe_rays()``, the rays the task's mapper fuses) give labelled points (free before a hit,
   occupied just behind it), stored in a replay buffer; ``steps_per_keyframe`` Adam steps per keyframe.
2. **Neural variability.** The field's weights are perturbed ``perturbations`` times with Gaussian noise;
   mean and variance of the predicted occupancy are taken on a coarse grid of the map (``score_cell_m``).
3. **Candidates.** Reachable cells on every ``candidate_stride_cells``-th cell of the safe set FBE uses
   (known-free, clear of known obstacles and of unknown cells by the planner's clearance + 0.1 m), within
   the task's path limit, not blacklisted, at least ``min_goal_distance_m`` away.
4. **Score.** ``view_rays`` rays of ``view_range_m`` from each candidate; along each, the variance is summed
   weighted by the transmittance of the field's own mean occupancy (a ray stops at what the neural map
   believes is a wall). The utility is that gain times ``exp(-distance_decay_per_m * geodesic distance)``.
5. **Goal.** The best candidate; the agent flies along the safe geodesic path to the farthest cell within
   the action range, checked against the task's planner as FBE does
   (:meth:`~gleam_ms.explorer.planner.Planner.first_safe_goal`). A rejected or reached target is blacklisted (a disc
   of ``blacklist_radius_m``); when no candidate's gain reaches ``min_gain`` the agent stays.

Settings come from a JSON file (``checkpoints/anm_cpu.json``: ANM trains online and ships no weights);
docs/baselines.md, section "ANM", gives the method, the deviations and the cost.
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Optional

import torch

from gleam_ms.implicit import (FieldSpec, ImplicitOccupancyField, OnlineFieldTrainer, RaySampleSpec, TrainerSpec,
                               keyframe_samples, perturbed_occupancy)
from gleam_ms.ops.planning import shortest_path
from gleam_ms.explorer.planner import SAFE_EXTRA_CLEARANCE_M
from gleam_ms.explorer.view import ExplorerView
from gleam_ms.policies.base import ExplorationPolicy, as_env_index, frontier_targets, world_goal_to_action

__all__ = ["GoalSpec", "ANMSettings", "ANMPolicy", "view_gain"]


@dataclass(frozen=True)
class GoalSpec:
    """Goal-selection settings."""

    perturbations: int = 8
    perturbation_std: float = 0.1
    """Std of the weight noise, relative to each weight tensor's RMS."""
    score_cell_m: float = 0.2
    candidate_stride_cells: int = 4
    view_rays: int = 24
    view_range_m: float = 5.0
    view_step_m: float = 0.2
    distance_decay_per_m: float = 0.1
    min_gain: float = 1e-4
    min_goal_distance_m: float = 0.5
    blacklist_radius_m: float = 0.5
    extra_clearance_m: float = SAFE_EXTRA_CLEARANCE_M
    max_waypoints: int = 12
    """Waypoints tried along the path, from the farthest in range back to the first step."""


@dataclass(frozen=True)
class ANMSettings:
    """Everything ANM needs, as stored in its JSON settings file."""

    field: FieldSpec = dataclasses.field(default_factory=FieldSpec)
    rays: RaySampleSpec = dataclasses.field(default_factory=RaySampleSpec)
    trainer: TrainerSpec = dataclasses.field(default_factory=TrainerSpec)
    goal: GoalSpec = dataclasses.field(default_factory=GoalSpec)

    @classmethod
    def from_json(cls, path: str) -> "ANMSettings":
        """Read and check a settings file; any problem is one ValueError naming the file, the key and the fix."""
        try:
            raw = json.loads(Path(path).read_text())
        except (OSError, json.JSONDecodeError) as err:
            raise ValueError(f"ANM settings {path!r} is not readable JSON ({err}); see checkpoints/anm_cpu.json "
                             f"for the format") from None
        if not isinstance(raw, dict) or raw.get("method") != "anm":
            raise ValueError(f"ANM settings {path!r} must be a JSON object with \"method\": \"anm\"")
        sections = {f.name: f.type for f in dataclasses.fields(cls)}
        unknown = sorted(set(raw) - set(sections) - {"method", "description"})
        if unknown:
            raise ValueError(f"ANM settings {path!r}: unknown section(s) {unknown}; allowed: {sorted(sections)}")
        parts = {name: _section(path, name, spec_cls, raw.get(name, {}))
                 for name, spec_cls in ((f.name, type(f.default_factory())) for f in dataclasses.fields(cls))}
        if parts["goal"].perturbations < 2:
            raise ValueError(f"ANM settings {path!r}: goal.perturbations must be >= 2 (a variance needs two "
                             f"copies), got {parts['goal'].perturbations}")
        return cls(**parts)

    def to_json(self) -> dict:
        """The settings as the JSON object :meth:`from_json` reads."""
        return {"method": "anm", **{f.name: dataclasses.asdict(getattr(self, f.name)) for f in dataclasses.fields(self)}}


def _section(path: str, name: str, spec_cls: type, values: Any) -> Any:
    """One section of the settings file as its dataclass, every value checked against the default's type."""
    if not isinstance(values, dict):
        raise ValueError(f"ANM settings {path!r}: section {name!r} must be an object, got {values!r}")
    defaults = spec_cls()
    allowed = {f.name: getattr(defaults, f.name) for f in dataclasses.fields(spec_cls)}
    kwargs = {}
    for key, value in values.items():
        if key not in allowed:
            raise ValueError(f"ANM settings {path!r}: unknown key {name}.{key}; allowed: {sorted(allowed)}")
        kwargs[key] = _checked(path, f"{name}.{key}", allowed[key], value)
    return spec_cls(**kwargs)


def _checked(path: str, key: str, default: Any, value: Any) -> Any:
    """``value`` if it has the default's kind and is positive (``min_gain`` may be 0), else a ValueError."""
    if isinstance(default, (tuple, list)):
        ok = isinstance(value, list) and value and all(_is_number(v) and v > 0 for v in value)
        if not ok:
            raise ValueError(f"ANM settings {path!r}: {key} must be a non-empty list of positive numbers, "
                             f"got {value!r}")
        return tuple(float(v) for v in value)
    kind = int if isinstance(default, int) else float
    if not _is_number(value) or (kind is int and not float(value).is_integer()):
        raise ValueError(f"ANM settings {path!r}: {key} must be {'an integer' if kind is int else 'a number'}, "
                         f"got {value!r}")
    if value < 0 or (value == 0 and not key.endswith(("min_gain", "distance_decay_per_m", "extra_clearance_m"))):
        raise ValueError(f"ANM settings {path!r}: {key} must be > 0, got {value!r}")
    return kind(value)


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def view_gain(mean: torch.Tensor, variance: torch.Tensor, origin_xy: torch.Tensor, cell_m: float,
              viewpoints: torch.Tensor, rays: int, range_m: float, step_m: float) -> torch.Tensor:
    """Uncertainty a viewpoint would see: variance summed along rays, weighted by the field's transmittance.

    Args:
        mean, variance: (H, W) occupancy mean and variance on a grid of ``cell_m`` cells (row = x, col = y).
        origin_xy: (2,) world xy of the grid's corner.
        cell_m: the grid's cell size.
        viewpoints: (N, 2) world xy.
        rays, range_m, step_m: ``rays`` evenly spread directions, sampled every ``step_m`` up to ``range_m``.

    Returns:
        (N,) mean over rays of sum_k T_k var_k, with T_k = prod_{j<k} (1 - mean_j); points off the grid stop
        a ray (T = 0).
    """
    h, w = mean.shape
    angles = torch.arange(rays, dtype=torch.float32) * (2 * math.pi / rays)
    steps = torch.arange(1, int(range_m / step_m) + 1, dtype=torch.float32) * step_m
    offsets = torch.stack([torch.cos(angles), torch.sin(angles)], -1)[:, None] * steps[None, :, None]  # (R, S, 2)
    points = viewpoints[:, None, None] + offsets[None]  # (N, R, S, 2)
    cells = torch.floor((points - origin_xy) / cell_m).long()
    inside = (cells[..., 0] >= 0) & (cells[..., 0] < h) & (cells[..., 1] >= 0) & (cells[..., 1] < w)
    flat = cells[..., 0].clamp(0, h - 1) * w + cells[..., 1].clamp(0, w - 1)
    occ = torch.where(inside, mean.reshape(-1)[flat], torch.ones_like(flat, dtype=torch.float32))
    var = torch.where(inside, variance.reshape(-1)[flat], torch.zeros_like(occ))
    transmittance = torch.cumprod(torch.cat([torch.ones_like(occ[..., :1]), 1.0 - occ[..., :-1]], -1), -1)
    return (transmittance * var).sum(-1).mean(-1)


class ANMPolicy(ExplorationPolicy):
    """Active Neural Mapping with the task's planner as its local policy (module doc for the algorithm).

    Args:
        settings: field, ray-sampling, optimisation and goal settings.
        seed: seed of the field's initial weights, the ray draws and the weight perturbations.
    """

    name = "anm"

    def __init__(self, settings: ANMSettings = ANMSettings(), seed: Optional[int] = None) -> None:
        super().__init__(seed)
        self.settings = settings
        self.generator = torch.Generator().manual_seed(0 if seed is None else int(seed))
        self.trainers: list[Optional[OnlineFieldTrainer]] = []
        self.blacklist: Optional[torch.Tensor] = None
        """(B, H, W) bool map cells no longer to aim at in this episode."""
        self.target_cell: Optional[torch.Tensor] = None
        """(B, 2) long candidate aimed at by the last action, -1 when none."""
        self.last_gain: Optional[torch.Tensor] = None
        """(B,) the chosen candidate's view gain (0 when staying), for inspection."""
        self.uncertainty: list[Optional[tuple[torch.Tensor, torch.Tensor]]] = []
        """Per env, the latest (mean, variance) grids of ``score_cell_m`` (for inspection and figures)."""

    @classmethod
    def from_checkpoint(cls, path: str, view: ExplorerView, seed: Optional[int] = None,
                        deterministic: bool = True) -> "ANMPolicy":
        """The policy with the settings of a JSON file (ANM has no weights; ``deterministic`` changes nothing:
        for a given seed its choices are always the same)."""
        return cls(ANMSettings.from_json(path), seed=seed)

    # ------------------------------------------------------------------ episodes
    def _reset(self, view: ExplorerView, env_idx=None, seed: Optional[int] = None) -> None:
        if seed is not None:
            self.generator = torch.Generator().manual_seed(int(seed))
        b, (h, w), device = view.num_envs, view.frame.shape, view.device
        full = self.blacklist is None or env_idx is None or self.blacklist.shape != (b, h, w)
        if full:
            self.blacklist = torch.zeros(b, h, w, dtype=torch.bool, device=device)
            self.target_cell = torch.full((b, 2), -1, dtype=torch.long, device=device)
            self.last_gain = torch.zeros(b, device=device)
            self.trainers, self.uncertainty = [None] * b, [None] * b
        idx = as_env_index(env_idx, b, device)
        self.blacklist[idx] = False
        self.target_cell[idx] = -1
        for i in idx.tolist():
            self.trainers[i] = self._new_trainer(view, i)
            self.uncertainty[i] = None

    def _new_trainer(self, view: ExplorerView, i: int) -> OnlineFieldTrainer:
        """A fresh field over env ``i``'s map bounds and its optimiser."""
        h, w = view.frame.shape
        extent = [h * view.cfg.map_cell_size_m, w * view.cfg.map_cell_size_m]
        field = ImplicitOccupancyField(view.frame.origin_xy[i].cpu().tolist(), extent, self.settings.field,
                                       generator=self.generator)
        return OnlineFieldTrainer(field, self.settings.trainer, generator=self.generator)

    # ------------------------------------------------------------------ acting
    def _act(self, obs: Any, view: ExplorerView) -> torch.Tensor:
        b, (h, w) = view.num_envs, view.frame.shape
        if self.blacklist is None or self.blacklist.shape != (b, h, w) or None in self.trainers:
            self._reset(view, None, None)
        self.update_fields(view)
        return self.select_goal(view)

    def select_goal(self, view: ExplorerView) -> torch.Tensor:
        """The action to the best viewpoint on the fields as they are (goal selection of one keyframe)."""
        self._blacklist_done_targets(view)
        planner = view.planner()
        frontiers = frontier_targets(view, planner.inflation_cells(self.settings.goal.extra_clearance_m) + 1)
        safe, distance = planner.safe_reachable(self.settings.goal.extra_clearance_m, targets=frontiers)
        start = view.believed_cells()
        target, has_goal = self.choose_targets(view, distance)
        candidates, valid = self._path_waypoints(view, safe, distance, start, target)
        waypoint, found, _ = planner.first_safe_goal(candidates, valid & has_goal[:, None], safe)
        unusable = has_goal & ~found
        if bool(unusable.any()):
            self._blacklist_around(target, unusable, view.cfg.map_cell_size_m)
        moving = has_goal & found
        self.target_cell = torch.where(moving[:, None], target, torch.full_like(target, -1))
        goal_xy = view.frame.origin_xy + (waypoint.float() + 0.5) * view.cfg.map_cell_size_m
        goal_xy = torch.where(moving[:, None], goal_xy, view.believed_xy)  # nothing worth seeing: stay
        return world_goal_to_action(view, goal_xy)

    def update_fields(self, view: ExplorerView) -> None:
        """Train every env's field on the latest keyframe's rays (the field update of one keyframe)."""
        cfg = view.cfg
        depth, intrinsic, cam2world = view.keyframe_rays()
        for i, trainer in enumerate(self.trainers):
            xy, labels = keyframe_samples(depth[i], intrinsic[i], cam2world[i], cfg.flight_height_m,
                                          cfg.map_height_band_m, cfg.camera_far_m, self.settings.rays,
                                          generator=self.generator)
            trainer.add_keyframe(xy, labels)


    def uncertainty_grid(self, view: ExplorerView, i: int) -> tuple[torch.Tensor, torch.Tensor]:
        """Env ``i``'s field under weight perturbation: (X, Y) mean and variance on ``score_cell_m`` cells."""
        g = self.settings.goal
        fld = self.trainers[i].field
        nx, ny = (max(1, math.ceil(float(e) / g.score_cell_m - 1e-6)) for e in fld.extent_m.tolist())
        ix = torch.arange(nx, dtype=torch.float32)
        iy = torch.arange(ny, dtype=torch.float32)
        centres = torch.stack(torch.meshgrid(ix, iy, indexing="ij"), -1).reshape(-1, 2)
        centres = fld.origin_xy + (centres + 0.5) * g.score_cell_m
        mean, variance = perturbed_occupancy(fld, centres, g.perturbations, g.perturbation_std, self.generator)
        self.uncertainty[i] = (mean.reshape(nx, ny), variance.reshape(nx, ny))
        return self.uncertainty[i]

    def choose_targets(self, view: ExplorerView, distance: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The candidate of highest utility per env (goal selection of one keyframe).

        Args:
            view: the policy's view.
            distance: (B, H, W) geodesic distance in cells from the agents over the safe cells.

        Returns:
            (B, 2) long target cells (the agent's cell where none) and (B,) bool whether there is one.
        """
        g, cfg = self.settings.goal, view.cfg
        cell = cfg.map_cell_size_m
        b, h, w = distance.shape
        lattice = torch.zeros(h, w, dtype=torch.bool, device=distance.device)
        lattice[::g.candidate_stride_cells, ::g.candidate_stride_cells] = True
        dist_m = distance * cell
        ok = lattice & torch.isfinite(dist_m) & (dist_m <= cfg.max_path_length_m - cell) & \
            (dist_m >= g.min_goal_distance_m) & ~self.blacklist
        target, has = view.believed_cells().clone(), torch.zeros(b, dtype=torch.bool, device=distance.device)
        self.last_gain = torch.zeros(b, device=distance.device)
        for i in range(b):
            mean, variance = self.uncertainty_grid(view, i)
            cells = ok[i].nonzero()
            if len(cells) == 0:
                continue
            xy = view.frame.origin_xy[i].cpu() + (cells.cpu().float() + 0.5) * cell
            gain = view_gain(mean, variance, self.trainers[i].field.origin_xy, g.score_cell_m, xy, g.view_rays,
                             g.view_range_m, g.view_step_m)
            utility = gain * torch.exp(-g.distance_decay_per_m * dist_m[i, cells[:, 0], cells[:, 1]].cpu())
            utility = torch.where(gain >= g.min_gain, utility, torch.full_like(utility, -1.0))
            best = int(utility.argmax())
            if float(utility[best]) < 0:
                continue
            target[i], has[i] = cells[best], True
            self.last_gain[i] = float(gain[best])
        return target, has

    # ------------------------------------------------------------------ helpers
    def _blacklist_done_targets(self, view: ExplorerView) -> None:
        """Blacklist last step's target where the task rejected the goal or the agent has reached it."""
        had = self.target_cell[:, 0] >= 0
        near = (view.believed_cells() - self.target_cell).float().norm(dim=1) * view.cfg.map_cell_size_m
        done = had & ((view.rejected_goal != 0) | (near <= self.settings.goal.min_goal_distance_m))
        if bool(done.any()):
            self._blacklist_around(self.target_cell, done, view.cfg.map_cell_size_m)

    def _blacklist_around(self, cells: torch.Tensor, which: torch.Tensor, cell_m: float) -> None:
        b, h, w = self.blacklist.shape
        r = max(int(round(self.settings.goal.blacklist_radius_m / cell_m)), 0)
        ii = torch.arange(h, device=cells.device)[None, :, None] - cells[:, 0, None, None]
        jj = torch.arange(w, device=cells.device)[None, None, :] - cells[:, 1, None, None]
        self.blacklist |= (ii ** 2 + jj ** 2 <= r * r) & which[:, None, None]

    def _path_waypoints(self, view: ExplorerView, safe: torch.Tensor, distance: torch.Tensor, start: torch.Tensor,
                        target: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Waypoints on the safe path to ``target``: the farthest cell within the action range and the path
        limit first, then nearer ones down to the first step; (B, K, 2) cells and (B, K) bool valid."""
        cfg, b = view.cfg, safe.shape[0]
        paths, lengths, _ = shortest_path(safe, start, target, connectivity=cfg.path_connectivity, distance=distance)
        steps = paths.shape[1]
        if steps < 2:
            return start[:, None], torch.zeros(b, 1, dtype=torch.bool, device=safe.device)
        env_ix = torch.arange(b, device=safe.device)
        valid = (torch.arange(steps, device=safe.device)[None] < lengths[:, None]) & (paths[..., 0] >= 0)
        delta = view.frame.origin_xy[:, None] + (paths.float() + 0.5) * cfg.map_cell_size_m - view.believed_xy[:, None]
        c, s = torch.cos(view.believed_yaw)[:, None], torch.sin(view.believed_yaw)[:, None]
        forward, left = c * delta[..., 0] + s * delta[..., 1], -s * delta[..., 0] + c * delta[..., 1]
        h, w = safe.shape[1:]
        along = distance[env_ix[:, None], paths[..., 0].clamp(0, h - 1), paths[..., 1].clamp(0, w - 1)]
        limit = cfg.translation_range_m - 0.5 * cfg.map_cell_size_m
        within = (forward.abs() <= limit) & (left.abs() <= limit) & valid & \
            (along <= cfg.max_path_length_m / cfg.map_cell_size_m - 1.0)
        leaves = ~within
        first_out = torch.where(leaves.any(1), leaves.float().argmax(1), torch.full_like(lengths, steps))
        last_in = (first_out - 1).clamp(min=0)
        fractions = torch.linspace(1.0, 0.0, self.settings.goal.max_waypoints, device=safe.device)
        index = 1 + ((last_in - 1).clamp(min=0)[:, None].float() * fractions[None]).round().long()
        index = index.clamp(max=steps - 1)
        ok = (last_in[:, None] >= 1) & (index < lengths[:, None])
        return paths[env_ix[:, None], index], ok
