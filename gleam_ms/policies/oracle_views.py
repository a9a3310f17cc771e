"""The privileged oracle's view sets: which observable 3D voxels each lattice viewpoint of a scene sees.

A **view set** belongs to one scene and one rig. Its viewpoints are a lattice over the scene's true navigable space
at flight height, every ``spacing_m`` (0.5 m, coarser on big floors so that there are at most ``max_views``): in
each block, the navigable cell nearest the block centre that keeps one cell of clearance, else the nearest
navigable cell. For every viewpoint, the task renders its four depth cameras at heading 0 and voxelises the points
exactly as a keyframe's 3D coverage does (:func:`gleam_ms.tasks.view_sweep.target_voxels_seen_from`).
The result is a sparse (views x target voxels) 0/1 matrix: a candidate's gain is a sparse product with the unseen
target, not a render.

Columns follow the scene's target voxels in lexicographic (i, j, k) order, which does not depend on the padding of
a batch's voxel grid, so a set is cached on disk beside the ground truth (``<cache>/views/<scene>-<digest>.npz``,
the digest covering the ground truth's content, the camera model and the lattice; ``$GLEAM_MS_VIEW_CACHE`` names
another folder for them) and reused by later runs.
Building one costs one render per viewpoint (about 0.2 viewpoints per m^2 of navigable floor).
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Optional, Union

import numpy as np
import scipy.sparse
import torch

from gleam_ms.core.atomic import atomic_path
from gleam_ms.explorer.view import ExplorerView
from gleam_ms.scene_builders.ground_truth import budget_spacing, sweep_viewpoints

__all__ = ["ViewSet", "view_lattice", "view_set_digest", "build_view_sets"]

log = logging.getLogger(__name__)

FORMAT_VERSION = 1
"""Bumped whenever what a cached view set holds changes."""


@dataclass
class ViewSet:
    """The lattice viewpoints of one scene and the target voxels each one sees (module doc)."""

    cells: np.ndarray
    """(K, 2) int64 map cells of the viewpoints."""
    xy: np.ndarray
    """(K, 2) float32 world xy of the viewpoints (their cell centres), metres; heading 0."""
    visible: scipy.sparse.csr_matrix
    """(K, M) float32 0/1: viewpoint k sees target voxel m (columns in lexicographic voxel order)."""

    @property
    def num_views(self) -> int:
        return int(self.cells.shape[0])

    def save(self, path: Path) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        with atomic_path(path) as tmp, open(tmp, "wb") as f:
            np.savez_compressed(f, version=np.int64(FORMAT_VERSION), cells=self.cells, xy=self.xy,
                                indptr=self.visible.indptr.astype(np.int64),
                                indices=self.visible.indices.astype(np.int32),
                                shape=np.asarray(self.visible.shape, np.int64))

    @classmethod
    def load(cls, path: Path) -> "ViewSet":
        with np.load(path) as z:
            if int(z["version"]) != FORMAT_VERSION:
                raise ValueError(f"{path}: view set format {int(z['version'])}, expected {FORMAT_VERSION}")
            visible = _visibility(z["indices"], z["indptr"], tuple(int(n) for n in z["shape"]))
            return cls(cells=z["cells"], xy=z["xy"], visible=visible)


def _visibility(indices: np.ndarray, indptr: np.ndarray, shape: tuple[int, int]) -> scipy.sparse.csr_matrix:
    """The 0/1 float32 (views x voxels) matrix whose row k holds the columns ``indices[indptr[k]:indptr[k + 1]]``."""
    return scipy.sparse.csr_matrix((np.ones(len(indices), np.float32), indices, indptr), shape=shape)


def view_lattice(navigable: np.ndarray, cell_size_m: float, spacing_m: float = 0.5,
                 max_views: int = 1500) -> tuple[np.ndarray, float]:
    """(K, 2) viewpoint cells over ``navigable`` (H, W) bool and the spacing used (module doc).

    The spacing grows in whole cells until the lattice has at most ``max_views`` viewpoints (big floors)."""
    from scipy import ndimage

    clear = ndimage.binary_erosion(navigable, np.ones((3, 3), bool))
    spacing = budget_spacing(navigable, cell_size_m, spacing_m, max_views,
                             count=lambda s: len(_lattice(navigable, clear, cell_size_m, s)))
    return _lattice(navigable, clear, cell_size_m, spacing), spacing


def _lattice(navigable: np.ndarray, clear: np.ndarray, cell_size_m: float, spacing_m: float) -> np.ndarray:
    block = max(1, int(round(spacing_m / cell_size_m)))
    roomy = sweep_viewpoints(clear, cell_size_m, spacing_m)
    any_cell = sweep_viewpoints(navigable, cell_size_m, spacing_m)
    taken = {tuple(c) for c in (roomy // block).tolist()}
    rest = np.array([c for c in any_cell.tolist() if tuple(np.asarray(c) // block) not in taken], np.int64)
    cells = np.concatenate([roomy.reshape(-1, 2), rest.reshape(-1, 2)]).astype(np.int64)
    return cells[np.lexsort((cells[:, 1], cells[:, 0]))]


def view_set_digest(ground_truth: Any, cfg: Any, spacing_m: float, max_views: int) -> str:
    """Content digest of what a scene's view set depends on: the ground truth, the rig and the lattice."""
    h = ground_truth.content_hash(("origin_xy", "navigable", "voxel_origin", "voxel_size_m", "surface_voxels",
                                   "observable_voxels"))
    rig = (cfg.camera_width, cfg.camera_height, cfg.camera_hfov_deg, cfg.camera_near_m, cfg.camera_far_m,
           cfg.flight_height_m, cfg.coverage_3d_pixel_stride, cfg.coverage_3d_voxels, spacing_m, max_views,
           FORMAT_VERSION)
    h.update(repr(rig).encode())
    return h.hexdigest()[:20]


def build_view_sets(view: ExplorerView, target_flat: list[torch.Tensor], spacing_m: float = 0.5,
                    max_views: int = 1500, cache_dir: Union[str, Path, None] = None) -> list[ViewSet]:
    """One :class:`ViewSet` per env of a reset task, from the disk cache where it holds one.

    Args:
        view: a privileged view of the task; its scenes' ground truths and renders are used.
        target_flat: per env, the sorted flat indices of its target voxels in the task's voxel grid (the columns).
        spacing_m, max_views: the lattice (module doc).
        cache_dir: the folder above ``views/`` (default: ``$GLEAM_MS_VIEW_CACHE``, else the ground-truth cache's root,
            ``$GLEAM_MS_CACHE`` or ``~/.cache/gleam_ms``).
    """
    from gleam_ms.scene_builders.catalog import default_cache_dir

    root = Path(cache_dir or os.environ.get("GLEAM_MS_VIEW_CACHE") or default_cache_dir())
    inputs = view.privileged_inputs()
    gts = list(inputs.scene_ground_truths)
    sets: list[Optional[ViewSet]] = [None] * view.num_envs
    paths, lattices = [], []
    for b, gt in enumerate(gts):
        name = inputs.scene_names[b]
        path = root / "views" / f"{name}-{view_set_digest(gt, view.cfg, spacing_m, max_views)}.npz"
        paths.append(path)
        lattices.append(view_lattice(np.asarray(gt.navigable, bool), gt.cell_size_m, spacing_m, max_views)[0])
        if path.exists():
            try:
                loaded = ViewSet.load(path)
                if loaded.visible.shape[1] == len(target_flat[b]) and np.array_equal(loaded.cells, lattices[b]):
                    sets[b] = loaded
            except (OSError, ValueError, KeyError):
                sets[b] = None  # a broken or stale file is rebuilt
    todo = [b for b in range(view.num_envs) if sets[b] is None]
    if todo:
        built = _sweep(view, gts, lattices, target_flat, todo)
        for b in todo:
            sets[b] = built[b]
            try:
                built[b].save(paths[b])
            except OSError as error:  # a read-only cache still gives the view set, uncached
                log.warning("could not cache the oracle's view set at %s: %s", paths[b], error)
    return sets  # type: ignore[return-value]


def _sweep(view: ExplorerView, gts: list, lattices: list[np.ndarray], target_flat: list[torch.Tensor],
           todo: list[int]) -> dict[int, ViewSet]:
    """Render the lattices of the envs ``todo`` (one viewpoint per env per render; the others render where they
    believe they are, and their rows are dropped)."""
    b_all = view.num_envs
    seen_from = view.privileged_inputs().target_voxels_seen_from
    rounds = max(len(lattices[b]) for b in todo)
    rows: dict[int, list[np.ndarray]] = {b: [] for b in todo}
    centres = {b: np.asarray(gts[b].origin_xy, np.float32) + (lattices[b].astype(np.float32) + 0.5) * gts[b].cell_size_m
               for b in todo}
    log.info("oracle view sets: rendering %s viewpoints", {b: len(lattices[b]) for b in todo})
    for r in range(rounds):
        xy = view.believed_xy.detach().cpu().numpy().astype(np.float32).copy()
        for b in todo:
            if len(centres[b]):
                xy[b] = centres[b][min(r, len(centres[b]) - 1)]
        seen = seen_from(torch.as_tensor(xy), torch.zeros(b_all))
        for b in todo:
            if r < len(centres[b]):
                columns = torch.searchsorted(target_flat[b].to(seen[b].device), seen[b])
                rows[b].append(columns.cpu().numpy().astype(np.int32))
    out = {}
    for b in todo:
        indptr = np.zeros(len(rows[b]) + 1, np.int64)
        indptr[1:] = np.cumsum([len(r) for r in rows[b]])
        indices = np.concatenate(rows[b]) if rows[b] else np.zeros(0, np.int32)
        visible = _visibility(indices, indptr, (len(rows[b]), len(target_flat[b])))
        out[b] = ViewSet(cells=lattices[b], xy=centres[b].astype(np.float32), visible=visible)
    return out
