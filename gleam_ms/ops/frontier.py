"""Frontier cells (free space bordering the unknown) and their connected clusters, batched over envs.

Two frontier rules:

* ``"yamauchi"`` (default, Yamauchi 1997): a FREE cell with at least one UNKNOWN 4-neighbour. Cells
  beyond the map border count as not unknown.
* ``"gleam_reference"``: the GLEAM reference code's rule (reference spec section 3). With the ordering
  occupied > unknown > free, let P = 3x3 max-pool of the map (beyond the border ignored). A cell is a
  frontier iff its whole 3x3 block is free (P = free), at least one 4-neighbour's 3x3 block holds an
  unknown cell but no occupied one (P = unknown at that neighbour; beyond the border does not count),
  and the cell is not occupied. It is a band about one cell inside the free region, kept off walls.

FRONTIER codes in the input are read as FREE, so feeding an egocentric map back in is harmless.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F

from gleam_ms.core.config import CHOICES
from gleam_ms.core.constants import FREE, FRONTIER, OCCUPIED, UNKNOWN
from gleam_ms.ops.masks import code_equals

__all__ = ["frontier_mask", "FrontierClusters", "frontier_clusters", "connected_components", "approach_cells",
           "FRONTIER_VARIANTS"]

FRONTIER_VARIANTS = CHOICES["frontier_variant"]  # written once, in ExploreConfig


def _check_state(state: torch.Tensor) -> None:
    if state.dim() != 3 or state.dtype != torch.uint8:
        raise ValueError(f"state must be a (B, H, W) uint8 map, got {tuple(state.shape)} {state.dtype}")


def _any_4_neighbour(mask: torch.Tensor) -> torch.Tensor:
    """(B, H, W) bool: some 4-neighbour inside the map is True."""
    out = torch.zeros_like(mask)
    out[:, 1:] |= mask[:, :-1]
    out[:, :-1] |= mask[:, 1:]
    out[:, :, 1:] |= mask[:, :, :-1]
    out[:, :, :-1] |= mask[:, :, 1:]
    return out


def frontier_mask(state: torch.Tensor, variant: str = "yamauchi") -> torch.Tensor:
    """Frontier cells of maps ``state`` ((B, H, W) uint8 codes) -> (B, H, W) bool (rules: module doc)."""
    _check_state(state)
    free = code_equals(state, FREE) | code_equals(state, FRONTIER)
    if variant == "yamauchi":
        return free & _any_4_neighbour(code_equals(state, UNKNOWN))
    if variant == "gleam_reference":
        rank = torch.zeros(state.shape, dtype=torch.float32, device=state.device)  # free = 0
        rank[state == UNKNOWN] = 1.0
        rank[state == OCCUPIED] = 2.0
        # max_pool2d pads with -inf, so cells beyond the border never raise the maximum.
        pooled = F.max_pool2d(rank[:, None], kernel_size=3, stride=1, padding=1)[:, 0]
        block_free = pooled == 0.0
        near_unknown_only = _any_4_neighbour(pooled == 1.0)
        return block_free & near_unknown_only & (state != OCCUPIED)
    raise ValueError(f"variant must be one of {FRONTIER_VARIANTS}, got {variant!r}")


@dataclass
class FrontierClusters:
    """Connected frontier clusters per env, padded to the largest count in the batch (Kmax).

    Clusters are numbered 1..count[b] in the row-major order of their first cell.
    """

    labels: torch.Tensor
    """(B, H, W) long: 0 = not in a kept cluster, else the cluster number 1..count[b]."""
    sizes: torch.Tensor
    """(B, Kmax) long: cells per cluster (index k holds cluster k + 1); 0 = padding."""
    centroids: torch.Tensor
    """(B, Kmax, 2) float32: mean (i, j) cell index per cluster; 0 for padding."""
    count: torch.Tensor
    """(B,) long: number of clusters per env."""


def _neighbour_min(labels: torch.Tensor, connectivity: int, fill: int) -> torch.Tensor:
    """Minimum of each cell and its 4- or 8-neighbours (beyond the border = ``fill``)."""
    padded = F.pad(labels, (1, 1, 1, 1), value=fill)
    centre = padded[:, 1:-1, 1:-1]
    if connectivity == 8:  # the 3x3 box minimum is separable: rows, then columns
        rows = torch.minimum(torch.minimum(padded[:, :-2], padded[:, 1:-1]), padded[:, 2:])
        return torch.minimum(torch.minimum(rows[:, :, :-2], rows[:, :, 1:-1]), rows[:, :, 2:])
    out = torch.minimum(centre, padded[:, :-2, 1:-1])
    out = torch.minimum(out, padded[:, 2:, 1:-1])
    out = torch.minimum(out, padded[:, 1:-1, :-2])
    return torch.minimum(out, padded[:, 1:-1, 2:])


def connected_components(mask: torch.Tensor, connectivity: int = 8) -> torch.Tensor:
    """Label connected True regions of ``mask`` (B, H, W) bool -> (B, H, W) long.

    Each region gets the smallest row-major flat index (within its env) of its cells as its label;
    cells outside the mask get ``H * W``. Method (Shiloach-Vishkin style, all cells in parallel): every
    cell keeps a parent, initially itself. Each round, every cell takes the smallest parent among itself
    and its 4/8-neighbours and also hands that value to its parent ("hooking": the parent then passes
    it on to its whole tree, instead of a label moving one cell per round), then parents are replaced
    by grandparents until that changes nothing ("pointer jumping"). Rounds stop when nothing changes;
    a 16k-cell spiral, which needs ~500 rounds of plain label propagation, takes 3.
    """
    if connectivity not in (4, 8):
        raise ValueError(f"connectivity must be 4 or 8, got {connectivity}")
    B, H, W = mask.shape
    none = H * W
    flat_mask = mask.reshape(B, H * W)
    index = torch.arange(H * W, device=mask.device).expand(B, H * W)
    parent = torch.where(flat_mask, index, none)
    sentinel = torch.full((B, 1), none, dtype=torch.long, device=mask.device)
    while True:
        previous = parent
        smallest = _neighbour_min(parent.view(B, H, W), connectivity, none).view(B, H * W)
        smallest = torch.where(flat_mask, smallest, none)
        # Hook: the parent of each cell adopts the smallest label seen next to the cell.
        hooked = torch.cat((torch.minimum(parent, smallest), sentinel), dim=1)
        hooked.scatter_reduce_(1, parent, smallest, "amin")
        parent = hooked[:, :none]
        while True:  # pointer jumping
            jumped = torch.gather(torch.cat((parent, sentinel), dim=1), 1, parent)
            if torch.equal(jumped, parent):
                break
            parent = jumped
        if torch.equal(parent, previous):
            return parent.view(B, H, W)


def frontier_clusters(mask: torch.Tensor, connectivity: int = 8, min_size: int = 1) -> FrontierClusters:
    """Group frontier cells ``mask`` ((B, H, W) bool) into connected clusters (see :class:`FrontierClusters`).

    Clusters smaller than ``min_size`` cells are dropped (label 0) before numbering.
    """
    if mask.dim() != 3 or mask.dtype != torch.bool:
        raise ValueError(f"mask must be a (B, H, W) bool tensor, got {tuple(mask.shape)} {mask.dtype}")
    B, H, W = mask.shape
    device = mask.device
    roots = connected_components(mask, connectivity).view(B, H * W)
    in_mask = mask.view(B, H * W)

    # Size of every component, stored at its root cell.
    root_size = torch.zeros(B, H * W + 1, dtype=torch.long, device=device)
    root_size.scatter_add_(1, roots, in_mask.long())
    root_size = root_size[:, : H * W]
    is_kept_root = (root_size >= max(min_size, 1)) & in_mask & (roots == torch.arange(H * W, device=device))

    # Number kept roots 1..K in row-major order, then give every cell its root's number.
    number_at_root = torch.where(is_kept_root, torch.cumsum(is_kept_root.long(), dim=1), 0)
    number_at_root = torch.cat((number_at_root, torch.zeros(B, 1, dtype=torch.long, device=device)), dim=1)
    labels = torch.gather(number_at_root, 1, roots)
    count = is_kept_root.sum(dim=1)
    k_max = int(count.max()) if B > 0 else 0

    cell_i = torch.arange(H, device=device).repeat_interleave(W).to(torch.float32).expand(B, -1)
    cell_j = torch.arange(W, device=device).repeat(H).to(torch.float32).expand(B, -1)
    sizes = torch.zeros(B, k_max + 1, dtype=torch.long, device=device).scatter_add_(1, labels, torch.ones_like(labels))
    sum_i = torch.zeros(B, k_max + 1, device=device).scatter_add_(1, labels, cell_i)
    sum_j = torch.zeros(B, k_max + 1, device=device).scatter_add_(1, labels, cell_j)
    sizes = sizes[:, 1:]
    denominator = sizes.clamp_min(1).to(torch.float32)
    centroids = torch.stack((sum_i[:, 1:] / denominator, sum_j[:, 1:] / denominator), dim=-1)
    return FrontierClusters(labels=labels.view(B, H, W), sizes=sizes, centroids=centroids, count=count)


def approach_cells(frontier: torch.Tensor, radius_cells: int) -> torch.Tensor:
    """(B, H, W) bool cells within ``radius_cells`` (Chebyshev) of a cell of ``frontier`` (B, H, W) bool: where
    a frontier can be approached from (its cells border unknown space, so they are never safe themselves)."""
    grown = F.max_pool2d(frontier[:, None].float(), kernel_size=2 * radius_cells + 1, stride=1, padding=radius_cells)
    return grown[:, 0] > 0.5
