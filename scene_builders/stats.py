"""Scene statistics in the style of the GLEAM paper's Table 2, and top-down pictures.

``python -m gleam_ms.scene_builders.stats procthor:test [--png] [--out docs/img]``

Per group (ProcTHOR category, dataset folder) and overall: number of scenes, mean navigable area (our ``navigable``
map: free at flight height, drone radius off obstacles), mean floor area (procedural houses and ProcTHOR JSONs:
the footprint inside the exterior walls' centre lines; meshes: the inside-the-building map), mean rooms, and NC,
an approximation of the navigation complexity (the largest geodesic / Euclidean distance ratio over pairs of
navigable cells at least 1 m apart, geodesics on the 8-connected navigable grid from 8 seeded sources). Totals are
printed in k m^2 like the paper's NS / FS columns. Only the 2D maps are computed (fast, nothing cached).
"""

from __future__ import annotations

import argparse
import sys
from collections import Counter, defaultdict
from pathlib import Path
from typing import Optional

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from gleam_ms.cli_errors import add_debug_flag, run_cli
from gleam_ms.scene_builders.catalog import resolve_scenes
from gleam_ms.scene_builders.ground_truth import GroundTruthConfig, compute_maps_2d, largest_component

__all__ = ["scene_stats", "split_stats", "format_table", "draw_top_down", "main"]


def navigation_complexity(nav: np.ndarray, cell: float, n_sources: int = 8, seed: int = 0) -> float:
    main = largest_component(nav)
    idx = np.argwhere(main)
    if len(idx) < 2:
        return float("nan")
    node = -np.ones(nav.shape, np.int64)
    node[main] = np.arange(len(idx))
    rows, cols, w = [], [], []
    for di, dj in ((1, 0), (0, 1), (1, 1), (1, -1)):
        a = idx
        b = idx + (di, dj)
        ok = (b[:, 0] >= 0) & (b[:, 1] >= 0) & (b[:, 0] < nav.shape[0]) & (b[:, 1] < nav.shape[1])
        a, b = a[ok], b[ok]
        nb = node[b[:, 0], b[:, 1]]
        keep = nb >= 0
        rows.append(node[a[keep, 0], a[keep, 1]])
        cols.append(nb[keep])
        w.append(np.full(keep.sum(), np.hypot(di, dj)))
    r, c, ww = np.concatenate(rows), np.concatenate(cols), np.concatenate(w)
    G = coo_matrix((np.r_[ww, ww], (np.r_[r, c], np.r_[c, r])), shape=(len(idx), len(idx))).tocsr()
    rng = np.random.default_rng(seed)
    src = rng.choice(len(idx), size=min(n_sources, len(idx)), replace=False)
    D = dijkstra(G, indices=src)
    best = 1.0
    for k, s in enumerate(src):
        eu = np.hypot(*(idx - idx[s]).T)
        ok = (eu * cell >= 1.0) & np.isfinite(D[k])
        if ok.any():
            best = max(best, float((D[k][ok] / eu[ok]).max()))
    return best


def scene_stats(source, config: Optional[GroundTruthConfig] = None, complexity: bool = True) -> dict:
    cfg = config or GroundTruthConfig()
    g = source.geometry()
    m = compute_maps_2d(g, cfg)
    c2 = cfg.cell_size_m**2
    floor = g.metadata.get("floor_area_m2")
    if floor is None:
        fp = g.metadata.get("footprint_rects")
        floor = float(sum((r[2] - r[0]) * (r[3] - r[1]) for r in fp)) if fp else float(m["inside"].sum() * c2)
    return {
        "name": g.name,
        "group": source.group,
        "navigable_m2": float(m["navigable"].sum() * c2),
        "floor_m2": float(floor),
        "rooms": g.metadata.get("num_rooms"),
        "boxes": int(len(g.boxes)),
        "nc": navigation_complexity(m["navigable"], cfg.cell_size_m) if complexity else float("nan"),
    }


def split_stats(spec, config: Optional[GroundTruthConfig] = None, complexity: bool = True) -> list[dict]:
    return [scene_stats(s, config, complexity) for s in resolve_scenes(spec)]


def format_table(rows: list[dict]) -> str:
    groups = defaultdict(list)
    for r in rows:
        groups[r["group"]].append(r)
    groups["all"] = rows
    head = f"| {'group':<26} | {'scenes':>6} | {'NS mean m^2':>11} | {'FS mean m^2':>11} | {'rooms':>5} | " \
           f"{'NC':>5} | {'boxes':>5} | {'NS total':>8} | {'FS total':>8} |"
    lines = [head, "|" + "|".join("-" * (len(x)) for x in head.split("|")[1:-1]) + "|"]

    def mean(vals):
        v = [x for x in vals if x is not None and np.isfinite(x)]
        return float(np.mean(v)) if v else float("nan")

    for gname, rs in groups.items():
        rooms = mean([r["rooms"] for r in rs])
        lines.append(
            f"| {gname:<26} | {len(rs):>6} | {mean([r['navigable_m2'] for r in rs]):>11.1f} | "
            f"{mean([r['floor_m2'] for r in rs]):>11.1f} | {rooms:>5.2f} | {mean([r['nc'] for r in rs]):>5.2f} | "
            f"{mean([r['boxes'] for r in rs]):>5.0f} | {sum(r['navigable_m2'] for r in rs) / 1000:>7.2f}k | "
            f"{sum(r['floor_m2'] for r in rs) / 1000:>7.2f}k |")
    return "\n".join(lines)


def room_histogram(rows: list[dict], width: int = 50) -> str:
    cnt = Counter(r["rooms"] for r in rows if r["rooms"] is not None)
    if not cnt:
        return "(no room counts)"
    top = max(cnt.values())
    return "\n".join(f"{k:>3} rooms | {'#' * max(1, round(width * v / top)):<{width}} {v}" for k, v in sorted(cnt.items()))


def draw_top_down(geometry, path, config: Optional[GroundTruthConfig] = None, title: Optional[str] = None):
    """Top-down picture: navigable space, walls at flight height, furniture (red: reaches flight height)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle

    cfg = config or GroundTruthConfig()
    m = compute_maps_2d(geometry, cfg)
    fig, ax = plt.subplots(figsize=(6, 6))
    o = m["origin_xy"]
    sh = m["navigable"].shape
    ext = [o[0], o[0] + sh[0] * cfg.cell_size_m, o[1], o[1] + sh[1] * cfg.cell_size_m]
    ax.imshow(np.where(m["navigable"], 1.0, np.nan).T, origin="lower", extent=ext, cmap="Greens", vmin=0, vmax=3,
              interpolation="nearest")
    h = cfg.flight_height_m
    for b, k in zip(np.asarray(geometry.boxes), geometry.box_kinds):
        if k in ("floor", "ceiling"):
            continue
        z0, z1 = b[2] - b[5], b[2] + b[5]
        if k == "wall" and z0 > h + cfg.height_band_m:
            continue  # lintels over doors
        colour = "black" if k == "wall" else ("tab:red" if z1 > h - cfg.height_band_m and z0 < h + cfg.height_band_m
                                               else "tab:orange")
        ax.add_patch(Rectangle((b[0] - b[3], b[1] - b[4]), 2 * b[3], 2 * b[4], fc=colour, ec="none",
                               alpha=1.0 if k == "wall" else 0.7))
    for r in geometry.metadata.get("rooms", []):
        x0, y0, x1, y1 = max(r["rects"], key=lambda q: (q[2] - q[0]) * (q[3] - q[1]))
        ax.text((x0 + x1) / 2, (y0 + y1) / 2, r["type"], ha="center", va="center", fontsize=7, color="navy")
    ax.set_xlim(ext[0], ext[1])
    ax.set_ylim(ext[2], ext[3])
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(title or geometry.name, fontsize=9)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=80, bbox_inches="tight")
    plt.close(fig)
    return path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m gleam_ms.scene_builders.stats", description=__doc__.split("\n")[0])
    ap.add_argument("spec", nargs="?", default="procthor:test", help="scene spec (default procthor:test)")
    ap.add_argument("--png", action="store_true", help="write a top-down picture of one house per program")
    ap.add_argument("--out", default="docs/img", help="folder for --png (default docs/img)")
    ap.add_argument("--no-nc", action="store_true", help="skip the navigation-complexity column (faster)")
    a = add_debug_flag(ap).parse_args(argv)
    rows = split_stats(a.spec, complexity=not a.no_nc)
    print(f"scene spec: {a.spec}")
    print(format_table(rows))
    print("\nroom counts:")
    print(room_histogram(rows))
    if a.png:
        from gleam_ms.scene_builders.procedural import PROGRAMS, generate_apartment

        for p in PROGRAMS:
            g = generate_apartment(p, 0)
            out = draw_top_down(g, Path(a.out) / f"procthor-{p}.png",
                                title=f"{g.name}: {g.metadata['num_rooms']} rooms, {len(g.boxes)} boxes")
            print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(run_cli(main))
