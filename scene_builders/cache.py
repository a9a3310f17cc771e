"""Fill the ground-truth cache of a scene spec ahead of training or evaluation, in parallel on Ray if asked.

``python -m gleam_ms.scene_builders.cache SPEC [--workers N] [--ray-address ADDR] [--set FIELD=VALUE]``

Each scene's ground truth (2D maps, surface points and voxels) is computed once and cached as
``gt/<name>-<hash>.npz`` (see :mod:`gleam_ms.scene_builders.catalog`), keyed by the ground-truth settings of
:class:`~gleam_ms.core.config.ExploreConfig` (``--set`` changes them as ``gym.make(..., config=...)`` would). Scenes
already cached are only checked. ``--workers N > 1`` computes N scenes at a time in Ray tasks (the ``ray``
extra): a local loopback-only instance, or the cluster at ``--ray-address`` (the cache folder must then be
shared by the machines). Cache files are written atomically, so concurrent writers never leave a broken file.
"""

from __future__ import annotations

import argparse
import logging
import os
import sys
import time
from pathlib import Path
from typing import Iterator, Optional, Sequence

from gleam_ms.cli_common import add_overrides, configure_logging, overrides
from gleam_ms.core.config import ExploreConfig
from gleam_ms.scene_builders.catalog import SceneSource, default_cache_dir, resolve_scenes
from gleam_ms.scene_builders.ground_truth import GroundTruthConfig, env_ground_truth_config

log = logging.getLogger(__name__)

__all__ = ["env_ground_truth_config", "cache_scene", "fill_cache", "main"]


def cache_scene(source: SceneSource, gt_config: GroundTruthConfig, cache_dir: Optional[str]) -> dict:
    """Compute and cache one scene's ground truth unless it is cached already.

    Returns ``{"scene", "path", "status": "cached" | "computed" | "failed", "seconds", "error"}``.
    """
    t0 = time.perf_counter()
    path = None
    try:
        path = source.gt_cache_path(source.geometry(cache_dir), gt_config, cache_dir)
        status = "cached" if path.exists() else "computed"
        source.load(gt_config=gt_config, cache_dir=cache_dir)  # reads a good cache file, else computes and writes
        error = None
    except Exception as e:  # noqa: BLE001 - one bad scene is reported, the others go on
        status, error = "failed", f"{type(e).__name__}: {e}"
    return {"scene": source.name, "path": None if path is None else str(path), "status": status,
            "seconds": time.perf_counter() - t0, "error": error}


def fill_cache(sources: Sequence[SceneSource], gt_config: GroundTruthConfig, cache_dir: Optional[str] = None,
               workers: int = 1, ray_address: Optional[str] = None) -> Iterator[dict]:
    """Yield :func:`cache_scene`'s record of every scene as it is done (in this process, or ``workers`` Ray
    tasks at a time when ``workers > 1`` or ``ray_address`` is given)."""
    if workers <= 1 and ray_address is None:
        for source in sources:
            yield cache_scene(source, gt_config, cache_dir)
        return
    from gleam_ms.ray_cluster import connect

    ray, started = connect(ray_address, workers)
    task = ray.remote(num_cpus=1)(cache_scene)
    queue, pending = list(sources), []
    try:
        while queue or pending:
            while queue and len(pending) < workers:  # at most `workers` scenes at a time, also on a bigger cluster
                pending.append(task.remote(queue.pop(0), gt_config, cache_dir))
            (ref,), pending = ray.wait(pending, num_returns=1)
            yield ray.get(ref)
    finally:
        for ref in pending:
            ray.cancel(ref)
        if started:
            ray.shutdown()


def main(argv: Optional[Sequence[str]] = None) -> int:
    configure_logging()
    ap = argparse.ArgumentParser(prog="python -m gleam_ms.scene_builders.cache", description=__doc__.split("\n")[0])
    ap.add_argument("spec", help="scene spec (gleam_ms.scene_builders.catalog), e.g. procthor:train")
    ap.add_argument("--workers", type=int, default=1, help="scenes computed at a time (Ray, the 'ray' extra, if > 1)")
    ap.add_argument("--ray-address", default=None, metavar="ADDR",
                    help="run on this Ray cluster (e.g. auto or HOST:PORT); default: a local, loopback-only instance")
    ap.add_argument("--cache-dir", default=None,
                    help=f"cache folder (default: $GLEAM_MS_CACHE or {default_cache_dir()})")
    add_overrides(ap, help="ExploreConfig override (JSON value) that changes the ground truth, e.g. --set "
                           "flight_height_m=1.2")
    a = ap.parse_args(argv)
    if a.workers < 1:
        ap.error(f"--workers must be >= 1, got {a.workers}")
    if a.workers > 1 or a.ray_address:
        from gleam_ms.ray_cluster import INSTALL_HINT, ray_installed

        if not ray_installed():
            print(INSTALL_HINT, file=sys.stderr)
            return 2
    sources = resolve_scenes(a.spec)
    gt_config = env_ground_truth_config(ExploreConfig.from_kwargs(overrides(a.set), {}))
    cache_dir = None if a.cache_dir is None else os.fspath(Path(a.cache_dir).expanduser())
    counts = {"cached": 0, "computed": 0, "failed": 0}
    t0 = time.perf_counter()
    for k, record in enumerate(fill_cache(sources, gt_config, cache_dir, a.workers, a.ray_address), 1):
        counts[record["status"]] += 1
        detail = record["error"] if record["error"] else record["path"]
        log.info("[%d/%d] %s: %s in %.1f s (%s)", k, len(sources), record["scene"], record["status"],
                 record["seconds"], detail)
    print(f"{len(sources)} scenes in {time.perf_counter() - t0:.1f} s: {counts['computed']} computed, "
          f"{counts['cached']} already cached, {counts['failed']} failed")
    return 1 if counts["failed"] else 0


if __name__ == "__main__":
    sys.exit(main())
