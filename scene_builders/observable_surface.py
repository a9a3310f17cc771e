"""The observable 3D coverage target: the surface voxels the task's own rig can see from its navigable space.

A surface voxel is **observable** when, from some viewpoint of the navigable space at flight height, the straight
segment to the voxel's nearest point

* has a length within the cameras' range ``[near, far]``,
* rises or falls no steeper than half the cameras' vertical field of view (the four cameras cover every heading,
  and a drone can turn, so only the elevation limits what the rig sees), and
* passes through no other occupied voxel (exact voxel traversal, Amanatides & Woo 1987) on its way; where it
  crosses an edge or a corner of the grid, every voxel meeting there counts as passed (a line of sight through
  the corner between two occupied voxels is not one). The segment ends a tenth of a voxel edge inside the
  voxel, so that a voxel touched only at an edge or a corner is not seen.

Occupied voxels are those that hold scene surface (the voxelised surface before the interior is removed: a solid
object is a closed shell of them). The viewpoints are the navigable cells nearest the centres of a
``viewpoint_spacing_m`` lattice over the navigable space, so the target depends on the scene and the rig only,
never on a policy; the scene check's oracle measures it with the real renderer from a sparser sweep.

Everything here is batched torch on the CPU: the segments of many (viewpoint, voxel) pairs are traversed at once,
and a voxel found visible is not tested again from later viewpoints.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch

__all__ = ["RigVisibility", "observable_voxels", "clear_segments"]

_EPS = 1e-6
_TOUCH_M = 1e-4
"""A segment passing this close to a voxel edge or corner touches the voxels that meet there."""
_INSET = 0.1
"""Segments end this fraction of a voxel edge inside the voxel's box."""


@dataclass(frozen=True)
class RigVisibility:
    """What the rig can see: the range and elevation limits of its cameras, and where it may fly from."""

    flight_height_m: float
    near_m: float
    far_m: float
    max_elevation_rad: float
    """Half the vertical field of view of the cameras."""
    viewpoint_spacing_m: float = 0.5
    nearest_viewpoints: int = 120
    """Viewpoints a voxel may be seen from: the nearest ones (120 on a 0.5 m lattice reach about 3 m around it)."""
    segments_per_voxel: int = 24
    """Segments traced at most per voxel, to the nearest of those viewpoints that have it in view."""


def observable_voxels(occupied: np.ndarray, surface_ijk: np.ndarray, voxel_origin: np.ndarray,
                      voxel_size_m: np.ndarray, viewpoints_xy: np.ndarray, rig: RigVisibility,
                      viewpoints_per_round: int = 6, max_crossings: int = 4_000_000) -> np.ndarray:
    """(M,) bool: which of the surface voxels ``surface_ijk`` (M, 3) some viewpoint sees (module doc).

    Each voxel tries the viewpoints nearest to it first (of the ``rig.nearest_viewpoints`` nearest), those that
    have it in view, ``viewpoints_per_round`` per round, and at most ``rig.segments_per_voxel`` segments in all; a
    voxel seen in one round is not traced again. Most visible voxels are settled in the first round by short
    segments; a voxel that none of its nearest views sees counts as hidden.

    Args:
        occupied: (X, Y, Z) bool voxels that hold scene surface (they block the line of sight).
        surface_ijk: (M, 3) int indices of the candidate voxels.
        voxel_origin, voxel_size_m: (3,) world corner of voxel (0, 0, 0) and the voxel edges, metres.
        viewpoints_xy: (V, 2) world xy of the viewpoints (at ``rig.flight_height_m``).
        rig: the cameras' limits.
        max_crossings: voxel-boundary crossings traced at once (memory).
    """
    surface = torch.as_tensor(np.asarray(surface_ijk), dtype=torch.long).reshape(-1, 3)
    visible = torch.zeros(surface.shape[0], dtype=torch.bool)
    if surface.shape[0] == 0 or len(viewpoints_xy) == 0:
        return visible.numpy()
    grid = torch.as_tensor(np.asarray(occupied, bool))
    # float32: metres to a micrometre over a hundred metres, half the memory traffic of float64.
    origin = torch.as_tensor(np.asarray(voxel_origin, np.float32))
    size = torch.as_tensor(np.asarray(voxel_size_m, np.float32))
    # The segments end just inside each voxel (a tenth of its edge): a voxel touched only along an edge or at a
    # corner shows the cameras no surface.
    box_lo = origin + (surface.to(origin.dtype) + _INSET) * size
    box_hi = box_lo + (1 - 2 * _INSET) * size
    eyes = torch.as_tensor(np.c_[np.asarray(viewpoints_xy, np.float64).reshape(-1, 2),
                                 np.full(len(viewpoints_xy), rig.flight_height_m)].astype(np.float32))
    # A line of sight runs through empty voxels joined by faces: only voxels next to the air around the
    # viewpoints can be seen (this settles the outside of a closed building without tracing it).
    candidate = torch.as_tensor(_next_to_air(np.asarray(occupied, bool), np.asarray(surface_ijk).reshape(-1, 3),
                                             np.floor((eyes.numpy() - np.asarray(voxel_origin)) /
                                                      np.asarray(voxel_size_m)).astype(np.int64)))
    ranking = _nearest_first(0.5 * (box_lo + box_hi), eyes, rig.nearest_viewpoints)  # (M, K), nearest first
    tan_elevation = math.tan(rig.max_elevation_rad)
    traced = torch.zeros(surface.shape[0], dtype=torch.long)
    for first in range(0, ranking.shape[1], viewpoints_per_round):
        todo = torch.nonzero(~visible & candidate & (traced < rig.segments_per_voxel))[:, 0]
        if todo.numel() == 0:
            break
        picks = ranking[todo, first:first + viewpoints_per_round]  # (T, k)
        eye = eyes[picks]  # (T, k, 3)
        nearest = torch.minimum(torch.maximum(eye, box_lo[todo][:, None]), box_hi[todo][:, None])
        delta = nearest - eye
        length = delta.norm(dim=2)
        in_view = (length >= rig.near_m) & (length <= rig.far_m) & \
            (delta[..., 2].abs() <= tan_elevation * delta[..., :2].norm(dim=2) + _EPS)
        traced[todo] += in_view.sum(1)
        voxel, which = torch.nonzero(in_view, as_tuple=True)
        clear = clear_segments(grid, origin, size, eye[voxel, which], nearest[voxel, which], surface[todo[voxel]],
                               max_crossings)
        visible[todo[voxel[clear]]] = True
    return visible.numpy()


def _next_to_air(occupied: np.ndarray, surface_ijk: np.ndarray, eye_cells: np.ndarray) -> np.ndarray:
    """(M,) bool: the voxels with a face-neighbour in a component of empty voxels that holds a viewpoint's voxel (or
    touches it by a face, for a viewpoint whose voxel holds surface)."""
    from scipy import ndimage

    labels, _ = ndimage.label(~occupied)  # face connectivity
    shape = np.array(occupied.shape)
    seeds = []
    for offset in np.vstack([np.zeros((1, 3), np.int64), np.eye(3, dtype=np.int64), -np.eye(3, dtype=np.int64)]):
        cells = eye_cells + offset
        ok = ((cells >= 0) & (cells < shape)).all(1)
        seeds.append(labels[tuple(cells[ok].T)])
    air = np.isin(labels, np.setdiff1d(np.concatenate(seeds), [0]))
    padded = np.pad(air, 1)
    near = np.zeros(len(surface_ijk), bool)
    for offset in np.vstack([np.eye(3, dtype=np.int64), -np.eye(3, dtype=np.int64)]):
        cells = surface_ijk + offset + 1
        near |= padded[tuple(cells.T)]
    return near


def _nearest_first(points: torch.Tensor, eyes: torch.Tensor, count: int, pairs: int = 20_000_000) -> torch.Tensor:
    """(M, K) long: for each point (M, 3), its ``count`` nearest viewpoints (V, 3) by increasing distance."""
    k = min(count, eyes.shape[0])
    chunk = max(1, pairs // eyes.shape[0])
    out = torch.empty(points.shape[0], k, dtype=torch.long)
    for start in range(0, points.shape[0], chunk):
        distance = torch.cdist(points[start:start + chunk], eyes)
        out[start:start + chunk] = torch.topk(distance, k, dim=1, largest=False, sorted=True).indices
    return out


def clear_segments(grid: torch.Tensor, origin: torch.Tensor, size: torch.Tensor, eyes: torch.Tensor,
                   ends: torch.Tensor, targets: torch.Tensor, max_crossings: int = 4_000_000,
                   near_target_crossings: int = 6) -> torch.Tensor:
    """(R,) bool: each segment ``eyes`` -> ``ends`` (R, 3) enters no occupied voxel of ``grid`` (X, Y, Z) but
    ``targets`` (R, 3) (the voxel it ends on) and its eye's own voxel.

    Exact voxel traversal without stepping: the segment crosses the boundary planes of axis ``a`` at evenly spaced
    parameters t, and the voxel it enters at each crossing has the plane's index along ``a`` and the floor of the
    crossing point along the other two axes. The ``near_target_crossings`` crossings of each axis nearest the target
    are checked first: a hidden voxel is nearly always hidden by its own neighbourhood (the far face of a wall, the
    floor under a cupboard), so most blocked segments are settled without tracing their whole length.
    """
    r = eyes.shape[0]
    clear = torch.ones(r, dtype=torch.bool)
    if r == 0:
        return clear
    direction = ends - eyes
    start_cell = torch.floor((eyes - origin) / size).long()
    counts = (torch.floor((ends - origin) / size).long() - start_cell).abs()
    # An end on a voxel face may floor into the neighbour; crossings at t >= 1 are dropped below either way.
    near = (counts - near_target_crossings).clamp(min=0)
    for low, high in ((near, counts), (torch.zeros_like(counts), near)):
        todo = torch.nonzero(clear & (high > low).any(1))[:, 0]
        widths = (high - low)[todo].max(1).values
        order = todo[torch.argsort(widths)]
        widths = (high - low)[order].max(1).values
        begin = 0
        while begin < order.numel():
            width = int(widths[min(begin + max(1, max_crossings // (3 * max(int(widths[begin]), 1))), order.numel()) - 1])
            n = max(1, max_crossings // (3 * max(width, 1)))
            rows = order[begin:begin + n]
            begin += n
            clear[rows] &= ~_blocked(grid, origin, size, eyes[rows], direction[rows], start_cell[rows], low[rows],
                                     high[rows], targets[rows])
    return clear


def _blocked(grid, origin, size, eyes, direction, start_cell, low, high, targets) -> torch.Tensor:
    """(R,) bool: one of the voxels entered at the crossings ``low`` <= m < ``high`` (R, 3) of each axis is
    occupied (and neither the target nor the eye's voxel)."""
    X, Y, Z = grid.shape
    flat = grid.reshape(-1)
    forward = direction > 0
    sign = torch.where(forward, 1, -1)
    moving = direction.abs() > 1e-9
    safe_direction = torch.where(moving, direction, torch.ones_like(direction))
    target_index, eye_index = _linear(targets, Y, Z), _linear(start_cell, Y, Z)
    nudge = _TOUCH_M / direction.norm(dim=1).clamp(min=1e-9)  # (R,) that distance in segment parameter
    blocked = torch.zeros(eyes.shape[0], dtype=torch.bool)
    for axis in range(3):
        width = int((high[:, axis] - low[:, axis]).max().item())
        if width <= 0:
            continue
        m = low[:, axis, None] + torch.arange(width)[None]  # (R, W) crossing numbers along this axis
        plane = start_cell[:, axis, None] + forward[:, axis, None].long() + sign[:, axis, None] * m
        t = (origin[axis] + plane.to(origin.dtype) * size[axis] - eyes[:, axis, None]) / safe_direction[:, axis, None]
        real = (m < high[:, axis, None]) & moving[:, axis, None] & (t < 1.0 - 1e-6)
        # The other two indices just before and just after the plane: where the segment crosses an edge or a
        # corner of the grid, every voxel it touches there counts (a line through a corner is not a way through).
        for shift in (-nudge, nudge):
            index = []
            for other in range(3):
                if other == axis:  # the entered voxel along the crossed axis: the one beyond the plane
                    index.append(start_cell[:, axis, None] + sign[:, axis, None] * (m + 1))
                else:
                    coordinate = eyes[:, other, None] + (t + shift[:, None]) * direction[:, other, None]
                    index.append(torch.floor((coordinate - origin[other]) / size[other]).long())
            i, j, k = index
            ok = real & (i >= 0) & (i < X) & (j >= 0) & (j < Y) & (k >= 0) & (k < Z)
            linear = torch.where(ok, (i * Y + j) * Z + k, 0)
            hit = flat[linear] & ok & (linear != target_index[:, None]) & (linear != eye_index[:, None])
            blocked |= hit.any(1)
    return blocked


def _linear(cells: torch.Tensor, Y: int, Z: int) -> torch.Tensor:
    """(R,) linear indices of (R, 3) voxel indices (out-of-grid ones may alias; only compared, never read)."""
    return (cells[:, 0] * Y + cells[:, 1]) * Z + cells[:, 2]
